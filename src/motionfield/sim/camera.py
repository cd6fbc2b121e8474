"""The one place where MuJoCo's camera convention meets the project's OpenCV convention.

MuJoCo cameras look along their -z axis with +y up; OpenCV cameras look along +z with +y down, so
``R_cv = R_mj @ diag(1, -1, -1)``. MuJoCo renders a symmetric frustum of vertical field of view ``fovy`` with
square pixels, i.e. ``K = K_from_fov(fovy, W, H)`` with the principal point at ((W-1)/2, (H-1)/2) in the
pixel-centre-at-integer convention (tested against rendered images in ``tests/sim/test_camera.py``).
The world frame of every scene is the robot base frame, so a camera's world pose is ``T_bc``.
"""
from __future__ import annotations

import mujoco
import numpy as np

from motionfield.geometry import K_from_fov, make_T

MJ_TO_CV = np.diag([1.0, -1.0, -1.0])


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """OpenCV camera pose ``T_wc`` (4,4) at ``eye`` (3,) m looking at ``target`` (3,) m, image up ~ ``up``."""
    eye, target, up = (np.asarray(a, np.float64) for a in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)           # right = forward x up  (OpenCV: y points down)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError(f"look_at: viewing direction {z} is parallel to up {up}")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_T(np.stack([x, y, z], axis=1), eye)


def orbit_pose(look_at_point, distance: float, elevation_deg: float, azimuth_deg: float) -> np.ndarray:
    """OpenCV ``T_wc`` (4,4) of a camera ``distance`` m from ``look_at_point``, raised ``elevation_deg`` above
    the horizontal, in the horizontal direction ``azimuth_deg`` from +x (counter-clockwise seen from above)."""
    el, az = np.radians(elevation_deg), np.radians(azimuth_deg)
    d = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    c = np.asarray(look_at_point, np.float64)
    return look_at(c + distance * d, c)


def mujoco_camera_quat(T_wc: np.ndarray) -> np.ndarray:
    """MuJoCo camera orientation quaternion (w, x, y, z) for an OpenCV camera pose ``T_wc`` (4,4)."""
    R_mj = np.asarray(T_wc, np.float64)[:3, :3] @ MJ_TO_CV
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, R_mj.reshape(-1))
    return q


def camera_T_wc(data: mujoco.MjData, cam_id: int) -> np.ndarray:
    """OpenCV pose (4,4) of MuJoCo camera ``cam_id`` in the world (after ``mj_forward``)."""
    R_mj = data.cam_xmat[cam_id].reshape(3, 3)
    return make_T(R_mj @ MJ_TO_CV, data.cam_xpos[cam_id].copy())


def camera_K(model: mujoco.MjModel, cam_id: int, width: int, height: int) -> np.ndarray:
    """Intrinsics (3,3) of MuJoCo camera ``cam_id`` rendered at width x height pixels."""
    return K_from_fov(float(model.cam_fovy[cam_id]), width, height)


def quat_from_R(R: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation matrix (3,3)."""
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, np.float64).reshape(-1))
    return q


def R_from_quat(q) -> np.ndarray:
    """Rotation matrix (3,3) of a quaternion (w, x, y, z)."""
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, np.float64))
    return m.reshape(3, 3)
