"""A realistic active-stereo depth sensor (D435-like), applied to the simulator's clean depth.

This is the *test-time* world's sensor, deliberately different from the estimator's training augmentation
(paper Table 3). Each effect follows from how a stereo depth camera works:

1. Stereo shadows: a pixel of the reference (left) view gets no depth when the second imager, ``baseline_m``
   to the right, cannot see the same surface point (occluded by a nearer surface or outside its image). The
   second view is rendered (``depth_right``) and every left pixel is checked against it.
2. Disparity noise: depth is ``f b / d``; white plus spatially correlated noise on the disparity ``d``
   (in pixels of the native stereo imager) gives a depth error std ``z^2 sigma_d / (f b)``, growing with z^2.
3. Flying pixels at depth edges: some pixels on a depth discontinuity read a value between foreground and
   background; some edge pixels read nothing.
4. Dropouts: clumped missing regions, a base rate plus a rate growing with the image-plane motion blur
   (speed in native pixels/s times the exposure).
5. Quantisation to ``depth_unit_m`` and the working range.

Pixel-sized parameters are stated at the native stereo resolution (``native_width`` pixels wide) and scaled to
the render resolution, so the same config gives the same physical sensor at 128x96 and at 640x480 (edge
effects, which hit about one native pixel at a discontinuity, become rarer per pixel of a coarser render).
``strength`` scales every random effect (noise std, probabilities); stereo shadows are geometric and stay.
"""
from __future__ import annotations

import cv2
import numpy as np
from scipy.special import ndtr

from motionfield.sim.config import SensorConfig


def smooth_normal(shape: tuple[int, int], length_px: float, rng: np.random.Generator) -> np.ndarray:
    """Spatially correlated standard-normal field (H,W) float32 with correlation length ~``length_px`` pixels."""
    h, w = shape
    if length_px <= 1.0:
        return rng.standard_normal((h, w)).astype(np.float32)
    gh, gw = max(2, int(np.ceil(h / length_px)) + 1), max(2, int(np.ceil(w / length_px)) + 1)
    f = cv2.resize(rng.standard_normal((gh, gw)).astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC)
    f -= f.mean()
    return f / max(float(f.std()), 1e-6)


def stereo_shadow(depth: np.ndarray, depth_right: np.ndarray, K: np.ndarray, baseline_m: float,
                  tol_abs_m: float = 0.004, tol_rel: float = 0.01) -> np.ndarray:
    """Pixels of the left view that the right imager cannot see -> (H,W) bool (True = hole).

    depth, depth_right: (H,W) clean z-depth in metres of the left camera and of a camera with the same K
    translated by ``baseline_m`` along the left camera's +x. A left pixel at depth z appears in the right view
    at column ``u - fx b / z`` of the same row; it is visible there if it lies inside the image and the right
    view's depth at the (two neighbouring) columns is not nearer than z by more than the tolerance.
    """
    h, w = depth.shape
    fx = float(K[0, 0])
    valid = depth > 0
    z = np.where(valid, depth, 1.0).astype(np.float64)
    u_r = np.arange(w, dtype=np.float64)[None, :] - fx * baseline_m / z
    inside = (u_r >= 0.0) & (u_r <= w - 1.0)
    u0 = np.clip(np.floor(u_r).astype(np.int64), 0, w - 1)
    u1 = np.clip(u0 + 1, 0, w - 1)
    rows = np.arange(h)[:, None]
    zr = np.maximum(depth_right[rows, u0], depth_right[rows, u1]).astype(np.float64)
    zr = np.where(zr > 0, zr, np.inf)
    seen = zr >= z - (tol_abs_m + tol_rel * z)
    return valid & ~(inside & seen)


def depth_edges(depth: np.ndarray, threshold_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Depth discontinuities: (edge (H,W) bool, local min (H,W), local max (H,W)) over 3x3 neighbourhoods."""
    d = depth.astype(np.float32)
    big = np.where(d > 0, d, np.float32(1e3))
    kernel = np.ones((3, 3), np.uint8)
    lo = cv2.erode(big, kernel, borderType=cv2.BORDER_REPLICATE)
    hi = cv2.dilate(d, kernel, borderType=cv2.BORDER_REPLICATE)
    edge = (d > 0) & (hi - lo > threshold_m) & (lo < 1e3)
    return edge, lo, hi


class DepthSensor:
    """The sensor model for one camera (K at the render resolution ``hw``)."""

    def __init__(self, cfg: SensorConfig, K: np.ndarray, hw: tuple[int, int]):
        self.cfg = cfg
        self.K = np.asarray(K, np.float64)
        self.hw = hw
        self.scale = hw[1] / float(cfg.native_width)      # render pixels per native pixel

    @property
    def needs_right_view(self) -> bool:
        return self.cfg.enabled and self.cfg.stereo_shadows

    def __call__(self, depth: np.ndarray, rng: np.random.Generator, depth_right: np.ndarray | None = None,
                 velocity: np.ndarray | None = None) -> np.ndarray:
        """Sensor depth (H,W) float32 metres (0 = no measurement) from clean z-depth ``depth`` (H,W).

        depth_right: clean depth of the right imager (required when stereo shadows are on).
        velocity: (H,W,3) camera-frame velocity (m/s) of the surface seen at each pixel (None = static scene).
        """
        cfg = self.cfg
        clean = np.asarray(depth, np.float32)
        if not cfg.enabled:
            return clean.copy()
        s = cfg.strength
        out = clean.astype(np.float64)
        holes = np.zeros(clean.shape, bool)
        if cfg.stereo_shadows:
            if depth_right is None:
                raise ValueError("DepthSensor: stereo shadows need the right imager's depth (depth_right)")
            holes |= stereo_shadow(clean, depth_right, self.K, cfg.baseline_m)
        edge, lo, hi = depth_edges(clean, cfg.edge_threshold_m)
        # the edge effects hit ~1 native pixel at the discontinuity: a coarser render pixel samples it less often
        e = s * min(1.0, self.scale)
        fly = edge & (rng.random(clean.shape) < min(1.0, e * cfg.flying_prob))
        alpha = rng.random(clean.shape)
        out = np.where(fly, lo + alpha * (hi - lo), out)
        holes |= edge & (rng.random(clean.shape) < min(1.0, e * cfg.edge_dropout_prob))
        out = self._disparity_noise(out, rng)
        holes |= self._dropouts(out, velocity, rng)
        if cfg.depth_unit_m > 0:
            out = np.round(out / cfg.depth_unit_m) * cfg.depth_unit_m
        holes |= (out < cfg.min_depth_m) | (out > cfg.max_depth_m) | (clean <= 0)
        return np.where(holes, 0.0, out).astype(np.float32)

    def depth_std(self, z: np.ndarray | float) -> np.ndarray:
        """Model std (m) of the depth error at depth z (m): ``z^2 sigma_d / (f b)`` with both noise terms."""
        cfg = self.cfg
        sigma_d = self.cfg.strength * np.hypot(cfg.disparity_noise_px, cfg.disparity_corr_noise_px)
        return np.asarray(z, np.float64) ** 2 * sigma_d / (cfg.stereo_focal_px * cfg.baseline_m)

    def _disparity_noise(self, z: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        cfg = self.cfg
        fb = cfg.stereo_focal_px * cfg.baseline_m
        n = cfg.strength * (cfg.disparity_noise_px * rng.standard_normal(z.shape)
                            + cfg.disparity_corr_noise_px
                            * smooth_normal(z.shape, cfg.noise_corr_px * self.scale, rng))
        safe = np.where(z > 0, z, 1.0)
        disp = fb / safe + n
        return np.where((z > 0) & (disp > 0), fb / np.maximum(disp, 1e-9), 0.0)

    def _dropouts(self, z: np.ndarray, velocity: np.ndarray | None, rng: np.random.Generator) -> np.ndarray:
        cfg = self.cfg
        p = np.full(z.shape, cfg.dropout_base)
        if velocity is not None and cfg.dropout_motion > 0:
            blur = self.motion_blur_px(z, velocity)
            p = p + cfg.dropout_motion * (1.0 - np.exp(-blur / cfg.blur_scale_px))
        p = np.clip(cfg.strength * p, 0.0, 1.0)
        u = ndtr(smooth_normal(z.shape, cfg.dropout_blob_px * self.scale, rng))
        return u < p

    def motion_blur_px(self, z: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """Image-plane blur length (H,W) in native pixels during one exposure, from camera-frame velocities."""
        h, w = z.shape
        K = self.K
        safe = np.where(z > 0, z, 1.0)
        x = (np.arange(w)[None, :] - K[0, 2]) / K[0, 0]         # X / Z
        y = (np.arange(h)[:, None] - K[1, 2]) / K[1, 1]         # Y / Z
        du = (velocity[..., 0] - x * velocity[..., 2]) / safe    # (d/dt of X/Z) in rad/s
        dv = (velocity[..., 1] - y * velocity[..., 2]) / safe
        return self.cfg.stereo_focal_px * np.hypot(du, dv) * self.cfg.exposure_s
