"""The waving test set (paper sec. 5.1): the robot gripper holds a random object and waves it in front of the
camera with diverse motions; the ground-truth object SE(3) per frame comes from the simulator (the paper reads it
from the robot's gripper pose).

Objects: MuJoCo primitives (``SHAPES``) or meshes of unseen shapes from mesh folders (read with
``motionfield.simgen.objects.load_mesh_folder``). Motions: min-jerk moves between random waypoints in front of
the camera; each move translates, rotates, or both, at a log-uniform speed (slow to fast), with holds between.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import mujoco
import numpy as np

from motionfield.geometry import invert, so3_exp, so3_log
from motionfield.sim.config import SimConfig, WavingConfig
from motionfield.sim.camera import quat_from_R
from motionfield.sim.paths import Hold, Linear, Plan, Timed, pose, rot_z
from motionfield.sim.robot import build_gripper
from motionfield.sim.scene import GEOM, add_holder, base_spec, textured
from motionfield.sim.tasks.base import R_TOP_GRASP
from motionfield.sim.world import Observation, World

ShapeBuilder = Callable[[mujoco.MjSpec, mujoco.MjsBody, np.random.Generator, float], np.ndarray]


def _solid(**kw) -> dict:
    return dict(contype=0, conaffinity=0, mass=0.1, **kw)


def _box(spec, body, rng, size):
    dims = np.sort(rng.uniform(0.3, 1.0, 3))[::-1] * size
    body.add_geom(type=GEOM.mjGEOM_BOX, size=list(dims / 2), **_solid(material=textured(spec, "obj_mat", rng)))
    return dims


def _cylinder(spec, body, rng, size):
    r, h = rng.uniform(0.15, 0.5) * size, rng.uniform(0.4, 1.0) * size
    body.add_geom(type=GEOM.mjGEOM_CYLINDER, size=[r, h / 2, 0],
                  **_solid(material=textured(spec, "obj_mat", rng, cube=True)))
    return np.array([2 * r, 2 * r, h])


def _capsule(spec, body, rng, size):
    r = rng.uniform(0.12, 0.3) * size
    h = max(size - 2 * r, 0.2 * size)
    body.add_geom(type=GEOM.mjGEOM_CAPSULE, size=[r, h / 2, 0],
                  **_solid(material=textured(spec, "obj_mat", rng, cube=True)))
    return np.array([2 * r, 2 * r, h + 2 * r])


def _ellipsoid(spec, body, rng, size):
    radii = np.sort(rng.uniform(0.25, 0.5, 3))[::-1] * size
    radii = radii[[1, 2, 0]]            # long axis along z, narrow along y (between the jaws)
    body.add_geom(type=GEOM.mjGEOM_ELLIPSOID, size=list(radii),
                  **_solid(material=textured(spec, "obj_mat", rng, cube=True)))
    return 2 * radii


def _sphere(spec, body, rng, size):
    r = rng.uniform(0.3, 0.5) * size
    body.add_geom(type=GEOM.mjGEOM_SPHERE, size=[r, 0, 0], **_solid(material=textured(spec, "obj_mat", rng,
                                                                                       cube=True)))
    return np.full(3, 2 * r)


def _composite(spec, body, rng, size):
    """Two or three boxes / cylinders glued into an L, T or cross shape (asymmetric silhouettes)."""
    mat = textured(spec, "obj_mat", rng)
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    n = int(rng.integers(2, 4))
    for i in range(n):
        dims = np.array([rng.uniform(0.2, 0.35), rng.uniform(0.2, 0.35), rng.uniform(0.5, 1.0)]) * size
        R = np.eye(3) if i == 0 else so3_exp(np.array([0.0, 1.0, 0.0]) * rng.choice([np.pi / 2, np.pi / 4]))
        off = np.zeros(3) if i == 0 else np.array([0.0, 0.0, rng.uniform(-0.4, 0.4) * dims[2]])
        body.add_geom(type=GEOM.mjGEOM_BOX, size=list(dims / 2), pos=list(off), quat=quat_from_R(R),
                      **_solid(material=mat))
        half = np.abs(R) @ (dims / 2)
        lo, hi = np.minimum(lo, off - half), np.maximum(hi, off + half)
    return hi - lo


#: primitive shape families: builder(spec, object body, rng, largest size m) -> (3,) bounding box extents (m)
SHAPES: dict[str, ShapeBuilder] = {"box": _box, "cylinder": _cylinder, "capsule": _capsule,
                                   "ellipsoid": _ellipsoid, "sphere": _sphere, "composite": _composite}


def _mesh(spec, body, rng, shape) -> np.ndarray:
    """Add a mesh (``simgen.objects.Shape``) as the held object; returns its extents (m)."""
    v = np.asarray(shape.vertices_m, np.float64)
    mesh = spec.add_mesh(name="obj_mesh", uservert=v.reshape(-1).tolist(),
                         userface=np.asarray(shape.faces, np.int64).reshape(-1).tolist())
    mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_CONVEX
    body.add_geom(type=GEOM.mjGEOM_MESH, meshname="obj_mesh",
                  **_solid(material=textured(spec, "obj_mat", rng, cube=True)))
    return np.ptp(v, axis=0)


@dataclass
class WaveObject:
    """What the gripper holds: shape family, bounding box extents (3,) m, grasp ``T_og`` (4,4), jaw width."""

    family: str
    extents: np.ndarray
    T_og: np.ndarray
    width: float


def top_grasp(extents: np.ndarray) -> tuple[np.ndarray, float]:
    """Grasp at the top (+z) of a bounding box, closing across its narrower horizontal side -> (T_og, width)."""
    ex, ey, ez = extents
    R = R_TOP_GRASP if ey <= ex else rot_z(np.pi / 2) @ R_TOP_GRASP
    depth = min(0.012, 0.3 * ez)
    return pose(R, [0.0, 0.0, ez / 2 - depth]), float(min(ex, ey))


class WavingScene:
    """One waving video's world: a random object in the gripper, the table and the camera."""

    def __init__(self, sim_cfg: SimConfig, cfg: WavingConfig, rng: np.random.Generator, mesh_families=()):
        self.sim_cfg, self.cfg = sim_cfg, cfg
        spec = base_spec(sim_cfg, rng)
        size = float(rng.uniform(*cfg.size_m))
        holder, obj = add_holder(spec, sim_cfg.physics)
        if mesh_families and rng.random() < cfg.mesh_prob:
            fam = mesh_families[int(rng.integers(len(mesh_families)))]
            family = fam.name
            extents = _mesh(spec, obj, rng, fam.sample(rng, (size, size)))
        else:
            family = cfg.shapes[int(rng.integers(len(cfg.shapes)))]
            extents = SHAPES[family](spec, obj, rng, size)
        T_og, width = top_grasp(extents)
        build_gripper(holder, width, rng)
        for g in holder.geoms:          # waving happens in free space: nothing to touch
            g.contype, g.conaffinity = 0, 0
        self.object = WaveObject(family, np.asarray(extents), T_og, width)
        self.world = World(spec, sim_cfg, {"object": "object"})
        self.world.set_grasp(T_og)

    def close(self) -> None:
        self.world.close()


def wave_plan(rng: np.random.Generator, cfg: WavingConfig, T_bc: np.ndarray, K: np.ndarray, hw: tuple[int, int],
              extents: np.ndarray, T_og: np.ndarray) -> tuple[Plan, list[str]]:
    """Object path (world poses) of one waving video and the kind of each move.

    Waypoints: object centre at a camera depth in ``distance_m`` and a pixel in the central 60% of the image,
    at least its half size above the table; gripper approach axis within ``max_tilt_deg`` of a mean direction
    between straight down and towards the camera, random roll. Moves: ``translate``, ``rotate`` or ``both``.
    """
    h, w = hw
    radius = 0.5 * float(np.linalg.norm(extents))
    mean = np.array([0.0, 0.0, -0.8]) - 0.6 * T_bc[:3, 2]       # between straight down and towards the camera
    mean /= np.linalg.norm(mean)

    def waypoint_pos() -> np.ndarray:
        for _ in range(500):
            z = rng.uniform(*cfg.distance_m)
            u, v = rng.uniform(0.2 * w, 0.8 * w), rng.uniform(0.2 * h, 0.8 * h)
            p_c = np.array([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z])
            p = T_bc[:3, :3] @ p_c + T_bc[:3, 3]
            if p[2] >= radius + 0.03:
                return p
        raise ValueError("waving: no waypoint above the table in view; check waving.distance_m / sim.camera")

    def orientation() -> np.ndarray:
        tilt = np.radians(rng.uniform(0.0, cfg.max_tilt_deg))
        axis = np.cross(mean, rng.normal(size=3))
        axis /= np.linalg.norm(axis)
        approach = so3_exp(axis * tilt) @ mean                    # grip z in the world
        x = np.cross(approach, rng.normal(size=3))
        x /= np.linalg.norm(x)
        R_wg = np.stack([x, np.cross(approach, x), approach], axis=1)
        return R_wg @ invert(T_og)[:3, :3]                       # object orientation R_wo

    def lo_hi_log(r) -> float:
        return float(np.exp(rng.uniform(np.log(r[0]), np.log(r[1]))))

    T = pose(orientation(), waypoint_pos())
    pieces, kinds, total = [], [], 0.0
    while total < cfg.duration_s:
        kind = ["translate", "rotate", "both"][int(rng.integers(3))]
        p = waypoint_pos() if kind != "rotate" else T[:3, 3]
        R = orientation() if kind != "translate" else T[:3, :3]
        T1 = pose(R, p)
        dist = float(np.linalg.norm(T1[:3, 3] - T[:3, 3]))
        ang = float(np.degrees(np.linalg.norm(so3_log(T[:3, :3].T @ T1[:3, :3]))))
        # slow or fast; a single move never takes more than half the video
        dur = min(max(dist / lo_hi_log(cfg.speed_mps), ang / lo_hi_log(cfg.rot_speed_dps), 0.3),
                  max(0.5 * cfg.duration_s, 0.3))
        pieces.append(Timed(Linear(T, T1), dur, warp=rng.uniform(-0.3, 0.3)))
        kinds.append(kind)
        total += dur
        if rng.random() < 0.3:
            hold = rng.uniform(0.1, 0.4)
            pieces.append(Timed(Hold(T1), hold))
            kinds.append("hold")
            total += hold
        T = T1
    return Plan(pieces), kinds


def wave(scene: WavingScene, plan: Plan, seed: int, num_frames: int, fps: float) -> list[Observation]:
    """Run the gripper along ``plan`` (object poses) and render ``num_frames`` frames at ``fps``."""
    w = scene.world
    T_og = scene.object.T_og
    w.reset(plan.pose(0.0) @ T_og, seed)
    frames = [w.render()]
    for _ in range(1, num_frames):
        t0 = w.time
        w.advance(lambda dt, t0=t0: plan.pose(t0 + dt) @ T_og, 1.0 / fps)
        frames.append(w.render())
    return frames
