"""Tool use II, wrench (paper sec. 5.2 T4): tighten a hinged hex nut by a full round with an open-end wrench.

The nut turns about a fixed vertical bolt (hinge with friction), only through contact with the wrench's jaws, so
the motion is kinematically constrained: a wrench path off the circle around the bolt pushes against it.
Success: the nut turned clockwise (seen from above) by at least ``min_turn_deg``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from motionfield.config import check
from motionfield.sim.hand import Move
from motionfield.sim.paths import Linear, Screw, pose, rot_z, yaw_of
from motionfield.sim.scene import GEOM, add_box, textured
from motionfield.sim.tasks import register_task
from motionfield.sim.tasks.base import R_TOP_GRASP, Grasp, Layout, Task, closest_equivalent, planar_pose

NUT_JOINT = "nut_hinge"


@dataclass
class WrenchConfig:
    """Attributes:
        nut_flat_m / nut_height_m: hex nut size across flats and height.
        plate_m: square base plate (side, thickness) the bolt stands on.
        clearance_m: jaw gap minus the nut's width across flats.
        handle_m: handle (length from the nut axis, width, thickness).
        nut_friction_nm / nut_damping: hinge friction loss (N m) and damping (N m s/rad).
        turn_deg: the demonstrator's turn (clockwise); min_turn_deg: success threshold.
        area_half_m: nut position uniform in a square of this half side around the look-at point.
        start_height_m: [low, high] height of the held wrench at t = 0 (grasp given, in the air).
        turn_speed_dps: nominal turning speed (speed 1).
        durations_s: nominal durations of approach and engage.
        lift: the demonstrator lifts the wrench off the nut after the turn (``False``: the demo ends engaged).
            The default turn ends 10 deg from where it began and the layout draws that angle at random, so the
            lift passes nearly the approach's poses (10 deg apart) the other way round: a policy of one frame
            sees "lower and turn" and "lift" at almost the same pose. Measured: dropping the lift does not help.
    """

    nut_flat_m: float = 0.03
    nut_height_m: float = 0.016
    plate_m: list[float] = field(default_factory=lambda: [0.09, 0.01])
    clearance_m: float = 0.002
    handle_m: list[float] = field(default_factory=lambda: [0.13, 0.016, 0.007])
    nut_friction_nm: float = 0.02
    nut_damping: float = 0.002
    turn_deg: float = 370.0
    min_turn_deg: float = 340.0
    area_half_m: float = 0.05
    start_height_m: list[float] = field(default_factory=lambda: [0.05, 0.09])
    turn_speed_dps: float = 170.0
    durations_s: list[float] = field(default_factory=lambda: [1.2, 0.5])
    lift: bool = True

    def __post_init__(self) -> None:
        k = "sim.tasks.wrench."
        check(self.nut_flat_m > 0.005 and self.nut_height_m > 0.003, k + "nut_flat_m/nut_height_m",
              (self.nut_flat_m, self.nut_height_m), "must be > 5 mm / 3 mm")
        check(self.clearance_m >= 0, k + "clearance_m", self.clearance_m, "must be >= 0")
        check(len(self.handle_m) == 3 and self.handle_m[0] > self.nut_flat_m, k + "handle_m", self.handle_m,
              "must be (length > nut_flat_m, width, thickness)")
        check(len(self.plate_m) == 2 and min(self.plate_m) > 0, k + "plate_m", self.plate_m, "must be 2 sizes")
        check(0 < self.min_turn_deg <= self.turn_deg, k + "min_turn_deg", self.min_turn_deg,
              "must be in (0, turn_deg]")
        check(self.turn_speed_dps > 0, k + "turn_speed_dps", self.turn_speed_dps, "must be > 0")
        check(len(self.start_height_m) == 2 and 0.02 <= self.start_height_m[0] <= self.start_height_m[1],
              k + "start_height_m", self.start_height_m, "must be [low, high] >= 2 cm")
        check(len(self.durations_s) == 2 and min(self.durations_s) > 0, k + "durations_s", self.durations_s,
              "must be 2 positive durations (approach, engage)")


@register_task
class Wrench(Task):
    name = "wrench"
    config_cls = WrenchConfig
    relevant = {"object": "object", "target": "nut"}

    @property
    def _nut_z(self) -> float:
        return self.cfg.plate_m[1] + self.cfg.nut_height_m / 2 + 0.001

    def build(self, spec: mujoco.MjSpec, obj: mujoco.MjsBody, rng: np.random.Generator) -> None:
        c = self.cfg
        F, side = c.nut_flat_m, c.nut_flat_m / np.sqrt(3.0)
        # Wrench: object origin on the nut axis at the jaws' mid-height; handle along +x; jaws open towards -x.
        steel = textured(spec, "wrench_mat", rng, base_rgb=[0.55, 0.57, 0.62], contrast=0.3)
        L, hw, ht = c.handle_m
        gap = F + c.clearance_m
        jaw_w = 0.007
        jaw_kw = dict(material=steel, density=7800.0, friction=[0.8, 0.01, 0.001])
        for sign in (1.0, -1.0):
            add_box(obj, [2 * side + 0.012, jaw_w, ht + 0.003],
                    pos=[0.006 - 0.2 * side, sign * (gap / 2 + jaw_w / 2), 0], **jaw_kw)
        back = side + 0.004
        add_box(obj, [0.01, gap + 2 * jaw_w, ht + 0.003], pos=[back + 0.005, 0, 0], **jaw_kw)
        add_box(obj, [L - back - 0.005, hw, ht], pos=[(L + back + 0.005) / 2, 0, 0], **jaw_kw)

        base = spec.worldbody.add_body(name="nut_base")
        ps, pt = c.plate_m
        plate = textured(spec, "plate_mat", rng, base_rgb=[0.4, 0.4, 0.42])
        add_box(base, [ps, ps, pt], pos=[0, 0, pt / 2], material=plate)
        base.add_geom(type=GEOM.mjGEOM_CYLINDER, size=[F * 0.3, c.nut_height_m + 0.012, 0],
                      pos=[0, 0, pt + c.nut_height_m / 2 + 0.006], rgba=[0.7, 0.7, 0.72, 1.0],
                      contype=0, conaffinity=0)
        nut = base.add_body(name="nut", pos=[0, 0, self._nut_z])
        nut.add_joint(name=NUT_JOINT, type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1],
                      frictionloss=c.nut_friction_nm, damping=c.nut_damping, armature=1e-4)
        mat = textured(spec, "nut_mat", rng, base_rgb=[0.85, 0.7, 0.25], contrast=0.3)
        for k in range(3):   # hexagon = union of 3 rectangles F x side at 0, 60, 120 deg (flats normal to y at 0)
            add_box(nut, [side, F, c.nut_height_m], R=rot_z(np.pi / 3 * k), material=mat, density=7800.0,
                    friction=[0.8, 0.01, 0.001])
        spec.add_exclude(bodyname1="nut_base", bodyname2="nut")

    def grasp(self) -> Grasp:
        return Grasp(pose(R_TOP_GRASP, [self.cfg.handle_m[0] - 0.025, 0.0, 0.0]), self.cfg.handle_m[1])

    def sample_layout(self, rng: np.random.Generator) -> Layout:
        c = self.cfg
        nut = self.centre + rng.uniform(-c.area_half_m, c.area_half_m, 2)
        # the wrench starts 12 cm from the nut on the side away from the camera (yaw 0 = the camera's side would
        # put it below the view's near edge): the approach direction is the drawn layout yaw + 180 deg
        ang = self.draw_yaw(rng) + np.pi
        p0 = nut + 0.12 * np.array([np.cos(ang), np.sin(ang)])
        T0 = planar_pose(p0[0], p0[1], rng.uniform(*c.start_height_m), ang + rng.uniform(-0.8, 0.8))
        theta0 = rng.uniform(-np.pi / 3, np.pi / 3)
        return Layout(object_start=T0, bodies={"nut_base": planar_pose(nut[0], nut[1], 0.0, 0.0)},
                      joints={NUT_JOINT: theta0}, info={"nut_xy": nut, "theta0": theta0},
                      keepout=np.stack([nut, p0]))

    def moves(self, layout: Layout) -> list[Move]:
        c, info = self.cfg, layout.info
        T0 = layout.object_start
        # prongs are parallel to the nut's flats when the wrench yaw equals the nut angle modulo 60 deg
        yaw = closest_equivalent(info["theta0"], yaw_of(T0[:3, :3]), np.pi / 3)
        engaged = planar_pose(info["nut_xy"][0], info["nut_xy"][1], self._nut_z, yaw)
        above = engaged.copy()
        above[2, 3] += 0.035
        turn = -np.radians(c.turn_deg)
        screw = Screw(engaged, np.append(info["nut_xy"], 0.0), np.array([0.0, 0.0, 1.0]), turn)
        done = screw.T1
        lift = done.copy()
        lift[2, 3] += 0.035
        d_move, d_down = c.durations_s
        moves = [Move(Linear(T0, above), d_move, free=True), Move(Linear(above, engaged), d_down),
                 Move(screw, c.turn_deg / c.turn_speed_dps)]
        return moves + [Move(Linear(done, lift), d_down)] if c.lift else moves

    def turned_deg(self, world) -> float:
        """Clockwise turn of the nut since the episode start (deg)."""
        return float(np.degrees(self.layout.info["theta0"] - world.joint_qpos(NUT_JOINT)))

    def success(self, world) -> bool:
        return self.turned_deg(world) >= self.cfg.min_turn_deg

    def metrics(self, world) -> dict[str, float]:
        return {"success": float(self.success(world)), "turned_deg": self.turned_deg(world)}
