"""Pictures and videos people look at: mp4 writing, colour maps for depth / flow / motion fields."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import numpy as np


def write_mp4(path: str | os.PathLike, frames: np.ndarray | Sequence[np.ndarray], fps: float = 15.0,
              quality: int = 8) -> Path:
    """Write ``T,H,W,3`` uint8 frames as H.264 mp4 (even sizes padded); atomic."""
    import imageio.v2 as imageio

    from motionfield.io import atomic_path

    frames = [np.asarray(f) for f in frames]
    if not frames:
        raise ValueError(f"{path}: no frames to write")
    h, w = frames[0].shape[:2]
    ph, pw = h + (h % 2), w + (w % 2)
    path = Path(path)
    with atomic_path(path) as tmp:
        writer = imageio.get_writer(str(tmp), format="FFMPEG", mode="I", fps=fps, codec="libx264",
                                    quality=quality, macro_block_size=1, pixelformat="yuv420p",
                                    ffmpeg_log_level="error")
        try:
            for f in frames:
                f = _to_rgb_u8(f)
                if (ph, pw) != (h, w):
                    f = np.pad(f, ((0, ph - h), (0, pw - w), (0, 0)))
                writer.append_data(f)
        finally:
            writer.close()
    return path


def _to_rgb_u8(f: np.ndarray) -> np.ndarray:
    if f.ndim == 2:
        f = np.repeat(f[..., None], 3, axis=-1)
    if f.dtype != np.uint8:
        f = np.clip(f * (255.0 if f.max() <= 1.0 else 1.0), 0, 255).astype(np.uint8)
    return np.ascontiguousarray(f[..., :3])


def colorize(x: np.ndarray, vmin: float | None = None, vmax: float | None = None, cmap: str = "viridis",
             mask: np.ndarray | None = None) -> np.ndarray:
    """Scalar ``H,W`` -> ``H,W,3`` uint8 through a matplotlib colour map; pixels outside ``mask`` black."""
    import matplotlib

    x = np.asarray(x, dtype=np.float64)
    valid = np.isfinite(x) if mask is None else (mask & np.isfinite(x))
    vals = x[valid]
    lo = vmin if vmin is not None else (float(vals.min()) if vals.size else 0.0)
    hi = vmax if vmax is not None else (float(vals.max()) if vals.size else 1.0)
    t = np.clip((x - lo) / max(hi - lo, 1e-12), 0, 1)
    rgb = (matplotlib.colormaps[cmap](np.nan_to_num(t))[..., :3] * 255).astype(np.uint8)
    rgb[~valid] = 0
    return rgb


def motion_to_rgb(motion: np.ndarray, mask: np.ndarray | None = None, scale: float | None = None) -> np.ndarray:
    """3D motion ``3,H,W`` (metres) -> ``H,W,3`` uint8: (dX, dY, dZ) mapped to (R, G, B) around grey."""
    m = np.asarray(motion, dtype=np.float64)
    valid = np.ones(m.shape[1:], bool) if mask is None else mask.astype(bool)
    s = scale if scale is not None else max(float(np.abs(m[:, valid]).max()) if valid.any() else 0.0, 1e-9)
    rgb = np.clip(0.5 + 0.5 * m / s, 0, 1).transpose(1, 2, 0)
    out = (rgb * 255).astype(np.uint8)
    out[~valid] = 0
    return out


def flow_to_rgb(flow: np.ndarray, mask: np.ndarray | None = None, max_mag: float | None = None) -> np.ndarray:
    """2D flow ``2,H,W`` (pixels) -> ``H,W,3`` uint8, hue = direction, value = magnitude."""
    import cv2

    du, dv = np.asarray(flow[0], np.float32), np.asarray(flow[1], np.float32)
    mag, ang = cv2.cartToPolar(du, dv, angleInDegrees=True)
    valid = np.ones(du.shape, bool) if mask is None else mask.astype(bool)
    mm = max_mag if max_mag is not None else max(float(mag[valid].max()) if valid.any() else 0.0, 1e-6)
    hsv = np.zeros((*du.shape, 3), np.uint8)
    hsv[..., 0] = (ang / 2).astype(np.uint8)
    hsv[..., 1] = 255
    hsv[..., 2] = np.clip(mag / mm * 255, 0, 255).astype(np.uint8)
    rgb = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
    rgb[~valid] = 0
    return rgb


def image_grid(rows: Sequence[Sequence[np.ndarray]], pad: int = 2) -> np.ndarray:
    """Tile equally sized ``H,W,3`` uint8 images into one grid picture."""
    h = max(im.shape[0] for r in rows for im in r)
    w = max(im.shape[1] for r in rows for im in r)
    ncol = max(len(r) for r in rows)
    out = np.full((len(rows) * (h + pad) + pad, ncol * (w + pad) + pad, 3), 255, np.uint8)
    for i, r in enumerate(rows):
        for j, im in enumerate(r):
            im = _to_rgb_u8(im)
            y, x = pad + i * (h + pad), pad + j * (w + pad)
            out[y:y + im.shape[0], x:x + im.shape[1]] = im
    return out
