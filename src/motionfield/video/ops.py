"""Operations on whole videos: frame selection, crop + resize with K updated, aspect-ratio crops."""
from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from motionfield.geometry import crop_resize, crop_resize_K
from motionfield.video.types import Video


def select_frames(video: Video, frames: Sequence[int] | np.ndarray) -> Video:
    """The video restricted to ``frames`` (indices, in the given order); everything per-frame follows."""
    idx = np.asarray(frames, dtype=np.int64).reshape(-1)
    if idx.size == 0 or idx.min() < 0 or idx.max() >= video.num_frames:
        raise IndexError(f"video {video.name!r}: frames {idx.tolist()} out of range 0..{video.num_frames - 1}")
    return dataclasses.replace(
        video, rgb=video.rgb[idx], depth=video.depth[idx], masks={k: m[idx] for k, m in video.masks.items()},
        poses={k: p[idx] for k, p in video.poses.items()},
        depth_clean=None if video.depth_clean is None else video.depth_clean[idx], meta=dict(video.meta))


def crop_resize_video(video: Video, box: Sequence[float], out_hw: tuple[int, int]) -> Video:
    """Crop ``box`` = (x0, y0, x1, y1) (integer pixel edges; may extend past the image, zero-padded there) out of
    every frame and resize to ``out_hw`` = (H', W'); K follows (``geometry.crop_resize_K``).

    rgb is resampled bilinearly; depth, masks and clean depth with nearest neighbour (depths are never blended).
    Poses and T_bc are unchanged (same camera frame); boxes are mapped into the new pixels.
    """
    x0, y0, x1, y1 = (float(b) for b in box)
    h2, w2 = (int(s) for s in out_hw)
    K = crop_resize_K(video.K, (x0, y0, x1, y1), (h2, w2))

    def each(arr: np.ndarray, interp: str) -> np.ndarray:
        return np.stack([crop_resize(a, (x0, y0, x1, y1), (h2, w2), interp) for a in arr])

    boxes = None
    if video.boxes is not None:
        sx, sy = w2 / (x1 - x0), h2 / (y1 - y0)
        b = np.asarray(video.boxes, np.float64)
        boxes = np.stack([(b[:, 0] - x0) * sx, (b[:, 1] - y0) * sy, (b[:, 2] - x0) * sx, (b[:, 3] - y0) * sy], 1)
    meta = dict(video.meta)
    meta["crops"] = [*meta.get("crops", []), {"box": [x0, y0, x1, y1], "out_hw": [h2, w2]}]
    return dataclasses.replace(
        video, rgb=each(video.rgb, "linear"), depth=each(video.depth.astype(np.float32), "nearest"), K=K,
        masks={k: each(m.astype(bool), "nearest") for k, m in video.masks.items()}, boxes=boxes,
        depth_clean=None if video.depth_clean is None else each(video.depth_clean.astype(np.float32), "nearest"),
        meta=meta)


def map_points(points: np.ndarray, K_from: np.ndarray, K_to: np.ndarray) -> np.ndarray:
    """Pixel coordinates ``...,2`` (u, v) of one camera under intrinsics ``K_from`` -> the same rays' pixels under
    ``K_to`` (e.g. native frame -> object crop, with ``K_to = crop_resize_K(K_from, box, out_hw)``). Exact for
    any crop / resize, since both share the camera frame."""
    p = np.asarray(points, dtype=np.float64)
    A = np.asarray(K_to, np.float64) @ np.linalg.inv(np.asarray(K_from, np.float64))
    return p @ A[:2, :2].T + A[:2, 2]


def center_crop_box(hw: tuple[int, int], aspect: float) -> tuple[int, int, int, int]:
    """Largest centred integer box (x0, y0, x1, y1) of width/height ratio ``aspect`` inside an ``(H, W)`` image,
    e.g. a 1280x720 (16:9) RealSense frame -> the central 960x720 (4:3)."""
    h, w = int(hw[0]), int(hw[1])
    if aspect <= 0 or h <= 0 or w <= 0:
        raise ValueError(f"center_crop_box: need positive size and aspect, got hw={hw}, aspect={aspect}")
    cw, ch = (int(round(h * aspect)), h) if w / h >= aspect else (w, int(round(w / aspect)))
    cw, ch = min(cw, w), min(ch, h)
    x0, y0 = (w - cw) // 2, (h - ch) // 2
    return x0, y0, x0 + cw, y0 + ch
