"""A compiled scene: physics with a mocap-welded holder, rendering of RGB / depth / segmentation through the
camera, the stereo sensor model, and ground-truth poses. Shared by the task envs and the waving recorder.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import mujoco
import numpy as np

from motionfield.geometry import depth_to_points, invert, make_T, so3_log
from motionfield.sim.camera import R_from_quat, camera_K, camera_T_wc, quat_from_R
from motionfield.sim.config import SimConfig
from motionfield.sim.scene import CAMERA, CAMERA_RIGHT, HOLDER, HOLDER_TARGET, OBJECT
from motionfield.sim.render import SceneRenderer
from motionfield.sim.sensor import DepthSensor

#: clean depth beyond this (m) is "nothing there" (MuJoCo returns the far plane) and reads 0.
FAR_M = 10.0

TargetFn = Callable[[float], np.ndarray]


@dataclass
class Observation:
    """One camera frame.

    Attributes:
        rgb: (H,W,3) uint8.
        depth: (H,W) float32 metres from the sensor model (0 = no measurement).
        depth_clean: (H,W) float32 metres, noiseless z-depth.
        masks: task-relevant object name -> (H,W) bool visible-pixel mask (the hand / gripper is never in it);
            always "object" (the held object) and "target" (what it acts on / is brought to).
        poses: object name -> (4,4) ground-truth ``T_co`` (object in the OpenCV camera frame).
        K: (3,3) intrinsics.
        T_bc: (4,4) camera pose in the robot base frame.
        T_bg: (4,4) actual holder (hand / gripper grip frame) pose in the base frame.
        time: simulation time (s).
    """

    rgb: np.ndarray
    depth: np.ndarray
    depth_clean: np.ndarray
    masks: dict[str, np.ndarray]
    poses: dict[str, np.ndarray]
    K: np.ndarray
    T_bc: np.ndarray
    T_bg: np.ndarray
    time: float


def _subtree(model: mujoco.MjModel, root: int) -> list[int]:
    out = [root]
    for b in range(model.nbody):
        p = b
        while p > 0 and p != root:
            p = int(model.body_parentid[p])
        if p == root and b != root:
            out.append(b)
    return out


class World:
    """Physics + rendering of one compiled scene (see ``scene.py`` for the named parts it expects).

    relevant: video object name -> body name (or a tuple of body names): the object's mask is the visible
    part of those bodies' subtrees, its pose the first body's.
    """

    def __init__(self, spec: mujoco.MjSpec, cfg: SimConfig, relevant: dict[str, str | tuple[str, ...]]):
        self.cfg = cfg
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.h, self.w = cfg.camera.height, cfg.camera.width
        self.renderer = SceneRenderer(m, self.h, self.w, shadows=cfg.shadows)
        self.cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA)
        self.cam_right = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA_RIGHT)
        mujoco.mj_forward(m, self.data)
        self.T_bc = camera_T_wc(self.data, self.cam)
        self.T_cb = invert(self.T_bc)
        self.K = camera_K(m, self.cam, self.w, self.h)
        self.sensor = DepthSensor(cfg.sensor, self.K, (self.h, self.w))

        self.holder = self.body_id(HOLDER)
        self.obj = self.body_id(OBJECT)
        self.mocap = int(m.body_mocapid[self.body_id(HOLDER_TARGET)])
        self.holder_qadr = int(m.jnt_qposadr[m.body_jntadr[self.holder]])
        self.holder_dadr = int(m.jnt_dofadr[m.body_jntadr[self.holder]])
        groups = {name: (body,) if isinstance(body, str) else tuple(body) for name, body in relevant.items()}
        self.relevant = {name: self.body_id(bodies[0]) for name, bodies in groups.items()}   # pose: first body
        self._labels = list(groups)
        self._label_geoms = np.zeros((len(groups), m.ngeom + 1), bool)   # [label, geom id + 1] -> in mask
        for i, bodies in enumerate(groups.values()):
            for body in bodies:
                for b in _subtree(m, self.body_id(body)):
                    self._label_geoms[i, 1 + np.flatnonzero(m.geom_bodyid == b)] = True
        self._geom_body = np.concatenate([[0], m.geom_bodyid]).astype(np.int64)   # geom id + 1 -> body
        self.time = 0.0
        self._clock = 0.0          # ideal time (sum of requested durations); physics stays within dt/2 of it
        self.rng = np.random.default_rng(0)
        self._prev: tuple[np.ndarray, np.ndarray, float] | None = None

    # ------------------------------------------------------------------------------------------ state
    def body_id(self, name: str) -> int:
        bid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)
        if bid < 0:
            raise KeyError(f"scene has no body {name!r}")
        return int(bid)

    def body_pose(self, body: int | str) -> np.ndarray:
        """World (= base) pose (4,4) of a body."""
        b = self.body_id(body) if isinstance(body, str) else body
        return make_T(self.data.xmat[b].reshape(3, 3).copy(), self.data.xpos[b].copy())

    def holder_pose(self) -> np.ndarray:
        """Actual pose (4,4) of the holder's grip frame in the base frame."""
        return self.body_pose(self.holder)

    def holder_target(self) -> np.ndarray:
        """Current mocap target (4,4) of the holder in the base frame."""
        return make_T(R_from_quat(self.data.mocap_quat[self.mocap]), self.data.mocap_pos[self.mocap].copy())

    def joint_qpos(self, name: str) -> float:
        return float(self.data.joint(name).qpos[0])

    def set_grasp(self, T_og: np.ndarray) -> None:
        """Hold the object with grip frame ``T_og`` (4,4, in the object frame): object pose in the holder."""
        T_go = invert(T_og)
        self.model.body_pos[self.obj] = T_go[:3, 3]
        self.model.body_quat[self.obj] = quat_from_R(T_go[:3, :3])

    def place(self, bodies: dict[str, np.ndarray], joints: dict[str, float]) -> None:
        """Move static bodies / teleport free bodies to poses (4,4), set joint positions."""
        m, d = self.model, self.data
        for name, T in bodies.items():
            b = self.body_id(name)
            q = quat_from_R(T[:3, :3])
            if m.body_jntnum[b] > 0 and m.jnt_type[m.body_jntadr[b]] == mujoco.mjtJoint.mjJNT_FREE:
                adr = int(m.jnt_qposadr[m.body_jntadr[b]])
                d.qpos[adr:adr + 3] = T[:3, 3]
                d.qpos[adr + 3:adr + 7] = q
            else:
                m.body_pos[b] = T[:3, 3]
                m.body_quat[b] = q
        for name, value in joints.items():
            d.joint(name).qpos[0] = value

    def reset(self, T_bg: np.ndarray, seed: int, bodies: dict[str, np.ndarray] | None = None,
              joints: dict[str, float] | None = None) -> None:
        """Zero the state, place bodies, put the holder and its target at ``T_bg`` (4,4); seed the sensor."""
        mujoco.mj_resetData(self.model, self.data)
        self.place(bodies or {}, joints or {})
        q = quat_from_R(T_bg[:3, :3])
        self.data.qpos[self.holder_qadr:self.holder_qadr + 3] = T_bg[:3, 3]
        self.data.qpos[self.holder_qadr + 3:self.holder_qadr + 7] = q
        self.data.mocap_pos[self.mocap] = T_bg[:3, 3]
        self.data.mocap_quat[self.mocap] = q
        mujoco.mj_forward(self.model, self.data)
        self.time = 0.0
        self._clock = 0.0
        self.rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5E4507]))
        self._prev = None

    def forward(self) -> None:
        """Recompute derived quantities after the model or state was edited (``mj_forward``)."""
        mujoco.mj_forward(self.model, self.data)

    def advance(self, target: TargetFn, duration: float,
                on_substep: Callable[[], None] | None = None) -> None:
        """Step physics for ``duration`` s; before each step the mocap target is ``target(t)`` (4,4), t the
        time since the start of this call (end of the step). The number of steps keeps the simulation time
        within half a step of the sum of the requested durations (frames at 1/fps stay on the clock)."""
        dt = self.model.opt.timestep
        self._clock += duration
        n = max(1, int(round((self._clock - self.time) / dt)))
        for k in range(1, n + 1):
            T = target(k * dt)
            self.data.mocap_pos[self.mocap] = T[:3, 3]
            self.data.mocap_quat[self.mocap] = quat_from_R(T[:3, :3])
            mujoco.mj_step(self.model, self.data)
            if on_substep is not None:
                on_substep()
        self.time += n * dt

    # ------------------------------------------------------------------------------------------ render
    def render(self) -> Observation:
        """RGB, sensor and clean depth, masks and ground-truth poses at the current state."""
        r = self.renderer
        rgb = r.rgb(self.data, self.cam)
        seg, depth = r.seg_depth(self.data, self.cam)
        depth = np.where(depth < FAR_M, depth, 0.0).astype(np.float32)
        depth_right = None
        if self.sensor.needs_right_view:
            _, depth_right = r.seg_depth(self.data, self.cam_right, with_seg=False)
            depth_right = np.where(depth_right < FAR_M, depth_right, 0.0).astype(np.float32)
        geom1 = seg + 1                                                    # 0 = no geom
        masks = {name: self._label_geoms[i][geom1] for i, name in enumerate(self._labels)}
        velocity = self._pixel_velocity(depth, geom1)
        sensed = self.sensor(depth, self.rng, depth_right=depth_right, velocity=velocity)
        poses = {name: self.T_cb @ self.body_pose(b) for name, b in self.relevant.items()}
        return Observation(rgb=rgb, depth=sensed, depth_clean=depth, masks=masks, poses=poses, K=self.K.copy(),
                           T_bc=self.T_bc.copy(), T_bg=self.holder_pose(), time=self.time)

    def _pixel_velocity(self, depth: np.ndarray, geom1: np.ndarray) -> np.ndarray | None:
        """(H,W,3) camera-frame velocity (m/s) of the surface at each pixel, by finite differences of body poses
        since the previous render (None on the first frame after a reset)."""
        xpos, xmat = self.data.xpos.copy(), self.data.xmat.reshape(-1, 3, 3).copy()
        prev, self._prev = self._prev, (xpos, xmat, self.time)
        if prev is None or self.time <= prev[2]:
            return None
        dt = self.time - prev[2]
        v = (xpos - prev[0]) / dt                                        # (nbody,3) world
        w = so3_log(xmat @ np.swapaxes(prev[1], -1, -2)) / dt             # (nbody,3) world angular velocity
        body = self._geom_body[geom1]                                    # (H,W)
        P = depth_to_points(depth, self.K) @ self.T_bc[:3, :3].T + self.T_bc[:3, 3]   # world points
        vel_w = v[body] + np.cross(w[body], P - xpos[body])
        vel_w[body == 0] = 0.0
        return vel_w @ self.T_bc[:3, :3]                                 # R_cb v = (v^T R_bc)

    def close(self) -> None:
        self.renderer.close()
