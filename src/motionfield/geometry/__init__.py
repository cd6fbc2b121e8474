"""Geometry core: pinhole camera, SE(3), rigid fits (pure numpy float64 functions).

Conventions: OpenCV camera frame (x right, y down, z forward), metres; pixel (u, v) = (column, row) with
centres at integer coordinates; ``T_ab`` (4, 4) maps frame b to frame a. Bad or degenerate input raises
``GeometryError`` (a ValueError).
"""
from motionfield.geometry.camera import (
    DEPTH_LOOKUPS,
    INTRINSICS_MAP_CHANNELS,
    K_from_fov,
    check_K,
    crop_K,
    crop_resize,
    crop_resize_K,
    depth_to_points,
    edge_aware_bilinear,
    intrinsics_map,
    make_K,
    pixel_grid,
    project,
    resize_K,
    sample_on_mask,
    square_box_around_mask,
    unproject,
)
from motionfield.geometry.errors import GeometryError
from motionfield.geometry.fit import FitResult, kabsch, ransac_kabsch, ransac_kabsch_or_none
from motionfield.geometry.se3 import (
    compose,
    conjugate,
    hat,
    invert,
    make_T,
    random_rotation_vector,
    random_se3,
    rotation_angle,
    rotation_error_fro,
    so3_exp,
    so3_log,
    transform_points,
    twist_exp,
    twist_log,
    vee,
)

__all__ = [
    "DEPTH_LOOKUPS", "INTRINSICS_MAP_CHANNELS", "K_from_fov", "check_K", "crop_K", "crop_resize", "crop_resize_K",
    "depth_to_points", "edge_aware_bilinear", "intrinsics_map", "make_K", "pixel_grid", "project", "resize_K", "sample_on_mask",
    "square_box_around_mask",
    "unproject",
    "GeometryError",
    "FitResult", "kabsch", "ransac_kabsch", "ransac_kabsch_or_none",
    "compose", "conjugate", "hat", "invert", "make_T", "random_rotation_vector", "random_se3", "rotation_angle",
    "rotation_error_fro", "so3_exp", "so3_log", "transform_points", "twist_exp", "twist_log", "vee",
]
