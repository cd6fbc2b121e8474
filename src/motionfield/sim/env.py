"""Task environments: one interface for the human demonstrator and the robot.

    env = make_task("insert", cfg.sim)
    obs = env.reset(seed=3, agent="robot")        # grasp given: the gripper holds the peg at its start pose
    obs = env.step_to(T_bg_target)                # one control step (1 / fps s) towards a gripper target
    env.success()                                  # the task's check on the simulator state

    obs = env.reset(seed=3, agent="hand")
    while not env.demo_done: obs = env.step_demo()  # the demonstrator's minimum-jerk plan with tremor

``env.plan`` is the episode's demonstrated path of the object (world poses, a function of time, the same for
both agents except the demonstrator's opt-in misses and corrections, ``sim.hand.correction_prob``, which only the
hand's plan has); ``env.demo_target(t)`` the holder pose that realises it. All poses are 4x4 in the robot base
frame (= MuJoCo world); observations carry ``T_bc`` and camera-frame ground truth (``Observation``).
"""
from __future__ import annotations

import zlib

import numpy as np

from motionfield.sim import hand as hand_mod
from motionfield.sim import robot as robot_mod
from motionfield.sim.config import AGENTS, SimConfig
from motionfield.sim.paths import Plan
from motionfield.sim.scene import add_distractors, add_holder, base_spec, camera_pose
from motionfield.sim.tasks import TASKS, Task
from motionfield.sim.tasks.base import Layout, planar_pose
from motionfield.sim.world import Observation, World

#: agent name -> holder builder (geoms in the grip frame)
HOLDER_BUILDERS = {"hand": hand_mod.build_hand, "robot": robot_mod.build_gripper}
#: 180-degree turn of the grip frame about its approach axis (an equivalent grasp for every task object)
_FLIP = np.diag([-1.0, -1.0, 1.0, 1.0])


def make_task(name: str, cfg: SimConfig) -> "TaskEnv":
    """The environment of registered task ``name`` (``motionfield.sim.tasks.TASKS``) in world ``cfg``."""
    if name not in TASKS:
        raise KeyError(f"unknown task {name!r}; registered: {sorted(TASKS)}")
    task = TASKS[name](getattr(cfg.tasks, name), centre=cfg.camera.look_at[:2],
                       camera_xy=camera_pose(cfg.camera)[:2, 3], yaw_deg=cfg.layout_yaw_deg)
    return TaskEnv(task, cfg)


def seed_stream(seed: int, purpose: str) -> np.random.Generator:
    """An independent generator for ``purpose`` of an episode ``seed``."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), zlib.crc32(purpose.encode())]))


class TaskEnv:
    """A task in the simulated world, driven by the hand (demos) or the robot (``step_to``)."""

    def __init__(self, task: Task, cfg: SimConfig):
        self.task = task
        self.cfg = cfg
        self.name = task.name
        self.fps = float(cfg.fps)
        self.T_bc = camera_pose(cfg.camera)
        self._worlds: dict[str, World] = {}
        self._distractors: list[str] = []
        self.world: World | None = None
        self.agent: str | None = None
        self.plan: Plan | None = None
        self.layout: Layout | None = None
        self.T_og: np.ndarray | None = None
        self._tremor: hand_mod.Tremor | None = None
        self.seed: int | None = None

    # ------------------------------------------------------------------------------------------ setup
    def _world(self, agent: str) -> World:
        if agent not in self._worlds:
            rng = np.random.default_rng(np.random.SeedSequence([self.cfg.appearance_seed,
                                                                zlib.crc32(self.name.encode())]))
            spec = base_spec(self.cfg, rng)
            holder, obj = add_holder(spec, self.cfg.physics)
            self.task.build(spec, obj, rng)                      # same look for both agents: the holder last
            self._distractors = add_distractors(spec, self.cfg.distractors, rng)
            HOLDER_BUILDERS[agent](holder, self.task.grasp().width, rng)
            self._worlds[agent] = World(spec, self.cfg, self.task.relevant)
        return self._worlds[agent]

    @property
    def K(self) -> np.ndarray:
        return self._world(self.agent or "robot").K

    def reset(self, seed: int, agent: str = "hand") -> Observation:
        """Start episode ``seed`` (layout, demonstrated path) with ``agent`` holding the object; frame 0."""
        if agent not in AGENTS:
            raise ValueError(f"agent={agent!r}: must be one of {AGENTS}")
        self.seed, self.agent = int(seed), agent
        self.world = self._world(agent)
        layout = self.task.sample_layout(seed_stream(seed, "layout"))
        self.layout = layout
        self.plan = hand_mod.humanize(self.task.moves(layout), seed_stream(seed, "plan"), self.cfg.hand,
                                      corrections=agent == "hand")
        self._tremor = hand_mod.make_tremor(seed_stream(seed, "tremor"), self.cfg.hand, self.plan.duration + 1.0)
        self.T_og = self._choose_grasp()
        self.world.set_grasp(self.T_og)
        bodies = dict(layout.bodies)
        bodies.update(self._place_distractors(layout, seed_stream(seed, "distractors")))
        self.world.reset(layout.object_start @ self.T_og, seed, bodies, layout.joints)
        self.task.reset(self.world, layout)
        self.world.forward()
        return self.world.render()

    def _choose_grasp(self) -> np.ndarray:
        """The task's grasp or its 180-degree flip about the approach axis, whichever keeps the hand's wrist
        and forearm (grip +x) pointing away from the camera over the demonstrated path."""
        base = self.task.grasp().T_og
        poses = self.plan.sample(10.0 / max(self.plan.duration, 1e-3))

        def away(T_og: np.ndarray) -> float:
            d = poses[:, :2, 3] - self.T_bc[:2, 3]
            fwd = (poses @ T_og)[:, :2, 0]
            return float(np.einsum("ij,ij->", fwd, d / np.linalg.norm(d, axis=1, keepdims=True)))

        return max((base, base @ _FLIP), key=away)

    def _place_distractors(self, layout: Layout, rng: np.random.Generator) -> dict[str, np.ndarray]:
        out = {}
        c = np.asarray(self.cfg.camera.look_at, np.float64)
        placed = [p for p in np.asarray(layout.keepout, np.float64).reshape(-1, 2)]
        for name in self._distractors:
            for _ in range(200):
                p = c[:2] + rng.uniform([-0.2, -0.25], [0.2, 0.25])
                if all(np.linalg.norm(p - q) > 0.08 for q in placed):
                    break
            placed.append(p)
            out[name] = planar_pose(p[0], p[1], 0.0, rng.uniform(0.0, 2 * np.pi))
        return out

    # ------------------------------------------------------------------------------------------ stepping
    def _require(self) -> World:
        if self.world is None:
            raise RuntimeError(f"{self.name}: call reset() first")
        return self.world

    @property
    def time(self) -> float:
        return self._require().time

    @property
    def num_demo_frames(self) -> int:
        """Frames of a full demonstration at ``fps`` including frame 0 (plan duration + 0.2 s settle)."""
        return int(np.ceil((self.plan.duration + 0.2) * self.fps)) + 1

    @property
    def demo_done(self) -> bool:
        return int(round(self.time * self.fps)) + 1 >= self.num_demo_frames

    def demo_target(self, t: float) -> np.ndarray:
        """Holder pose (4,4, base frame) that puts the object on the demonstrated path at time t (no tremor)."""
        return self.plan.pose(t) @ self.T_og

    def step_demo(self) -> Observation:
        """One frame of the demonstration: the holder follows the plan (plus tremor for the hand)."""
        w = self._require()
        t0 = w.time
        tremor = self._tremor if self.agent == "hand" else None

        def target(dt: float) -> np.ndarray:
            T = self.plan.pose(t0 + dt)
            if tremor is not None:
                T = tremor.apply(T, t0 + dt)
            return T @ self.T_og

        w.advance(target, 1.0 / self.fps, self._on_substep)
        return w.render()

    def step_to(self, T_bg: np.ndarray) -> Observation:
        """One control step (1/fps s): move the holder target to ``T_bg`` (4,4, base frame) along the screw of
        the motion, limited to the robot's speeds (``sim.robot``); physics steps (contacts act), then render."""
        w = self._require()
        T_bg = np.asarray(T_bg, np.float64)
        if T_bg.shape != (4, 4) or not np.isfinite(T_bg).all():
            raise ValueError(f"step_to: target must be a finite 4x4 pose, got shape {T_bg.shape}")
        duration = 1.0 / self.fps
        start = w.holder_target()
        xi = robot_mod.screw_motion(start, T_bg, self.cfg.robot.max_speed_mps * duration,
                                    np.radians(self.cfg.robot.max_angular_speed_dps) * duration)
        w.advance(lambda dt: robot_mod.along_screw(start, xi, min(1.0, dt / duration)), duration,
                  self._on_substep)
        return w.render()

    def _on_substep(self) -> None:
        self.task.on_substep(self.world)

    # ------------------------------------------------------------------------------------------ queries
    def render(self) -> Observation:
        return self._require().render()

    def success(self) -> bool:
        """The task's success check on the current simulator state (and its history)."""
        return bool(self.task.success(self._require()))

    def metrics(self) -> dict[str, float]:
        return self.task.metrics(self._require())

    def holder_pose(self) -> np.ndarray:
        """Actual gripper / hand grip-frame pose (4,4) in the base frame."""
        return self._require().holder_pose()

    def holder_target(self) -> np.ndarray:
        """The holder's current commanded target (4,4) in the base frame."""
        return self._require().holder_target()

    def object_pose(self) -> np.ndarray:
        """Held object's pose T_bo (4,4) in the base frame."""
        w = self._require()
        return w.body_pose(w.obj)

    def close(self) -> None:
        for w in self._worlds.values():
            w.close()
        self._worlds.clear()
        self.world = None

