"""Random rigid motions of an object: one screw motion per object, split into ``steps`` samples.

The distribution follows the authors' code: the screw axis passes within 3 cm of the
object's centre (20% of objects up to 1 m away), the farthest object point travels an arc of 1-5 mm or
log-uniform up to 5 cm, plus an optional translation of up to 1-3 cm along the axis. Sample ``i`` of ``steps``
applies the fraction ``i / steps`` of that twist, so one object gives small (tremor-sized) to full motions.
All quantities are in the frame-0 camera frame, metres and radians.
"""
from __future__ import annotations

import numpy as np

from motionfield.geometry import transform_points, twist_exp
from motionfield.simgen.config import MotionConfig


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _in_ball(rng: np.random.Generator, radius: float) -> np.ndarray:
    return _unit(rng) * radius * float(rng.random()) ** (1.0 / 3.0)


def screw_twist(axis: np.ndarray, point: np.ndarray, angle: float, axial: float) -> np.ndarray:
    """Twist [v, w] (6,) of the screw: rotate ``angle`` rad about the line through ``point`` (3,) m along unit
    ``axis`` (3,), and translate ``axial`` m along ``axis``. ``twist_exp`` of it maps x to
    ``R (x - point) + point + axial * axis``."""
    w = angle * np.asarray(axis, dtype=np.float64)
    v = -np.cross(w, point) + axial * np.asarray(axis, dtype=np.float64)
    return np.concatenate([v, w])


def sample_twist(rng: np.random.Generator, cfg: MotionConfig, centre: np.ndarray, radius: float) -> np.ndarray:
    """The full motion of one object as a twist [v, w] (6,) in the camera frame.

    centre: (3,) the object's bounding-sphere centre in the camera frame, m; radius: its bounding radius, m.
    """
    axis = _unit(rng)
    far = rng.random() < cfg.centre_far_prob
    point = centre + _in_ball(rng, cfg.centre_far_m if far else cfg.centre_near_m)
    if rng.random() < cfg.arc_large_prob:
        arc = float(np.exp(rng.uniform(np.log(cfg.arc_small_m[0]), np.log(cfg.arc_large_max_m))))
    else:
        arc = float(rng.uniform(*cfg.arc_small_m))
    off = centre - point
    lever = float(np.linalg.norm(off - off.dot(axis) * axis)) + radius  # distance of the farthest point
    axial = 0.0
    if rng.random() < cfg.axial_prob:
        axial = float(rng.uniform(-1.0, 1.0) * rng.uniform(*cfg.axial_max_m))
    return screw_twist(axis, point, arc / lever, axial)


def step_twists(twist: np.ndarray, steps: int) -> np.ndarray:
    """Twists (steps, 6) of the fractions i/steps, i = 1..steps, of ``twist`` (6,)."""
    return (np.arange(1, steps + 1, dtype=np.float64) / steps)[:, None] * twist[None, :]


def sample_motions(rng: np.random.Generator, cfg: MotionConfig, vertices_cam: np.ndarray, centre: np.ndarray,
                   radius: float, max_tries: int = 20) -> tuple[np.ndarray, np.ndarray, int]:
    """Per-step twists (steps, 6) and motions T (steps, 4, 4) keeping every vertex in front of the near plane.

    vertices_cam: (V,3) the object's vertices in the frame-0 camera frame, m. Returns the twists, the
    transforms and how many draws were rejected (a vertex came closer than ``cfg.near_clip_m`` to the camera).
    """
    for tries in range(max_tries):
        twists = step_twists(sample_twist(rng, cfg, centre, radius), cfg.steps)
        Ts = twist_exp(twists)
        z = transform_points(Ts, np.broadcast_to(vertices_cam, (cfg.steps,) + vertices_cam.shape))[..., 2]
        if z.min() >= cfg.near_clip_m:
            return twists, Ts, tries
    raise RuntimeError(f"simgen: {max_tries} motions in a row moved the object closer than "
                       f"simgen.motion.near_clip_m={cfg.near_clip_m} m to the camera; reduce the motion ranges")
