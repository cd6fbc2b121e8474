"""``eval_estimator``: the direct lifting on synthetic observations, SE(3) errors in the gripper frame, the stage."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from motionfield import geometry as G
from motionfield.evaluation.estimator_config import FitConfig
from motionfield.evaluation.estimator_eval import WavingPair, common_pairs, direct_lift, exact_tracks, fit_motion, \
    noisy_video, pair_errors, reduction, run, summarize
from motionfield.label.trackers import Tracks
from motionfield.label.labelers import OracleLabeler, gt_object_motion
from motionfield.simgen.shards import open_split
from motionfield.stage import run_stage
from motionfield.video import write_video
from tests.estimator.fake import fake_sample, write_fake_dataset
from tests.evaluation.synth import plate_video, smoke_checkpoint


def test_direct_lift_is_exact_on_clean_observations_and_filters_big_dz():
    s = fake_sample(np.random.default_rng(0), 32, 32)
    m = s["mask"]
    dz = np.where(m, s["depth1"] - s["depth0"], 0.0)
    flow = np.concatenate([s["flow"], dz[None]]).astype(np.float32)
    vis = s["visible"]
    motion, ok = direct_lift(s["depth0"], flow, vis & m, s["K"], 0.1)
    assert ok.sum() == (vis & m).sum()
    np.testing.assert_allclose(motion[:, ok], s["motion"][:, ok], atol=1e-5)
    flow[2][m] = 0.5
    assert not direct_lift(s["depth0"], flow, vis & m, s["K"], 0.1)[1].any()


def test_errors_are_expressed_in_the_gripper_frame():
    v = plate_video(num_frames=3)
    T_gt = gt_object_motion(v, "object", 0, 1)
    T_cg = v.poses["gripper"][0]
    assert pair_errors(T_gt, T_gt, T_cg) == pytest.approx((0.0, 0.0), abs=1e-9)
    # a failed fit counts as "no motion": its translation error is the gripper-frame displacement of the gripper
    tse, rot = pair_errors(None, T_gt, T_cg)
    B = np.linalg.inv(T_cg) @ T_gt @ T_cg
    assert tse == pytest.approx(float(np.sum((B[:3, 3] * 1000) ** 2)))
    assert rot == pytest.approx(float(G.rotation_error_fro(np.eye(3), T_gt[:3, :3])))
    # a small rotation error about the gripper: tiny translation error in the gripper frame, a large one in the
    # camera frame (the 0.45 m lever arm); the rotation error is the same in both
    Rs = G.make_T(G.so3_exp(np.array([0.0, 0.01, 0.0])), np.zeros(3))
    T_off = T_cg @ Rs @ np.linalg.inv(T_cg) @ T_gt
    tse_g, rot_g = pair_errors(T_off, T_gt, T_cg)
    tse_c, rot_c = pair_errors(T_off, T_gt, np.eye(4))
    assert rot_g == pytest.approx(rot_c) and tse_c > 10 * tse_g


def test_fit_recovers_the_true_motion_from_the_oracle_field():
    v = plate_video(num_frames=3)
    lab = OracleLabeler().label(v, 0, 2, v.masks["object"][0], None, obj="object")
    T = fit_motion(lab, v.K, FitConfig(), seed=0)
    np.testing.assert_allclose(T, gt_object_motion(v, "object", 0, 2), atol=1e-6)
    lab.valid[:] = False
    assert fit_motion(lab, v.K, FitConfig(), seed=0) is None


def test_exact_tracks_end_where_the_simulator_moves_each_start_point():
    v = plate_video(num_frames=3)
    m = v.masks["object"][0]
    truth = OracleLabeler().label(v, 0, 2, m, None, obj="object")
    vs, us = np.nonzero(truth.valid)
    p0 = np.stack([us, vs], 1).astype(np.float32)[::7]
    p0 = np.concatenate([p0, [[0.0, 0.0]]]).astype(np.float32)           # a start point off the object
    n = len(p0)
    valid = np.ones(n, bool)
    valid[0] = False                                                         # a track the tracker dropped
    tracks = Tracks(points0=p0, points1=p0 + 5.0, valid=valid, fb_error=np.zeros(n, np.float32),
                    patch_error=np.zeros(n, np.float32))
    ex = exact_tracks(WavingPair(0, 0, 2, m, tracks, truth), v.K)
    T = gt_object_motion(v, "object", 0, 2)
    P0 = G.unproject(p0[1:-1].astype(np.float64), truth.field[0, p0[1:-1, 1].astype(int), p0[1:-1, 0].astype(int)],
                     v.K)
    np.testing.assert_allclose(ex.points1[1:-1], G.project(G.transform_points(T, P0), v.K), atol=1e-3)
    assert ex.valid[1:-1].all() and not ex.valid[-1]
    assert not ex.valid[0]                                                   # the same tracks as the tracker
    with pytest.raises(ValueError, match="clean depth"):
        exact_tracks(WavingPair(0, 0, 2, m, tracks, None), v.K)


@pytest.mark.parametrize("key, value", [("trim_fraction", 0.5), ("trim_fraction", -0.1), ("bootstrap", -1)])
def test_waving_config_rejects_bad_trim_and_bootstrap(key, value):
    from motionfield.config import ConfigError
    from motionfield.evaluation.estimator_config import WavingEvalConfig

    with pytest.raises(ConfigError, match=f"eval_estimator.waving.{key}"):
        WavingEvalConfig(**{key: value})


def test_summaries_reductions_and_noise():
    rec = [{"object": o, "trans_sq_mm2": t, "rot_fro": r, "fit_ok": True, "points": 10}
           for o, t, r in (("a", 1.0, 0.1), ("a", 3.0, 0.3), ("b", 8.0, 0.2))]
    s = summarize(rec)
    assert s["translation_mse"] == pytest.approx(4.0) and s["translation_mse_median"] == 3.0
    assert s["per_object"]["a"]["rotation_fro"] == pytest.approx(0.2) and s["per_object"]["b"]["pairs"] == 1
    assert s["translation_mse_trimmed"] == pytest.approx(4.0)                 # 1% of 3 pairs: none left out
    assert summarize(rec, trim_fraction=0.34)["translation_mse_trimmed"] == pytest.approx(2.0)   # the 8 is out
    assert reduction(1.0, 4.0) == 0.75
    paired = [{**x, "video": "w", "t": i} for i, x in enumerate(rec)]
    assert common_pairs({"direct": paired, "estimator": paired}, 0.01)["translation_mse_reduction"] == 0.0
    with pytest.raises(AssertionError, match="same pairs"):                   # the paired statistics need order
        common_pairs({"direct": paired, "estimator": paired[::-1]}, 0.01)
    v = plate_video(num_frames=2)
    n = noisy_video(v, 0.005, np.random.default_rng(0))
    holes = v.depth == 0
    assert (n.depth[holes] == 0).all() and 3e-3 < np.std((n.depth - v.depth)[~holes]) < 7e-3
    assert noisy_video(v, 0.0, np.random.default_rng(0)) is v


@pytest.mark.slow
def test_eval_estimator_stage_writes_metrics_plots_and_ablation(tmp_path):
    ckpt = smoke_checkpoint(tmp_path / "train")
    write_fake_dataset(tmp_path / "data/simgen", {"train": 8, "val": 8, "test": 12}, H=32, W=32, per_shard=8)
    assert len(open_split(tmp_path / "data/simgen", "test")) == 12
    for k in range(2):
        write_video(plate_video(num_frames=5, seed=k, name=f"wave{k}"), tmp_path / f"data/waving/wave{k}")
    (tmp_path / "models/abl/full").mkdir(parents=True)
    shutil.copy(ckpt, tmp_path / "models/abl/full/best.pt")
    metrics = run_stage("eval_estimator", run, [
        f"eval_estimator.checkpoint={ckpt}", "eval_estimator.ablation.models_dir=models/abl",
        "eval_estimator.ablation.variants=[full]", "eval_estimator.robustness.std_mm=[0,10]",
        "eval_estimator.synthetic.batch_size=5"], preset="smoke", root=tmp_path)
    res = json.loads((tmp_path / "metrics/estimator.json").read_text())
    w = res["waving"]
    for m in ("direct", "estimator"):
        assert w[m]["pairs"] == 8 and w[m]["translation_mse"] >= 0 and w[m]["rotation_fro"] >= 0
        assert set(w[m]["per_object"]) == {"plate"}
        sp = w[m]["by_speed"]
        assert sp["slow"]["pairs"] + sp["fast"]["pairs"] == 8 and "rotation_gain" in w[m]
    assert w["translation_mse_reduction"] == pytest.approx(
        1 - w["estimator"]["translation_mse"] / w["direct"]["translation_mse"])
    assert metrics["waving.translation_mse_reduction"] == pytest.approx(w["translation_mse_reduction"])
    ci = w["translation_mse_reduction_ci95"]                                 # two videos: an interval exists
    assert ci["lo"] <= ci["hi"] and metrics["waving.translation_mse_reduction_ci95.lo"] == pytest.approx(ci["lo"])
    assert "translation_mse_trimmed_reduction" in w and w["trim_fraction"] == 0.01
    assert w["common"]["direct"]["pairs"] <= 8 and "translation_mse_reduction" in w["common"]
    for part in ("exact_tracks", "object_frame", "exact_tracks_object_frame"):
        d = w["decomposition"][part]
        assert d["direct"]["translation_mse"] >= 0 and "translation_mse_reduction" in d
    for part in ("tracker_pixels_exact_depth", "exact_pixels_tracker_depth"):
        d = w["decomposition"]["direct_depth_lookup"][part]
        assert d["translation_mse"] >= 0 and d["by_speed"]["slow"]["pairs"] + d["by_speed"]["fast"]["pairs"] == 8
    base = w["decomposition"]["estimator_base_only"]
    assert set(base) == {"tracker", "exact_tracks"} and base["tracker"]["translation_mse"] >= 0
    lk = w["decomposition"]["depth_lookup"]
    assert lk["direct_bilinear"]["translation_mse"] >= 0
    floor = lk["exact_tracks_clean_depth"]
    assert set(floor) == {"nearest", "bilinear"}
    # exact tracks on clean depth: only the lookup is left, and the bilinear one reads the plane exactly
    assert floor["bilinear"]["translation_mse"] <= floor["nearest"]["translation_mse"] + 1e-9
    # like for like: the direct method with the estimator labeler's (bilinear) lookup, on both track sets
    same, ex = w["decomposition"]["same_lookup"], w["decomposition"]["exact_tracks"]
    assert set(same) == {"tracker", "exact_tracks"}
    assert same["tracker"]["translation_mse_reduction"] == pytest.approx(
        1 - w["estimator"]["translation_mse"] / lk["direct_bilinear"]["translation_mse"])
    assert same["exact_tracks"]["translation_mse_reduction"] == pytest.approx(
        1 - ex["estimator"]["translation_mse"] / same["exact_tracks"]["direct"]["translation_mse"])
    # the plate's exact tracks + the clean-ish synthetic depth: direct is near exact
    assert w["decomposition"]["exact_tracks"]["direct"]["translation_mse"] <= w["direct"]["translation_mse"] + 1e-9
    assert w["estimator"]["field_epe_mm"] > 0 and w["direct"]["depth_err_mm"] >= 0
    assert res["synthetic"]["samples"]["count"] == 12
    assert res["synthetic"]["direct"]["motion_coverage"] < 1.0
    assert res["robustness"]["std_mm"] == [0.0, 10.0] and len(res["robustness"]["direct"]["translation_mse"]) == 2
    assert res["ablation"]["full"]["waving_translation_mse"] == pytest.approx(w["estimator"]["translation_mse"])
    plots = tmp_path / "metrics/estimator_plots"
    for f in ("waving_errors.csv", "robustness.csv", "ablation.csv", "synthetic.csv", "errors.png",
              "robustness.png", "ablation.png", "side_by_side.png", "waving_pairs.csv"):
        assert (plots / f).is_file(), f


@pytest.mark.slow
def test_same_lookup_is_the_headline_when_both_methods_read_depth_alike(tmp_path):
    ckpt = smoke_checkpoint(tmp_path / "train")
    for k in range(2):
        write_video(plate_video(num_frames=5, seed=k, name=f"wave{k}"), tmp_path / f"data/waving/wave{k}")
    run_stage("eval_estimator", run, [
        f"eval_estimator.checkpoint={ckpt}", "eval_estimator.synthetic.enabled=false",
        "eval_estimator.ablation.variants=[]", "eval_estimator.robustness.std_mm=[0]",
        "eval_estimator.direct.depth_lookup=bilinear"], preset="smoke", root=tmp_path)
    w = json.loads((tmp_path / "metrics/estimator.json").read_text())["waving"]
    same, ex = w["decomposition"]["same_lookup"], w["decomposition"]["exact_tracks"]
    assert same["tracker"]["translation_mse_reduction"] == pytest.approx(w["translation_mse_reduction"])
    assert same["exact_tracks"]["translation_mse_reduction"] == pytest.approx(ex["translation_mse_reduction"])
    assert "direct_nearest" in w["decomposition"]["depth_lookup"]          # the swapped one is the other lookup


def test_rotation_gain_and_speed_split_of_pair_records():
    from motionfield.evaluation.estimator_eval import by_speed, rotation_gain

    rec = lambda dps, fit, gt, e: {"deg_per_s": dps, "rotvec_fit": fit, "rotvec_gt": gt, "trans_sq_mm2": e,
                                   "rot_fro": 0.1}
    records = [rec(10.0, [0.0, 0.01, 0.0], [0.0, 0.01, 0.0], 1.0),     # slow, exact
               rec(90.0, [0.05, 0.0, 0.0], [0.1, 0.0, 0.0], 3.0)]      # fast, half the rotation
    assert rotation_gain(records[1:]) == pytest.approx(0.5)
    assert rotation_gain(records) == pytest.approx((1e-4 + 5e-3) / (1e-4 + 1e-2))
    sp = by_speed(records, 60.0)
    assert sp["slow"]["pairs"] == 1 and sp["slow"]["rotation_gain"] == pytest.approx(1.0)
    assert sp["fast"]["translation_mse"] == 3.0 and sp["fast"]["rotation_gain"] == pytest.approx(0.5)
    assert np.isnan(rotation_gain([rec(0.0, [0, 0, 0], [0, 0, 0], 0.0)]))


def test_synthetic_test_noises_every_sample_whatever_the_training_clean_fraction():
    import dataclasses

    from motionfield.config import load
    from motionfield.evaluation.estimator_eval import synthetic_test_set
    from tests.estimator.fake import fake_samples

    cfg = load(preset="smoke").estimator
    all_clean = dataclasses.replace(cfg, augment=dataclasses.replace(cfg.augment, clean_prob=1.0, clean_keep=[]))
    source = fake_samples(4, seed=2)
    a, b = synthetic_test_set(source, all_clean, 0), synthetic_test_set(source, cfg, 0)
    for i in range(len(source)):
        np.testing.assert_array_equal(a[i]["depth"], b[i]["depth"])         # the same noise as clean_prob 0
        assert np.abs(a[i]["depth"] - a[i]["gt_depth"])[a[i]["mask"]].max() > 1e-4    # and noise it is
