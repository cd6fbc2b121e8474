"""The robot: a parallel-jaw gripper holding the object, driven by SE(3) targets in its base frame.

The gripper is a free body welded to a mocap target (``scene.add_holder``); its palm and jaws collide with the
world, the held object is a rigid child body, so pushing, turning and inserting happen through contacts while
the weld's compliance lets the gripper lag behind a target it cannot reach. Grip frame as in ``hand.py``:
+z approach, +y closing direction.
"""
from __future__ import annotations

import mujoco
import numpy as np

from motionfield.geometry import invert, twist_exp, twist_log

ALU_RGBA = (0.62, 0.64, 0.68, 1.0)
DARK_RGBA = (0.12, 0.12, 0.14, 1.0)
PAD_RGBA = (0.05, 0.05, 0.05, 1.0)


def build_gripper(body: mujoco.MjsBody, grasp_width: float, rng: np.random.Generator) -> None:
    """Add a parallel-jaw gripper (palm, two jaws with pads, wrist flange, arm link) to ``body`` (grip frame).

    ``grasp_width`` (m): the object's width along y; the jaws touch it there. ``rng`` is unused (the robot
    looks the same in every episode) and kept for the same signature as ``hand.build_hand``.
    """
    del rng
    half = grasp_width / 2.0
    jaw_t = 0.008
    solid = dict(contype=1, conaffinity=1, group=2, friction=[1.0, 0.02, 0.001])
    span = half + jaw_t + 0.012
    # Jaws span z in [-0.030, +0.008] of the grip frame: fingertips 8 mm past the grasp centre, so a grasp
    # 8 mm above the table clears it.
    body.add_geom(name="gripper_palm", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.022, span, 0.012],
                  pos=[0.0, 0.0, -0.042], rgba=list(DARK_RGBA), **solid)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        y = sign * (half + jaw_t / 2.0)
        body.add_geom(name=f"gripper_jaw_{side}", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.011, jaw_t / 2, 0.019],
                      pos=[0.0, y, -0.011], rgba=list(ALU_RGBA), **solid)
        body.add_geom(name=f"gripper_rail_{side}", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.016, 0.005, 0.006],
                      pos=[0.0, sign * (half + jaw_t + 0.004), -0.036], rgba=list(ALU_RGBA), **solid)
    visual = dict(contype=0, conaffinity=0, group=2)
    body.add_geom(name="gripper_flange", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.032, 0.008, 0],
                  pos=[0.0, 0.0, -0.062], rgba=list(ALU_RGBA), **visual)
    body.add_geom(name="gripper_link", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.024, 0.08, 0],
                  pos=[0.0, 0.0, -0.15], rgba=[0.85, 0.85, 0.87, 1.0], **visual)


def screw_motion(T_from: np.ndarray, T_to: np.ndarray, max_step_m: float, max_step_rad: float) -> np.ndarray:
    """The commanded motion as a twist ``xi`` (6,) in the base frame, with ``exp(xi) T_from = T_to``, shortened
    so that the gripper origin moves at most ``max_step_m`` and turns at most ``max_step_rad``.

    Interpolating ``exp(s xi) T_from`` for s in [0, 1] moves the gripper along the screw of the motion (a turn
    about a nut's axis stays on the circle), as the object motion ``T_a = T_bc T_o T_bc^-1`` describes it.
    """
    xi = twist_log(T_to @ invert(T_from))
    dp = float(np.linalg.norm(T_to[:3, 3] - T_from[:3, 3]))
    ang = float(np.linalg.norm(xi[3:]))
    k = min(1.0, max_step_m / dp if dp > 0 else 1.0, max_step_rad / ang if ang > 0 else 1.0)
    return xi * k


def along_screw(T_from: np.ndarray, xi: np.ndarray, s: float) -> np.ndarray:
    """Pose (4,4) after the fraction s of the base-frame twist ``xi`` applied to ``T_from``."""
    return twist_exp(s * xi) @ T_from
