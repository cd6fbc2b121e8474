"""Insertion (paper sec. 5.2 T5): pick a square peg, turn it to the slot's yaw and insert it, 2.5 mm clearance.

The slot is a fixed block with a square through-hole ``clearance_m`` wider than the peg (1.25 mm per side);
peg and walls collide, so a misaligned peg stops on the rim. Success: the peg's bottom at least
``min_depth_m`` below the slot's top face with its axis within ``max_offset_m`` of the hole's axis.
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
class InsertConfig:
    """Attributes:
        peg_m: peg (side, length); the peg stands upright at the start.
        clearance_m: hole side minus peg side (paper: 2.5 mm).
        slot_m: slot block (outer side, height).
        insert_depth_m: how deep the demonstrator inserts; min_depth_m: success threshold.
        max_offset_m / max_tilt_deg: success: peg axis near the hole axis, peg upright.
        area_half_m / min_distance_m: peg and slot positions around the look-at point, pairwise distance.
        min_yaw_change_deg: least yaw change (modulo 90 deg) the peg needs.
        insert_speed_mps: nominal insertion speed (speed 1).
        durations_s: nominal durations of lift, transfer, align.
    """

    peg_m: list[float] = field(default_factory=lambda: [0.02, 0.08])
    clearance_m: float = 0.0025
    slot_m: list[float] = field(default_factory=lambda: [0.08, 0.04])
    insert_depth_m: float = 0.03
    min_depth_m: float = 0.02
    max_offset_m: float = 0.004
    max_tilt_deg: float = 6.0
    area_half_m: float = 0.1
    min_distance_m: float = 0.12
    min_yaw_change_deg: float = 15.0
    insert_speed_mps: float = 0.05
    durations_s: list[float] = field(default_factory=lambda: [0.6, 1.3, 0.6])

    def __post_init__(self) -> None:
        k = "sim.tasks.insert."
        check(len(self.peg_m) == 2 and self.peg_m[0] > 0.005 and self.peg_m[1] > 2 * self.peg_m[0], k + "peg_m",
              self.peg_m, "must be (side > 5 mm, length > 2 sides)")
        check(self.clearance_m > 0, k + "clearance_m", self.clearance_m, "must be > 0")
        check(len(self.slot_m) == 2 and self.slot_m[0] > self.peg_m[0] + self.clearance_m + 0.01,
              k + "slot_m", self.slot_m, "outer side must exceed the hole by > 1 cm")
        check(0 < self.min_depth_m <= self.insert_depth_m < self.slot_m[1], k + "insert_depth_m",
              (self.min_depth_m, self.insert_depth_m), "need 0 < min_depth_m <= insert_depth_m < slot height")
        check(self.peg_m[1] - self.insert_depth_m > 0.035, k + "insert_depth_m", self.insert_depth_m,
              "must leave > 3.5 cm of the peg above the slot (the grasp is there)")
        check(0 <= self.min_yaw_change_deg <= 45, k + "min_yaw_change_deg", self.min_yaw_change_deg,
              "must be in [0, 45]")
        check(self.insert_speed_mps > 0 and self.max_offset_m > 0 and self.max_tilt_deg > 0,
              k + "insert_speed_mps/max_offset_m/max_tilt_deg",
              (self.insert_speed_mps, self.max_offset_m, self.max_tilt_deg), "must be > 0")
        check(len(self.durations_s) == 3 and min(self.durations_s) > 0, k + "durations_s", self.durations_s,
              "must be 3 positive durations (lift, transfer, align)")


@register_task
class Insert(Task):
    name = "insert"
    config_cls = InsertConfig
    relevant = {"object": "object", "target": "slot"}

    def build(self, spec: mujoco.MjSpec, obj: mujoco.MjsBody, rng: np.random.Generator) -> None:
        c = self.cfg
        side, length = c.peg_m
        peg = textured(spec, "peg_mat", rng, base_rgb=[0.8, 0.25, 0.45])
        add_box(obj, [side, side, length], material=peg, density=600.0,
                friction=[0.4, 0.005, 0.0001])
        slot = spec.worldbody.add_body(name="slot")
        outer, h = c.slot_m
        hole = side + c.clearance_m
        wall = (outer - hole) / 2
        mat = textured(spec, "slot_mat", rng, base_rgb=[0.35, 0.4, 0.75], contrast=0.25)
        kw = dict(material=mat, friction=[0.4, 0.005, 0.0001])
        off = hole / 2 + wall / 2
        add_box(slot, [outer, wall, h], pos=[0, off, h / 2], **kw)
        add_box(slot, [outer, wall, h], pos=[0, -off, h / 2], **kw)
        add_box(slot, [wall, hole, h], pos=[off, 0, h / 2], **kw)
        add_box(slot, [wall, hole, h], pos=[-off, 0, h / 2], **kw)

    def grasp(self) -> Grasp:
        return Grasp(pose(R_TOP_GRASP, [0.0, 0.0, self.cfg.peg_m[1] / 2 - 0.012]), self.cfg.peg_m[0])

    def sample_layout(self, rng: np.random.Generator) -> Layout:
        c = self.cfg
        peg, slot = sample_positions(rng, self.centre, c.area_half_m, 2, c.min_distance_m)
        slot_yaw = self.draw_yaw(rng)
        change = np.radians(rng.uniform(c.min_yaw_change_deg, 45.0)) * rng.choice([-1.0, 1.0])
        return Layout(object_start=planar_pose(peg[0], peg[1], c.peg_m[1] / 2 + 1e-4, slot_yaw + change),
                      bodies={"slot": planar_pose(slot[0], slot[1], 0.0, slot_yaw)},
                      info={"slot_xy": slot, "slot_yaw": slot_yaw}, keepout=np.stack([peg, slot]))

    def moves(self, layout: Layout) -> list[Move]:
        c, info = self.cfg, layout.info
        T0 = layout.object_start
        half = c.peg_m[1] / 2
        top = c.slot_m[1]
        yaw = closest_equivalent(info["slot_yaw"], yaw_of(T0[:3, :3]), np.pi / 2)
        up = T0.copy()
        up[2, 3] = top + half + 0.03
        sx, sy = info["slot_xy"]
        above = planar_pose(sx, sy, top + half + 0.03, yaw)
        entry = planar_pose(sx, sy, top + half + 0.008, yaw)
        inserted = planar_pose(sx, sy, top + half - c.insert_depth_m, yaw)
        d_lift, d_move, d_align = c.durations_s
        return [Move(Linear(T0, up), d_lift), Move(Linear(up, above), d_move, free=True),
                Move(Linear(above, entry), d_align, aim=True),
                Move(Linear(entry, inserted), (c.insert_depth_m + 0.008) / c.insert_speed_mps)]

    def _state(self, world) -> tuple[float, float, float, float]:
        """Insertion depth (m), axis offset (m), tilt (deg) and yaw off the hole's (deg, modulo 90)."""
        c, info = self.cfg, self.layout.info
        T = world.body_pose(world.obj)
        depth = c.slot_m[1] - (T[2, 3] - c.peg_m[1] / 2)
        offset = float(np.linalg.norm(T[:2, 3] - info["slot_xy"]))
        yaw = np.degrees(yaw_error(yaw_of(T[:3, :3]), info["slot_yaw"], np.pi / 2))
        return depth, offset, tilt_deg(T[:3, :3]), float(yaw)

    def success(self, world) -> bool:
        depth, offset, tilt, _ = self._state(world)
        c = self.cfg
        return depth >= c.min_depth_m and offset <= c.max_offset_m and tilt <= c.max_tilt_deg

    def metrics(self, world) -> dict[str, float]:
        """The success figures and the peg's yaw off the hole's (deg, modulo 90): a peg turned more than a few
        degrees (~8 at the default sizes) does not fit the hole's clearance and rests on the rim."""
        depth, offset, tilt, yaw = self._state(world)
        return {"success": float(self.success(world)), "insert_depth_m": depth, "axis_offset_m": offset,
                "tilt_deg": tilt, "yaw_err_deg": yaw}
