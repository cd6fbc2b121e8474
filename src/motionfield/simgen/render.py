"""Embree ray casting of one object seen by a pinhole camera at the origin (OpenCV frame, metres).

The object's acceleration structure is built once, in the object's own frame; a pose (and a moved pose) is
applied to the rays instead of the mesh, so frame 0 and every moved frame 1 share it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from motionfield.geometry import project, transform_points
from motionfield.simgen.camera import Pose


class Raycaster:
    """First-hit queries against a triangle mesh (vertices (V,3), faces (F,3)) in the mesh's own frame.

    Embree (embreex, the backend of ``trimesh.ray.ray_pyembree``) called directly for the hit distance: half the
    time of trimesh's wrapper, float32 distances (error ~0.2 um at 0.5 m).
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        self._scene = rtcore_scene.EmbreeScene()
        self._mesh = TriangleMesh(scene=self._scene, vertices=np.ascontiguousarray(vertices, np.float32),
                                  indices=np.ascontiguousarray(faces, np.int32))

    def first_hit(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Distance (N,) float64 along unit ``directions`` (N,3) from ``origins`` (N,3) to the first surface hit;
        ``inf`` where the ray misses."""
        if len(origins) == 0:
            return np.zeros(0)
        res = self._scene.run(np.ascontiguousarray(origins, np.float32), np.ascontiguousarray(directions, np.float32),
                              output=1)
        t = res["tfar"].astype(np.float64)
        t[res["geomID"] < 0] = np.inf
        return t


def cast_from_camera(caster: Raycaster, poses: list[Pose], directions: np.ndarray, counts: list[int]) -> np.ndarray:
    """Distances (N,) m from the camera centre along unit camera-frame ``directions`` (N,3) to the object.

    The first ``counts[0]`` rays see the object at ``poses[0]``, the next ``counts[1]`` at ``poses[1]``, ...
    (one embree call for all). ``inf`` where a ray misses.
    """
    origins = np.empty_like(directions)
    dirs = np.empty_like(directions)
    scale = np.empty(len(directions))
    start = 0
    for pose, n in zip(poses, counts):
        R, t = pose.T[:3, :3], pose.T[:3, 3]
        sl = slice(start, start + n)
        origins[sl] = -(R.T @ t) / pose.scale
        dirs[sl] = directions[sl] @ R  # R^T d
        scale[sl] = pose.scale
        start += n
    return caster.first_hit(origins, dirs) * scale


def pixel_directions(K: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Unit camera-frame ray directions (N,3) through pixels ``uv`` (N,2) of a camera with intrinsics K (3,3)."""
    d = np.empty((len(uv), 3))
    d[:, 0] = (uv[:, 0] - K[0, 2]) / K[0, 0]
    d[:, 1] = (uv[:, 1] - K[1, 2]) / K[1, 1]
    d[:, 2] = 1.0
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def pixel_grid(height: int, width: int) -> np.ndarray:
    """(H*W, 2) float64 pixel centres (u, v), row-major (index = v * W + u)."""
    v, u = np.mgrid[0:height, 0:width]
    return np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float64)


@dataclass
class Frame0:
    """Ray-cast first frame: depth (H,W) float32 m (0 = no object), mask (H,W) bool, points (N,3) float64 m of the
    N mask pixels (row-major order) in the camera frame, their pixel coordinates uv (N,2)."""

    depth: np.ndarray
    mask: np.ndarray
    points: np.ndarray
    uv: np.ndarray


def render_frame0(caster: Raycaster, pose: Pose, K: np.ndarray, height: int, width: int) -> Frame0:
    """Ray cast every pixel of an H x W image with intrinsics K (3,3) against the object at ``pose``."""
    uv = pixel_grid(height, width)
    d = pixel_directions(K, uv)
    t = cast_from_camera(caster, [pose], d, [len(d)])
    hit = np.isfinite(t)
    points = d[hit] * t[hit, None]
    depth = np.zeros(height * width, np.float32)
    depth[hit] = points[:, 2]
    return Frame0(depth=depth.reshape(height, width), mask=hit.reshape(height, width), points=points, uv=uv[hit])


@dataclass
class Tracked:
    """Per step s and mask pixel n: moved point (S,N,3) m, flow (S,N,2) px, depth1 (S,N) m, visible (S,N)."""

    moved: np.ndarray
    flow: np.ndarray
    depth1: np.ndarray
    visible: np.ndarray


def track(caster: Raycaster, pose: Pose, motions: np.ndarray, frame0: Frame0, K: np.ndarray, height: int,
          width: int, visibility_tol: float) -> Tracked:
    """Move the frame-0 surface points by each motion T (S,4,4) and look at them in frame 1.

    flow = projection of the moved point minus the pixel; depth1 = the depth frame 1 shows at the nearest pixel
    to the tracked position (0 if outside the image or nothing there); visible = the tracked position is inside
    the image and the first surface hit on the camera ray to the moved point lies at most ``visibility_tol`` m in
    front of it (not self-occluded).
    """
    S, N = len(motions), len(frame0.points)
    moved = transform_points(motions, np.broadcast_to(frame0.points, (S, N, 3)))  # (S,N,3)
    uv1 = project(moved, K)
    flow = uv1 - frame0.uv[None]
    iu, iv = np.rint(uv1[..., 0]).astype(np.int64), np.rint(uv1[..., 1]).astype(np.int64)
    inside = (iu >= 0) & (iu < width) & (iv >= 0) & (iv < height)
    poses = [pose.moved(T) for T in motions]

    # visibility: one ray per (step, point) from the camera to the moved point
    dist = np.linalg.norm(moved, axis=-1)
    t_vis = cast_from_camera(caster, poses, (moved / dist[..., None]).reshape(-1, 3), [N] * S).reshape(S, N)
    visible = inside & (t_vis >= dist - visibility_tol)

    # depth frame 1 shows at the tracked nearest pixel: one ray per distinct inside pixel of each step
    depth1 = np.zeros((S, N))
    pix = iv * width + iu
    uniq, counts, inverse = [], [], []
    for s in range(S):
        u_s, inv_s = np.unique(pix[s][inside[s]], return_inverse=True)
        uniq.append(u_s)
        counts.append(len(u_s))
        inverse.append(inv_s)
    flat = np.concatenate(uniq)
    grid_uv = np.stack([flat % width, flat // width], axis=1).astype(np.float64)
    d = pixel_directions(K, grid_uv)
    z = cast_from_camera(caster, poses, d, counts) * d[:, 2]
    z[~np.isfinite(z)] = 0.0
    start = 0
    for s in range(S):
        depth1[s, inside[s]] = z[start:start + counts[s]][inverse[s]]
        start += counts[s]
    return Tracked(moved=moved, flow=flow, depth1=depth1, visible=visible)
