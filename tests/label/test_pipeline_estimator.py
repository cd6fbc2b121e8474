"""The ``estimator`` labeler: crop geometry, rasterisation into the crop, mapping back, and the label stage with it."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from motionfield.config import ConfigError
from motionfield.geometry import crop_resize_K, make_K, project, square_box_around_mask
from motionfield.label.config import LabelersConfig
from motionfield.label.dataset import open_labels
from motionfield.label.estimator_labeler import Crop, EstimatorLabeler, EstimatorLabelerConfig, checkpoint_resolution, \
    rasterize_in_crop, sample_on_mask
from motionfield.label.labelers import LABELERS, build_labeler
from motionfield.label.pipeline import run
from motionfield.label.sampling import SamplingConfig, sample_object_points
from motionfield.label.trackers import LucasKanadeTracker
from motionfield.stage import run_stage
from motionfield.video import write_video
from tests.evaluation.synth import plate_video, smoke_checkpoint


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    return smoke_checkpoint(tmp_path_factory.mktemp("estimator"))


def test_crop_coordinates_match_the_crop_intrinsics():
    K = make_K(300.0, 310.0, 160.0, 120.0)
    mask = np.zeros((240, 320), bool)
    mask[50:90, 200:260] = True
    crop = Crop.around(mask, K, 64, 0.15, 16)
    assert crop.box == tuple(square_box_around_mask(mask, 0.15, 16)) and crop.box[2] - crop.box[0] == 78
    np.testing.assert_allclose(crop.K, crop_resize_K(K, crop.box, (64, 64)))
    P = np.array([[0.1, -0.05, 0.5], [0.12, -0.08, 0.6]])
    np.testing.assert_allclose(crop.to_crop(project(P, K)), project(P, crop.K), atol=1e-9)


def test_rasterize_in_crop_scales_flow_averages_and_ignores_off_mask_tracks():
    crop = Crop(box=(0, 0, 32, 32), size=16, K=np.eye(3))   # 2 full pixels per crop pixel
    mask_c = np.zeros((16, 16), bool)
    mask_c[4:10, 4:10] = True
    uv0 = np.array([[10.0, 10.0], [10.6, 10.0], [30.0, 30.0]])  # two land on crop pixel (5, 5); one off the mask
    duv = np.array([[2.0, 0.0], [4.0, 2.0], [1.0, 1.0]])
    flow, valid = rasterize_in_crop(crop, uv0, duv, np.array([0.01, 0.03, 0.0]), mask_c)
    assert valid.sum() == 1 and valid[5, 5]
    np.testing.assert_allclose(flow[:, 5, 5], [1.5, 0.5, 0.02], rtol=1e-6)


def test_sample_on_mask_is_bilinear_inside_and_nearest_where_the_mask_is_thin():
    S = 12
    yy, xx = np.mgrid[0:S, 0:S].astype(np.float64)
    field = np.stack([xx + 2 * yy, np.ones((S, S))])
    mask = np.zeros((S, S), bool)
    mask[2:9, 2:9] = True
    out = sample_on_mask(field, mask, np.array([[4.25, 5.5], [8.4, 4.0]]))
    np.testing.assert_allclose(out[0], [4.25 + 11.0, 1.0])
    np.testing.assert_allclose(out[1], [8.0 + 8.0, 1.0])  # neighbours off the mask get no weight
    lone = np.zeros((S, S), bool)
    lone[3, 3] = True
    np.testing.assert_allclose(sample_on_mask(field, lone, np.array([[6.5, 7.5]]))[0], [9.0, 1.0])


def test_estimator_labeler_is_registered_and_configurable():
    assert "estimator" in LABELERS
    with pytest.raises(ConfigError, match="labeler.estimator.resolution=4"):
        EstimatorLabelerConfig(resolution=4)
    with pytest.raises(FileNotFoundError, match="no such estimator checkpoint"):
        build_labeler(LabelersConfig(name="estimator", estimator=EstimatorLabelerConfig(checkpoint="/nope.pt")))


def test_estimator_labels_the_whole_mask_and_batches_like_single_calls():
    from motionfield.config import load
    from motionfield.estimator.model import MotionFieldEstimator

    v = plate_video(num_frames=4)
    m = v.masks["object"]
    model = MotionFieldEstimator(load(preset="smoke").estimator)  # fresh weights: mechanics only
    lab = EstimatorLabeler(EstimatorLabelerConfig(resolution=32), model=model)
    assert lab.size == 32 and lab.dense_tracks
    tr = LucasKanadeTracker()
    rng = np.random.default_rng(0)
    pairs = [(t, t + 1, m[t], tr.track(v.rgb[t:t + 2], sample_object_points(m[t], rng, SamplingConfig(dense=True))))
             for t in range(3)]
    many = lab.label_many(v, pairs)
    for (t, t2, mk, tk), L in zip(pairs, many):
        one = lab.label(v, t, t2, mk, tk)
        np.testing.assert_allclose(one.field, L.field, atol=1e-5)
        assert L.field.shape == (4, *v.hw) and np.isfinite(L.field).all()
        assert L.valid.sum() == mk.sum() and not (L.valid & ~mk).any()  # defined on the whole mask, holes too
        assert 0.3 < np.median(L.field[0][L.valid]) < 0.6
        assert L.stats["tracks_kept"] > 0.5 * L.stats["tracks"]


@pytest.mark.slow
def test_label_stage_with_the_estimator_on_a_project_format_video(ckpt, tmp_path):
    vids = tmp_path / "demos"
    write_video(plate_video(num_frames=5, name="ep0"), vids / "ep0")
    metrics = run_stage("label", run, [f"label.videos={vids}", "label.task=plate", "label.labeler.name=estimator",
                                       f"label.labeler.estimator.checkpoint={ckpt}"], preset="smoke", root=tmp_path)
    assert checkpoint_resolution(ckpt) == 32  # the smoke estimator's training resolution, from its checkpoint
    man, (lv,) = open_labels(tmp_path / "data/labels/plate/estimator")
    assert man["labeler"] == "estimator" and man["frames"] == 4 and len(lv) == 4
    assert np.isfinite(lv.T_gt).all() and lv.valid.sum() > 0
    assert metrics["epe_vs_gt_mm"] > 0 and metrics["s_per_frame_label"] > 0


def _spin_video_and_tracks(n_tracks: int):
    """A fronto-parallel plane at 0.5 m turned about the optical axis and shifted in x, y (it stays at 0.5 m):
    exact tracks of ``n_tracks`` mask pixels, the true motion."""
    from motionfield.geometry import make_T, so3_exp, unproject
    from motionfield.label.trackers import Tracks
    from motionfield.video.types import Video

    h, w = 48, 64
    K = make_K(60.0, 60.0, 31.5, 23.5)
    depth = np.full((2, h, w), 0.5, np.float32)
    mask = np.zeros((2, h, w), bool)
    mask[:, 14:34, 20:44] = True
    rgb = np.random.default_rng(0).integers(0, 255, (2, h, w, 3), dtype=np.uint8)
    M = make_T(so3_exp(np.array([0.0, 0.0, 0.06])), np.array([0.004, -0.003, 0.0]))
    video = Video(rgb=rgb, depth=depth, K=K, fps=15.0, name="spin", masks={"object": mask})
    vs, us = np.nonzero(mask[0])
    pick = np.random.default_rng(1).choice(len(us), n_tracks, replace=False)
    p0 = np.stack([us[pick], vs[pick]], 1).astype(np.float64)
    P1 = unproject(p0, np.full(n_tracks, 0.5), K) @ M[:3, :3].T + M[:3, 3]
    p1 = project(P1, K)
    n = n_tracks
    tracks = Tracks(p0.astype(np.float32), p1.astype(np.float32), np.ones(n, bool), np.zeros(n, np.float32),
                    np.zeros(n, np.float32))
    return video, tracks, M


def test_few_tracks_fall_back_to_the_rigid_fit_of_the_tracks_on_the_whole_mask():
    from motionfield.config import load
    from motionfield.estimator.model import MotionFieldEstimator
    from motionfield.geometry import unproject

    model = MotionFieldEstimator(load(preset="smoke").estimator)  # fresh weights: its motion is not the truth
    video, tracks, M = _spin_video_and_tracks(12)
    mask = video.masks["object"][0]

    def labeler(min_tracks):
        return EstimatorLabeler(EstimatorLabelerConfig(resolution=32, min_tracks=min_tracks), model=model)

    net = labeler(0).label(video, 0, 1, mask, tracks)
    few = labeler(13).label(video, 0, 1, mask, tracks)  # 12 kept tracks < 13
    assert net.stats["rigid_fallback"] == 0 and few.stats["rigid_fallback"] == 1 and few.stats["no_motion"] == 0
    np.testing.assert_array_equal(few.valid, net.valid)
    np.testing.assert_array_equal(few.field[0], net.field[0])  # the network's depth is kept ...
    assert np.abs(few.field[0][few.valid] - 0.5).max() > 2e-3   # ... and differs from the sensor's
    vs, us = np.nonzero(few.valid)
    X = unproject(np.stack([us, vs], 1).astype(np.float64), few.field[0, vs, us].astype(np.float64), video.K)
    expect = X @ (M[:3, :3] - np.eye(3)).T + M[:3, 3]  # the true rigid motion at the labelled depth
    np.testing.assert_allclose(few.field[1:, vs, us].T, expect, atol=2e-5)
    assert np.abs(net.field[1:, vs, us].T - expect).max() > 1e-3  # the network alone is not it
    assert labeler(12).label(video, 0, 1, mask, tracks).stats["rigid_fallback"] == 0  # 12 is enough
    # 12 of 48 tracked points survive: 25%
    tracks48 = dataclasses.replace(tracks, **{k: np.concatenate([getattr(tracks, k)] * 4) for k in
                                              ("points0", "points1", "valid", "fb_error", "patch_error")})
    tracks48.valid[12:] = False
    cover = EstimatorLabeler(EstimatorLabelerConfig(resolution=32, min_kept_fraction=0.3), model=model)
    lab = cover.label(video, 0, 1, mask, tracks48)
    assert lab.stats["rigid_fallback"] == 1 and lab.stats["tracks_kept"] == 12
    np.testing.assert_allclose(lab.field, few.field)
    cover.cfg.min_kept_fraction = 0.25
    assert cover.label(video, 0, 1, mask, tracks48).stats["rigid_fallback"] == 0
    # below rigid_fallback_min_tracks (10) no fit is trusted: no motion, the depth still labelled
    video2, nine, _ = _spin_video_and_tracks(9)
    none = labeler(13).label(video2, 0, 1, mask, nine)
    assert none.stats["no_motion"] == 1 and not none.valid.any() and none.depth_valid.sum() == net.valid.sum()
    assert (none.field[1:] == 0).all()
    with pytest.raises(ConfigError, match="labeler.estimator.min_tracks=-1"):
        EstimatorLabelerConfig(min_tracks=-1)
    with pytest.raises(ConfigError, match="labeler.estimator.min_kept_fraction=1.5"):
        EstimatorLabelerConfig(min_kept_fraction=1.5)
    with pytest.raises(ConfigError, match="labeler.estimator.rigid_fallback_min_tracks=2"):
        EstimatorLabelerConfig(rigid_fallback_min_tracks=2)
