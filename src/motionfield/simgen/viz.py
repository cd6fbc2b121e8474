"""Picture of samples: one row per sample, columns depth0 | mask | flow (colour wheel) | GT motion (RGB) |
depth1 | visible. Returns uint8 RGB images (for ``ctx.log_image``)."""
from __future__ import annotations

import cv2
import numpy as np

COLUMNS: tuple[str, ...] = ("depth0", "mask", "flow", "motion", "depth1", "visible")


def _depth_rgb(depth: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(H,W) m -> (H,W,3) uint8, near bright, invalid black; range per image over valid pixels."""
    out = np.zeros(depth.shape + (3,), np.uint8)
    if valid.any():
        d = depth[valid]
        lo, hi = float(d.min()), float(d.max())
        g = 1.0 - (depth - lo) / max(hi - lo, 1e-6)
        gray = (40 + 215 * np.clip(g, 0, 1)).astype(np.uint8)
        out[valid] = gray[valid, None]
    return out


def flow_rgb(flow: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(2,H,W) px -> (H,W,3) uint8: hue = direction, saturation = magnitude / max magnitude, black off-mask."""
    du, dv = flow[0].astype(np.float32), flow[1].astype(np.float32)
    mag, ang = cv2.cartToPolar(du, dv, angleInDegrees=True)
    m = float(mag[valid].max()) if valid.any() else 0.0
    hsv = np.zeros(du.shape + (3,), np.uint8)
    hsv[..., 0] = (ang / 2).astype(np.uint8)
    hsv[..., 1] = np.clip(255 * mag / max(m, 1e-9), 0, 255).astype(np.uint8)
    hsv[..., 2] = 255
    rgb = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
    rgb[~valid] = 0
    return rgb


def motion_rgb(motion: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(3,H,W) m -> (H,W,3) uint8: (dX, dY, dZ) mapped to RGB around grey by the largest |component|."""
    s = float(np.abs(motion[:, valid]).max()) if valid.any() else 0.0
    rgb = (0.5 + 0.5 * np.moveaxis(motion, 0, -1) / max(s, 1e-9)) * 255
    out = np.clip(rgb, 0, 255).astype(np.uint8)
    out[~valid] = 0
    return out


def _mask_rgb(mask: np.ndarray) -> np.ndarray:
    return np.repeat((mask.astype(np.uint8) * 255)[..., None], 3, axis=-1)


def sample_tiles(sample: dict[str, np.ndarray]) -> list[np.ndarray]:
    """The ``COLUMNS`` tiles (H,W,3) uint8 of one sample (per-sample arrays as ``SimgenSplit`` returns)."""
    m = sample["mask"].astype(bool)
    vis = np.zeros(m.shape + (3,), np.uint8)
    vis[m] = (200, 60, 60)
    vis[m & sample["visible"].astype(bool)] = (60, 200, 60)
    return [_depth_rgb(sample["depth0"], m), _mask_rgb(m), flow_rgb(sample["flow"], m),
            motion_rgb(sample["motion"], m), _depth_rgb(sample["depth1"], sample["depth1"] > 0), vis]


def sample_grid(samples: list[dict[str, np.ndarray]], min_tile: int = 96, gap: int = 2) -> np.ndarray:
    """Grid (rows = samples, columns = ``COLUMNS``) as (H', W', 3) uint8; tiles upscaled (nearest) to at least
    ``min_tile`` pixels high; visible column green = visible in frame 1, red = not."""
    if not samples:
        raise ValueError("sample_grid: no samples")
    H, W = samples[0]["mask"].shape
    k = max(1, -(-min_tile // H))
    rows = []
    for s in samples:
        tiles = [np.kron(t, np.ones((k, k, 1), np.uint8)) for t in sample_tiles(s)]
        sep = np.full((H * k, gap, 3), 255, np.uint8)
        rows.append(np.concatenate([x for t in tiles for x in (t, sep)][:-1], axis=1))
    hsep = np.full((gap, rows[0].shape[1], 3), 255, np.uint8)
    return np.concatenate([x for r in rows for x in (r, hsep)][:-1], axis=0)
