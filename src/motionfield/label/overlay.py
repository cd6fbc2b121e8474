"""Pictures of motion-field labels: the field as colour and arrows over the rgb frame."""
from __future__ import annotations

import numpy as np

from motionfield.geometry import project, unproject
from motionfield.media import motion_to_rgb


def overlay_field(rgb: np.ndarray, field: np.ndarray, valid: np.ndarray, K: np.ndarray, *, scale: float | None = None,
                  alpha: float = 0.6, arrow_step_px: int = 10, arrow_gain: float = 4.0) -> np.ndarray:
    """``H,W,3`` uint8 picture of a label.

    Args:
        rgb: ``H,W,3`` uint8 frame t.
        field: ``4,H,W`` label ``[Z, dX, dY, dZ]`` (metres, camera frame of t).
        valid: ``H,W`` bool where the motion is defined.
        K: ``3,3`` intrinsics of the frame.
        scale: motion (metres) mapped to full colour saturation (None = the largest component shown).
        alpha: opacity of the colour on the valid pixels.
        arrow_step_px: one arrow per grid cell of this size on the valid pixels.
        arrow_gain: arrows show the image-plane motion of the moved surface point, magnified this much.
    """
    import cv2

    out = np.asarray(rgb, np.uint8).copy()
    valid = np.asarray(valid, bool)
    if not valid.any():
        return out
    col = motion_to_rgb(field[1:], valid, scale=scale)
    out[valid] = np.clip((1 - alpha) * out[valid] + alpha * col[valid], 0, 255).astype(np.uint8)
    vs, us = np.nonzero(valid)
    step = int(arrow_step_px)
    cell = (vs // step) * (out.shape[1] // step + 1) + us // step
    _, first = np.unique(cell, return_index=True)
    vs, us = vs[first], us[first]
    uv = np.stack([us, vs], 1).astype(np.float64)
    P0 = unproject(uv, field[0, vs, us].astype(np.float64), K)
    P1 = P0 + arrow_gain * field[1:, vs, us].T.astype(np.float64)
    ok = (P0[:, 2] > 0) & (P1[:, 2] > 0)
    uv1 = project(np.where(ok[:, None], P1, [0.0, 0.0, 1.0]), K)
    for (a, b), (c, d), good in zip(uv, uv1, ok):
        if good and np.isfinite(c) and np.isfinite(d):
            cv2.arrowedLine(out, (int(round(a)), int(round(b))), (int(round(c)), int(round(d))), (255, 255, 255),
                            1, cv2.LINE_AA, tipLength=0.3)
    return out


def motion_scale(fields: np.ndarray, valid: np.ndarray, q: float = 98.0) -> float:
    """A colour scale shared by several frames: the ``q``-th percentile of ``|motion|`` on the valid pixels."""
    m = np.abs(np.asarray(fields)[:, 1:]).max(axis=1)[np.asarray(valid, bool)]
    return float(max(np.percentile(m, q), 1e-4)) if m.size else 1e-3
