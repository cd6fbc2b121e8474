"""Where to track: object points sampled on the eroded mask, as the authors do.

The authors erode the mask with a 3x3 kernel (boundary pixels are unreliable) and rasterise
``max(400, 0.5% of visible pixels)`` tracks per frame pair.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motionfield.config import check


@dataclass
class SamplingConfig:
    """How many object points to track and where.

    Attributes:
        min_points: at least this many points (the authors: 400), capped by the number of mask pixels.
        fraction: ... or this fraction of the mask pixels if larger (the authors: 0.005).
        erode: 3x3 erosion iterations applied to the mask first (the authors: 1); falls back to the raw mask
            when erosion leaves nothing.
        dense: track every pixel of the eroded mask instead (for the ``direct`` labeler's dense lifting).
    """

    min_points: int = 400
    fraction: float = 0.005
    erode: int = 1
    dense: bool = False

    def __post_init__(self) -> None:
        check(self.min_points >= 1, "sampling.min_points", self.min_points, "must be >= 1")
        check(0.0 <= self.fraction <= 1.0, "sampling.fraction", self.fraction, "must be in [0, 1]")
        check(self.erode >= 0, "sampling.erode", self.erode, "must be >= 0")


def erode_mask(mask: np.ndarray, iterations: int) -> np.ndarray:
    """``H,W`` bool mask eroded ``iterations`` times with a 3x3 kernel (empty result -> the input mask)."""
    import cv2

    mask = np.asarray(mask, dtype=bool)
    if iterations <= 0:
        return mask
    er = cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8), iterations=iterations).astype(bool)
    return er if er.any() else mask


def num_points(num_visible: int, cfg: SamplingConfig) -> int:
    """``min(num_visible, max(min_points, int(fraction * num_visible)))`` (all of them when ``dense``)."""
    if cfg.dense:
        return int(num_visible)
    return int(min(num_visible, max(cfg.min_points, int(cfg.fraction * num_visible))))


def sample_object_points(mask: np.ndarray, rng: np.random.Generator, cfg: SamplingConfig | None = None) -> np.ndarray:
    """Sample distinct integer pixels of the eroded ``mask`` -> ``N,2`` float32 ``(u, v)`` (column, row).

    Returns an empty ``0,2`` array for an empty mask.
    """
    cfg = cfg or SamplingConfig()
    region = erode_mask(mask, cfg.erode)
    vs, us = np.nonzero(region)
    n = num_points(int(np.count_nonzero(mask)) if not cfg.dense else us.size, cfg)
    n = min(n, us.size)
    idx = np.sort(rng.choice(us.size, size=n, replace=False)) if n < us.size else np.arange(us.size)
    return np.stack([us[idx], vs[idx]], axis=-1).astype(np.float32)
