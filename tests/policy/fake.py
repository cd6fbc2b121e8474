"""Synthetic labeled videos for the policy tests: a textured fronto-parallel square slides (and slightly turns)
towards a red target disc on a grey table plane. The label at each frame is the square's exact rigid motion over
the stride, a function of what the frame shows (where the square is relative to the target), so a policy can
learn it.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from motionfield.geometry import make_K, make_T, so3_exp, transform_points, unproject
from motionfield.label.dataset import LabeledVideo, write_manifest, write_video_labels

H, W = 60, 80
K = make_K(90.0, 90.0, (W - 1) / 2.0, (H - 1) / 2.0)
Z_OBJ, Z_TGT, Z_BG = 0.50, 0.70, 0.75
HALF = 0.045          # square half side (m)
GAIN = 0.15           # motion per stride = GAIN * (target - object) in the image plane


def _pixels() -> np.ndarray:
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    return np.stack([u, v], axis=-1)


def make_video(name: str, seed: int, frames: int = 10, hole_frac: float = 0.05) -> LabeledVideo:
    rng = np.random.default_rng(seed)
    uv = _pixels()
    tgt = np.array([rng.uniform(-0.12, 0.12), rng.uniform(-0.08, 0.08), Z_TGT])
    tex = rng.integers(40, 255, size=(4, 4, 3)).astype(np.uint8)
    c = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.07, 0.07), Z_OBJ])
    out = {k: [] for k in ("rgb", "depth", "mask_object", "mask_target", "field", "valid", "T_gt")}
    for _ in range(frames):
        step = GAIN * (tgt[:2] * Z_OBJ / Z_TGT - c[:2])
        T = make_T(so3_exp(np.array([0.0, 0.0, 0.05])), np.zeros(3))
        T = make_T(np.eye(3), np.array([step[0], step[1], 0.0])) @ make_T(np.eye(3), c) @ T @ make_T(np.eye(3), -c)
        P_obj = unproject(uv, np.full((H, W), Z_OBJ), K)
        rel = P_obj - c
        mo = (np.abs(rel[..., 0]) < HALF) & (np.abs(rel[..., 1]) < HALF)
        P_tgt = unproject(uv, np.full((H, W), Z_TGT), K)
        mt = np.linalg.norm(P_tgt[..., :2] - tgt[:2], axis=-1) < 0.03
        mt &= ~mo
        depth = np.full((H, W), Z_BG, np.float32)
        depth[mt] = Z_TGT
        depth[mo] = Z_OBJ
        depth[rng.random((H, W)) < hole_frac] = 0.0
        rgb = np.full((H, W, 3), 110, np.uint8)
        rgb[mt] = (220, 30, 30)
        iu = np.clip(((rel[..., 0] + HALF) / (2 * HALF) * 4).astype(int), 0, 3)
        iv = np.clip(((rel[..., 1] + HALF) / (2 * HALF) * 4).astype(int), 0, 3)
        rgb[mo] = tex[iv[mo], iu[mo]]
        motion = transform_points(T, P_obj) - P_obj
        field = np.zeros((4, H, W), np.float32)
        field[0][mo] = Z_OBJ
        field[1:, mo] = motion[mo].T
        for k, v in (("rgb", rgb), ("depth", depth), ("mask_object", mo), ("mask_target", mt), ("field", field),
                     ("valid", mo), ("T_gt", T)):
            out[k].append(v)
        c = transform_points(T, c)
    arr = {k: np.stack(v) for k, v in out.items()}
    return LabeledVideo(name=name, frame=np.arange(frames, dtype=np.int32), K=K.copy(), T_bc=np.eye(4), **arr)


def write_dataset(root: Path, task: str = "push", labeler: str = "oracle", videos: int = 5, frames: int = 10,
                  seed: int = 0) -> Path:
    """``<root>/data/labels/<task>/<labeler>/`` with ``videos`` synthetic videos; returns that folder."""
    folder = Path(root) / "data" / "labels" / task / labeler
    folder.mkdir(parents=True, exist_ok=True)
    vids = [make_video(f"ep{i:03d}", seed * 1000 + i, frames) for i in range(videos)]
    for v in vids:
        write_video_labels(folder / f"{v.name}.npz", v)
    write_manifest(folder, task=task, labeler=labeler, stride=1, videos=vids)
    return folder
