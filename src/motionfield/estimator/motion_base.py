"""Residual bases of the motion head (``estimator.norm.motion_base``): a classical estimate computed from the
input tracks, which the network then corrects (the motion analogue of the depth head's residual on the input
depth).

All bases work on the scaled inputs of ``MotionFieldEstimator.encode`` and return ``B,3,H,W`` in motion units
(metres / (Z_ref * motion_unit)):

- ``none``: 0 (the paper's parameterisation: the head predicts the whole field);
- ``median``: the per-object median of the lifted tracks (a constant translation; robust to outlier tracks);
- ``affine``: a robust (IRLS, Cauchy weights) first-order fit ``F ~ A (X - Xbar) + b`` of the lifted tracks
  against their 3D start points, evaluated at every pixel (input depth, Z_ref in holes). Rigid motions are a
  special case; a ridge on ``A`` falls back to the robust mean when the points do not constrain it.
- ``rigid``: a robust (IRLS, Cauchy weights) weighted-Kabsch SE(3) of the lifted tracks, evaluated at every
  pixel as ``(R - I)(X - Xbar) + (Ybar - Xbar)``: 6 degrees of freedom instead of 12, so noisy depth cannot
  turn into shear or scale.
- ``learned_rigid``: the same robust SE(3) fit, but each track's weight is also multiplied by one the network
  predicts (a fourth channel of the motion head, through a sigmoid), and the fit is differentiable
  (``geometry.batched.rigid_gauss_newton``), so the network learns which tracks to trust (e.g. those at the
  outline, where a window tracker is pulled towards the background and the frame-1 depth lookup lands on the
  wrong surface point). It is computed in ``MotionFieldEstimator.decode`` from the head's output, not in
  ``encode``: see :data:`LEARNED_BASES`.

"Lifted" = General Flow's lifting of a track: ``unproject(u + du, v + dv, Z + dz) - unproject(u, v, Z)``.
"""
from __future__ import annotations

from typing import Callable

import torch

from motionfield.geometry.batched import rigid_gauss_newton, unproject_pixels, weighted_kabsch

MotionBase = Callable[..., torch.Tensor]


def lifted_tracks(depth: torch.Tensor, flow: torch.Tensor, K: torch.Tensor, z_ref: torch.Tensor
                  ) -> tuple[torch.Tensor, torch.Tensor]:
    """Start points and lifted motions of every pixel's track, float64, in units of Z_ref.

    Args:
        depth: ``B,H,W`` m. flow: ``B,3,H,W`` (du px, dv px, dz m). K: ``B,3,3``. z_ref: ``B`` m.
    Returns:
        X0 ``B,3,H,W`` (start point / Z_ref), D ``B,3,H,W`` (lifted motion / Z_ref); meaningful where a track is
        valid.
    """
    zr = z_ref.to(torch.float64)[:, None, None]
    X0 = unproject_pixels(depth.to(torch.float64) / zr, K)
    X1 = unproject_pixels((depth.to(torch.float64) + flow[:, 2].to(torch.float64)) / zr, K, flow[:, 0], flow[:, 1])
    return X0, X1 - X0


def _field_points(depth: torch.Tensor, K: torch.Tensor, z_ref: torch.Tensor) -> torch.Tensor:
    """``B,N,3`` points / Z_ref where a base is evaluated: every pixel at its input depth (Z_ref in holes)."""
    B = depth.shape[0]
    zr = z_ref.to(torch.float64)[:, None, None]
    zf = torch.where(depth > 0, depth.to(torch.float64) / zr, torch.ones_like(depth, dtype=torch.float64))
    return unproject_pixels(zf, K).reshape(B, 3, -1).transpose(1, 2)


def _cauchy_weights(w0: torch.Tensor, r: torch.Tensor, cauchy_c: float, min_scale: float) -> torch.Tensor:
    """IRLS weights ``w0 / (1 + (r / (c s))^2)`` for residuals ``r`` (``B,N``), s = the robust (MAD) residual
    scale of the valid tracks, floored at ``min_scale`` so that near-perfect tracks keep finite weights."""
    scale = 1.4826 * torch.nanmedian(torch.where(w0 > 0, r, torch.full_like(r, float("nan"))), dim=1).values
    scale = torch.nan_to_num(scale, nan=1.0).clamp(min=min_scale)
    return w0 / (1.0 + (r / (cauchy_c * scale[:, None])) ** 2)


def _to_image(out: torch.Tensor, w0: torch.Tensor, shape: tuple[int, ...], dtype: torch.dtype) -> torch.Tensor:
    """``B,N,3`` base values -> ``B,3,H,W``, 0 for objects with fewer than 3 valid tracks."""
    B, H, W = shape
    out = torch.where((w0.sum(1) < 3)[:, None, None], torch.zeros_like(out), out)
    return out.transpose(1, 2).reshape(B, 3, H, W).to(dtype)


def base_none(depth, flow, valid, K, z_ref, motion_unit) -> torch.Tensor:
    return torch.zeros_like(flow)


def base_median(depth, flow, valid, K, z_ref, motion_unit) -> torch.Tensor:
    """Per-object, per-component median of the lifted tracks (0 without tracks), broadcast over the image."""
    B = depth.shape[0]
    _, D = lifted_tracks(depth, flow, K, z_ref)
    D = torch.where(valid[:, None], D / motion_unit, torch.full_like(D, float("nan"))).reshape(B, 3, -1)
    med = torch.nan_to_num(torch.nanmedian(D, dim=2).values, nan=0.0)
    return med[:, :, None, None].expand(-1, -1, *depth.shape[1:]).to(flow.dtype)


def base_affine(depth, flow, valid, K, z_ref, motion_unit, iters: int = 6, ridge: float = 1e-4,
                cauchy_c: float = 2.4, min_scale: float = 0.05) -> torch.Tensor:
    """Robust affine fit of the lifted tracks (see the module docstring), evaluated on every pixel.

    ``ridge`` (relative to the number of tracks) regularises ``A`` only; ``min_scale`` (motion units) floors the
    robust residual scale (:func:`_cauchy_weights`).
    """
    B = depth.shape[0]
    dt = torch.float64
    X0, D = lifted_tracks(depth, flow, K, z_ref)
    w0 = valid.to(dt).reshape(B, -1)
    Xf = X0.reshape(B, 3, -1).transpose(1, 2)
    Ff = (D / motion_unit).reshape(B, 3, -1).transpose(1, 2)
    n = w0.sum(1).clamp(min=1.0)
    xbar = (w0[..., None] * Xf).sum(1) / n[:, None]
    on = w0[..., None] > 0
    Dm = torch.where(on, torch.cat([Xf - xbar[:, None], torch.ones_like(Xf[..., :1])], 2), 0.0)
    Ff = torch.where(on, Ff, 0.0)
    eye = torch.eye(4, dtype=dt, device=depth.device)
    reg = ridge * n[:, None, None] * torch.diag(torch.tensor([1.0, 1.0, 1.0, 0.0], dtype=dt, device=depth.device))
    w = w0
    for _ in range(iters):
        A = torch.einsum("bn,bni,bnj->bij", w, Dm, Dm) + reg + 1e-9 * eye
        Mt = torch.linalg.solve(A, torch.einsum("bn,bni,bnj->bij", w, Dm, Ff))          # B,4,3
        w = _cauchy_weights(w0, torch.linalg.norm(Ff - Dm @ Mt, dim=2), cauchy_c, min_scale)
    Xa = _field_points(depth, K, z_ref)
    out = torch.cat([Xa - xbar[:, None], torch.ones_like(Xa[..., :1])], 2) @ Mt
    return _to_image(out, w0, depth.shape, flow.dtype)


def _robust_rigid(depth, flow, valid, K, z_ref, motion_unit, weight: torch.Tensor | None, iters: int,
                  cauchy_c: float, min_scale: float) -> torch.Tensor:
    """IRLS rigid fit of the lifted tracks, evaluated on every pixel (0 where an object has fewer than 3 valid
    tracks). Track weights: ``valid`` (x ``weight`` B,H,W when given) x Cauchy factors of the residuals. Without
    ``weight`` each iteration is a weighted Kabsch (SVD); with it a Gauss-Newton step
    (:func:`rigid_gauss_newton`), differentiable in ``weight`` (the Cauchy factors are not differentiated)."""
    B = depth.shape[0]
    dt = torch.float64
    X0, D = lifted_tracks(depth, flow, K, z_ref)
    m = valid.to(dt).reshape(B, -1)
    w0 = m if weight is None else m * weight.to(dt).reshape(B, -1)
    P = X0.reshape(B, 3, -1).transpose(1, 2)
    Q = P + D.reshape(B, 3, -1).transpose(1, 2)
    on = m[..., None] > 0
    P, Q = torch.where(on, P, 0.0), torch.where(on, Q, 0.0)
    w, R = w0, None
    for _ in range(iters):
        R, t = weighted_kabsch(P, Q, w) if weight is None else rigid_gauss_newton(P, Q, w, R)
        r = torch.linalg.norm(P @ R.transpose(1, 2) + t[:, None] - Q, dim=2) / motion_unit
        w = w0 * _cauchy_weights(m, r.detach(), cauchy_c, min_scale)
    Xa = _field_points(depth, K, z_ref)
    out = (Xa @ R.transpose(1, 2) + t[:, None] - Xa) / motion_unit
    return _to_image(out, m, depth.shape, flow.dtype)


def base_rigid(depth, flow, valid, K, z_ref, motion_unit, iters: int = 6, cauchy_c: float = 2.4,
               min_scale: float = 0.05) -> torch.Tensor:
    """Robust rigid fit of the lifted tracks (see the module docstring), evaluated on every pixel; 0 where an
    object has fewer than 3 valid tracks."""
    return _robust_rigid(depth, flow, valid, K, z_ref, motion_unit, None, iters, cauchy_c, min_scale)


def base_learned_rigid(depth, flow, valid, K, z_ref, motion_unit, weight: torch.Tensor, iters: int = 6,
                       cauchy_c: float = 2.4, min_scale: float = 0.05) -> torch.Tensor:
    """Robust rigid fit of the lifted tracks with the track weights ``valid * weight`` (``weight`` B,H,W in
    [0, 1], from the network), evaluated on every pixel; differentiable in ``weight``."""
    return _robust_rigid(depth, flow, valid, K, z_ref, motion_unit, weight, iters, cauchy_c, min_scale)


#: ``estimator.norm.motion_base`` name -> base function (depth, flow, valid, K, z_ref, motion_unit) -> B,3,H,W.
MOTION_BASES: dict[str, MotionBase] = {"none": base_none, "median": base_median, "affine": base_affine,
                                        "rigid": base_rigid}
#: Bases that also take the network's per-pixel track weights (``weight=`` B,H,W); evaluated when decoding.
LEARNED_BASES: dict[str, MotionBase] = {"learned_rigid": base_learned_rigid}
