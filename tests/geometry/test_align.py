"""Rigid alignment to the next frame's depth (motionfield.geometry.align) on a ray-cast ellipsoid."""
import numpy as np
import pytest

from motionfield.geometry import GeometryError, kabsch, make_K, make_T, so3_exp, transform_points, unproject
from motionfield.geometry.align import align_to_depth, depth_roughness, depth_with_gradient

K = make_K(150.0, 150.0, 63.5, 47.5)
H, W = 96, 128


def ellipsoid_depth(T: np.ndarray, axes=(0.05, 0.035, 0.025), centre=(0.004, -0.003, 0.33)) -> np.ndarray:
    """Depth (H,W) of an ellipsoid at ``centre`` moved by T (camera frame), 0 off it: ray-quadric intersection."""
    Tw = T @ make_T(np.eye(3), np.asarray(centre))
    R, c = Tw[:3, :3], Tw[:3, 3]
    vs, us = np.mgrid[0:H, 0:W].astype(np.float64)
    d = np.stack([(us - K[0, 2]) / K[0, 0], (vs - K[1, 2]) / K[1, 1], np.ones_like(us)], -1)  # z = s
    A = np.diag(1.0 / np.asarray(axes) ** 2)
    M = R @ A @ R.T
    a = np.einsum("hwi,ij,hwj->hw", d, M, d)
    b = -2.0 * np.einsum("hwi,ij,j->hw", d, M, c)
    cc = c @ M @ c - 1.0
    disc = b * b - 4 * a * cc
    s = (-b - np.sqrt(np.maximum(disc, 0.0))) / (2 * a)
    return np.where(disc > 0, s, 0.0)


def scene(T_gt: np.ndarray):
    d0, d1 = ellipsoid_depth(np.eye(4)), ellipsoid_depth(T_gt)
    mask = d0 > 0
    vs, us = np.nonzero(mask)
    X = unproject(np.stack([us, vs], 1).astype(np.float64), d0[vs, us], K)
    return d0, d1, mask, X


def pose_error(T: np.ndarray, T_gt: np.ndarray, X: np.ndarray) -> float:
    """Mean distance (m) between the points moved by T and by T_gt."""
    return float(np.linalg.norm(transform_points(T, X) - transform_points(T_gt, X), axis=1).mean())


T_GT = make_T(so3_exp(np.radians([4.0, -6.0, 8.0])), np.array([0.004, -0.002, 0.003]))


def test_alignment_recovers_the_motion_from_a_biased_start():
    d0, d1, mask, X = scene(T_GT)
    T0 = make_T(so3_exp(np.radians([1.0, 1.5, -1.0])), np.array([0.001, 0.0015, -0.001])) @ T_GT
    tracks = X[::7]
    ends = (transform_points(T_GT, tracks) @ K.T)
    ends = ends[:, :2] / ends[:, 2:]
    T = align_to_depth(X, d1, K, T0, tracks, ends)
    assert pose_error(T0, T_GT, X) > 2e-3
    assert pose_error(T, T_GT, X) < 1e-4


def test_the_depth_term_ignores_where_the_tracker_ends():
    """Track ends pulled 40% short (a window tracker at the outline): the surface term still finds the motion
    better than the tracks alone say it."""
    d0, d1, mask, X = scene(T_GT)
    tracks = X[::5]
    true_end = transform_points(T_GT, tracks) @ K.T
    true_end = true_end[:, :2] / true_end[:, 2:]
    start = tracks @ K.T
    start = start[:, :2] / start[:, 2:]
    short = start + 0.6 * (true_end - start)
    u, v = np.rint(short).astype(int).T
    ok = d1[v, u] > 0
    T_short = kabsch(tracks[ok], unproject(short[ok], d1[v[ok], u[ok]], K))  # lifted at the short ends
    T = align_to_depth(X, d1, K, T_short, tracks, short, sigma_px=3.0)
    assert pose_error(T_short, T_GT, X) > 1e-3
    assert pose_error(T, T_GT, X) < 0.5 * pose_error(T_short, T_GT, X)


def test_rough_or_missing_depth_keeps_the_start():
    d0, d1, mask, X = scene(T_GT)
    T0 = make_T(so3_exp(np.radians([1.0, 0.0, 0.0])), np.zeros(3)) @ T_GT
    noisy = np.where(d1 > 0, d1 + np.random.default_rng(0).normal(0.0, 0.003, d1.shape), 0.0)
    assert depth_roughness(d1, np.stack(np.nonzero(d1 > 0)[::-1], 1).astype(float)) < 2e-4
    assert depth_roughness(noisy, np.stack(np.nonzero(d1 > 0)[::-1], 1).astype(float)) > 2e-3
    np.testing.assert_array_equal(align_to_depth(X, noisy, K, T0), T0)
    np.testing.assert_array_equal(align_to_depth(X, np.zeros_like(d1), K, T0), T0)


def test_depth_with_gradient_is_bilinear_and_refuses_edges_and_holes():
    d = np.tile(0.5 + 0.01 * np.arange(6.0), (5, 1))
    d[0, 0] = 0.0
    d[4, 5] = 0.9
    z, gu, gv, ok = depth_with_gradient(d, np.array([[2.25, 2.5], [0.5, 0.5], [4.5, 3.5], [-0.5, 1.0]]), 0.015)
    assert ok.tolist() == [True, False, False, False]
    assert z[0] == pytest.approx(0.5225) and gu[0] == pytest.approx(0.01) and gv[0] == pytest.approx(0.0)


def test_align_checks_its_inputs():
    d0, d1, mask, X = scene(T_GT)
    with pytest.raises(GeometryError, match="both"):
        align_to_depth(X, d1, K, np.eye(4), X[:3])
    with pytest.raises(GeometryError, match="4x4"):
        align_to_depth(X, d1, K, np.eye(3))
    with pytest.raises(GeometryError, match="track ends"):
        align_to_depth(X, d1, K, np.eye(4), X[:3], np.zeros((2, 2)))


def test_a_correction_beyond_the_limit_is_refused():
    d0, d1, mask, X = scene(T_GT)
    T0 = make_T(so3_exp(np.radians([1.0, 1.5, -1.0])), np.array([0.001, 0.0015, -0.001])) @ T_GT
    assert pose_error(align_to_depth(X, d1, K, T0), T_GT, X) < 5e-4  # depth alone: no tracks
    np.testing.assert_array_equal(align_to_depth(X, d1, K, T0, max_correction_m=1e-3), T0)
