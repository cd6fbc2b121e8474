"""Point sampling, track rasterisation, and the direct / oracle labelers against analytic motion."""
from __future__ import annotations

import numpy as np
import pytest

from motionfield.config import ConfigError
from motionfield.geometry import depth_to_points, make_K, make_T, so3_exp, transform_points
from motionfield.label.labelers import LABELERS, DirectConfig, Labeler, LabelerConfig, MotionFieldLabel, \
    build_labeler, gt_object_motion
from motionfield.label.lifting import rasterize_tracks, track_depths
from motionfield.label.sampling import SamplingConfig, erode_mask, sample_object_points
from motionfield.label.trackers import Tracks
from motionfield.video.types import Video
from tests.label.synth import plane_video


def perfect_tracks(points0: np.ndarray, points1: np.ndarray) -> Tracks:
    n = len(points0)
    return Tracks(points0.astype(np.float32), points1.astype(np.float32), np.ones(n, bool), np.zeros(n, np.float32),
                  np.zeros(n, np.float32))


# ------------------------------------------------------------------------------------------------ sampling
def test_sampling_counts_like_the_authors():
    rng = np.random.default_rng(0)
    big = np.zeros((400, 400), bool)
    big[50:350, 50:350] = True  # 90000 px -> 0.5% = 450 > 400
    pts = sample_object_points(big, rng)
    assert pts.shape == (450, 2) and pts.dtype == np.float32
    assert len({tuple(p) for p in pts.tolist()}) == 450
    core = erode_mask(big, 1)
    assert core[pts[:, 1].astype(int), pts[:, 0].astype(int)].all()
    small = np.zeros((64, 64), bool)
    small[10:40, 10:40] = True  # 900 px -> 400
    assert len(sample_object_points(small, rng)) == 400
    tiny = np.zeros((64, 64), bool)
    tiny[5:8, 5:8] = True  # eroded to one pixel
    assert len(sample_object_points(tiny, rng)) == 1
    assert len(sample_object_points(small, rng, SamplingConfig(dense=True))) == 28 * 28
    assert sample_object_points(np.zeros((8, 8), bool), rng).shape == (0, 2)


def test_sampling_config_checks():
    with pytest.raises(ConfigError, match="sampling.fraction=2.0"):
        SamplingConfig(fraction=2.0)


# ------------------------------------------------------------------------------------------------ lifting
def test_rasterize_tracks_and_general_flow_filters():
    h, w = 10, 12
    d0 = np.full((h, w), 0.5, np.float32)
    d1 = np.full((h, w), 0.52, np.float32)
    d0[0, 0] = 0.0          # hole at the start of track 1
    d1[5, 9] = 0.7          # |dz| = 0.2 m at the end of track 2
    p0 = np.array([[0, 0], [6, 5], [3, 4], [2, 2], [4, 4]], np.float32)
    p1 = np.array([[1, 0], [9.2, 5.1], [4.4, 3.7], [2, 2], [20, 4]], np.float32)
    valid = np.array([True, True, True, False, True])
    td = track_depths(p0, p1, valid, d0, d1)
    assert td.keep.tolist() == [False, False, True, False, False]
    assert td.dropped_zero_depth.tolist() == [True, False, False, False, False]
    assert td.dropped_dz.tolist() == [False, True, False, False, False]
    flow, tv = rasterize_tracks(p0, p1, valid, d0, d1)
    assert flow.shape == (3, h, w) and flow.dtype == np.float32 and tv.sum() == 1 and tv[4, 3]
    np.testing.assert_allclose(flow[:, 4, 3], [1.4, -0.3, 0.02], atol=1e-6)
    assert (flow[:, ~tv] == 0).all()


# ------------------------------------------------------------------------------------------------ labelers
@pytest.mark.parametrize("z0,tz,shift", [(0.5, 0.0, (2.0, -1.0)), (0.5, 0.03, (1.4, 0.7)), (0.6, -0.05, (0.0, 0.0))])
def test_direct_equals_analytic_translation_with_perfect_depth(z0, tz, shift):
    video, motion = plane_video(z0, tz, shift)
    K = video.K
    mask = video.masks["object"][0]
    vs, us = np.nonzero(mask)
    p0 = np.stack([us, vs], 1).astype(np.float64)
    # perfect tracks: project the translated 3D points
    P0 = depth_to_points(video.depth[0], K)[vs, us]
    P1 = P0 + motion
    p1 = np.stack([P1[:, 0] / P1[:, 2] * K[0, 0] + K[0, 2], P1[:, 1] / P1[:, 2] * K[1, 1] + K[1, 2]], 1)
    lab = build_labeler(LabelerConfig(name="direct")).label(video, 0, 1, mask, perfect_tracks(p0, p1))
    assert isinstance(lab, MotionFieldLabel) and lab.field.shape == (4, 48, 64) and lab.field.dtype == np.float32
    inside = (p1[:, 0] >= 0) & (p1[:, 0] <= 63) & (p1[:, 1] >= 0) & (p1[:, 1] <= 47)
    assert lab.valid.sum() == inside.sum() == lab.stats["tracks_kept"]
    np.testing.assert_allclose(lab.field[1:, lab.valid].T, np.broadcast_to(motion, (int(lab.valid.sum()), 3)),
                               atol=1e-6)
    np.testing.assert_allclose(lab.field[0, mask], z0, atol=1e-7)
    assert lab.depth_valid[mask].all() and not lab.valid[~mask].any() and (lab.field[:, ~mask] == 0).all()


def test_direct_on_a_tilted_plane_with_pixel_aligned_shift():
    h, w, f = 40, 50, 50.0
    K = make_K(f, f, 24.5, 19.5)
    us = np.arange(w, dtype=np.float32)
    # plane whose depth varies along u; the scene content slides 3 px right with its depth pattern
    Zrow = 0.4 + 0.004 * us
    d0 = np.tile(Zrow, (h, 1)).astype(np.float32)
    d1 = np.zeros_like(d0)
    d1[:, 3:] = d0[:, :-3]
    rgb = np.zeros((2, h, w, 3), np.uint8)
    video = Video(rgb=rgb, depth=np.stack([d0, d1]), K=K, fps=10.0)
    mask = np.zeros((h, w), bool)
    mask[5:35, 5:40] = True
    vs, uu = np.nonzero(mask)
    p0 = np.stack([uu, vs], 1).astype(np.float64)
    lab = build_labeler(LabelerConfig()).label(video, 0, 1, mask, perfect_tracks(p0, p0 + [3.0, 0.0]))
    Z = d0[vs, uu].astype(np.float64)
    expect = np.stack([(uu + 3 - K[0, 2]) * Z / f - (uu - K[0, 2]) * Z / f, np.zeros_like(Z), np.zeros_like(Z)], 1)
    np.testing.assert_allclose(lab.field[1:, vs, uu].T, expect, atol=1e-6)
    assert lab.valid[mask].all()


def test_direct_drops_holes_and_depth_jumps():
    video, motion = plane_video(0.5, 0.0, (0.0, 0.0))
    video.depth[1, 20, 20] = 0.0
    video.depth[1, 21, 21] = 0.9
    mask = video.masks["object"][0]
    vs, us = np.nonzero(mask)
    p0 = np.stack([us, vs], 1).astype(np.float64)
    lab = build_labeler(LabelerConfig(direct=DirectConfig(dense=True))).label(video, 0, 1, mask,
                                                                             perfect_tracks(p0, p0))
    assert not lab.valid[20, 20] and not lab.valid[21, 21]
    assert lab.stats["dropped_zero_depth"] == 1 and lab.stats["dropped_dz"] == 1
    assert lab.valid.sum() == mask.sum() - 2


def rigid_scene(seed: int = 0):
    """A tilted textured plane (clean depth) moved by a known rotation + translation between frames 0 and 2."""
    rng = np.random.default_rng(seed)
    h, w = 40, 48
    K = make_K(52.0, 52.0, 23.5, 19.5)
    vs, us = np.mgrid[0:h, 0:w].astype(np.float64)
    depth = (0.45 + 0.002 * us + 0.001 * vs).astype(np.float32)
    T_co0 = make_T(so3_exp(np.array([0.1, -0.2, 0.05])), np.array([0.01, -0.02, 0.47]))
    M = make_T(so3_exp(np.array([0.02, 0.05, -0.03])), np.array([0.004, -0.01, 0.015]))  # motion in camera frame
    poses = np.stack([T_co0, make_T(np.eye(3), np.zeros(3)) @ T_co0, M @ T_co0])
    mask = np.zeros((3, h, w), bool)
    mask[:, 6:34, 8:40] = True
    mask[0, 10, 10] = False
    rgb = rng.integers(0, 255, (3, h, w, 3), dtype=np.uint8)
    dc = np.stack([depth] * 3)
    dc[0, 12, 12] = 0.0  # a pixel with no clean depth
    video = Video(rgb=rgb, depth=dc + 0.003, K=K, fps=30.0, name="rigid", masks={"object": mask},
                  poses={"object": poses, "target": np.tile(np.eye(4), (3, 1, 1))}, depth_clean=dc)
    return video, M


def test_oracle_equals_the_known_motion():
    video, M = rigid_scene()
    mask = video.masks["object"][0]
    lab = build_labeler(LabelerConfig(name="oracle")).label(video, 0, 2, mask, None, obj="object")
    P = depth_to_points(video.depth_clean[0], video.K)
    expect = transform_points(M, P) - P
    valid = mask & (video.depth_clean[0] > 0)
    np.testing.assert_array_equal(lab.valid, valid)
    assert not lab.valid[12, 12] and not lab.valid[10, 10]
    np.testing.assert_allclose(lab.field[1:].transpose(1, 2, 0)[valid], expect[valid], atol=1e-6)
    np.testing.assert_allclose(lab.field[0][valid], video.depth_clean[0][valid])
    assert (lab.field[:, ~valid] == 0).all()
    np.testing.assert_allclose(gt_object_motion(video, "object", 0, 2), M, atol=1e-12)
    # the same pair with no motion in between
    still = build_labeler(LabelerConfig(name="oracle")).label(video, 0, 1, mask, None, obj="object")
    np.testing.assert_allclose(still.field[1:], 0.0, atol=1e-9)


def test_oracle_needs_ground_truth_and_an_object_name():
    video, _ = rigid_scene()
    oracle = build_labeler(LabelerConfig(name="oracle"))
    mask = video.masks["object"][0]
    with pytest.raises(ValueError, match="name the object"):
        oracle.label(video, 0, 2, mask, None)
    with pytest.raises(KeyError, match="no ground-truth pose for object 'hand'"):
        oracle.label(video, 0, 2, mask, None, obj="hand")
    video.depth_clean = None
    with pytest.raises(ValueError, match="needs simulator ground truth"):
        oracle.label(video, 0, 2, mask, None, obj="object")


def test_direct_and_oracle_agree_on_a_rigid_motion_with_perfect_data():
    video, M = rigid_scene()
    video.depth = video.depth_clean.copy()
    mask = video.masks["object"][0] & (video.depth_clean[0] > 0)
    vs, us = np.nonzero(mask)
    P0 = depth_to_points(video.depth_clean[0], video.K)[vs, us]
    P1 = transform_points(M, P0)
    K = video.K
    p1 = np.stack([P1[:, 0] / P1[:, 2] * K[0, 0] + K[0, 2], P1[:, 1] / P1[:, 2] * K[1, 1] + K[1, 2]], 1)
    # frame 2's depth as the moved surface shows it at the (rounded) end pixels
    d2 = np.zeros_like(video.depth[2])
    r = np.rint(p1).astype(int)
    ok = (r[:, 0] >= 0) & (r[:, 0] < d2.shape[1]) & (r[:, 1] >= 0) & (r[:, 1] < d2.shape[0])
    d2[r[ok, 1], r[ok, 0]] = P1[ok, 2]
    video.depth[2] = d2
    direct = build_labeler(LabelerConfig()).label(video, 0, 2, mask, perfect_tracks(np.stack([us, vs], 1), p1))
    oracle = build_labeler(LabelerConfig(name="oracle")).label(video, 0, 2, mask, None, obj="object")
    both = direct.valid & oracle.valid
    assert both.sum() > 0.8 * mask.sum()
    # what is left is the direct method's own floor: the nearest-pixel depth lookup at the end point
    # (a neighbouring surface point, <= ~0.7 px away on a plane sloping ~2 mm/px)
    err = np.linalg.norm(direct.field[1:, both] - oracle.field[1:, both], axis=0)
    assert np.median(err) < 1e-3 and err.max() < 3e-3, (np.median(err), err.max())


def test_every_registered_labeler_builds_and_labels():
    video, _ = rigid_scene()
    mask = video.masks["object"][0]
    vs, us = np.nonzero(mask)
    p0 = np.stack([us, vs], 1)
    assert {"direct", "oracle"} <= set(LABELERS.names())
    for name in ("direct", "oracle"):  # ``estimator`` needs a checkpoint: tested with the estimator
        lab = build_labeler(LabelerConfig(name=name))
        assert isinstance(lab, Labeler)
        out = lab.label(video, 0, 2, mask, perfect_tracks(p0, p0) if lab.needs_tracks else None, obj="object")
        assert out.field.shape == (4, *video.hw) and out.valid.shape == video.hw and np.isfinite(out.field).all()
        assert not (out.valid & ~mask).any() and not (out.valid & ~out.depth_valid).any()
    with pytest.raises(ConfigError, match="labeler.name='magic'"):
        LabelerConfig(name="magic")


def test_track_at_native_resolution_label_on_the_object_crop():
    """The label stage's flow: sample + track on the native frames, crop the pair around mask_t, remap tracks."""
    from motionfield.geometry import square_box_around_mask
    from motionfield.video.ops import crop_resize_video

    video, motion = plane_video(0.5, 0.02, (1.5, -0.5), h=96, w=128, f=120.0)
    mask = np.zeros((96, 128), bool)
    mask[30:60, 40:90] = True
    video.masks["object"][:] = mask
    vs, us = np.nonzero(mask)
    p0 = np.stack([us, vs], 1).astype(np.float64)
    P1 = depth_to_points(video.depth[0], video.K)[vs, us] + motion
    K = video.K
    p1 = np.stack([P1[:, 0] / P1[:, 2] * K[0, 0] + K[0, 2], P1[:, 1] / P1[:, 2] * K[1, 1] + K[1, 2]], 1)
    box = square_box_around_mask(mask)
    crop = crop_resize_video(video, box, (32, 32))
    tracks = perfect_tracks(p0, p1).remap(video.K, crop.K)
    lab = build_labeler(LabelerConfig()).label(crop, 0, 1, crop.masks["object"][0], tracks)
    assert lab.valid.sum() > 0.9 * crop.masks["object"][0].sum()
    # fronto-parallel plane: depth is constant, so the coarse crop pixels' depths are exact, and the lifting
    # uses the tracks' sub-pixel positions in the crop
    np.testing.assert_allclose(lab.field[1:, lab.valid].T, np.broadcast_to(motion, (int(lab.valid.sum()), 3)),
                               atol=1e-6)


def test_lift_tracks_can_read_the_frame_t2_depth_elsewhere():
    from motionfield.label.lifting import lift_tracks

    K = make_K(100.0, 100.0, 10.0, 10.0)
    d0 = np.full((20, 20), 0.5, np.float32)
    d1 = (0.5 + 0.01 * np.arange(20, dtype=np.float32))[None, :].repeat(20, 0)   # a ramp in frame t2
    p0 = np.array([[5.0, 5.0], [8.0, 8.0]])
    p1 = p0 + [2.0, 0.0]
    td, P0, P1 = lift_tracks(p0, p1, np.ones(2, bool), d0, d1, K)
    assert P1[0, 2] == pytest.approx(0.57)                       # depth at the end pixel (column 7)
    td2, _, Q1 = lift_tracks(p0, p1, np.ones(2, bool), d0, d1, K, depth_points1=p0)
    assert Q1[0, 2] == pytest.approx(0.55)                       # depth read at column 5 instead
    np.testing.assert_allclose(Q1[:, :2] / Q1[:, 2:], P1[:, :2] / P1[:, 2:])   # same pixels (rays)
    assert td2.keep.all()


def test_edge_aware_bilinear_lookup_reads_the_surface_not_the_edge_or_hole():
    from motionfield.label.lifting import edge_aware_bilinear, track_depths

    d = (0.5 + 0.01 * np.arange(20, dtype=np.float32))[None, :].repeat(20, 0)   # a ramp: 1 cm per column
    d[:, 15:] = 0.9                                                              # a depth edge at column 15
    d[10, 4] = 0.0                                                               # a hole
    pts = np.array([[6.3, 5.0], [14.4, 5.0], [4.0, 10.0], [3.4, 10.2]])
    near = d[np.rint(pts[:, 1]).astype(int), np.rint(pts[:, 0]).astype(int)]
    z = edge_aware_bilinear(pts, d, near, edge_tol_m=0.02)
    assert z[0] == pytest.approx(0.563, abs=1e-6)          # between columns 6 and 7 (nearest: 0.56)
    assert z[1] == pytest.approx(0.64, abs=1e-6)           # the background at column 15 is not mixed in
    assert z[2] == 0.0                                     # the nearest pixel is a hole: stays a hole
    assert z[3] == pytest.approx(0.53 + 0.01 * 0.08 / 0.68, abs=1e-6)   # next to the hole: the 3 others only
    p0 = np.array([[6.0, 5.0]])
    valid = np.ones(1, bool)
    tn = track_depths(p0, p0 + [0.3, 0.0], valid, d, d)
    tb = track_depths(p0, p0 + [0.3, 0.0], valid, d, d, lookup="bilinear")
    assert tn.z1[0] - tn.z0[0] == 0.0                      # nearest: a 0.3 px move reads no depth change
    assert tb.z1[0] - tb.z0[0] == pytest.approx(0.003, abs=1e-6)
    with pytest.raises(ValueError, match="depth lookup"):
        track_depths(p0, p0, valid, d, d, lookup="cubic")


def test_labeler_configs_check_the_depth_lookup():
    from motionfield.config import ConfigError
    from motionfield.label.estimator_labeler import EstimatorLabelerConfig
    from motionfield.label.labelers import DirectConfig

    assert DirectConfig().depth_lookup == "nearest" and EstimatorLabelerConfig().depth_lookup == "bilinear"
    with pytest.raises(ConfigError, match="depth_lookup"):
        DirectConfig(depth_lookup="linear")
    with pytest.raises(ConfigError, match="depth_edge_tol_m"):
        EstimatorLabelerConfig(depth_edge_tol_m=0.0)


def test_estimator_labeler_checks_its_alignment_settings():
    from motionfield.label.estimator_labeler import EstimatorLabelerConfig

    c = EstimatorLabelerConfig()
    assert (c.align, c.align_points) == ("depth", "raw")
    for bad, match in ((dict(align="icp"), "align"), (dict(align_points="clean"), "align_points"),
                       (dict(align_sigma_px=0.0), "align_sigma_px"), (dict(align_sigma_z_m=-1.0), "align_sigma_z_m"),
                       (dict(align_iters=0), "align_iters")):
        with pytest.raises(ValueError, match=match):
            EstimatorLabelerConfig(**bad)
