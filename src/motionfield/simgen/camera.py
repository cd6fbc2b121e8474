"""Random camera, object placement and the view that is ray cast (registry ``VIEWS``).

A view function draws the camera's vertical FoV, places the object (bounding sphere inside the view at a random
depth) and returns the intrinsics of the H x W image that is ray cast:

- ``object_crop``: a full-resolution camera (``camera.full_width x full_height``); the output image is the box
  around the object's projection (``geometry.square_box_around_mask`` semantics, widened to the output aspect,
  optionally jittered) resized to H x W. Rays are cast at the output pixels directly with
  ``K = crop_resize_K(K_full, box, (H, W))``, which equals rendering the full frame and cropping+resizing.
- ``full``: the whole frame at H x W.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from motionfield.geometry import K_from_fov, crop_resize_K, make_T, project, square_box_around_mask
from motionfield.simgen.objects import Shape, random_rotation


@dataclass
class Pose:
    """Object placement ``x_cam = R (scale * x_obj) + t``: T (4,4) rigid object->camera, ``scale`` m per unit."""

    T: np.ndarray
    scale: float = 1.0

    def moved(self, T_motion: np.ndarray) -> "Pose":
        """The pose after the camera-frame motion ``T_motion`` (4,4)."""
        return Pose(T_motion @ self.T, self.scale)


@dataclass
class View:
    """What one object is rendered with.

    Attributes:
        K: (3,3) float64 intrinsics of the output image (height x width).
        pose: object placement in the camera frame.
        fov_y_deg: vertical FoV of the full camera, degrees.
        box: (x0, y0, x1, y1) crop box in full-frame pixel edges (object_crop) or None (full).
    """

    K: np.ndarray
    pose: Pose
    fov_y_deg: float
    box: tuple[int, int, int, int] | None = None


def place_object(rng: np.random.Generator, shape: Shape, K: np.ndarray, width: int, height: int,
                 distance_m: tuple[float, float]) -> Pose:
    """Random rotation, bounding sphere fully inside the view of (K, width, height) at a random depth.

    The centre's depth is uniform in [max(near, r / sin(half FoV)), far] (r = bounding radius), its direction
    uniform in angle within the FoV shrunk by the sphere's angular radius.
    """
    r = shape.radius_m
    half_x = math.atan(((width - 1) / 2.0 + 0.5) / K[0, 0])
    half_y = math.atan(((height - 1) / 2.0 + 0.5) / K[1, 1])
    z_fit = r / math.sin(min(half_x, half_y)) * (1.0 + 1e-6)
    z_lo = max(distance_m[0], z_fit)
    if z_lo > distance_m[1]:
        raise ValueError(f"simgen: object of bounding radius {r:.3f} m does not fit in the view at "
                         f"{distance_m[1]} m (needs {z_fit:.3f} m)")
    z = float(rng.uniform(z_lo, distance_m[1]))
    alpha = math.asin(min(1.0, r / z))
    ax = float(rng.uniform(-1.0, 1.0)) * max(0.0, half_x - alpha)
    ay = float(rng.uniform(-1.0, 1.0)) * max(0.0, half_y - alpha)
    centre = np.array([math.tan(ax) * z, math.tan(ay) * z, z])
    return Pose(make_T(random_rotation(rng), centre), shape.scale)


def object_box(uv: np.ndarray, margin: float, aspect: float) -> tuple[int, int, int, int]:
    """Integer box (x0, y0, x1, y1) (pixel edges) around projected points uv (N,2): the square box of
    ``square_box_around_mask`` for the pixels the points cover, widened (aspect > 1) or heightened to
    width/height = ``aspect``."""
    px = np.rint(uv).astype(np.int64)
    lo, hi = px.min(axis=0), px.max(axis=0)
    off = np.minimum(lo, 0)
    # two corner pixels span the same bounding box as the object's silhouette pixels
    mask = np.zeros((hi[1] - off[1] + 1, hi[0] - off[0] + 1), dtype=bool)
    mask[lo[1] - off[1], lo[0] - off[0]] = mask[hi[1] - off[1], hi[0] - off[0]] = True
    x0, y0, x1, y1 = square_box_around_mask(mask, margin=margin, min_size=1)
    x0, x1, y0, y1 = x0 + off[0], x1 + off[0], y0 + off[1], y1 + off[1]
    side = x1 - x0
    if aspect > 1.0:
        w = int(round(side * aspect))
        x0 -= (w - side) // 2
        x1 = x0 + w
    elif aspect < 1.0:
        h = int(round(side / aspect))
        y0 -= (h - side) // 2
        y1 = y0 + h
    return int(x0), int(y0), int(x1), int(y1)


def jitter_box(rng: np.random.Generator, box: tuple[int, int, int, int], jitter: float) -> tuple[int, int, int, int]:
    """Shift the box centre by U[-j, j] of its size per axis and scale it by 1 + U[-j, j] (integer result)."""
    if jitter <= 0.0:
        return box
    x0, y0, x1, y1 = box
    w, h = x1 - x0, y1 - y0
    s = 1.0 + float(rng.uniform(-jitter, jitter))
    cx = (x0 + x1) / 2.0 + float(rng.uniform(-jitter, jitter)) * w
    cy = (y0 + y1) / 2.0 + float(rng.uniform(-jitter, jitter)) * h
    w2, h2 = max(1, int(round(w * s))), max(1, int(round(h * s)))
    nx0, ny0 = int(math.floor(cx - w2 / 2.0 + 0.5)), int(math.floor(cy - h2 / 2.0 + 0.5))
    return nx0, ny0, nx0 + w2, ny0 + h2


def _fov(rng: np.random.Generator, cfg) -> float:
    return float(rng.uniform(*cfg.camera.fov_y_deg))


def object_crop_view(rng: np.random.Generator, cfg, shape: Shape) -> View:
    """``cfg``: SimgenConfig. Full camera, object placed in it, box around its projection -> output K."""
    cam = cfg.camera
    fov = _fov(rng, cfg)
    K_full = K_from_fov(fov, cam.full_width, cam.full_height)
    pose = place_object(rng, shape, K_full, cam.full_width, cam.full_height, tuple(cam.distance_m))
    verts = shape.vertices_m @ pose.T[:3, :3].T + pose.T[:3, 3]
    box = object_box(project(verts, K_full), cam.crop_margin, cfg.width / cfg.height)
    box = jitter_box(rng, box, cam.crop_jitter)
    return View(K=crop_resize_K(K_full, box, (cfg.height, cfg.width)), pose=pose, fov_y_deg=fov, box=box)


def full_view(rng: np.random.Generator, cfg, shape: Shape) -> View:
    """``cfg``: SimgenConfig. The whole frame at the output resolution."""
    fov = _fov(rng, cfg)
    K = K_from_fov(fov, cfg.width, cfg.height)
    pose = place_object(rng, shape, K, cfg.width, cfg.height, tuple(cfg.camera.distance_m))
    return View(K=K, pose=pose, fov_y_deg=fov)


VIEWS: dict[str, Callable[[np.random.Generator, object, Shape], View]] = {
    "object_crop": object_crop_view,
    "full": full_view,
}
