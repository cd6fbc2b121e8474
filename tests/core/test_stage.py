import subprocess
import sys
from pathlib import Path

import mlflow
import numpy as np
import pytest

from motionfield import io as mio
from motionfield.config import REPO_ROOT
from motionfield.stage import _with_hydra_defaults, run_stage


def _probe(cfg, ctx):
    p = ctx.out("data/probe/out.txt")
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(str(cfg.run.seed))
    return {"seed_metric": float(cfg.run.seed)}


def test_run_stage_logs_one_run_with_tags_params_and_config(tmp_path):
    metrics = run_stage("probe", _probe, ["run.seed=7"], preset="smoke", root=tmp_path)
    assert metrics == {"seed_metric": 7.0}
    assert (tmp_path / "data/probe/out.txt").read_text() == "7"
    runs = mlflow.search_runs(experiment_names=["motionfield"], filter_string="tags.stage = 'probe'")
    row = runs.iloc[0]
    assert row["params.run.seed"] == "7"
    assert row["metrics.seed_metric"] == 7.0
    assert row["tags.git_commit"]
    art = mlflow.artifacts.download_artifacts(run_id=row["run_id"], artifact_path="config.yaml",
                                              dst_path=str(tmp_path / "dl"))
    assert "seed: 7" in Path(art).read_text()


def test_failed_stage_raises_and_marks_run_failed(tmp_path):
    def boom(cfg, ctx):
        raise RuntimeError("kaput")

    with pytest.raises(RuntimeError, match="kaput"):
        run_stage("boom", boom, preset="smoke", root=tmp_path)
    runs = mlflow.search_runs(experiment_names=["motionfield"], filter_string="tags.stage = 'boom'")
    assert runs.iloc[0]["status"] == "FAILED"


def test_hydra_defaults_keep_options_first_and_user_overrides_win():
    args = _with_hydra_defaults(["--config-dir", ".", "--config-name", "params", "hydra.run.dir=x", "a=1"])
    assert args[:4] == ["--config-dir", ".", "--config-name", "params"]
    assert "hydra.run.dir=." not in args and args[-2:] == ["hydra.run.dir=x", "a=1"]
    multi = _with_hydra_defaults(["-m", "a=1,2"])
    assert multi[0] == "-m" and any(a.startswith("hydra.sweep.dir=") for a in multi)


@pytest.mark.slow
def test_hydra_multirun_jobs_write_into_their_own_folders_and_are_child_runs(tmp_path):
    script = tmp_path / "probe.py"
    script.write_text(
        "import sys\nsys.path.insert(0, %r)\n" % str(Path(__file__).parent)
        + "from test_stage import _probe\nfrom motionfield.stage import stage_main\n"
        "stage_main('probe', _probe)\n")
    sweep = tmp_path / "sweep"
    r = subprocess.run([sys.executable, str(script), "-m", "run.seed=1,2", f"hydra.sweep.dir={sweep}"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert (sweep / "0/data/probe/out.txt").read_text() == "1"
    assert (sweep / "1/data/probe/out.txt").read_text() == "2"
    assert not (tmp_path / "data").exists()
    parent = (sweep / "mlflow_parent_run_id").read_text().strip()
    runs = mlflow.search_runs(experiment_names=["motionfield"], filter_string="tags.stage = 'probe'")
    kids = runs[runs["tags.mlflow.parentRunId"] == parent]
    assert sorted(kids["params.run.seed"]) == ["1", "2"]


def test_atomic_path_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "out"
    with pytest.raises(ValueError):
        with mio.atomic_path(target, is_dir=True) as tmp:
            (tmp / "a.txt").write_text("partial")
            raise ValueError("fail mid-write")
    assert not target.exists() and list(tmp_path.iterdir()) == []
    with mio.atomic_path(target, is_dir=True) as tmp:
        (tmp / "a.txt").write_text("done")
    assert (target / "a.txt").read_text() == "done"
    with mio.atomic_path(target, is_dir=True) as tmp:  # replaces a previous output whole
        (tmp / "b.txt").write_text("new")
    assert sorted(p.name for p in target.iterdir()) == ["b.txt"]
    with pytest.raises(IsADirectoryError, match="is a folder"):   # a file never replaces a folder
        with mio.atomic_path(target) as tmp:
            tmp.write_text("file")
    assert sorted(p.name for p in target.iterdir()) == ["b.txt"]


def test_save_npz_is_byte_deterministic(tmp_path):
    a = np.random.default_rng(0).normal(size=(8, 8)).astype(np.float32)
    mio.save_npz(tmp_path / "x.npz", a=a)
    b1 = (tmp_path / "x.npz").read_bytes()
    mio.save_npz(tmp_path / "x.npz", a=a)
    assert (tmp_path / "x.npz").read_bytes() == b1


def test_repo_layout_exists():
    for p in ("dvc.yaml", "params.yaml", "conf/config.yaml", "Makefile", ".ci/run", "README.md",
              "requirements.lock"):
        assert (REPO_ROOT / p).exists(), p
    assert "torch==2.13.0" in (REPO_ROOT / "requirements.lock").read_text().splitlines()


def test_nonzero_torchrun_rank_runs_the_stage_without_an_mlflow_run(tmp_path, monkeypatch):
    def logging_probe(cfg, ctx):
        assert not ctx.tracked
        ctx.log_metrics({"x": 1.0})
        ctx.log_image(np.zeros((4, 4, 3), np.uint8), "img.png")
        return _probe(cfg, ctx)

    monkeypatch.setenv("RANK", "1")
    metrics = run_stage("rank_probe", logging_probe, ["run.seed=3"], preset="smoke", root=tmp_path)
    assert metrics == {"seed_metric": 3.0}
    assert (tmp_path / "data/probe/out.txt").read_text() == "3"
    monkeypatch.delenv("RANK")
    run_stage("rank_probe0", _probe, ["run.seed=3"], preset="smoke", root=tmp_path)  # rank 0: one run
    found = mlflow.search_runs(experiment_names=["motionfield"], filter_string="tags.stage LIKE 'rank_probe%'")
    assert list(found["tags.stage"]) == ["rank_probe0"]
