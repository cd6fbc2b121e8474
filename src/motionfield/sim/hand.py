"""The human demonstrator: a hand-like body (palm, fingers, thumb, forearm; skin colour) holding the object,
moving it along randomised minimum-jerk paths with speed variation and a ~7 Hz physiological tremor.

Holder frame ("grip frame", shared with the robot gripper): origin at the grasp centre, +z the approach
direction (from the wrist towards the object), +y the closing direction of the fingers against the thumb.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from motionfield.sim.paths import Hold, Linear, Plan, Segment, Timed, quat, quat_mat, quat_world_rotate, rot_z

SKIN_RGBA = (0.87, 0.66, 0.54, 1.0)
SLEEVE_RGBA = (0.18, 0.30, 0.55, 1.0)


def build_hand(body: mujoco.MjsBody, grasp_width: float, rng: np.random.Generator) -> None:
    """Add the hand's visual geoms to ``body`` (grip frame); ``grasp_width`` (m) is the object's width along y.

    The hand does not collide with anything: the demonstrator avoids unintended contacts, and the held object
    (a child body) carries every intended contact. Skin tone varies a little per build.
    """
    skin = np.clip(np.array(SKIN_RGBA[:3]) * rng.uniform(0.85, 1.1) + rng.normal(0, 0.02, 3), 0, 1)
    rgba = [*skin, 1.0]
    half = grasp_width / 2.0
    visual = dict(contype=0, conaffinity=0, group=1, rgba=rgba)
    # The palm stays well above the grasp (a fingertip pinch), so the camera sees most of the object.
    body.add_geom(name="hand_palm", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.04, 0.034, 0.012],
                  pos=[0.01, 0.0, -0.068], **visual)
    # Four fingers come down the +y side of the object, the thumb presses on the -y side.
    y = half + 0.008
    for i, x in enumerate((-0.022, -0.007, 0.008, 0.023)):
        tip_z = 0.002 - 0.004 * abs(i - 1.5)
        body.add_geom(name=f"hand_finger{i}_prox", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.0075, 0, 0],
                      fromto=[x, 0.026 + 0.2 * y, -0.062, x, y + 0.004, -0.034], **visual)
        body.add_geom(name=f"hand_finger{i}_dist", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.0068, 0, 0],
                      fromto=[x, y + 0.004, -0.034, x, y, tip_z], **visual)
    ty = -(half + 0.009)
    body.add_geom(name="hand_thumb_prox", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.0095, 0, 0],
                  fromto=[0.04, -0.03, -0.064, 0.024, ty - 0.004, -0.032], **visual)
    body.add_geom(name="hand_thumb_dist", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.0085, 0, 0],
                  fromto=[0.024, ty - 0.004, -0.032, 0.01, ty, -0.004], **visual)
    # Wrist and forearm leave the scene upwards and backwards (towards the demonstrator).
    body.add_geom(name="hand_wrist", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.024, 0, 0],
                  fromto=[0.045, 0.0, -0.074, 0.11, 0.0, -0.115], **visual)
    sleeve = dict(visual, rgba=list(SLEEVE_RGBA))
    body.add_geom(name="hand_forearm", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.034, 0, 0],
                  fromto=[0.125, 0.0, -0.122, 0.32, 0.0, -0.25], **sleeve)


@dataclass
class Move:
    """A task's keyframe motion: a segment, its nominal duration at speed 1 (s), and whether it moves in free
    space (the demonstrator may then wander off the straight line) or against a constraint (exact path); ``aim``
    marks a straight move whose end the demonstrator may miss and correct (``HandConfig.correction_prob``)."""

    segment: Segment
    duration: float
    free: bool = False
    aim: bool = False


def humanize(moves: list[Move], rng: np.random.Generator, cfg, corrections: bool = True) -> Plan:
    """A demonstrator's timed plan from a task's moves (cfg: ``HandConfig``).

    Speed: one episode factor ``speed * LogU[1/(1+j), 1+j]`` (j = ``speed_jitter``), a per-segment factor
    U[1 - segment_jitter, 1 + segment_jitter], a time warp of random amplitude up to ``time_warp`` within each
    segment (the minimum-jerk bell becomes lopsided), short random pauses between segments. Free-space straight
    segments bulge sideways by up to ``via_offset_m`` at mid-path. An aimed move's end is missed and corrected
    with probability ``correction_prob`` (``corrections=False``: never, as for the robot's reference path).
    """
    j = cfg.speed_jitter
    episode = cfg.speed * float(np.exp(rng.uniform(-np.log1p(j), np.log1p(j))))
    pieces: list[Timed] = []
    for i, mv in enumerate(moves):
        seg = mv.segment
        if mv.free and isinstance(seg, Linear) and cfg.via_offset_m > 0:
            d = seg.T1[:3, 3] - seg.T0[:3, 3]
            n = np.linalg.norm(d)
            if n > 1e-6:
                perp = np.cross(d / n, rng.normal(size=3))
                perp /= max(np.linalg.norm(perp), 1e-9)
                amp = rng.uniform(0.0, cfg.via_offset_m) * min(1.0, n / 0.1)
                seg = Linear(seg.T0, seg.T1, bulge=perp * amp)
        factor = episode * rng.uniform(1.0 - cfg.segment_jitter, 1.0 + cfg.segment_jitter)
        warp = rng.uniform(-cfg.time_warp, cfg.time_warp)
        if (mv.aim and corrections and cfg.correction_prob > 0 and isinstance(seg, Linear)
                and rng.uniform() < cfg.correction_prob):
            miss = missed_pose(seg.T1, rng, cfg)
            pieces += [Timed(Linear(seg.T0, miss, bulge=seg.bulge), mv.duration / factor, warp),
                       Timed(Hold(miss), 0.1 + rng.uniform(*cfg.pause_s)),   # sees the miss
                       Timed(Linear(miss, seg.T1), cfg.correction_s / factor)]
        else:
            pieces.append(Timed(seg, mv.duration / factor, warp))
        if i + 1 < len(moves) and cfg.pause_s[1] > 0:
            pause = rng.uniform(*cfg.pause_s)
            if pause > 1e-3:
                pieces.append(Timed(Hold(seg.pose_at(1.0)), pause))
    return Plan(pieces)


def missed_pose(T: np.ndarray, rng: np.random.Generator, cfg) -> np.ndarray:
    """``T`` moved horizontally by ``correction_offset_m`` in a random direction and turned about the vertical
    through its origin by U[-correction_yaw_deg, correction_yaw_deg]: where a demonstrator's aim ends."""
    ang, r = rng.uniform(0.0, 2 * np.pi), rng.uniform(*cfg.correction_offset_m)
    yaw = np.radians(rng.uniform(-cfg.correction_yaw_deg, cfg.correction_yaw_deg))
    out = T.copy()
    out[:3, :3] = rot_z(yaw) @ T[:3, :3]
    out[:2, 3] += r * np.array([np.cos(ang), np.sin(ang)])
    return out


class Tremor:
    """Band-limited physiological tremor around ``freq_hz``: translation (m) and rotation vector (rad) of t.

    A sum of sinusoids with random frequencies in ``freq_hz +- bandwidth_hz`` and random phases, scaled so that
    the largest acceleration over ``[0, horizon]`` is ``peak_acc`` (m/s^2) and ``peak_ang_acc`` (rad/s^2).
    """

    def __init__(self, rng: np.random.Generator, freq_hz: float, bandwidth_hz: float, peak_acc: float,
                 peak_ang_acc: float, horizon: float, num_components: int = 6):
        lo = max(0.5, freq_hz - bandwidth_hz)
        self.freqs = rng.uniform(lo, freq_hz + bandwidth_hz, size=(2, num_components))   # trans / rot
        self.phases = rng.uniform(0, 2 * np.pi, size=(2, num_components, 3))
        self.amps = rng.uniform(0.3, 1.0, size=(2, num_components, 3))
        grid = np.arange(0.0, max(horizon, 1.0), 1.0 / 500.0)
        for k, peak in enumerate((peak_acc, peak_ang_acc)):
            acc = self._acc(k, grid)
            top = float(np.linalg.norm(acc, axis=-1).max())
            self.amps[k] *= (peak / top) if top > 0 else 0.0

    def _acc(self, k: int, t: np.ndarray) -> np.ndarray:
        w = 2 * np.pi * self.freqs[k]                                         # (M,)
        arg = w[None, :, None] * np.asarray(t)[:, None, None] + self.phases[k][None]
        return -(self.amps[k][None] * w[None, :, None] ** 2 * np.sin(arg)).sum(axis=1)   # (N,3)

    def offset(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(translation (3,) m, rotation vector (3,) rad) at time t."""
        out = []
        for k in range(2):
            w = 2 * np.pi * self.freqs[k]
            out.append((self.amps[k] * np.sin(w[:, None] * t + self.phases[k])).sum(axis=0))
        return out[0], out[1]

    def acceleration(self, t: np.ndarray) -> np.ndarray:
        """Translational acceleration (N,3) m/s^2 at times t (N,)."""
        return self._acc(0, np.atleast_1d(t))

    def apply(self, T: np.ndarray, t: float) -> np.ndarray:
        """Pose T (4,4) perturbed by the tremor at time t (rotation about the pose's own origin)."""
        d, r = self.offset(t)
        out = np.eye(4)
        out[:3, :3] = quat_mat(quat_world_rotate(r, quat(T[:3, :3])))
        out[:3, 3] = T[:3, 3] + d
        return out


def make_tremor(rng: np.random.Generator, cfg, horizon: float) -> Tremor:
    """The tremor of one episode from ``HandConfig``."""
    return Tremor(rng, cfg.tremor_freq_hz, cfg.tremor_bandwidth_hz, cfg.tremor_peak_acc,
                  cfg.tremor_peak_ang_acc, horizon)
