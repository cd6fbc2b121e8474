"""Prediction pictures of validation frames (logged to MLflow by the train_policy stage)."""
from __future__ import annotations

import numpy as np

from motionfield.media import colorize, image_grid, motion_to_rgb
from motionfield.policy.data import FrameSet


def prediction_grid(fs: FrameSet, indices: np.ndarray, pred: np.ndarray, upscale: int = 3) -> np.ndarray:
    """One column per frame; rows: segmented RGB (object + target), label F_motion, predicted F_motion (both as
    RGB = (dX, dY, dZ) around grey, one scale per frame), motion end-point error (0 .. label's max magnitude).
    pred: (len(indices), 4, h, w) metres. Returns an (H', W', 3) uint8 picture."""
    cols = []
    for j, i in enumerate(indices):
        m = fs.valid[i]
        mo, mt = fs.mask_object[i], fs.mask_target[i]
        seg = fs.rgb[i] * (mo | mt)[..., None]
        gt, pr = fs.field[i, 1:], pred[j, 1:]
        scale = max(float(np.abs(gt[:, m]).max()) if m.any() else 0.0, 1e-6)
        err = np.linalg.norm(pr - gt, axis=0)
        mag = float(np.linalg.norm(gt, axis=0)[m].max()) if m.any() else 1e-6
        col = [seg, motion_to_rgb(gt, m, scale), motion_to_rgb(pr, mo, scale),
               colorize(err, 0.0, max(mag, 1e-6), "magma", m)]
        cols.append([np.kron(c, np.ones((upscale, upscale, 1), np.uint8)) for c in col])
    rows = [[c[r] for c in cols] for r in range(4)]
    return image_grid(rows)
