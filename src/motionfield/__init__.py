"""motionfield: object-centric 3D motion fields for robot learning from human RGBD videos.

Conventions (one meaning everywhere, see README "Conventions"):
camera frame OpenCV (x right, y down, z forward), metres; pixel (u, v) = (column, row) with pixel
centres at integer coordinates; depth in metres, 0 = no measurement; motion field F = [Z, dX, dY, dZ]
(4,H,W) in the camera frame of the first frame; SE(3) as 4x4 float64, ``T_ab`` maps frame b to frame a.
"""
import os as _os

# MuJoCo renders offscreen on the CPU through EGL (Mesa); set before mujoco is imported anywhere.
_os.environ.setdefault("MUJOCO_GL", "egl")
_os.environ.setdefault("PYOPENGL_PLATFORM", _os.environ["MUJOCO_GL"])
# No telemetry from the tools we drive.
_os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
_os.environ.setdefault("DO_NOT_TRACK", "1")
_os.environ.setdefault("DVC_NO_ANALYTICS", "1")

__version__ = "0.1.0"
