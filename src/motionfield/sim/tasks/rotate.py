"""Pick, rotate and place (paper sec. 5.2 T1): bring a block onto a pad of its footprint, in the pad's yaw.

Success: the block's centre within ``pos_tol_m`` of the pad centre (xy), its yaw within ``yaw_tol_deg`` of the
pad's (modulo 180 deg: the block is symmetric), resting on the pad (bottom within ``height_tol_m``) and upright.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from motionfield.config import check
from motionfield.sim.hand import Move
from motionfield.sim.paths import Linear, pose, yaw_of
from motionfield.sim.scene import add_box, textured
from motionfield.sim.tasks import register_task
from motionfield.sim.tasks.base import (R_TOP_GRASP, Grasp, Layout, Task, closest_equivalent, planar_pose,
                                        sample_positions, tilt_deg, yaw_error)


@dataclass
class RotateConfig:
    """Attributes:
        block_size_m: block dimensions (x, y, z); held across y.
        pad_margin_m / pad_thickness_m: the pad is the block's footprint plus this margin on every side.
        area_half_m: start and pad positions are uniform in a square of this half side around the look-at point.
        min_distance_m: least distance between start and pad.
        min_yaw_change_deg: least yaw change (modulo 180 deg) from start to pad.
        lift_m: [low, high] lift height of the transfer.
        pos_tol_m, yaw_tol_deg, height_tol_m, tilt_tol_deg: success tolerances.
        durations_s: nominal durations (speed 1) of lift, transfer, place.
    """

    block_size_m: list[float] = field(default_factory=lambda: [0.09, 0.045, 0.03])
    pad_margin_m: float = 0.01
    pad_thickness_m: float = 0.004
    area_half_m: float = 0.1
    min_distance_m: float = 0.1
    min_yaw_change_deg: float = 30.0
    lift_m: list[float] = field(default_factory=lambda: [0.05, 0.09])
    pos_tol_m: float = 0.015
    yaw_tol_deg: float = 10.0
    height_tol_m: float = 0.01
    tilt_tol_deg: float = 10.0
    durations_s: list[float] = field(default_factory=lambda: [0.6, 1.4, 0.7])

    def __post_init__(self) -> None:
        check(len(self.block_size_m) == 3 and min(self.block_size_m) > 0.01, "sim.tasks.rotate.block_size_m",
              self.block_size_m, "must be 3 sizes > 1 cm")
        check(len(self.durations_s) == 3 and min(self.durations_s) > 0, "sim.tasks.rotate.durations_s",
              self.durations_s, "must be 3 positive durations (lift, transfer, place)")
        check(len(self.lift_m) == 2 and 0 < self.lift_m[0] <= self.lift_m[1], "sim.tasks.rotate.lift_m",
              self.lift_m, "must be [low, high] > 0")
        check(0 <= self.min_yaw_change_deg <= 90, "sim.tasks.rotate.min_yaw_change_deg", self.min_yaw_change_deg,
              "must be in [0, 90]")
        for k in ("pos_tol_m", "yaw_tol_deg", "height_tol_m", "tilt_tol_deg", "area_half_m", "pad_thickness_m"):
            check(getattr(self, k) > 0, f"sim.tasks.rotate.{k}", getattr(self, k), "must be > 0")


@register_task
class Rotate(Task):
    name = "rotate"
    config_cls = RotateConfig
    relevant = {"object": "object", "target": "pad"}

    def build(self, spec: mujoco.MjSpec, obj: mujoco.MjsBody, rng: np.random.Generator) -> None:
        c = self.cfg
        block = textured(spec, "block_mat", rng, base_rgb=[0.85, 0.35, 0.2])
        add_box(obj, c.block_size_m, material=block, density=400.0,
                friction=[0.8, 0.01, 0.001])
        pad = spec.worldbody.add_body(name="pad")
        size = [c.block_size_m[0] + 2 * c.pad_margin_m, c.block_size_m[1] + 2 * c.pad_margin_m, c.pad_thickness_m]
        add_box(pad, size, pos=[0, 0, c.pad_thickness_m / 2],
                material=textured(spec, "pad_mat", rng, base_rgb=[0.2, 0.55, 0.85], contrast=0.25))

    def grasp(self) -> Grasp:
        h = self.cfg.block_size_m[2]
        return Grasp(pose(R_TOP_GRASP, [0.0, 0.0, h / 2 - 0.01]), self.cfg.block_size_m[1])

    def sample_layout(self, rng: np.random.Generator) -> Layout:
        c = self.cfg
        start, goal = sample_positions(rng, self.centre, c.area_half_m, 2, c.min_distance_m)
        yaw0 = self.draw_yaw(rng)
        change = np.radians(rng.uniform(c.min_yaw_change_deg, 90.0)) * rng.choice([-1.0, 1.0])
        yaw_goal = yaw0 + change
        h = c.block_size_m[2]
        return Layout(object_start=planar_pose(start[0], start[1], h / 2 + 1e-4, yaw0),
                      bodies={"pad": planar_pose(goal[0], goal[1], 0.0, yaw_goal)},
                      info={"goal_xy": goal, "goal_yaw": yaw_goal, "lift": rng.uniform(*c.lift_m)},
                      keepout=np.stack([start, goal]))

    def moves(self, layout: Layout) -> list[Move]:
        c, info = self.cfg, layout.info
        T0 = layout.object_start
        up = T0.copy()
        up[2, 3] += info["lift"]
        yaw = closest_equivalent(info["goal_yaw"], yaw_of(T0[:3, :3]), np.pi)
        goal = planar_pose(*info["goal_xy"], c.pad_thickness_m + c.block_size_m[2] / 2 + 1e-3, yaw)
        above = goal.copy()
        above[2, 3] += 0.03
        d_lift, d_move, d_place = c.durations_s
        return [Move(Linear(T0, up), d_lift), Move(Linear(up, above), d_move, free=True),
                Move(Linear(above, goal), d_place)]

    def _errors(self, world) -> tuple[float, float, float, float]:
        c, info = self.cfg, self.layout.info
        T = world.body_pose(world.obj)
        dxy = float(np.linalg.norm(T[:2, 3] - info["goal_xy"]))
        dyaw = np.degrees(yaw_error(yaw_of(T[:3, :3]), info["goal_yaw"], np.pi))
        bottom = T[2, 3] - c.block_size_m[2] / 2 - c.pad_thickness_m
        return dxy, dyaw, bottom, tilt_deg(T[:3, :3])

    def success(self, world) -> bool:
        c = self.cfg
        dxy, dyaw, bottom, tilt = self._errors(world)
        return dxy <= c.pos_tol_m and dyaw <= c.yaw_tol_deg and bottom <= c.height_tol_m and tilt <= c.tilt_tol_deg

    def metrics(self, world) -> dict[str, float]:
        dxy, dyaw, bottom, tilt = self._errors(world)
        return {"success": float(self.success(world)), "goal_dist_m": dxy, "yaw_err_deg": dyaw,
                "height_above_pad_m": bottom, "tilt_deg": tilt}
