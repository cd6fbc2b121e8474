"""Tool use I, pushing (paper sec. 5.2 T3): a held paddle tool pushes a free box onto a goal marker.

Success: the box's centre within ``pos_tol_m`` of the goal (xy). The box slides under physics (friction with the
table, contact with the paddle), so a push that is off-centre turns or misses it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from motionfield.config import check
from motionfield.sim.hand import Move
from motionfield.sim.paths import Linear, pose
from motionfield.sim.scene import GEOM, add_box, textured
from motionfield.sim.tasks import register_task
from motionfield.sim.tasks.base import R_TOP_GRASP, Grasp, Layout, Task, planar_pose, sample_positions


@dataclass
class PushConfig:
    """Attributes:
        box_size_m / box_mass_kg / box_friction: the pushed box (a cube).
        goal_size_m: side of the flat goal marker.
        paddle_m: paddle (thickness along the push, width, height); stick_m: handle (side, length).
        push_distance_m: [low, high] distance from the box start to the goal.
        area_half_m: box start uniform in a square of this half side around the look-at point.
        pos_tol_m: success tolerance.
        push_speed_mps: nominal pushing speed (speed 1).
        durations_s: nominal durations of lift, transfer, descend.
    """

    box_size_m: float = 0.05
    box_mass_kg: float = 0.15
    box_friction: float = 0.5
    goal_size_m: float = 0.07
    paddle_m: list[float] = field(default_factory=lambda: [0.012, 0.08, 0.03])
    stick_m: list[float] = field(default_factory=lambda: [0.018, 0.11])
    push_distance_m: list[float] = field(default_factory=lambda: [0.08, 0.13])
    area_half_m: float = 0.06
    pos_tol_m: float = 0.02
    push_speed_mps: float = 0.08
    durations_s: list[float] = field(default_factory=lambda: [0.5, 1.2, 0.5])

    def __post_init__(self) -> None:
        k = "sim.tasks.push."
        check(self.box_size_m > 0.01 and self.box_mass_kg > 0, k + "box_size_m/box_mass_kg",
              (self.box_size_m, self.box_mass_kg), "must be > 1 cm and > 0 kg")
        check(len(self.paddle_m) == 3 and min(self.paddle_m) > 0, k + "paddle_m", self.paddle_m,
              "must be 3 positive sizes")
        check(len(self.stick_m) == 2 and min(self.stick_m) > 0, k + "stick_m", self.stick_m, "must be 2 sizes")
        check(len(self.push_distance_m) == 2 and 0 < self.push_distance_m[0] <= self.push_distance_m[1],
              k + "push_distance_m", self.push_distance_m, "must be [low, high] > 0")
        check(self.pos_tol_m > 0 and self.push_speed_mps > 0, k + "pos_tol_m/push_speed_mps",
              (self.pos_tol_m, self.push_speed_mps), "must be > 0")
        check(len(self.durations_s) == 3 and min(self.durations_s) > 0, k + "durations_s", self.durations_s,
              "must be 3 positive durations (lift, transfer, descend)")


@register_task
class Push(Task):
    name = "push"
    config_cls = PushConfig
    # the policy must see both the box and where it goes: "target" is the box and the goal marker together
    relevant = {"object": "object", "target": ("box", "goal"), "box": "box", "goal": "goal"}

    def build(self, spec: mujoco.MjSpec, obj: mujoco.MjsBody, rng: np.random.Generator) -> None:
        c = self.cfg
        tool = textured(spec, "tool_mat", rng, base_rgb=[0.85, 0.3, 0.25])
        t, w, h = c.paddle_m
        add_box(obj, [t, w, h], material=tool, density=500.0, friction=[0.3, 0.005, 0.0001])
        side, length = c.stick_m
        add_box(obj, [side, side, length], pos=[-t / 2 - side / 2, 0, h / 2 + length / 2 - 0.005], material=tool,
                density=500.0)
        box = spec.worldbody.add_body(name="box")
        box.add_freejoint(name="box_free")
        s = c.box_size_m
        add_box(box, [s, s, s], material=textured(spec, "box_mat", rng, base_rgb=[0.25, 0.35, 0.8]), mass=c.box_mass_kg,
                friction=[c.box_friction, 0.005, 0.0001])
        goal = spec.worldbody.add_body(name="goal")
        goal.add_geom(type=GEOM.mjGEOM_CYLINDER, size=[c.goal_size_m / 2, 0.001, 0], pos=[0, 0, 0.001],
                      material=textured(spec, "goal_mat", rng, base_rgb=[0.2, 0.75, 0.3], contrast=0.25),
                      contype=0, conaffinity=0)

    def _stick_top(self) -> np.ndarray:
        t, _, h = self.cfg.paddle_m
        side, length = self.cfg.stick_m
        return np.array([-t / 2 - side / 2, 0.0, h / 2 + length - 0.005])

    def grasp(self) -> Grasp:
        return Grasp(pose(R_TOP_GRASP, self._stick_top() - [0, 0, 0.012]), self.cfg.stick_m[0])

    def sample_layout(self, rng: np.random.Generator) -> Layout:
        c = self.cfg
        for _ in range(1000):
            box = self.centre + rng.uniform(-c.area_half_m, c.area_half_m, 2)
            ang = self.draw_yaw(rng)
            d = np.array([np.cos(ang), np.sin(ang)])
            goal = box + d * rng.uniform(*c.push_distance_m)
            tool = sample_positions(rng, self.centre, 0.13, 1, 0.0)[0]
            pre = box - d * 0.07
            far = min(np.linalg.norm(tool - p) for p in (box, goal, pre, (box + goal) / 2))
            if np.all(np.abs(goal - self.centre) <= c.area_half_m + 0.06) and far > 0.08:
                break
        _, _, h = c.paddle_m
        return Layout(object_start=planar_pose(tool[0], tool[1], h / 2 + 1e-4, self.draw_yaw(rng)),
                      bodies={"box": planar_pose(box[0], box[1], c.box_size_m / 2 + 1e-4,
                                                 rng.uniform(-0.3, 0.3) + ang),
                              "goal": planar_pose(goal[0], goal[1], 0.0, 0.0)},
                      info={"box_xy": box, "goal_xy": goal, "dir": d, "heading": ang},
                      keepout=np.stack([box, goal, tool]))

    def moves(self, layout: Layout) -> list[Move]:
        c, info = self.cfg, layout.info
        t, _, h = c.paddle_m
        d = np.append(info["dir"], 0.0)
        T0 = layout.object_start
        z_up, z_push = 0.09, h / 2 + 0.003
        up = T0.copy()
        up[2, 3] = z_up
        half = c.box_size_m / 2
        pre_xy = np.append(info["box_xy"], 0.0) - d * (half + t / 2 + 0.035)
        end_xy = np.append(info["goal_xy"], 0.0) - d * (half + t / 2 + 0.001)
        above = planar_pose(pre_xy[0], pre_xy[1], z_up, info["heading"])
        pre = planar_pose(pre_xy[0], pre_xy[1], z_push, info["heading"])
        end = planar_pose(end_xy[0], end_xy[1], z_push, info["heading"])
        back = end.copy()
        back[:3, 3] -= d * 0.03
        dist = float(np.linalg.norm(end_xy - pre_xy))
        d_lift, d_move, d_down = c.durations_s
        return [Move(Linear(T0, up), d_lift), Move(Linear(up, above), d_move, free=True),
                Move(Linear(above, pre), d_down), Move(Linear(pre, end), dist / c.push_speed_mps),
                Move(Linear(end, back), 0.4)]

    def _goal_dist(self, world) -> float:
        return float(np.linalg.norm(world.body_pose("box")[:2, 3] - self.layout.info["goal_xy"]))

    def success(self, world) -> bool:
        return self._goal_dist(world) <= self.cfg.pos_tol_m

    def metrics(self, world) -> dict[str, float]:
        return {"success": float(self.success(world)), "goal_dist_m": self._goal_dist(world)}
