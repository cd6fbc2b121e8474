"""Batched torch versions of the geometry the networks need inside their forward passes (float64 where it
matters). The numpy functions of this package stay the reference; these follow the same conventions (OpenCV
camera frame, metres, pixel centres at integer coordinates). Import explicitly: ``motionfield.geometry`` itself
stays numpy-only.
"""
from __future__ import annotations

import torch


def unproject_pixels(z: torch.Tensor, K: torch.Tensor, du: torch.Tensor | None = None,
                     dv: torch.Tensor | None = None) -> torch.Tensor:
    """``B,3,H,W`` float64 camera points of every pixel (u + du, v + dv) at depth ``z`` (``B,H,W``, any unit)."""
    B, H, W = z.shape
    dt = torch.float64
    v, u = torch.meshgrid(torch.arange(H, device=z.device, dtype=dt), torch.arange(W, device=z.device, dtype=dt),
                          indexing="ij")
    fx, fy, cx, cy = (K[:, i, j].to(dt)[:, None, None] for i, j in ((0, 0), (1, 1), (0, 2), (1, 2)))
    uu = u if du is None else u + du.to(dt)
    vv = v if dv is None else v + dv.to(dt)
    z = z.to(dt)
    return torch.stack([(uu - cx) / fx * z, (vv - cy) / fy * z, z], 1)


def hat(w: torch.Tensor) -> torch.Tensor:
    """Skew matrices B,3,3 of vectors B,3 (``hat(w) @ x = w x x``)."""
    z = torch.zeros_like(w[:, 0])
    return torch.stack([torch.stack([z, -w[:, 2], w[:, 1]], -1), torch.stack([w[:, 2], z, -w[:, 0]], -1),
                        torch.stack([-w[:, 1], w[:, 0], z], -1)], 1)


def weighted_kabsch(P: torch.Tensor, Q: torch.Tensor, w: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Batched weighted Kabsch: (R B,3,3, t B,3) minimising sum w |R P + t - Q|^2 (det R = +1).
    P, Q: B,N,3; w: B,N >= 0 (all-zero weights give the identity)."""
    ws = w.sum(1, keepdim=True).clamp_min(1e-12)
    cp, cq = (w[..., None] * P).sum(1) / ws, (w[..., None] * Q).sum(1) / ws
    H = torch.einsum("bn,bni,bnj->bij", w, P - cp[:, None], Q - cq[:, None])
    U, _, Vh = torch.linalg.svd(H + 1e-12 * torch.eye(3, dtype=H.dtype, device=H.device))
    d = torch.sign(torch.linalg.det(Vh.transpose(1, 2) @ U.transpose(1, 2)))
    D = torch.diag_embed(torch.stack([torch.ones_like(d), torch.ones_like(d), d], -1))
    R = Vh.transpose(1, 2) @ D @ U.transpose(1, 2)
    return R, cq - (R @ cp[..., None])[..., 0]


def so3_exp(w: torch.Tensor) -> torch.Tensor:
    """Rotation matrices B,3,3 of rotation vectors B,3 (Rodrigues; series near 0, finite gradients everywhere)."""
    theta2 = (w * w).sum(-1)
    small = theta2 < 1e-8
    theta = torch.sqrt(torch.where(small, torch.ones_like(theta2), theta2))
    a = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24.0, (1.0 - torch.cos(theta)) / torch.where(small, 1.0, theta2))
    K = hat(w)
    eye = torch.eye(3, dtype=w.dtype, device=w.device).expand_as(K)
    return eye + a[:, None, None] * K + b[:, None, None] * (K @ K)


def rigid_gauss_newton(P: torch.Tensor, Q: torch.Tensor, w: torch.Tensor, R: torch.Tensor | None = None,
                       ridge: float = 1e-6) -> tuple[torch.Tensor, torch.Tensor]:
    """One Gauss-Newton step of the weighted rigid fit ``min sum w |R P + t - Q|^2`` from rotation ``R``
    (identity if None) -> (R B,3,3, t B,3).

    With the points centred on their weighted centroid and rotated by ``R`` (``Y``), the update ``exp(dw) R``
    solves ``sum w (|Y|^2 I - Y Y^T) dw = sum w Y x (Q - Y)`` (the translation decouples); ``ridge``, relative
    to the system's trace, keeps it solvable for degenerate point sets. Unlike an SVD it has finite gradients
    when singular values repeat (symmetric objects), so weights can be learnt through it. Iterated it converges
    to the weighted Kabsch solution, in 2-3 steps for the rotations of one frame pair. P, Q: B,N,3; w: B,N >= 0.
    """
    B = P.shape[0]
    ws = w.sum(1).clamp_min(1e-12)
    cp = (w[..., None] * P).sum(1) / ws[:, None]
    cq = (w[..., None] * Q).sum(1) / ws[:, None]
    if R is None:
        R = torch.eye(3, dtype=P.dtype, device=P.device).expand(B, 3, 3)
    Y = (P - cp[:, None]) @ R.transpose(1, 2)
    r = (Q - cq[:, None]) - Y
    eye = torch.eye(3, dtype=P.dtype, device=P.device).expand(B, 3, 3)
    A = (w * (Y * Y).sum(-1)).sum(1)[:, None, None] * eye - torch.einsum("bn,bni,bnj->bij", w, Y, Y)
    A = A + (ridge * A.diagonal(dim1=1, dim2=2).sum(-1) / 3.0 + 1e-12)[:, None, None] * eye
    dw = torch.linalg.solve(A, (w[..., None] * torch.cross(Y, r, dim=-1)).sum(1)[..., None])[..., 0]
    R = so3_exp(dw) @ R
    return R, cq - (R @ cp[..., None])[..., 0]


def rotation_angle(R: torch.Tensor) -> torch.Tensor:
    """Rotation angles B (rad, in [0, pi]) of rotation matrices B,3,3."""
    return torch.arccos(((R.diagonal(dim1=1, dim2=2).sum(-1) - 1.0) / 2.0).clamp(-1.0, 1.0))


def rotation_log(R: torch.Tensor) -> torch.Tensor:
    """Rotation vectors B,3 (rad) of rotation matrices B,3,3; near pi the axis comes from R + I (the skew part
    vanishes there)."""
    theta = rotation_angle(R)
    skew = torch.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], -1)
    k = torch.where(theta < 1e-6, 0.5 + theta ** 2 / 12.0, theta / (2.0 * torch.sin(theta).clamp_min(1e-12)))
    w = k[:, None] * skew
    near_pi = theta > torch.pi - 1e-3
    if near_pi.any():
        B = R + torch.eye(3, dtype=R.dtype, device=R.device)      # = 2 a a^T at pi: any non-zero column is ~a
        col = B.gather(2, torch.linalg.vector_norm(B, dim=1).argmax(1)[:, None, None].expand(-1, 3, 1))[..., 0]
        axis = col / torch.linalg.vector_norm(col, dim=1, keepdim=True).clamp_min(1e-12)
        axis = torch.where((axis * skew).sum(1, keepdim=True) < 0, -axis, axis)
        w = torch.where(near_pi[:, None], theta[:, None] * axis, w)
    return w
