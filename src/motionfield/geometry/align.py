"""Rigid alignment to the next frame's depth surface (the geometric term of RGB-D odometry, plus the tracks).

A rigid fit of lifted tracks (the direct method, or the estimator's field) reads frame t2's depth where the
*tracker* ends. A window tracker pulled short at the outline makes that lookup read the wrong point of the
surface, and the fit under-states fast rotations by about a quarter (waving set: rotation gain 0.76 with LK,
0.99 with LK's pixels but the depth read at the exact ends). :func:`align_to_depth` instead refines an SE(3) so
that

- each surface point ``P`` (frame t, camera frame), moved by the motion, lies on frame t2's depth where it
  *projects*: ``r_z = Z(T P) - D_t2(pi(T P))`` (point to surface along the ray; the depth is read bilinear
  and differentiated, only on cells free of holes and depth edges: :func:`depth_with_gradient`), and
- each tracked point projects where the tracker says it ends: ``r_uv = pi(T P_track) - uv_end`` (pixels).

Both residuals are scaled by their noise (``sigma_z_m``, ``sigma_px``) and weighted by IRLS Cauchy factors, so
holes, flying pixels, points that leave the frame or land on another surface, and the tracker's outliers drop out.
The depth term needs no correspondence, which is why it is free of the tracker's outline bias; the track term
pins the motion along the surface (a plane or a cylinder's axis), which the depth term alone cannot see. Gauss-
Newton from ``T0`` (the rigid fit it refines): the residuals are linearised at each step, so it converges only
from a start within a few pixels of the answer, as a rigid fit of the tracks gives.
"""
from __future__ import annotations

import numpy as np

from motionfield.geometry.errors import GeometryError, as_float_array
from motionfield.geometry.camera import project as project_points
from motionfield.geometry.se3 import make_T, so3_exp


def depth_with_gradient(depth: np.ndarray, uv: np.ndarray, edge_tol_m: float
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Bilinear depth at sub-pixel ``uv`` (``N,2``) and its image gradient, where it is defined.

    Returns ``(z, dz/du, dz/dv, ok)`` (``N`` each): ``ok`` only where all four neighbours have depth and span at
    most ``edge_tol_m`` (no hole, no depth edge inside the cell) and the point lies inside the image.
    """
    d = np.asarray(depth, np.float64)
    h, w = d.shape
    p = np.where(np.isfinite(uv), uv, -1.0)
    u0 = np.floor(p[:, 0]).astype(np.int64)
    v0 = np.floor(p[:, 1]).astype(np.int64)
    ok = (u0 >= 0) & (v0 >= 0) & (u0 < w - 1) & (v0 < h - 1)
    u0, v0 = np.clip(u0, 0, max(w - 2, 0)), np.clip(v0, 0, max(h - 2, 0))
    a, b = p[:, 0] - u0, p[:, 1] - v0
    q = np.stack([d[v0, u0], d[v0, u0 + 1], d[v0 + 1, u0], d[v0 + 1, u0 + 1]], 1)
    ok &= (q > 0).all(1) & (q.max(1) - q.min(1) <= edge_tol_m)
    z = (1 - b) * ((1 - a) * q[:, 0] + a * q[:, 1]) + b * ((1 - a) * q[:, 2] + a * q[:, 3])
    gu = (1 - b) * (q[:, 1] - q[:, 0]) + b * (q[:, 3] - q[:, 2])
    gv = (1 - a) * (q[:, 2] - q[:, 0]) + a * (q[:, 3] - q[:, 1])
    return z, gu, gv, ok


def depth_roughness(depth: np.ndarray, uv: np.ndarray) -> float:
    """Robust per-pixel depth noise (metres) at the nearest pixels of ``uv``: 1.4826 x the median of ``|d - mean
    of its 4 neighbours|`` / 1.118 (the white-noise std) over the pixels whose 5 values all have depth; inf when
    fewer than 7 qualify."""
    d = np.asarray(depth, np.float64)
    h, w = d.shape
    p = np.where(np.isfinite(uv), uv, -10.0)
    u, v = np.rint(p[:, 0]).astype(np.int64), np.rint(p[:, 1]).astype(np.int64)
    inside = (u >= 1) & (v >= 1) & (u < w - 1) & (v < h - 1)
    u, v = u[inside], v[inside]
    q = np.stack([d[v, u], d[v, u - 1], d[v, u + 1], d[v - 1, u], d[v + 1, u]], 1)
    q = q[(q > 0).all(1)]
    if len(q) < 7:
        return float("inf")
    return float(1.4826 * np.median(np.abs(q[:, 0] - q[:, 1:].mean(1))) / 1.118)


def _project_jacobians(Q: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixels ``N,2`` of points ``Q`` and the Jacobians ``N,2,6`` of the pixel and ``N,6`` of the depth w.r.t. a
    left twist ``(w, v)`` applied to them (``dQ = w x Q + v``)."""
    X, Y, Z = Q[:, 0], Q[:, 1], Q[:, 2]
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    n = len(Q)
    JQ = np.zeros((n, 3, 6))
    JQ[:, 0, 1], JQ[:, 0, 2], JQ[:, 1, 0] = Z, -Y, -Z
    JQ[:, 1, 2], JQ[:, 2, 0], JQ[:, 2, 1] = X, Y, -X
    JQ[:, [0, 1, 2], [3, 4, 5]] = 1.0
    zero = np.zeros(n)
    dpi = np.stack([np.stack([fx / Z, zero, -fx * X / Z ** 2], 1), np.stack([zero, fy / Z, -fy * Y / Z ** 2], 1)], 1)
    uv = np.stack([fx * X / Z + cx, fy * Y / Z + cy], 1)
    return uv, np.einsum("nij,njk->nik", dpi, JQ), JQ[:, 2, :]


def _robust_scale(r: np.ndarray) -> float:
    """MAD scale of the defined normalised residuals ``r`` (NaN = undefined), floored at 1 (the stated noise)."""
    ok = np.isfinite(r)
    return max(1.4826 * float(np.median(np.abs(r[ok]))), 1.0) if ok.sum() > 6 else 1.0


def align_to_depth(points: np.ndarray, depth_t2: np.ndarray, K: np.ndarray, T0: np.ndarray,
                   track_points: np.ndarray | None = None, track_ends: np.ndarray | None = None, *,
                   sigma_px: float = 0.6, sigma_z_m: float = 0.0005, iters: int = 10, cauchy_c: float = 2.4,
                   edge_tol_m: float = 0.01, min_points: int = 10, min_surface_fraction: float = 0.25,
                   max_roughness_m: float = 0.001, max_correction_m: float = 0.02) -> np.ndarray:
    """Refine the rigid motion ``T0`` (4,4, camera frame, t -> t2) against frame t2's depth (module docstring).

    Args:
        points: ``N,3`` surface points of the object at t (metres); the depth term's points.
        depth_t2: ``H,W`` raw depth of frame t2 (metres, 0 = hole).
        K: ``3,3`` intrinsics of ``depth_t2``.
        T0: ``4,4`` start (a rigid fit of the same motion).
        track_points, track_ends: ``M,3`` tracked points at t and ``M,2`` the pixels where the tracker ends them
            at t2 (both or neither).
        sigma_px, sigma_z_m: noise of a track end (pixels) and of the depth (metres): the residuals' scales, i.e.
            the relative weight of the two terms.
        iters: Gauss-Newton steps. cauchy_c: Cauchy constant (in robust scales). edge_tol_m: see
            :func:`depth_with_gradient`.
        min_points: fewer defined residuals -> ``T0`` unchanged.
        min_surface_fraction: when fewer of the points than this land, at ``T0``, on a cell of frame t2's depth
            whose four pixels have depth within ``edge_tol_m`` of each other, that depth is too rough to align to
            (holes, or noise of several mm: the robustness test's injected noise) and ``T0`` is returned. The
            cells that do pass are then a biased few, which pulls the fit off.
        max_roughness_m: when frame t2's depth is rougher than this where the points land (:func:`depth_roughness`),
            its gradients are noise and Gauss-Newton diverges on some pairs: ``T0`` is returned. The simulated
            D435 reads about 0.5 mm on the waving set; 2 mm of white noise (the robustness test) about 2.2 mm.
        max_correction_m: a result that moves the points by more than this on average, against ``T0``, is a
            divergence (a thin object whose few smooth cells let it slide), not a correction: ``T0`` is returned
            (0 = no limit). The corrections the alignment exists for are a few mm: a fast turn a quarter short.

    Returns:
        The refined ``4,4``; ``T0`` itself when too few residuals are defined, the depth fails the checks above,
        a step is not finite, or the correction exceeds ``max_correction_m``.
    """
    P = as_float_array("points", points, last_dim=3).reshape(-1, 3)
    T0 = np.asarray(T0, np.float64)
    if T0.shape != (4, 4):
        raise GeometryError(f"align_to_depth: T0 must be 4x4, got {T0.shape}")
    if (track_points is None) != (track_ends is None):
        raise GeometryError("align_to_depth: give both track_points and track_ends, or neither")
    Pt = np.zeros((0, 3)) if track_points is None else as_float_array("track_points", track_points, 3).reshape(-1, 3)
    Ut = np.zeros((0, 2)) if track_ends is None else as_float_array("track_ends", track_ends, 2).reshape(-1, 2)
    if len(Pt) != len(Ut):
        raise GeometryError(f"align_to_depth: {len(Pt)} track points but {len(Ut)} track ends")
    K = np.asarray(K, np.float64)

    def residuals(R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
        """Normalised residuals (NaN = undefined), their Jacobian and the number of depth residuals."""
        Q = P @ R.T + t
        uv, Juv, Jz = _project_jacobians(Q, K)
        zs, gu, gv, ok = depth_with_gradient(depth_t2, uv, edge_tol_m)
        rz = np.where(ok & (Q[:, 2] > 0), (Q[:, 2] - zs) / sigma_z_m, np.nan)
        Jd = (Jz - gu[:, None] * Juv[:, 0] - gv[:, None] * Juv[:, 1]) / sigma_z_m
        Qt = Pt @ R.T + t
        uvt, Jt, _ = _project_jacobians(Qt, K)
        rt = np.where((Qt[:, 2] > 0)[:, None], (uvt - Ut) / sigma_px, np.nan).reshape(-1)
        return np.concatenate([rz, rt]), np.concatenate([Jd, (Jt / sigma_px).reshape(-1, 6)]), len(rz)

    R, t = T0[:3, :3].copy(), T0[:3, 3].copy()
    for i in range(iters):
        r, J, nz = residuals(R, t)
        if i == 0 and (np.count_nonzero(np.isfinite(r[:nz])) < min_surface_fraction * nz
                       or depth_roughness(depth_t2, project_points(P @ R.T + t, K)) > max_roughness_m):
            return T0.copy()  # frame t2's depth is too rough or too patchy where the points land: keep the fit
        ok = np.isfinite(r)
        if np.count_nonzero(ok) < min_points:
            return T0.copy()
        wts = np.where(ok, 1.0 / (1.0 + (np.where(ok, r, 0.0) / (cauchy_c * _robust_scale(r))) ** 2), 0.0)
        Jw = J * wts[:, None]
        step = -np.linalg.solve(Jw.T @ J + 1e-9 * np.eye(6), Jw.T @ np.where(ok, r, 0.0))
        if not np.isfinite(step).all():
            return T0.copy()
        dR = so3_exp(step[:3])
        R, t = dR @ R, dR @ t + step[3:]
    T = make_T(R, t)
    if max_correction_m and np.linalg.norm(P @ (R - T0[:3, :3]).T + (t - T0[:3, 3]), axis=1).mean() > max_correction_m:
        return T0.copy()
    return T
