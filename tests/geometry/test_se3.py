import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from motionfield.geometry import (
    GeometryError,
    compose,
    conjugate,
    hat,
    invert,
    make_T,
    random_se3,
    rotation_angle,
    rotation_error_fro,
    so3_exp,
    so3_log,
    transform_points,
    twist_exp,
    twist_log,
    vee,
)

seeds = st.integers(0, 2**32 - 1)
# Rotation angles across every branch: Taylor series (tiny), generic, and close to pi.
angles = st.one_of(
    st.floats(0.0, 1e-6), st.floats(1e-6, 1e-1), st.floats(1e-1, np.pi - 1e-2), st.floats(np.pi - 1e-2, np.pi - 1e-9)
)


def _axis(seed):
    a = np.random.default_rng(seed).normal(size=3)
    return a / np.linalg.norm(a)


def _assert_rotation(R, atol=1e-12):
    np.testing.assert_allclose(np.swapaxes(R, -1, -2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=atol)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=atol)


@settings(max_examples=50, deadline=None)
@given(seeds)
def test_hat_is_cross_product_and_vee_inverts(seed):
    w, p = np.random.default_rng(seed).normal(size=(2, 3))
    np.testing.assert_allclose(hat(w) @ p, np.cross(w, p), atol=1e-12)
    np.testing.assert_allclose(vee(hat(w)), w)
    xi = np.concatenate([p, w])
    H = hat(xi)
    assert H.shape == (4, 4)
    np.testing.assert_allclose(H[:3, :3], hat(w))
    np.testing.assert_allclose(H[:3, 3], p)
    assert not H[3].any()


@settings(max_examples=60, deadline=None)
@given(seeds, angles)
def test_twist_exp_pure_rotation_matches_scipy(seed, angle):
    w = _axis(seed) * angle
    T = twist_exp(np.concatenate([np.zeros(3), w]))
    np.testing.assert_allclose(T[:3, :3], Rotation.from_rotvec(w).as_matrix(), atol=1e-13)
    np.testing.assert_allclose(T[:3, 3], 0.0, atol=1e-15)
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
    np.testing.assert_allclose(rotation_angle(T), angle, atol=1e-7)  # arctan2 near 0 / pi is only ~1e-8 exact


@settings(max_examples=60, deadline=None)
@given(seeds, angles, st.floats(0.0, 2.0))
def test_twist_exp_matches_matrix_exponential(seed, angle, speed):
    rng = np.random.default_rng(seed)
    xi = np.concatenate([rng.normal(size=3) * speed, _axis(seed) * angle])
    np.testing.assert_allclose(twist_exp(xi), scipy.linalg.expm(hat(xi)), atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(seeds, angles)
def test_logs_invert_exps(seed, angle):
    rng = np.random.default_rng(seed)
    w = _axis(seed) * angle
    np.testing.assert_allclose(so3_log(so3_exp(w)), w, atol=1e-9)
    xi = np.concatenate([rng.normal(size=3) * 0.1, w])
    if angle < np.pi - 1e-6:  # V(w) is ill-conditioned at exactly pi
        np.testing.assert_allclose(twist_log(twist_exp(xi)), xi, atol=1e-9)


def test_so3_log_at_pi_gives_a_valid_rotation_vector():
    for axis in (np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), np.array([1.0, -2.0, 0.5]) / np.sqrt(5.25)):
        R = so3_exp(np.pi * axis)
        w = so3_log(R)
        np.testing.assert_allclose(np.linalg.norm(w), np.pi, atol=1e-12)
        np.testing.assert_allclose(so3_exp(w), R, atol=1e-12)


def test_batched_shapes():
    rng = np.random.default_rng(0)
    xi = rng.normal(size=(5, 2, 6))
    xi[..., 3:] *= 0.5  # rotation angles well below pi
    T = twist_exp(xi)
    assert T.shape == (5, 2, 4, 4)
    _assert_rotation(T[..., :3, :3])
    np.testing.assert_allclose(T[1, 1], twist_exp(xi[1, 1]))
    np.testing.assert_allclose(twist_log(T), xi, atol=1e-9)
    assert so3_exp(rng.normal(size=(7, 3))).shape == (7, 3, 3)
    assert rotation_angle(T).shape == (5, 2)
    assert rotation_error_fro(T, T).shape == (5, 2)


@settings(max_examples=50, deadline=None)
@given(seeds)
def test_invert_compose_transform_points(seed):
    rng = np.random.default_rng(seed)
    A, B, C = random_se3(rng, np.pi, 1.0, size=3)
    np.testing.assert_allclose(compose(A, invert(A)), np.eye(4), atol=1e-12)
    np.testing.assert_allclose(compose(A, B, C), A @ B @ C)
    np.testing.assert_allclose(compose(A), A)
    P = rng.normal(size=(4, 5, 3))
    homog = np.concatenate([P, np.ones((4, 5, 1))], axis=-1) @ A.T
    np.testing.assert_allclose(transform_points(A, P), homog[..., :3], atol=1e-12)
    np.testing.assert_allclose(transform_points(invert(A), transform_points(A, P)), P, atol=1e-12)


def test_transform_points_broadcasting():
    rng = np.random.default_rng(1)
    Ts = random_se3(rng, np.pi, 1.0, size=4)
    P = rng.normal(size=(4, 10, 3))
    out = transform_points(Ts, P)  # one transform per batch element, 10 points each
    assert out.shape == (4, 10, 3)
    for b in range(4):
        np.testing.assert_allclose(out[b], transform_points(Ts[b], P[b]))
    per_point = transform_points(Ts, P[:, 0])  # one transform per point
    np.testing.assert_allclose(per_point, out[:, 0])
    with pytest.raises(GeometryError):
        transform_points(Ts, rng.normal(size=3))


@settings(max_examples=50, deadline=None)
@given(seeds)
def test_conjugate_maps_camera_frame_motion_to_base_frame(seed):
    rng = np.random.default_rng(seed)
    T_bc, T_o = random_se3(rng, np.pi, 1.0, size=2)
    np.testing.assert_allclose(conjugate(T_bc, np.eye(4)), np.eye(4), atol=1e-12)
    np.testing.assert_allclose(conjugate(np.eye(4), T_o), T_o, atol=1e-15)
    np.testing.assert_allclose(conjugate(T_bc, T_o), T_bc @ T_o @ np.linalg.inv(T_bc), atol=1e-12)
    # A point moved by T_o in the camera frame moves by conjugate(T_bc, T_o) in the base frame.
    p_c = rng.normal(size=3)
    p_b_moved = transform_points(T_bc, transform_points(T_o, p_c))
    np.testing.assert_allclose(transform_points(conjugate(T_bc, T_o), transform_points(T_bc, p_c)), p_b_moved,
                               atol=1e-12)
    # Conjugation preserves the rotation angle.
    np.testing.assert_allclose(rotation_angle(conjugate(T_bc, T_o)), rotation_angle(T_o), atol=1e-7)


@settings(max_examples=50, deadline=None)
@given(seeds, st.floats(0.0, np.pi))
def test_rotation_error_fro(seed, angle):
    R_gt = so3_exp(np.random.default_rng(seed).normal(size=3))
    R = R_gt @ so3_exp(_axis(seed + 1) * angle)
    err = rotation_error_fro(R, R_gt)
    np.testing.assert_allclose(err, np.linalg.norm(R - R_gt), atol=1e-12)
    np.testing.assert_allclose(err, 2 * np.sqrt(2) * np.sin(angle / 2), atol=1e-12)
    np.testing.assert_allclose(rotation_error_fro(make_T(R, np.ones(3)), make_T(R_gt, np.zeros(3))), err)
    assert rotation_error_fro(R, R) == 0.0


def test_random_se3():
    T = random_se3(np.random.default_rng(3), 0.3, 0.05, size=500)
    assert T.shape == (500, 4, 4)
    _assert_rotation(T[:, :3, :3])
    assert rotation_angle(T).max() <= 0.3 + 1e-12
    assert np.linalg.norm(T[:, :3, 3], axis=-1).max() <= 0.05 + 1e-12
    np.testing.assert_array_equal(random_se3(7, 1.0, 1.0), random_se3(7, 1.0, 1.0))
    assert random_se3(7, 1.0, 1.0).shape == (4, 4)


def test_bad_shapes_raise():
    with pytest.raises(GeometryError):
        hat(np.zeros(4))
    with pytest.raises(GeometryError):
        twist_exp(np.zeros(3))
    with pytest.raises(GeometryError):
        make_T(np.eye(4), np.zeros(3))
    with pytest.raises(GeometryError):
        invert(np.eye(3))
    with pytest.raises(GeometryError):
        compose()
    assert issubclass(GeometryError, ValueError)
