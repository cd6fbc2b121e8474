"""SE(3) / SO(3) as 4x4 / 3x3 float64 matrices (numpy, batched over leading dimensions).

Conventions: ``T_ab`` maps points in frame b to frame a, ``p_a = T_ab @ [p_b, 1]``; translations in metres,
angles in radians. A twist is ``xi = [v, w]`` (translation part first, then rotation vector), and
``twist_exp(xi) = expm(hat(xi))`` exactly. Every function accepts leading batch dimensions ``...`` that follow
numpy broadcasting.
"""
from __future__ import annotations

import numpy as np

from motionfield.geometry.errors import GeometryError, check_matrix

# Below this angle (rad) the Rodrigues / Jacobian coefficients use their Taylor series (error < 1e-17).
_SMALL_ANGLE = 1e-2
# Above pi minus this, so3_log reads the rotation axis from the symmetric part of R.
_NEAR_PI = 1e-3


def _vec(name: str, x, n: int) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim < 1 or a.shape[-1] != n:
        raise GeometryError(f"{name}: expected shape (..., {n}), got {a.shape}")
    return a


def hat(x) -> np.ndarray:
    """Skew matrix of a 3-vector (``hat(w) @ p == cross(w, p)``) or 4x4 matrix of a twist.

    x: (..., 3) rotation vector -> (..., 3, 3); or (..., 6) twist [v, w] -> (..., 4, 4) ``[[hat(w), v], [0, 0]]``.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim >= 1 and x.shape[-1] == 6:
        out = np.zeros(x.shape[:-1] + (4, 4))
        out[..., :3, :3] = hat(x[..., 3:])
        out[..., :3, 3] = x[..., :3]
        return out
    w = _vec("hat", x, 3)
    out = np.zeros(w.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -w[..., 2], w[..., 1]
    out[..., 1, 0], out[..., 1, 2] = w[..., 2], -w[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -w[..., 1], w[..., 0]
    return out


def vee(W) -> np.ndarray:
    """Inverse of ``hat`` for 3x3 matrices: (..., 3, 3) -> (..., 3), using the antisymmetric part of W."""
    W = check_matrix("vee", W, 3, 3)
    return 0.5 * np.stack(
        [W[..., 2, 1] - W[..., 1, 2], W[..., 0, 2] - W[..., 2, 0], W[..., 1, 0] - W[..., 0, 1]], axis=-1
    )


def _series(theta: np.ndarray, exact, coeffs: tuple[float, ...]) -> np.ndarray:
    """exact(theta) where theta >= _SMALL_ANGLE, else the even Taylor series sum_k coeffs[k] * theta^(2k)."""
    small = theta < _SMALL_ANGLE
    safe = np.where(small, 1.0, theta)
    t2 = theta * theta
    taylor = np.zeros_like(theta)
    for c in reversed(coeffs):
        taylor = taylor * t2 + c
    return np.where(small, taylor, exact(safe))


def _rodrigues_coeffs(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A = sin(t)/t, B = (1-cos t)/t^2, C = (t - sin t)/t^3 for angles t (...)."""
    a = _series(theta, lambda t: np.sin(t) / t, (1.0, -1 / 6, 1 / 120, -1 / 5040))
    b = _series(theta, lambda t: (1 - np.cos(t)) / t**2, (0.5, -1 / 24, 1 / 720, -1 / 40320))
    c = _series(theta, lambda t: (t - np.sin(t)) / t**3, (1 / 6, -1 / 120, 1 / 5040, -1 / 362880))
    return a, b, c


def so3_exp(w) -> np.ndarray:
    """Rotation matrix of a rotation vector (axis * angle in rad): (..., 3) -> (..., 3, 3) (Rodrigues)."""
    w = _vec("so3_exp", w, 3)
    theta = np.linalg.norm(w, axis=-1)
    a, b, _ = _rodrigues_coeffs(theta)
    W = hat(w)
    return np.eye(3) + a[..., None, None] * W + b[..., None, None] * (W @ W)


def twist_exp(xi) -> np.ndarray:
    """Exact SE(3) exponential ``expm(hat(xi))`` of twists xi = [v, w]: (..., 6) -> (..., 4, 4).

    v in metres (per unit time), w a rotation vector in rad; ``R = exp(w)``, ``t = V(w) v`` with
    ``V = I + B W + C W^2``.
    """
    xi = _vec("twist_exp", xi, 6)
    v, w = xi[..., :3], xi[..., 3:]
    theta = np.linalg.norm(w, axis=-1)
    a, b, c = _rodrigues_coeffs(theta)
    W = hat(w)
    W2 = W @ W
    eye = np.eye(3)
    R = eye + a[..., None, None] * W + b[..., None, None] * W2
    V = eye + b[..., None, None] * W + c[..., None, None] * W2
    return make_T(R, (V @ v[..., None])[..., 0])


def so3_log(R) -> np.ndarray:
    """Rotation vector of rotation matrices: (..., 3, 3) (or (..., 4, 4), rotation block used) -> (..., 3).

    Angle in [0, pi]; at exactly pi the axis sign is arbitrary.
    """
    R = _rotation_block("so3_log", R)
    s = vee(R)  # = sin(theta) * axis
    sin_t = np.linalg.norm(s, axis=-1)
    cos_t = 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0)
    theta = np.arctan2(sin_t, cos_t)
    t_over_sin = _series(
        theta, lambda t: t / np.sin(np.minimum(t, np.pi - _NEAR_PI)), (1.0, 1 / 6, 7 / 360, 31 / 15120)
    )
    w = s * t_over_sin[..., None]
    near_pi = theta > np.pi - _NEAR_PI
    if np.any(near_pi):
        # (R + R^T)/2 = cos(t) I + (1 - cos(t)) a a^T: read the axis from the column with the largest diagonal.
        Rn, cn = R[near_pi], cos_t[near_pi]
        B = (0.5 * (Rn + np.swapaxes(Rn, -1, -2)) - cn[:, None, None] * np.eye(3)) / (1.0 - cn)[:, None, None]
        k = np.argmax(np.diagonal(B, axis1=-2, axis2=-1), axis=-1)
        col = np.take_along_axis(B, k[:, None, None], axis=-1)[..., 0]
        axis = col / np.linalg.norm(col, axis=-1, keepdims=True)
        sign = np.where(np.einsum("ni,ni->n", axis, s[near_pi]) < 0, -1.0, 1.0)
        w[near_pi] = axis * (sign * theta[near_pi])[:, None]
    return w


def twist_log(T) -> np.ndarray:
    """Inverse of ``twist_exp`` for rotation angles in [0, pi): (..., 4, 4) -> (..., 6) twist [v, w]."""
    T = check_matrix("twist_log", T, 4, 4)
    w = so3_log(T)
    theta = np.linalg.norm(w, axis=-1)
    # V^-1 = I - W/2 + D W^2, D = (1 - (t/2) cot(t/2)) / t^2
    d = _series(theta, lambda t: (1 - 0.5 * t / np.tan(0.5 * t)) / t**2, (1 / 12, 1 / 720, 1 / 30240))
    W = hat(w)
    V_inv = np.eye(3) - 0.5 * W + d[..., None, None] * (W @ W)
    v = (V_inv @ T[..., :3, 3, None])[..., 0]
    return np.concatenate([v, w], axis=-1)


def make_T(R, t) -> np.ndarray:
    """4x4 transforms from rotations R (..., 3, 3) and translations t (..., 3) in metres -> (..., 4, 4)."""
    R = check_matrix("make_T: R", R, 3, 3)
    t = _vec("make_T: t", t, 3)
    shape = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros(shape + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def invert(T) -> np.ndarray:
    """Inverse of rigid transforms (..., 4, 4) -> (..., 4, 4): ``[R^T, -R^T t]``."""
    T = check_matrix("invert", T, 4, 4)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    return make_T(Rt, -(Rt @ T[..., :3, 3, None])[..., 0])


def compose(*Ts) -> np.ndarray:
    """Matrix product left to right: ``compose(T_ab, T_bc, T_cd) = T_ab @ T_bc @ T_cd = T_ad`` (..., 4, 4)."""
    if not Ts:
        raise GeometryError("compose: needs at least one transform")
    out = check_matrix("compose", Ts[0], 4, 4)
    for T in Ts[1:]:
        out = out @ check_matrix("compose", T, 4, 4)
    return out


def transform_points(T, P) -> np.ndarray:
    """Apply rigid transforms to points: ``R p + t``.

    T: (B..., 4, 4); P: (B..., N..., 3) in metres whose leading dims broadcast against T's batch dims B...
    (a single T (4, 4) applies to points of any shape). Returns (B..., N..., 3).
    """
    T = check_matrix("transform_points: T", T, 4, 4)
    P = _vec("transform_points: P", P, 3)
    nb = T.ndim - 2
    if P.ndim - 1 < nb:
        raise GeometryError(f"transform_points: points {P.shape} have fewer batch dims than transforms {T.shape}")
    point_shape = P.shape[nb:-1]
    flat = P.reshape(P.shape[:nb] + (-1, 3))
    out = flat @ np.swapaxes(T[..., :3, :3], -1, -2) + T[..., None, :3, 3]
    return out.reshape(out.shape[:-2] + point_shape + (3,))


def conjugate(T_bc, T_o) -> np.ndarray:
    """Motion T_o (expressed in camera frame c) expressed in frame b: ``T_bc @ T_o @ inv(T_bc)`` (..., 4, 4).

    This is the robot action ``T_a`` for an object motion ``T_o`` seen by a camera with base pose ``T_bc``.
    """
    return compose(T_bc, T_o, invert(T_bc))


def _rotation_block(name: str, R) -> np.ndarray:
    R = np.asarray(R, dtype=np.float64)
    if R.ndim >= 2 and R.shape[-2:] == (4, 4):
        return R[..., :3, :3]
    return check_matrix(name, R, 3, 3)


def rotation_error_fro(R, R_gt) -> np.ndarray:
    """Frobenius rotation error ``||R - R_gt||_F`` (dimensionless, in [0, 2*sqrt(2)]).

    R, R_gt: (..., 3, 3) rotations or (..., 4, 4) transforms (rotation block used). Returns (...).
    Equals ``2 sqrt(2) sin(angle / 2)`` for the relative rotation angle.
    """
    d = _rotation_block("rotation_error_fro: R", R) - _rotation_block("rotation_error_fro: R_gt", R_gt)
    return np.sqrt(np.sum(d * d, axis=(-2, -1)))


def rotation_angle(R) -> np.ndarray:
    """Rotation angle in rad, in [0, pi], of (..., 3, 3) rotations or (..., 4, 4) transforms -> (...)."""
    R = _rotation_block("rotation_angle", R)
    sin_t = np.linalg.norm(vee(R), axis=-1)
    cos_t = 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0)
    return np.arctan2(sin_t, cos_t)


def random_rotation_vector(rng, max_angle: float, size=None) -> np.ndarray:
    """Random rotation vectors: uniform axis on the sphere, angle uniform in [0, max_angle] rad -> (size..., 3)."""
    rng = np.random.default_rng(rng)
    shape = () if size is None else tuple(np.atleast_1d(size))
    axis = rng.normal(size=shape + (3,))
    axis /= np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), 1e-300)
    return axis * rng.uniform(0.0, max_angle, size=shape + (1,))


def random_se3(rng, max_angle: float, max_trans: float, size=None) -> np.ndarray:
    """Random rigid transforms (for tests and synthetic data) -> (size..., 4, 4).

    rng: np.random.Generator or int seed. Rotation: uniform axis, angle uniform in [0, max_angle] rad;
    translation: uniform direction, length uniform in [0, max_trans] metres.
    """
    rng = np.random.default_rng(rng)
    R = so3_exp(random_rotation_vector(rng, max_angle, size))
    t = random_rotation_vector(rng, max_trans, size)  # same distribution: uniform direction, uniform length
    return make_T(R, t)
