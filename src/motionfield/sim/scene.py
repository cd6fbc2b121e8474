"""Scene construction with ``mujoco.MjSpec``: table, lights, the stereo RGBD camera, the holder (hand or robot
gripper welded to a mocap target) with the held object as a rigid child body, and optional distractors.

World frame = robot base frame (metres, z up); the table top is the plane z = 0.
"""
from __future__ import annotations

import mujoco
import numpy as np

from motionfield.sim.camera import mujoco_camera_quat, orbit_pose, quat_from_R
from motionfield.sim.textures import add_material, jitter_colour, random_colour

CAMERA = "rgbd"
CAMERA_RIGHT = "rgbd_right"
HOLDER = "holder"
HOLDER_TARGET = "holder_target"
OBJECT = "object"
TABLE_TOP_Z = 0.0
GEOM = mujoco.mjtGeom

def camera_pose(cam_cfg) -> np.ndarray:
    """OpenCV camera pose ``T_bc`` (4,4) in the base frame from ``CameraConfig``."""
    return orbit_pose(cam_cfg.look_at, cam_cfg.distance_m, cam_cfg.elevation_deg, cam_cfg.azimuth_deg)


def base_spec(cfg, rng: np.random.Generator) -> mujoco.MjSpec:
    """Spec with physics options, the table, lights and the two stereo cameras (cfg: ``SimConfig``)."""
    spec = mujoco.MjSpec()
    spec.modelname = "motionfield_world"
    spec.option.timestep = cfg.physics.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.noslip_iterations = cfg.physics.noslip_iterations
    # Contacts stiffer than the holder's weld: a commanded pose inside a wall leaves the gripper lagging
    # behind its target instead of pushing the object through the wall (< 1 mm penetration).
    spec.default.geom.solref = [cfg.physics.contact_timeconst, 1.0]
    spec.default.geom.solimp = [0.99, 0.999, 0.001, 0.5, 2.0]
    spec.visual.quality.shadowsize = 2048 if cfg.shadows else 0
    spec.visual.global_.offwidth = cfg.camera.width
    spec.visual.global_.offheight = cfg.camera.height
    spec.visual.quality.offsamples = cfg.msaa_samples
    spec.visual.quality.numslices = cfg.round_slices
    spec.visual.quality.numstacks = max(4, cfg.round_slices // 2)
    spec.visual.map.znear = 0.02      # fractions of the model extent (set below): ~2 cm .. ~50 m
    spec.visual.map.zfar = 50.0
    spec.stat.extent = 1.0
    spec.stat.center = [0.5, 0.0, 0.0]
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.25, 0.25, 0.25]
    spec.visual.headlight.specular = [0.0, 0.0, 0.0]

    wb = spec.worldbody
    c = np.asarray(cfg.camera.look_at, np.float64)
    wb.add_light(name="key", pos=[c[0] - 0.2, c[1] + 0.3, 1.2], dir=[0.15, -0.25, -1.0],
                 diffuse=[0.55, 0.55, 0.52], specular=[0.1, 0.1, 0.1], castshadow=cfg.shadows)
    wb.add_light(name="fill", pos=[c[0] + 0.6, c[1] - 0.4, 0.9], dir=[-0.5, 0.3, -0.6],
                 diffuse=[0.2, 0.2, 0.22], specular=[0.0, 0.0, 0.0], castshadow=False)

    wood = add_material(spec, "table_mat", rng, rng.uniform([0.55, 0.42, 0.28], [0.75, 0.6, 0.45]), cube=False,
                        texrepeat=4.0, contrast=0.35, hue_var=0.1, speckle=0.06)
    table = wb.add_body(name="table", pos=[c[0], c[1], TABLE_TOP_Z - 0.02])
    table.add_geom(name="table_top", type=GEOM.mjGEOM_BOX, size=[0.45, 0.55, 0.02], material=wood,
                   friction=[0.5, 0.005, 0.0001])
    for sx in (-1, 1):
        for sy in (-1, 1):
            table.add_geom(type=GEOM.mjGEOM_BOX, size=[0.025, 0.025, 0.36], pos=[sx * 0.4, sy * 0.5, -0.38],
                           rgba=[0.3, 0.22, 0.15, 1.0], contype=0, conaffinity=0)
    floor = add_material(spec, "floor_mat", rng, [0.45, 0.45, 0.47], cube=False, texrepeat=2.0, contrast=0.2)
    wb.add_geom(name="floor", type=GEOM.mjGEOM_PLANE, size=[3.0, 3.0, 0.1], pos=[0.5, 0.0, -0.76],
                material=floor, contype=0, conaffinity=0)

    T_bc = camera_pose(cfg.camera)
    q = mujoco_camera_quat(T_bc)
    wb.add_camera(name=CAMERA, pos=T_bc[:3, 3], quat=q, fovy=cfg.camera.fovy_deg)
    right = T_bc[:3, 3] + T_bc[:3, 0] * cfg.sensor.baseline_m     # second imager along the camera's +x
    wb.add_camera(name=CAMERA_RIGHT, pos=right, quat=q, fovy=cfg.camera.fovy_deg)
    return spec


def add_holder(spec: mujoco.MjSpec, physics_cfg) -> tuple[mujoco.MjsBody, mujoco.MjsBody]:
    """Add the mocap target, the holder body (free joint, gravity compensated) welded to it, and an empty
    ``object`` child body of the holder; returns (holder, object) bodies. The caller adds the holder's geoms
    (``hand.build_hand`` / ``robot.build_gripper``) and the object's.

    The object's pose in the holder (grip) frame is set per episode (``World.set_grasp``).
    """
    wb = spec.worldbody
    wb.add_body(name=HOLDER_TARGET, mocap=True, pos=[0.5, 0.0, 0.3])
    holder = wb.add_body(name=HOLDER, pos=[0.5, 0.0, 0.3], gravcomp=1.0)
    holder.add_freejoint(name=f"{HOLDER}_free")
    holder.mass = physics_cfg.holder_mass
    holder.inertia = [physics_cfg.holder_mass * 0.002] * 3
    holder.explicitinertial = True
    obj = holder.add_body(name=OBJECT, gravcomp=1.0)
    eq = spec.add_equality(name="holder_weld", type=mujoco.mjtEq.mjEQ_WELD, name1=HOLDER_TARGET, name2=HOLDER,
                           objtype=mujoco.mjtObj.mjOBJ_BODY)
    eq.data[:] = 0.0
    eq.data[6] = 1.0        # relative quaternion (w, x, y, z) = identity, anchor and offset zero
    eq.data[10] = 1.0       # torque scale
    eq.solref = [physics_cfg.weld_timeconst, 1.0]
    eq.solimp = [0.9, 0.95, 0.001, 0.5, 2.0]
    return holder, obj


def add_box(body: mujoco.MjsBody, size_full, pos=(0.0, 0.0, 0.0), R=None, **kw) -> mujoco.MjsGeom:
    """A box geom of full dimensions ``size_full`` (3,) metres at ``pos`` in the body frame."""
    extra = {} if R is None else {"quat": quat_from_R(R)}
    return body.add_geom(type=GEOM.mjGEOM_BOX, size=[s / 2.0 for s in size_full], pos=list(pos), **extra, **kw)


def textured(spec: mujoco.MjSpec, name: str, rng: np.random.Generator, base_rgb=None, cube: bool = False,
             **noise) -> str:
    """A textured material with a random (or given) base colour for an object; returns its name.

    cube=False: a 2D texture (right for boxes and flat faces); cube=True: a cube map (right for round shapes).
    A given ``base_rgb`` is jittered a little per build, so appearance seeds vary it.
    """
    rgb = random_colour(rng) if base_rgb is None else jitter_colour(rng, base_rgb)
    return add_material(spec, name, rng, rgb, cube=cube, texrepeat=14.0, **noise)


def add_distractors(spec: mujoco.MjSpec, count: int, rng: np.random.Generator) -> list[str]:
    """``count`` static, non-colliding textured primitives (placed per episode by the env); returns body names."""
    names = []
    kinds = (GEOM.mjGEOM_BOX, GEOM.mjGEOM_CYLINDER, GEOM.mjGEOM_SPHERE, GEOM.mjGEOM_CAPSULE)
    for i in range(count):
        name = f"distractor{i}"
        kind = kinds[int(rng.integers(len(kinds)))]
        mat = textured(spec, f"{name}_mat", rng, cube=kind != GEOM.mjGEOM_BOX)
        body = spec.worldbody.add_body(name=name, pos=[0.0, 0.0, -2.0])
        size = rng.uniform(0.015, 0.035, 3)
        if kind == GEOM.mjGEOM_CAPSULE:     # lying on its side
            body.add_geom(type=kind, size=[size[0], size[1], 0], pos=[0, 0, size[0]],
                          quat=[0.7071068, 0, 0.7071068, 0], material=mat, contype=0, conaffinity=0)
        else:
            z = {GEOM.mjGEOM_BOX: size[2], GEOM.mjGEOM_CYLINDER: size[1], GEOM.mjGEOM_SPHERE: size[0]}[kind]
            body.add_geom(type=kind, size=list(size), pos=[0, 0, z], material=mat, contype=0, conaffinity=0)
        names.append(name)
    return names
