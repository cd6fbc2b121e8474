"""Success statistics and the report stage, from synthetic evaluation metrics files."""
import json

import numpy as np
import pytest

from motionfield.evaluation.closed_loop import EpisodeResult
from motionfield.evaluation.config import MethodConfig
from motionfield.evaluation.pipeline import summarise
from motionfield.evaluation.report import MetricsFileError, run
from motionfield.evaluation.stats import reduction_interval, wilson_interval
from motionfield.io import save_json
from motionfield.stage import run_stage


@pytest.mark.parametrize("k,n,lo,hi", [
    (0, 5, 0.0, 0.43448), (5, 5, 0.56552, 1.0), (3, 10, 0.10779, 0.60322), (1, 2, 0.09453, 0.90547),
    (50, 100, 0.40383, 0.59617),
])
def test_wilson_interval_matches_reference_values(k, n, lo, hi):
    np.testing.assert_allclose(wilson_interval(k, n), (lo, hi), atol=5e-5)


def test_wilson_interval_edge_cases():
    assert wilson_interval(0, 0) == (0.0, 1.0)
    a, b = wilson_interval(3, 10, confidence=0.99)
    c, d = wilson_interval(3, 10)
    assert a < c and b > d
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(4, 3)


def _episode(seed, success, steps=30):
    return EpisodeResult(seed=seed, success=success, steps=steps, steps_to_success=steps if success else None,
                         step_limit=60, path_dev_mean_m=0.004, path_dev_max_m=0.01, final_goal_error_m=0.002,
                         holds=1, compute_s=[0.05] * steps, sim_s=[0.03] * steps,
                         progress=1.0 if success else 0.25,
                         task_metrics={"success": float(success), "yaw_err_deg": 5.0 if success else 40.0 + seed % 7})


RATES = {"ours": [4, 5, 3, 4, 3], "direct": [1, 2, 0, 1, 0], "oracle": [5, 5, 4, 5, 4],
         "gaussian": [None, None, None, 0, 1], "no_masked_noise": [None, None, None, 1, 1],
         "no_mask_aug": [None, None, None, 2, 1]}
TASKS = ["rotate", "track", "push", "wrench", "insert"]


def _write_synthetic(root):
    for m, ks in RATES.items():
        for task, k in zip(TASKS, ks):
            if k is None:
                continue
            eps = [_episode(100000 + i, i < k) for i in range(5)]
            s = summarise(eps, task, m, MethodConfig(label=f"label of {m}"), fps=15.0)
            save_json(root / "metrics" / "eval" / task / f"{m}.json", s)
    save_json(root / "metrics" / "estimator.json", {"waving": {
        "direct": {"translation_mse": 4e-5, "rotation_fro": 0.08},
        "estimator": {"translation_mse": 1.5e-5, "rotation_fro": 0.05}, "translation_mse_reduction": 0.625,
        "translation_mse_reduction_ci95": {"lo": 0.41, "hi": 0.73},
        "decomposition": {"same_lookup": {"tracker": {"translation_mse_reduction": -0.06},
                                          "exact_tracks": {"translation_mse_reduction": 0.02}}}},
        "synthetic": {"estimator": {"motion_epe_mm": 1.2}}})


def test_summarise_figures():
    s = summarise([_episode(1, True, 20), _episode(2, False, 60)], "rotate", "ours", MethodConfig(), fps=15.0)
    assert s["success_rate"] == 0.5 and s["successes"] == 1 and s["episodes"] == 2
    np.testing.assert_allclose(s["success_ci95"], wilson_interval(1, 2))
    assert s["steps_to_success"] == 20 and s["time_to_success_s"] == pytest.approx(20 / 15)
    assert s["control_rate_hz"] == pytest.approx(20.0) and s["loop_rate_hz"] == pytest.approx(12.5)
    assert s["path_deviation_mm"] == pytest.approx(4.0) and s["hold_fraction"] == pytest.approx(2 / 80)
    json.dumps(s)  # JSON-ready


@pytest.mark.slow
def test_report_renders_tables_plots_and_dvc_metrics(tmp_path):
    _write_synthetic(tmp_path)
    metrics = run_stage("report", run, preset="smoke", root=tmp_path)
    summary = json.loads((tmp_path / "metrics" / "summary.json").read_text())
    assert summary["rotate"]["ours"]["success_rate"] == pytest.approx(0.8)
    assert summary["push"]["direct"]["success_rate"] == 0.0
    assert summary["mean"]["ours"]["success_rate"] == pytest.approx(np.mean(RATES["ours"]) / 5)
    assert summary["mean"]["gaussian"]["tasks"] == 2
    assert summary["ablation"]["no_mask_aug"]["success_rate"] == pytest.approx(3 / 10)
    assert metrics["mean.direct.success_rate"] == pytest.approx(np.mean(RATES["direct"]) / 5)
    md = (tmp_path / "reports" / "summary.md").read_text()
    assert "| task | label of ours | label of direct | label of oracle |" in md
    assert "**80%** [38%, 96%] (4/5)" in md            # rotate / ours with its Wilson interval
    assert "**mean over tasks**" in md
    assert "| label of no_mask_aug | **30%**" in md       # Table 2 row, pooled over wrench + insert
    assert "Translation MSE reduction vs direct: **62%**, 95% interval 41% to 73% over the videos" in md
    assert "(like for like): -6% with the tracker's tracks, 2% with the simulator's exact tracks." in md
    # where the episodes end: rotate / direct has 1 success of 5, so the median yaw error is a failure's
    row = next(r for r in md.splitlines() if r.startswith("| rotate | label of direct | yaw_err_deg"))
    assert float(row.split("yaw_err_deg ")[1].split(" ")[0]) >= 40
    # path following: rotate / ours reached the path's end in 4 of 5 episodes, a quarter of it in the fifth
    row = next(r for r in md.splitlines() if r.startswith("| rotate | label of ours | 80% |"))
    assert row.split(" | ")[3] == f"{(4 + 0.25) / 5:.2f}" and "| path progress |" in md
    for name in ("success", "ablation", "estimator"):
        assert (tmp_path / "reports" / "plots" / f"{name}.png").stat().st_size > 1000
        assert f"plots/{name}.png" in md


@pytest.mark.slow
def test_report_copies_estimator_plots_handles_absent_metrics_and_rejects_bad_files(tmp_path):
    import imageio.v2 as imageio

    _write_synthetic(tmp_path)
    (tmp_path / "metrics" / "estimator.json").unlink()
    (tmp_path / "metrics" / "estimator_plots").mkdir()
    imageio.imwrite(tmp_path / "metrics" / "estimator_plots" / "robustness.png", np.zeros((8, 8, 3), np.uint8))
    run_stage("report", run, preset="smoke", root=tmp_path)
    md = (tmp_path / "reports" / "summary.md").read_text()
    assert "absent" in md and "](plots/estimator/robustness.png)" in md
    assert (tmp_path / "reports" / "plots" / "estimator" / "robustness.png").exists()
    bad = tmp_path / "metrics" / "eval" / "rotate" / "broken.json"
    bad.write_text("{not json")
    with pytest.raises(MetricsFileError, match="broken.json"):
        run_stage("report", run, preset="smoke", root=tmp_path)


def test_reduction_interval_resamples_whole_videos():
    rng = np.random.default_rng(0)
    groups = np.repeat([f"v{i}" for i in range(20)], 30)
    direct = rng.gamma(1.0, 0.6, groups.size)
    est = 0.7 * direct                                                       # 30% lower on every pair
    lo, hi = reduction_interval(est, direct, groups, 500, seed=0)
    assert lo == pytest.approx(0.3) and hi == pytest.approx(0.3)            # a ratio every resample keeps
    video_gain = np.repeat(rng.uniform(0.2, 1.4, 20), 30)                   # the gain varies by video only
    lo, hi = reduction_interval(video_gain * direct, direct, groups, 500, seed=0)
    point = 1 - (video_gain * direct).sum() / direct.sum()
    assert lo < point < hi and hi - lo > 0.1
    assert np.isnan(reduction_interval(est[:30], direct[:30], groups[:30], 500, seed=0)).all()   # one video
    with pytest.raises(ValueError, match="one length"):
        reduction_interval(est, direct[:-1], groups, 10, seed=0)


def test_the_full_method_alone_is_no_ablation(tmp_path):
    """The tiny preset evaluates only ours on the ablation tasks: no Table 2 row, summary key or plot of one."""
    from motionfield.evaluation.config import ReportConfig
    from motionfield.evaluation.report import collect, plot_ablation, render_markdown, summary_json

    rc = ReportConfig()
    for task in rc.ablation_tasks:
        s = summarise([_episode(1, True), _episode(2, False)], task, "ours", MethodConfig(label="Ours"), fps=15.0)
        save_json(tmp_path / task / "ours.json", s)
    ev = collect(tmp_path, rc)
    assert "ablation" not in summary_json(ev, rc) and plot_ablation(ev, rc) is None
    md = render_markdown(ev, rc, None, "tiny", {})
    assert "_No ablation ran" in md and "| Ours | **50%**" not in md
    s = summarise([_episode(3, False)], "insert", "gaussian", MethodConfig(label="Gaussian"), fps=15.0)
    save_json(tmp_path / "insert" / "gaussian.json", s)
    ev = collect(tmp_path, rc)
    assert set(summary_json(ev, rc)["ablation"]) == {"gaussian", "ours"}
    assert "| Ours | **50%**" in render_markdown(ev, rc, None, "tiny", {})
