"""The closed control loop of paper sec. 4 "Deployment", in the simulated world.

Every control step (one camera frame, ``1 / sim.fps`` s):

1. the simulator renders RGB + depth through the realistic sensor + segmentation (``TaskEnv.step_to`` returns it);
2. a segmenter (:data:`SEGMENTERS`) gives the masks of the task-relevant objects (never the gripper);
3. ``policy.predict`` gives the motion field ``F = [Z, dX, dY, dZ]`` (4,H,W, metres, camera frame) on the object;
4. :func:`fit_object_motion`: P0 = unproject(pixels, F_depth), P1 = P0 + F_motion -> RANSAC + Kabsch -> T_o,
   the object's motion in the camera frame (maps P0 to P1);
5. :func:`gripper_target`: T_a = T_bc T_o T_bc^-1 (the motion in the robot base frame); the object is rigidly
   held, so the gripper's target is T_a @ T_bg;
6. ``env.step_to(target)``; until ``env.success()`` or the step limit.

A step where the object is not visible or the field gives no trustworthy fit commands no motion (the gripper
holds its pose) and is counted as a hold. Pure functions (the fit, the frame algebra, path deviation) are
separate from :class:`ClosedLoop` so they can be tested alone.
"""
from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from motionfield.evaluation.config import ControlConfig, RolloutVideoConfig
from motionfield.geometry import (GeometryError, conjugate, invert, ransac_kabsch, so3_log, twist_exp, twist_log,
                                  unproject)
from motionfield.label.registry import Registry
from motionfield.policy.policy import Observation as PolicyObservation
from motionfield.policy.policy import PolicyInputError, PolicyOutput
from motionfield.sim.world import Observation as SimObservation


class FieldPolicy(Protocol):
    """What the loop needs of a policy (``motionfield.policy.Policy`` or a test double): ``predict``, and
    optionally ``horizon_frames`` (how many frames ahead the predicted motion reaches; 1 when absent)."""

    def predict(self, obs: PolicyObservation, seed: int = 0) -> PolicyOutput: ...


def policy_horizon(policy: Any) -> float:
    """Frames ahead a policy's predicted motion reaches (its ``horizon_frames``, default 1)."""
    h = float(getattr(policy, "horizon_frames", 1.0))
    if not h > 0:
        raise ValueError(f"policy horizon_frames={h} must be > 0")
    return h


class NoActionError(RuntimeError):
    """This step's field gives no trustworthy object motion (too few points, a failed or weak fit)."""


# ------------------------------------------------------------------------------------------------ segmenters
class Segmenter(ABC):
    """One camera frame -> (object mask, target mask), both (H,W) bool, of the objects named
    ``object_name`` (the manipulated one) and ``target_name``."""

    def __init__(self, object_name: str = "object", target_name: str = "target"):
        self.object_name, self.target_name = object_name, target_name

    @abstractmethod
    def __call__(self, obs: SimObservation) -> tuple[np.ndarray, np.ndarray]: ...

    def reset(self) -> None:
        """Start of an episode (stateful segmenters forget the previous one)."""


SEGMENTERS: Registry[Segmenter] = Registry("closed-loop segmenter")


@SEGMENTERS.register("sim")
class SimMaskSegmenter(Segmenter):
    """The simulator's segmentation of the task-relevant objects (the paper ensures correct segmentation during
    evaluation, restarting a trial otherwise). ``target`` absent from the frame -> an all-False mask."""

    def __call__(self, obs: SimObservation) -> tuple[np.ndarray, np.ndarray]:
        if self.object_name not in obs.masks:
            raise KeyError(f"the simulator gives no mask {self.object_name!r} (has {sorted(obs.masks)})")
        obj = np.asarray(obs.masks[self.object_name], bool)
        tgt = obs.masks.get(self.target_name)
        return obj, (np.zeros_like(obj) if tgt is None else np.asarray(tgt, bool))


def build_segmenter(name: str, object_name: str, target_name: str) -> Segmenter:
    return SEGMENTERS.get(name)(object_name, target_name)


# ------------------------------------------------------------------------------------------ field -> action
@dataclass
class MotionFit:
    """T_o (4,4): object motion in the camera frame (maps a surface point now to where it should be next);
    n_points used, n_inliers, rmse (m) of the inliers."""

    T_o: np.ndarray
    n_points: int
    n_inliers: int
    rmse: float


def field_point_pairs(field: np.ndarray, mask: np.ndarray, K: np.ndarray, max_points: int,
                      rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Corresponding clouds of a motion field: P0 = unproject(pixels, F_depth), P1 = P0 + F_motion.

    field (4,H,W) m; mask (H,W) bool (pixels with F_depth <= 0 are dropped); at most ``max_points`` pixels
    (seeded subsample). Returns P0, P1 (N,3) float64 metres, camera frame.
    """
    field = np.asarray(field)
    vs, us = np.nonzero(np.asarray(mask, bool) & (field[0] > 0) & np.isfinite(field).all(axis=0))
    if vs.size > max_points:
        keep = np.sort(rng.choice(vs.size, size=max_points, replace=False))
        vs, us = vs[keep], us[keep]
    uv = np.stack([us, vs], axis=1).astype(np.float64)
    P0 = unproject(uv, field[0, vs, us].astype(np.float64), K)
    P1 = P0 + field[1:, vs, us].T.astype(np.float64)
    return P0, P1


def fit_object_motion(field: np.ndarray, mask: np.ndarray, K: np.ndarray, ctl: ControlConfig,
                      rng: np.random.Generator) -> MotionFit:
    """The rigid object motion T_o (camera frame) a motion field describes: RANSAC + Kabsch on its point pairs.

    The inlier threshold is ``max(ctl.ransac_threshold_m, ctl.ransac_rel_threshold * median |F_motion|)``.
    Raises :class:`NoActionError` with fewer than ``ctl.min_points`` valid pixels, a degenerate sample or too
    few inliers (``ctl.min_inlier_frac``).
    """
    P0, P1 = field_point_pairs(field, mask, K, ctl.max_points, rng)
    n = P0.shape[0]
    if n < ctl.min_points:
        raise NoActionError(f"{n} valid field pixels < min_points={ctl.min_points}")
    min_in = max(3, int(np.ceil(ctl.min_inlier_frac * n)))
    threshold = max(ctl.ransac_threshold_m,
                    ctl.ransac_rel_threshold * float(np.median(np.linalg.norm(P1 - P0, axis=1))))
    try:
        fit = ransac_kabsch(P0, P1, iters=ctl.ransac_iters, threshold=threshold, rng=rng, min_inliers=min_in)
    except GeometryError as err:
        raise NoActionError(str(err)) from None
    return MotionFit(T_o=fit.T, n_points=n, n_inliers=fit.n_inliers, rmse=fit.rmse)


def scale_motion(T: np.ndarray, gain: float) -> np.ndarray:
    """``T ** gain`` (4,4): the motion along the same screw, ``gain`` times as far (``twist_exp(gain log T)``)."""
    if gain == 1.0:
        return np.asarray(T, np.float64)
    return twist_exp(gain * twist_log(T))


def gripper_target(T_bg: np.ndarray, T_bc: np.ndarray, T_o: np.ndarray) -> np.ndarray:
    """Gripper target (4,4, base frame) that moves the rigidly held object by ``T_o`` (4,4, camera frame).

    The robot action is ``T_a = T_bc T_o T_bc^-1`` (``geometry.conjugate``); it maps base-frame points at t to
    t+1, so the object pose becomes ``T_a T_bo`` and, with the grasp ``T_og`` fixed, the gripper
    ``T_a T_bo T_og = T_a T_bg``.
    """
    return conjugate(T_bc, T_o) @ np.asarray(T_bg, np.float64)


def visible_centroid(obs: SimObservation, name: str) -> np.ndarray:
    """Centroid (3,) m, camera frame, of object ``name``'s visible surface (its mask on the clean depth), where
    :func:`action_agreement` compares motions: an object's frame origin can sit where its motion is a pure turn
    (the wrench's on the nut's axis). The origin when nothing of it is visible."""
    m = np.asarray(obs.masks.get(name, np.zeros(obs.depth_clean.shape, bool)), bool) & (obs.depth_clean > 0)
    if not m.any():
        return np.asarray(obs.poses[name][:3, 3], np.float64)
    v, u = np.nonzero(m)
    return unproject(np.stack([u, v], axis=1).astype(np.float64), obs.depth_clean[v, u].astype(np.float64),
                     obs.K).mean(axis=0)


def action_agreement(T_pred: np.ndarray, T_ref: np.ndarray, centre: np.ndarray) -> tuple[float, float, float]:
    """How a commanded object motion compares with a reference one (both (4,4), camera frame), at the object's
    centre (3,) m: (cosine of the two centre displacements, |pred| / |ref| displacement, rotation angle between
    the two rotations in rad). The cosine is NaN when either displacement is below 0.1 mm."""
    c = np.asarray(centre, np.float64)
    d_pred = T_pred[:3, :3] @ c + T_pred[:3, 3] - c
    d_ref = T_ref[:3, :3] @ c + T_ref[:3, 3] - c
    n_pred, n_ref = float(np.linalg.norm(d_pred)), float(np.linalg.norm(d_ref))
    cos = float(d_pred @ d_ref / (n_pred * n_ref)) if min(n_pred, n_ref) > 1e-4 else float("nan")
    ratio = n_pred / n_ref if n_ref > 1e-4 else float("nan")
    R = T_pred[:3, :3].T @ T_ref[:3, :3]
    angle = float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))
    return cos, ratio, angle


def summarise_agreement(agreement: list[tuple[float, float, float]]) -> dict[str, float | None]:
    """Mean direction cosine, median magnitude ratio and mean rotation error (deg) of :func:`action_agreement`
    triples (None where no step gives a finite value)."""
    a = np.asarray(agreement, np.float64).reshape(-1, 3)

    def stat(fn, col: np.ndarray) -> float | None:
        col = col[np.isfinite(col)]
        return float(fn(col)) if col.size else None

    return {"action_cosine": stat(np.mean, a[:, 0]), "action_gain": stat(np.median, a[:, 1]),
            "action_rot_err_deg": stat(np.mean, np.degrees(a[:, 2]))}


# ------------------------------------------------------------------------------------------ path deviation
def path_points(plan: Any, spacing_s: float = 0.01) -> np.ndarray:
    """Object positions (N,3) of a demonstrated path (``sim.paths.Plan``: ``pose(t)``, ``duration``), every
    ``spacing_s`` seconds."""
    n = int(np.ceil(plan.duration / spacing_s)) + 1
    return np.stack([plan.pose(min(k * spacing_s, plan.duration))[:3, 3] for k in range(n)])


def path_deviation(positions: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Distance (m) of each position (T,3) to the nearest point of a densely sampled reference path (N,3)."""
    P = np.asarray(positions, np.float64)
    Q = np.asarray(reference, np.float64)
    d2 = ((P[:, None, :] - Q[None, :, :]) ** 2).sum(-1)
    return np.sqrt(d2.min(axis=1))


class PathReference:
    """The demonstrated path as a reference for the robot's state: where along it the object is, and how the
    demonstrator moved the object from there.

    plan: ``sim.paths.Plan`` of object poses (base frame); fps: control rate; spacing_s: path sampling;
    rot_weight_m: metres a radian of orientation difference counts as when finding the nearest path pose.
    Each :meth:`locate` finds the nearest pose on the whole path (the earliest of equally near ones), and the
    progress is the furthest path time located so far. Orientations are compared unwrapped: the rotation
    accumulated along the path (the sum of its small steps' rotation vectors, from its start) against the
    object's accumulated over the located poses (from the path's start orientation). The wrench's 370-deg
    turn ends 10 deg from where it starts, and by pose alone a wrench turned 10 deg and lifted off is the turn
    done; unwrapped, it is 360 deg from it. Before session 20 the search was also restricted to the path ahead
    of the progress, which forced it onto such a pose (wrench progress ~0.9 with the nut unturned). Searching
    the whole path lets a policy cut a corner of the demonstrated path and still progress.

    Locate every control step: the object's rotation is summed from one located pose to the next, so a turn of
    more than 180 deg between two calls wraps and leaves the sum a turn off. Summed rotation vectors are exact for
    turns about one axis (the tasks' yaw; track's pitch then tracing); an object that reaches the path's
    orientation by another route of mixed rotations reads somewhat off it.
    """

    def __init__(self, plan: Any, fps: float, spacing_s: float = 0.01, rot_weight_m: float = 0.05):
        self.plan, self.dt, self.spacing = plan, 1.0 / float(fps), float(spacing_s)
        n = int(np.ceil(plan.duration / spacing_s)) + 1
        self.times = np.minimum(np.arange(n) * spacing_s, plan.duration)
        poses = np.stack([plan.pose(t) for t in self.times])
        self.P, self.R = poses[:, :3, 3], poses[:, :3, :3]
        steps = so3_log(self.R[1:] @ np.swapaxes(self.R[:-1], -1, -2))        # world-frame rotation steps
        self.turned = np.concatenate([np.zeros((1, 3)), np.cumsum(steps, axis=0)])
        self.rot_weight = float(rot_weight_m)
        self.t, self.t_max = 0.0, 0.0
        self._R_last, self._turned_obj = self.R[0], np.zeros(3)   # the object's turn counts from the path's start

    def locate(self, T_bo: np.ndarray) -> float:
        """Path time (s) of the path pose nearest to object pose ``T_bo`` (4,4); updates the progress."""
        R = np.asarray(T_bo[:3, :3], np.float64)
        self._turned_obj = self._turned_obj + so3_log(R @ self._R_last.T)
        self._R_last = R
        d = (np.linalg.norm(self.P - T_bo[:3, 3], axis=1)
             + self.rot_weight * np.linalg.norm(self.turned - self._turned_obj, axis=1))
        self.t = float(self.times[int(np.argmin(d))])
        self.t_max = max(self.t_max, self.t)
        return self.t

    @property
    def progress(self) -> float:
        """Fraction (0..1) of the demonstrated path's duration reached."""
        return self.t_max / self.plan.duration if self.plan.duration > 0 else 1.0

    def demonstrated_motion(self) -> np.ndarray:
        """The demonstrator's object motion over one control step (4,4, base frame) from the path pose last
        located (:meth:`locate`)."""
        return self.plan.pose(self.t + self.dt) @ invert(self.plan.pose(self.t))


# ------------------------------------------------------------------------------------------------ the loop
@dataclass
class EpisodeResult:
    """One rollout.

    Attributes:
        seed: episode seed. success: the task's check held at the end. steps: control steps taken.
        steps_to_success: steps until the check first held (None if never).
        step_limit: the episode's step limit.
        path_dev_mean_m / path_dev_max_m: object position's distance to the demonstrated path (mean / max over
            the steps). final_goal_error_m: distance of the final object position to the path's end.
        holds: steps without a command (object not visible / no trustworthy fit).
        compute_s: per step, seconds of segmentation + policy + fit + target (the controller's own work).
        sim_s: per step, seconds of physics + rendering + sensor (the stand-in for the world and camera).
        task_metrics: the task's own figures at the end (``env.metrics()``).
        frames: rollout video frames (T,H,W,3 uint8) when recorded, else None.
        agreement: per commanded step, (cosine, magnitude ratio, rotation angle rad) of the commanded object
            motion against the demonstrator's motion from the nearest pose of the demonstrated path
            (:func:`action_agreement`, :class:`PathReference`; a diagnostic of the policy's actions from
            privileged simulator state, never fed back).
        progress: fraction of the demonstrated path reached at the end (:attr:`PathReference.progress`).
    """

    seed: int
    success: bool
    steps: int
    steps_to_success: int | None
    step_limit: int
    path_dev_mean_m: float
    path_dev_max_m: float
    final_goal_error_m: float
    holds: int
    compute_s: list[float]
    sim_s: list[float]
    task_metrics: dict[str, float]
    frames: np.ndarray | None = None
    hold_reasons: dict[str, int] = field(default_factory=dict)
    agreement: list[tuple[float, float, float]] = field(default_factory=list)
    progress: float = 0.0

    def summary(self) -> dict[str, Any]:
        """JSON-ready figures of the episode (no frames)."""
        c = np.asarray(self.compute_s)
        return {"seed": self.seed, "success": bool(self.success), "steps": self.steps,
                "steps_to_success": self.steps_to_success, "step_limit": self.step_limit,
                "path_deviation_mean_mm": 1e3 * self.path_dev_mean_m,
                "path_deviation_max_mm": 1e3 * self.path_dev_max_m,
                "final_goal_error_mm": 1e3 * self.final_goal_error_m, "holds": self.holds,
                "path_progress": self.progress,
                "hold_reasons": dict(self.hold_reasons),
                "compute_ms_mean": 1e3 * float(c.mean()) if c.size else float("nan"),
                **summarise_agreement(self.agreement),
                "task_metrics": {k: float(v) for k, v in self.task_metrics.items()}}


@dataclass
class _Trace:
    """Per-step records of one rollout (see :class:`EpisodeResult`)."""

    demo: PathReference
    positions: list[np.ndarray]
    compute_s: list[float] = field(default_factory=list)
    sim_s: list[float] = field(default_factory=list)
    reasons: dict[str, int] = field(default_factory=dict)
    frames: list[np.ndarray] = field(default_factory=list)
    agreement: list[tuple[float, float, float]] = field(default_factory=list)


class ClosedLoop:
    """Runs episodes of one policy on one task environment (``sim.env.TaskEnv``).

    Args:
        env: the task environment (its robot agent is used).
        policy: a :class:`FieldPolicy`.
        segmenter: a :class:`Segmenter`.
        control: field -> action settings.
        video: overlay settings of recorded rollouts.
        policy_seed: seed of the policy's sampler (mixed with the episode seed and step).
    """

    def __init__(self, env: Any, policy: FieldPolicy, segmenter: Segmenter, control: ControlConfig,
                 video: RolloutVideoConfig | None = None, policy_seed: int = 0):
        self.env, self.policy, self.segmenter = env, policy, segmenter
        self.control = control
        self.video = video or RolloutVideoConfig()
        self.policy_seed = int(policy_seed)
        self.last_motion = np.eye(4)
        self._twist: np.ndarray | None = None
        self.horizon = policy_horizon(policy)

    def step_limit(self, factor: float, min_steps: int) -> int:
        """Steps allowed for the current episode: ``factor`` x its demonstration's frames, at least min_steps."""
        return max(int(min_steps), int(np.ceil(factor * self.env.num_demo_frames)))

    def act(self, obs: SimObservation, reference: np.ndarray, rng: np.random.Generator,
            sample_seed: int) -> tuple[np.ndarray, PolicyOutput | None, str]:
        """One controller step: observation -> (gripper target (4,4), the policy's output or None, status).

        The commanded motion is ``T_o ** min(1, control.gain / horizon)``: the policy's prediction reaches
        ``horizon`` frames ahead (:func:`policy_horizon`), one control step is one frame.
        status is ``"move"`` or the reason of a hold (``"not_visible"``, ``"no_fit"``); a hold returns
        ``reference`` unchanged. The commanded camera-frame object motion is kept in ``self.last_motion``
        (identity on a hold).
        """
        self.last_motion = np.eye(4)
        mask_obj, mask_tgt = self.segmenter(obs)
        pobs = PolicyObservation(rgb=obs.rgb, depth=obs.depth, mask_object=mask_obj, mask_target=mask_tgt, K=obs.K,
                                 T_bc=obs.T_bc)
        try:
            out = self.policy.predict(pobs, seed=sample_seed)
        except PolicyInputError:
            return reference, None, "not_visible"
        try:
            fit = fit_object_motion(out.field, out.mask, obs.K, self.control, rng)
        except NoActionError:
            return reference, out, "no_fit"
        T_o = self._smooth(scale_motion(fit.T_o, min(1.0, self.control.gain / self.horizon)))
        self.last_motion = T_o
        return gripper_target(reference, obs.T_bc, T_o), out, "move"

    def _smooth(self, T_o: np.ndarray) -> np.ndarray:
        """Exponential smoothing of the commanded twist (``control.smoothing``; identity when 0)."""
        s = self.control.smoothing
        if s == 0.0:
            return T_o
        xi = twist_log(T_o)
        self._twist = xi if self._twist is None else (1.0 - s) * xi + s * self._twist
        return twist_exp(self._twist)

    def _reference(self, obs: SimObservation) -> np.ndarray:
        return obs.T_bg if self.control.reference == "measured" else self.env.holder_target()

    def run_episode(self, seed: int, max_steps: int | None = None, factor: float = 1.5, min_steps: int = 10,
                    record: bool = False) -> EpisodeResult:
        """One rollout from episode ``seed``'s start layout until success or the step limit."""
        env = self.env
        obs = env.reset(seed, agent="robot")
        self.segmenter.reset()
        self._twist = None
        limit = max_steps if max_steps is not None else self.step_limit(factor, min_steps)
        trace = _Trace(demo=PathReference(env.plan, env.fps), positions=[env.object_pose()[:3, 3]])
        trace.demo.locate(env.object_pose())
        first_success: int | None = 0 if env.success() else None
        steps = 0
        while first_success is None and steps < limit:
            obs = self._step(obs, seed, steps, trace, record)
            steps += 1
            if env.success():
                first_success = steps
        if record:
            trace.frames.append(self.render_frame(obs, None, steps, "success" if first_success is not None else "end"))
        ref = path_points(env.plan)
        dev = path_deviation(np.stack(trace.positions), ref)
        return EpisodeResult(
            seed=int(seed), success=bool(env.success()), steps=steps, steps_to_success=first_success,
            step_limit=int(limit), path_dev_mean_m=float(dev.mean()), path_dev_max_m=float(dev.max()),
            final_goal_error_m=float(np.linalg.norm(trace.positions[-1] - ref[-1])),
            holds=int(sum(trace.reasons.values())), compute_s=trace.compute_s, sim_s=trace.sim_s,
            task_metrics=env.metrics(), frames=np.stack(trace.frames) if record else None,
            hold_reasons=trace.reasons, agreement=trace.agreement, progress=trace.demo.progress)

    def _step(self, obs: SimObservation, seed: int, step: int, trace: "_Trace", record: bool) -> SimObservation:
        """Act on ``obs``, command the robot, record the step in ``trace``; the next observation."""
        env = self.env
        t0 = time.perf_counter()
        rng = np.random.default_rng([int(seed), step, 0xC1])
        sample_seed = int(np.random.SeedSequence([self.policy_seed, int(seed), step]).generate_state(1)[0])
        target, out, status = self.act(obs, self._reference(obs), rng, sample_seed)
        trace.compute_s.append(time.perf_counter() - t0)
        if status != "move":
            trace.reasons[status] = trace.reasons.get(status, 0) + 1
        else:
            T_ref = invert(env.T_bc) @ trace.demo.demonstrated_motion() @ env.T_bc
            trace.agreement.append(action_agreement(self.last_motion, T_ref,
                                                    visible_centroid(obs, self.segmenter.object_name)))
        if record:
            trace.frames.append(self.render_frame(obs, out, step, status))
        t1 = time.perf_counter()
        obs = env.step_to(target)
        trace.sim_s.append(time.perf_counter() - t1)
        T_bo = env.object_pose()
        trace.positions.append(T_bo[:3, 3])
        trace.demo.locate(T_bo)
        return obs

    def render_frame(self, obs: SimObservation, out: PolicyOutput | None, step: int, status: str) -> np.ndarray:
        """Camera view with the predicted motion field (colour + magnified arrows) | sensor depth, (H',W',3)."""
        from motionfield.evaluation.render import rollout_frame

        return rollout_frame(obs, out, step, status, self.video)
