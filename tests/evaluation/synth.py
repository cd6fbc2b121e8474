"""Test helpers for the estimator evaluation and the estimator labeler: a smoke-trained checkpoint and tiny
analytic "waving" videos (a textured square plate moved rigidly by a gripper, ray cast exactly)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from motionfield import geometry as G
from motionfield.video.types import Video
from tests.label.synth import texture, to_u8


def smoke_checkpoint(out_dir: Path, epochs: int = 1, train_samples: int = 8) -> Path:
    """A smoke-preset estimator trained for a step or two on fake 32x32 samples (mechanics, not quality);
    returns its ``best.pt``."""
    import torch

    from motionfield.config import load, to_dict
    from motionfield.estimator.train import Trainer
    from tests.estimator.fake import fake_samples

    cfg = load(preset="smoke")
    ec = cfg.estimator
    ec.train.figures = 0
    ec.train.epochs = epochs
    samples = fake_samples(train_samples + 8, seed=1, H=cfg.simgen.height, W=cfg.simgen.width)
    res = Trainer(ec, to_dict(cfg), samples[:train_samples], samples[train_samples:], seed=0, out_dir=Path(out_dir) / "est",
                  resume_dir=Path(out_dir) / "resume", resume_key="k", device=torch.device("cpu")).fit()
    return res.files["best"]


def plate_video(num_frames: int = 6, h: int = 96, w: int = 128, f: float = 110.0, seed: int = 0,
                side_m: float = 0.08, noise_mm: float = 1.0, name: str = "wave0") -> Video:
    """A textured square plate (``side_m``) held by a "gripper" 4 cm behind it, at ~0.45 m, moved by a small
    random twist per frame over a textured wall at 0.8 m. Depth: exact (``depth_clean``) and with Gaussian noise
    of ``noise_mm`` plus 3% holes (``depth``). Poses ``object`` (plate centre) and ``gripper``."""
    rng = np.random.default_rng(seed)
    K = G.make_K(f, f, (w - 1) / 2.0, (h - 1) / 2.0)
    tex = texture(256, 256, rng, tint=(1.0, 0.6, 0.3), lo=0.2, sigma=1.5)
    wall = texture(h, w, rng, tint=(0.3, 0.8, 0.9), lo=0.2)
    T = G.make_T(G.so3_exp(np.array([0.25, -0.2, 0.1])), np.array([0.01, -0.005, 0.45]))
    step = G.twist_exp(np.array([0.004, -0.003, 0.002, 0.03, -0.02, 0.04]))
    T_og = G.make_T(np.eye(3), np.array([0.0, 0.0, 0.04]))
    uv = G.pixel_grid(h, w)
    rays = G.unproject(uv, np.ones((h, w)), K)
    rgb, depth, clean, mask, poses = [], [], [], [], []
    for _ in range(num_frames):
        R, t = T[:3, :3], T[:3, 3]
        n = R[:, 2]                                    # plate normal (its local z)
        s = (n @ t) / (rays @ n)                       # ray parameter of the plane hit
        P = rays * s[..., None]
        local = (P - t) @ R                            # plate coordinates (x, y in the plate plane)
        inside = (np.abs(local[..., 0]) < side_m / 2) & (np.abs(local[..., 1]) < side_m / 2) & (s > 0)
        tu = np.clip((local[..., 0] / side_m + 0.5) * 255, 0, 255).astype(np.float32)
        tv = np.clip((local[..., 1] / side_m + 0.5) * 255, 0, 255).astype(np.float32)
        import cv2

        col = cv2.remap(tex, tu, tv, cv2.INTER_LINEAR)
        rgb.append(to_u8(np.where(inside[..., None], col, wall)))
        z = np.where(inside, P[..., 2], 0.8).astype(np.float32)
        clean.append(z)
        noisy = z + rng.normal(0, noise_mm * 1e-3, z.shape).astype(np.float32)
        noisy[rng.random(z.shape) < 0.03] = 0.0
        depth.append(noisy.astype(np.float32))
        mask.append(inside)
        poses.append(T.copy())
        T = T @ step
    poses = np.stack(poses)
    return Video(rgb=np.stack(rgb), depth=np.stack(depth), K=K, fps=10.0, name=name,
                 masks={"object": np.stack(mask)}, poses={"object": poses, "gripper": poses @ T_og},
                 depth_clean=np.stack(clean), meta={"object": "plate"})
