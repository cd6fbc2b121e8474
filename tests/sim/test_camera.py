"""MuJoCo <-> OpenCV camera conversion: rendered pixels and depths agree with the project's projection."""
import numpy as np
import pytest

from motionfield.geometry import invert, make_T, project
from motionfield.sim.camera import R_from_quat, look_at, mujoco_camera_quat, orbit_pose, quat_from_R
from motionfield.sim.paths import rot_z
from motionfield.sim.scene import camera_pose

from tests.sim.helpers import PARKED, world_with_box


def test_look_at_is_an_opencv_pose():
    T = look_at([1.0, 0.5, 0.6], [0.5, 0.0, 0.0])
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    z = np.array([0.5, 0.0, 0.0]) - np.array([1.0, 0.5, 0.6])
    np.testing.assert_allclose(R[:, 2], z / np.linalg.norm(z), atol=1e-12)   # looks at the target
    assert abs(R[2, 0]) < 1e-12                                              # image x is horizontal
    assert R[2, 1] < 0                                                       # image y points down in the world


def test_orbit_pose_distance_and_elevation():
    T = orbit_pose([0.5, 0.0, 0.0], 0.45, 55.0, 30.0)
    d = T[:3, 3] - [0.5, 0.0, 0.0]
    assert np.linalg.norm(d) == pytest.approx(0.45)
    assert np.degrees(np.arcsin(d[2] / 0.45)) == pytest.approx(55.0)


def test_quaternion_round_trip():
    T = orbit_pose([0.5, 0.0, 0.0], 0.45, 40.0, 120.0)
    np.testing.assert_allclose(R_from_quat(quat_from_R(T[:3, :3])), T[:3, :3], atol=1e-12)
    q = mujoco_camera_quat(T)
    np.testing.assert_allclose(R_from_quat(q) @ np.diag([1.0, -1.0, -1.0]), T[:3, :3], atol=1e-12)


@pytest.fixture(scope="module")
def plate_world(_smoke_sim):
    import copy
    cfg = copy.deepcopy(_smoke_sim)
    cfg.camera.width, cfg.camera.height = 320, 240
    cfg.sensor.enabled = False
    w = world_with_box(cfg, [0.04, 0.04, 0.0002])      # thin: no side faces in view
    yield w
    w.close()


def test_world_camera_is_the_configured_one(plate_world):
    np.testing.assert_allclose(plate_world.T_bc, camera_pose(plate_world.cfg.camera), atol=1e-7)
    K = plate_world.K
    assert K[0, 2] == pytest.approx((320 - 1) / 2) and K[1, 2] == pytest.approx((240 - 1) / 2)


@pytest.mark.parametrize("p_c", [(0.0, 0.0, 0.40), (0.09, -0.05, 0.45), (-0.11, -0.07, 0.50), (0.05, 0.06, 0.33)])
def test_rendered_pixels_match_projection(plate_world, p_c):
    """A fronto-parallel square's mask centroid is the projection of its centre (perspective is affine on a
    plane parallel to the image), and its rendered depth is the face's z. Turned in the image plane so that
    pixel quantisation of its edges averages out."""
    w = plate_world
    half_t = 0.0001
    T_cp = make_T(rot_z(0.3), np.asarray(p_c))
    w.reset(PARKED, seed=0, bodies={"box": w.T_bc @ T_cp})
    obs = w.render()
    mask = obs.masks["box"]
    assert mask.sum() > 50
    v, u = np.nonzero(mask)
    face = np.asarray(p_c) - [0.0, 0.0, half_t]          # the face the camera sees
    uv = project(face, obs.K)
    assert abs(u.mean() - uv[0]) < 0.5 and abs(v.mean() - uv[1]) < 0.5
    np.testing.assert_allclose(np.median(obs.depth_clean[mask]), face[2], atol=1e-3)
    # the ground-truth pose in the observation is the same camera-frame pose
    np.testing.assert_allclose(obs.poses["box"], T_cp, atol=1e-6)
    np.testing.assert_allclose(invert(obs.T_bc) @ w.body_pose("box"), T_cp, atol=1e-6)
