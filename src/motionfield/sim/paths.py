"""Timed SE(3) paths: minimum-jerk segments with speed variation (pure functions of time).

A :class:`Plan` is a sequence of :class:`Segment`; each segment maps a phase ``s`` in [0, 1] to a pose
(4x4, world = robot base frame, metres) and is traversed in ``duration`` seconds along the minimum-jerk time
law ``s = 10 w^3 - 15 w^4 + 6 w^5`` of a monotone time warp ``w(tau)`` (speed variation within the segment).
The demonstrator (``hand.py``), the robot's scripted solution and the waving motions all use these paths.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from motionfield.geometry.se3 import make_T, so3_log

# Scalar hot paths (the demonstrator's target is evaluated at every physics step) use MuJoCo's quaternion
# routines: quaternions (w, x, y, z).


def quat(R: np.ndarray) -> np.ndarray:
    """Quaternion (4,) of a rotation matrix (3,3)."""
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, np.float64).reshape(9))
    return q


def quat_mat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix (3,3) of a quaternion (4,)."""
    m = np.empty(9)
    mujoco.mju_quat2Mat(m, q)
    return m.reshape(3, 3)


def quat_diff(q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """Rotation vector w (3,) in q0's frame with q0 * exp(w) = q1."""
    w = np.empty(3)
    mujoco.mju_subQuat(w, q1, q0)
    return w


def quat_step(q0: np.ndarray, w: np.ndarray, s: float) -> np.ndarray:
    """q0 * exp(s w) (4,), w a rotation vector in q0's frame."""
    q = q0.copy()
    mujoco.mju_quatIntegrate(q, w, float(s))
    return q


def quat_world_rotate(rotvec: np.ndarray, q: np.ndarray) -> np.ndarray:
    """exp(rotvec) * q (4,): q rotated by the world-frame rotation vector ``rotvec`` (3,)."""
    out = np.empty(4)
    r = np.array([1.0, 0.0, 0.0, 0.0])
    mujoco.mju_quatIntegrate(r, np.asarray(rotvec, np.float64), 1.0)
    mujoco.mju_mulQuat(out, r, q)
    return out


def min_jerk(tau: np.ndarray | float) -> np.ndarray:
    """Minimum-jerk phase ``10 t^3 - 15 t^4 + 6 t^5`` of normalised time ``tau`` (clipped to [0, 1])."""
    t = np.clip(np.asarray(tau, dtype=np.float64), 0.0, 1.0)
    return t**3 * (10.0 + t * (-15.0 + 6.0 * t))


def time_warp(tau: np.ndarray | float, amplitude: float) -> np.ndarray:
    """Monotone warp of [0, 1] onto itself: ``tau + a sin(2 pi tau) / (2 pi)`` (|a| < 1 keeps it monotone)."""
    if not -1.0 < amplitude < 1.0:
        raise ValueError(f"time_warp: amplitude={amplitude} must be in (-1, 1) to stay monotone")
    t = np.clip(np.asarray(tau, dtype=np.float64), 0.0, 1.0)
    return t + amplitude * np.sin(2.0 * np.pi * t) / (2.0 * np.pi)


def slerp_R(R0: np.ndarray, R1: np.ndarray, s: float) -> np.ndarray:
    """Geodesic interpolation of rotations (3,3) at phase s in [0, 1]."""
    q0 = quat(R0)
    return quat_mat(quat_step(q0, quat_diff(q0, quat(R1)), s))


def _min_jerk_scalar(tau: float) -> float:
    t = 0.0 if tau < 0.0 else (1.0 if tau > 1.0 else tau)
    return t * t * t * (10.0 + t * (-15.0 + 6.0 * t))


def _warp_scalar(tau: float, amplitude: float) -> float:
    t = 0.0 if tau < 0.0 else (1.0 if tau > 1.0 else tau)
    return t + amplitude * math.sin(2.0 * math.pi * t) / (2.0 * math.pi)


def rot_z(angle: float) -> np.ndarray:
    """Rotation (3,3) by ``angle`` rad about +z."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_of(R: np.ndarray) -> float:
    """Heading (rad) of a rotation's x axis in the world xy-plane."""
    return float(np.arctan2(R[1, 0], R[0, 0]))


def pose(R: np.ndarray, t) -> np.ndarray:
    """4x4 pose from R (3,3) and t (3,)."""
    return make_T(np.asarray(R, np.float64), np.asarray(t, np.float64))


class Segment:
    """One piece of a path: ``pose_at(s)`` for phase s in [0, 1]; ``length`` in metres (+ radians x 0.1 m)."""

    def pose_at(self, s: float) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    @property
    def length(self) -> float:  # pragma: no cover - interface
        raise NotImplementedError


@dataclass
class Linear(Segment):
    """Straight-line translation with geodesic rotation; optional sideways ``bulge`` (3,) metres at mid-path."""

    T0: np.ndarray
    T1: np.ndarray
    bulge: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        self._q0 = quat(self.T0[:3, :3])
        self._w = quat_diff(self._q0, quat(self.T1[:3, :3]))

    def pose_at(self, s: float) -> np.ndarray:
        p = (1 - s) * self.T0[:3, 3] + s * self.T1[:3, 3] + math.sin(math.pi * s) * self.bulge
        T = np.eye(4)
        T[:3, :3] = quat_mat(quat_step(self._q0, self._w, s))
        T[:3, 3] = p
        return T

    @property
    def length(self) -> float:
        ang = float(np.linalg.norm(so3_log(self.T0[:3, :3].T @ self.T1[:3, :3])))
        return float(np.linalg.norm(self.T1[:3, 3] - self.T0[:3, 3])) + 0.1 * ang


@dataclass
class Screw(Segment):
    """Rotation of the whole pose ``T0`` by ``angle`` rad about the world line through ``centre`` along ``axis``."""

    T0: np.ndarray
    centre: np.ndarray
    axis: np.ndarray
    angle: float

    def pose_at(self, s: float) -> np.ndarray:
        a = np.asarray(self.axis, np.float64) / np.linalg.norm(self.axis)
        R = quat_mat(quat_world_rotate(a * (s * self.angle), np.array([1.0, 0.0, 0.0, 0.0])))
        c = np.asarray(self.centre, np.float64)
        return pose(R @ self.T0[:3, :3], c + R @ (self.T0[:3, 3] - c))

    @property
    def length(self) -> float:
        r = np.linalg.norm(np.cross(self.T0[:3, 3] - self.centre, self.axis / np.linalg.norm(self.axis)))
        return float(abs(self.angle) * max(r, 0.1))

    @property
    def T1(self) -> np.ndarray:
        return self.pose_at(1.0)


@dataclass
class Curve(Segment):
    """Pure translation of ``T0`` along a polyline: the pose's origin moves by ``points(s) - points[0]``.

    points: (N,3) metres, traversed at constant arc-length speed in s.
    """

    T0: np.ndarray
    points: np.ndarray

    def __post_init__(self) -> None:
        seg = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        self._cum = np.concatenate([[0.0], np.cumsum(seg)])

    def point_at(self, s: float) -> np.ndarray:
        d = min(max(s, 0.0), 1.0) * self._cum[-1]
        i = min(int(np.searchsorted(self._cum, d, side="right")) - 1, len(self._cum) - 2)
        seg = self._cum[i + 1] - self._cum[i]
        f = (d - self._cum[i]) / seg if seg > 0 else 0.0
        return (1 - f) * self.points[i] + f * self.points[i + 1]

    def pose_at(self, s: float) -> np.ndarray:
        T = self.T0.copy()
        T[:3, 3] = self.T0[:3, 3] + self.point_at(s) - self.points[0]
        return T

    @property
    def length(self) -> float:
        return float(self._cum[-1])

    @property
    def T1(self) -> np.ndarray:
        return self.pose_at(1.0)


@dataclass
class Hold(Segment):
    """Stay at ``T0`` (a pause)."""

    T0: np.ndarray

    def pose_at(self, s: float) -> np.ndarray:
        return self.T0.copy()

    @property
    def length(self) -> float:
        return 0.0

    @property
    def T1(self) -> np.ndarray:
        return self.T0


@dataclass
class Timed:
    """A segment with its duration (s) and time-warp amplitude (speed variation within it)."""

    segment: Segment
    duration: float
    warp: float = 0.0


class Plan:
    """A continuous pose path ``pose(t)`` (4x4) for t in [0, duration] seconds, held at the ends."""

    def __init__(self, pieces: list[Timed]):
        if not pieces:
            raise ValueError("Plan needs at least one segment")
        for p in pieces:
            if not p.duration > 0:
                raise ValueError(f"Plan: segment duration must be > 0, got {p.duration}")
        self.pieces = pieces
        self.starts = np.concatenate([[0.0], np.cumsum([p.duration for p in pieces])])

    @property
    def duration(self) -> float:
        return float(self.starts[-1])

    def pose(self, t: float) -> np.ndarray:
        """Pose (4,4) at time t seconds."""
        t = min(max(float(t), 0.0), self.duration)
        i = min(max(int(np.searchsorted(self.starts, t, side="right")) - 1, 0), len(self.pieces) - 1)
        p = self.pieces[i]
        tau = (t - self.starts[i]) / p.duration
        return p.segment.pose_at(_min_jerk_scalar(_warp_scalar(tau, p.warp)))

    def sample(self, fps: float, num_frames: int | None = None) -> np.ndarray:
        """Poses at ``k / fps`` for k = 0..num_frames-1 (default: through the end) -> (T,4,4)."""
        n = num_frames if num_frames is not None else int(np.ceil(self.duration * fps - 1e-9)) + 1
        return np.stack([self.pose(k / fps) for k in range(n)])
