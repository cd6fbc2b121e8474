"""Synthetic textured scenes for the video and labeling tests (numpy / OpenCV only, deterministic)."""
from __future__ import annotations

import cv2
import numpy as np

from motionfield.geometry import make_K
from motionfield.video.types import Video


def texture(h: int, w: int, rng: np.random.Generator, tint=(1.0, 1.0, 1.0), sigma: float = 1.2,
            lo: float = 0.0, hi: float = 1.0) -> np.ndarray:
    """``H,W,3`` float32 in [0,1]: blurred colour noise (trackable texture) mapped into [lo, hi] x tint."""
    n = rng.random((h, w, 3)).astype(np.float32)
    n = cv2.GaussianBlur(n, (0, 0), sigma)
    n = (n - n.min()) / max(float(n.max() - n.min()), 1e-6)
    return (lo + (hi - lo) * n) * np.asarray(tint, np.float32)


def to_u8(img: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8)


def shift_image(img: np.ndarray, du: float, dv: float) -> np.ndarray:
    """Content moved by (+du, +dv) pixels (bicubic, reflected border)."""
    h, w = img.shape[:2]
    A = np.array([[1.0, 0.0, du], [0.0, 1.0, dv]], np.float32)
    return cv2.warpAffine(img, A, (w, h), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)


def disc_video(num_frames: int = 10, h: int = 96, w: int = 128, radius: float = 18.0, seed: int = 0,
               step=(2.2, 1.1), bg_tint=(0.35, 0.85, 0.9), obj_tint=(1.0, 0.45, 0.25)) -> tuple[np.ndarray, np.ndarray]:
    """A textured disc (reddish by default) moving over a textured (blue-green) background.

    Returns ``rgb`` ``T,H,W,3`` uint8 and the true masks ``T,H,W`` bool.
    """
    rng = np.random.default_rng(seed)
    bg = texture(h, w, rng, tint=bg_tint, lo=0.2)
    obj_tex = texture(2 * h, 2 * w, rng, tint=obj_tint, lo=0.3)
    vs, us = np.mgrid[0:h, 0:w].astype(np.float32)
    rgb = np.zeros((num_frames, h, w, 3), np.uint8)
    masks = np.zeros((num_frames, h, w), bool)
    c0 = np.array([w * 0.3, h * 0.4])
    for t in range(num_frames):
        cu, cv = c0 + t * np.asarray(step)
        m = (us - cu) ** 2 + (vs - cv) ** 2 <= radius ** 2
        # texture attached to the disc: sample the object texture at disc-relative coordinates
        mx, my = (us - cu + w).astype(np.float32), (vs - cv + h).astype(np.float32)
        tex = cv2.remap(obj_tex, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        rgb[t], masks[t] = to_u8(np.where(m[..., None], tex, bg)), m
    return rgb, masks


def plane_video(z0: float, tz: float, shift_px=(0.0, 0.0), h: int = 48, w: int = 64, f: float = 60.0,
                seed: int = 0) -> tuple[Video, np.ndarray]:
    """Two frames of a fronto-parallel textured plane at depth z0 translating by (tx, ty, tz) chosen so the
    centre pixel moves by ``shift_px``; perfect depth. Returns the video and the true motion (3,)."""
    rng = np.random.default_rng(seed)
    K = make_K(f, f, (w - 1) / 2.0, (h - 1) / 2.0)
    img = to_u8(texture(h, w, rng))
    z1 = z0 + tz
    # centre ray moves by shift_px at depth z1: X1 = X0 + tx with X0 = 0 at the principal point
    tx, ty = shift_px[0] * z1 / f, shift_px[1] * z1 / f
    depth = np.stack([np.full((h, w), z0, np.float32), np.full((h, w), z1, np.float32)])
    rgb = np.stack([img, img])
    mask = np.zeros((2, h, w), bool)
    mask[:, 8:-8, 8:-8] = True
    video = Video(rgb=rgb, depth=depth, K=K, fps=30.0, name="plane", masks={"object": mask})
    return video, np.array([tx, ty, tz])
