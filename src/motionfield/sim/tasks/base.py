"""The task interface: what a task adds to the scene, how an episode is laid out, the demonstrator's keyframe
moves, and the success check read from simulator state.

A task never steps physics or renders; ``motionfield.sim.env.TaskEnv`` does that for every task alike.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import mujoco
import numpy as np

from motionfield.sim.hand import Move
from motionfield.sim.paths import pose, rot_z

if TYPE_CHECKING:
    from motionfield.sim.world import World

# Top grasp: approach straight down the object's -z, fingers closing along the object's y.
R_TOP_GRASP = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])


@dataclass
class Grasp:
    """Where the holder holds the object: ``T_og`` (4,4) grip frame in the object frame; ``width`` (m) of the
    object between the jaws / fingers."""

    T_og: np.ndarray
    width: float


@dataclass
class Layout:
    """One episode's arrangement.

    Attributes:
        object_start: T_wo (4,4) of the held object at t = 0.
        bodies: body name -> pose (4,4) for the episode (static bodies are moved, free bodies teleported).
        joints: joint name -> position (rad or m).
        info: task values the moves and the success check use (goal pose, line points, ...).
        keepout: (N,2) xy points (m) that distractors keep away from.
    """

    object_start: np.ndarray
    bodies: dict[str, np.ndarray] = field(default_factory=dict)
    joints: dict[str, float] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)
    keepout: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))


class Task:
    """Base class of a registered task. Subclasses set ``name``, ``config_cls``, ``relevant`` and implement
    ``build``, ``grasp``, ``sample_layout``, ``moves`` and ``success``."""

    name: ClassVar[str]
    config_cls: ClassVar[type]
    #: names in the video (masks / poses) -> body name(s) whose subtrees form that object (pose: the first).
    #: Always "object" (the held object) and "target" (everything the policy must see besides it).
    relevant: ClassVar[dict[str, str | tuple[str, ...]]]

    def __init__(self, cfg: Any, centre=(0.5, 0.0), camera_xy=(0.76, 0.0), yaw_deg=(-180.0, 180.0)):
        """cfg: the task's config; centre, camera_xy: (2,) xy of the work area and of the camera (base frame, m);
        yaw_deg: [low, high] of the absolute yaws the layouts draw (``sim.layout_yaw_deg``)."""
        self.cfg = cfg
        self.centre = np.asarray(centre, np.float64)[:2]
        self.camera_xy = np.asarray(camera_xy, np.float64)[:2]
        self.yaw_range = tuple(float(np.radians(a)) for a in yaw_deg)
        self.layout: Layout | None = None

    def draw_yaw(self, rng: np.random.Generator) -> float:
        """One absolute layout yaw (rad), uniform in ``yaw_deg`` (the full circle: ``uniform(-pi, pi)``)."""
        return float(rng.uniform(*self.yaw_range))

    # ---- scene
    def build(self, spec: mujoco.MjSpec, obj: mujoco.MjsBody, rng: np.random.Generator) -> None:
        """Add the held object's geoms to ``obj`` (object frame) and the task's bodies to ``spec``."""
        raise NotImplementedError

    def grasp(self) -> Grasp:
        raise NotImplementedError

    # ---- episode
    def sample_layout(self, rng: np.random.Generator) -> Layout:
        raise NotImplementedError

    def moves(self, layout: Layout) -> list[Move]:
        """The demonstrator's keyframe motion of the object (world poses) from ``layout.object_start``."""
        raise NotImplementedError

    def reset(self, world: "World", layout: Layout) -> None:
        """Start an episode (after the world is placed); subclasses with history extend this."""
        self.layout = layout

    def on_substep(self, world: "World") -> None:
        """Called after every physics step (history-based checks record here)."""

    def success(self, world: "World") -> bool:
        raise NotImplementedError

    def metrics(self, world: "World") -> dict[str, float]:
        """Task progress figures (for logging / evaluation); ``success`` as 0/1 at least."""
        return {"success": float(self.success(world))}


# ------------------------------------------------------------------------------------------------ helpers
def planar_pose(x: float, y: float, z: float, yaw: float) -> np.ndarray:
    """Pose (4,4) at (x, y, z) rotated by ``yaw`` rad about +z."""
    return pose(rot_z(yaw), [x, y, z])


def sample_positions(rng: np.random.Generator, centre, half_extent: float, count: int, min_dist: float,
                     max_tries: int = 1000) -> np.ndarray:
    """``count`` xy points (count,2) uniform in a square of half side ``half_extent`` around ``centre`` (2,),
    pairwise at least ``min_dist`` apart (rejection sampling; raises if the square is too small)."""
    c = np.asarray(centre, np.float64)[:2]
    for _ in range(max_tries):
        p = c + rng.uniform(-half_extent, half_extent, size=(count, 2))
        d = np.linalg.norm(p[:, None] - p[None], axis=-1) + np.eye(count) * 1e9
        if d.min() >= min_dist:
            return p
    raise ValueError(f"cannot place {count} points {min_dist} m apart in a square of half side {half_extent} m")


def yaw_error(a: float, b: float, period: float) -> float:
    """Smallest |a - b| modulo ``period`` (rad)."""
    d = (a - b) % period
    return float(min(d, period - d))


def closest_equivalent(yaw: float, ref: float, period: float) -> float:
    """The yaw ``yaw + k * period`` closest to ``ref``."""
    return float(yaw + period * np.round((ref - yaw) / period))


def tilt_deg(R: np.ndarray) -> float:
    """Angle (deg) between a rotation's z axis and world +z."""
    return float(np.degrees(np.arccos(np.clip(R[2, 2], -1.0, 1.0))))
