"""From 2D tracks and raw depth to 3D: per-track depth lookup, General Flow lifting, and the rasterised
"3D pixel flow" the estimator takes as input.

Depth at a tracked position is read at the nearest pixel (``lookup="nearest"``: no interpolation across depth
edges or holes), as the authors' parser effectively does, or edge-aware bilinear (``lookup="bilinear"``: the
four neighbours with a depth within ``edge_tol_m`` of the nearest pixel's, weights renormalised). Nearest reads
the surface up to half a pixel from the tracked point: on the sloped parts of a small object at 160x120 that
alone costs the direct method 0.146 mm^2 of translation MSE on the waving set with exact tracks and clean depth,
against 0.010 with the bilinear lookup (``eval_estimator`` ``waving.decomposition.depth_lookup``). General
Flow's filters: a track is dropped when the depth is zero at either end or ``|dz| > max_abs_dz`` (0.1 m in the
authors' parser).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motionfield.geometry import DEPTH_LOOKUPS as LOOKUPS
from motionfield.geometry import edge_aware_bilinear, unproject


def nearest_pixel(points: np.ndarray, h: int, w: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``N,2`` (u, v) -> (column ``N`` int, row ``N`` int, inside ``N`` bool); outside points clamp to the border."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    finite = np.isfinite(p).all(axis=1)
    r = np.rint(np.where(finite[:, None], p, -1.0))
    inside = finite & (r[:, 0] >= 0) & (r[:, 0] <= w - 1) & (r[:, 1] >= 0) & (r[:, 1] <= h - 1)
    u = np.clip(r[:, 0], 0, w - 1).astype(np.int64)
    v = np.clip(r[:, 1], 0, h - 1).astype(np.int64)
    return u, v, inside


@dataclass
class TrackDepths:
    """Per-track depth lookup and the General Flow filters.

    Attributes:
        u0, v0: ``N`` int start pixel (column, row) in frame t.
        z0: ``N`` float32 raw depth of frame t at the start point (metres, 0 = none).
        z1: ``N`` float32 raw depth of frame t2 at the end point (nearest pixel, or edge-aware bilinear).
        keep: ``N`` bool: track valid, both ends inside, both depths > 0, ``|z1 - z0| <= max_abs_dz``.
        dropped_zero_depth, dropped_dz: ``N`` bool, why valid tracks were dropped.
    """

    u0: np.ndarray
    v0: np.ndarray
    z0: np.ndarray
    z1: np.ndarray
    keep: np.ndarray
    dropped_zero_depth: np.ndarray
    dropped_dz: np.ndarray


def track_depths(points0: np.ndarray, points1: np.ndarray, valid: np.ndarray, depth_t: np.ndarray,
                 depth_t2: np.ndarray, max_abs_dz: float = 0.1, lookup: str = "nearest",
                 edge_tol_m: float = 0.01) -> TrackDepths:
    """Look up raw depth at both ends of each track and apply General Flow's filters (see :class:`TrackDepths`).

    Args:
        points0, points1: ``N,2`` (u, v) pixels in frames t and t2.
        valid: ``N`` bool tracker validity.
        depth_t, depth_t2: ``H,W`` float metres, 0 = no measurement.
        max_abs_dz: drop tracks whose depth changes by more than this (metres); ``inf`` disables.
        lookup: ``nearest`` (General Flow) or ``bilinear`` (:func:`edge_aware_bilinear`, ``edge_tol_m``). Holes
            and the inside test are the nearest pixel's either way.
    """
    if lookup not in LOOKUPS:
        raise ValueError(f"depth lookup {lookup!r}: must be one of {LOOKUPS}")
    h, w = depth_t.shape
    if depth_t2.shape != (h, w):
        raise ValueError(f"depth_t {depth_t.shape} and depth_t2 {depth_t2.shape} differ")
    u0, v0, in0 = nearest_pixel(points0, h, w)
    u1, v1, in1 = nearest_pixel(points1, h, w)
    z0 = np.asarray(depth_t, np.float32)[v0, u0]
    z1 = np.asarray(depth_t2, np.float32)[v1, u1]
    if lookup == "bilinear":
        z0 = edge_aware_bilinear(points0, depth_t, z0, edge_tol_m)
        z1 = edge_aware_bilinear(points1, depth_t2, z1, edge_tol_m)
    ok = np.asarray(valid, bool).reshape(-1) & in0 & in1
    zero = ok & ~((z0 > 0) & (z1 > 0))
    big = ok & ~zero & ~(np.abs(z1 - z0) <= max_abs_dz)
    return TrackDepths(u0=u0, v0=v0, z0=z0, z1=z1, keep=ok & ~zero & ~big, dropped_zero_depth=zero,
                       dropped_dz=big)


def rasterize_tracks(points0: np.ndarray, points1: np.ndarray, valid: np.ndarray, depth_t: np.ndarray,
                     depth_t2: np.ndarray, max_abs_dz: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """Sparse tracks -> the estimator's "3D pixel flow" image, as the authors rasterise it.

    Each kept track (see :func:`track_depths`) writes at its start pixel ``(du, dv, dz)``: the pixel
    displacement ``points1 - points0`` in pixels and ``dz = depth_t2[end] - depth_t[start]`` in metres.
    Scaling to O(1) is the estimator's business.

    Returns:
        flow: ``3,H,W`` float32 ``(du px, dv px, dz m)``, 0 where no kept track starts.
        track_valid: ``H,W`` bool, a kept track starts at the pixel.
    """
    h, w = depth_t.shape
    td = track_depths(points0, points1, valid, depth_t, depth_t2, max_abs_dz)
    k = td.keep
    d = (np.asarray(points1, np.float64).reshape(-1, 2) - np.asarray(points0, np.float64).reshape(-1, 2))[k]
    flow = np.zeros((3, h, w), np.float32)
    flow[0, td.v0[k], td.u0[k]] = d[:, 0]
    flow[1, td.v0[k], td.u0[k]] = d[:, 1]
    flow[2, td.v0[k], td.u0[k]] = (td.z1 - td.z0)[k]
    track_valid = np.zeros((h, w), bool)
    track_valid[td.v0[k], td.u0[k]] = True
    return flow, track_valid


def lift_tracks(points0: np.ndarray, points1: np.ndarray, valid: np.ndarray, depth_t: np.ndarray,
                depth_t2: np.ndarray, K: np.ndarray, max_abs_dz: float = 0.1,
                depth_points1: np.ndarray | None = None, lookup: str = "nearest", edge_tol_m: float = 0.01
                ) -> tuple[TrackDepths, np.ndarray, np.ndarray]:
    """General Flow lifting of tracks: ``P0 = unproject(u, v, Z)``, ``P1 = unproject(u', v', Z')``.

    ``(u, v)`` and ``(u', v')`` are the track's start and end points as given (sub-pixel once tracks are mapped
    into a crop), ``Z`` and ``Z'`` the raw depths of frames t and t2 there (``lookup``, ``edge_tol_m``: see
    :func:`track_depths`). ``depth_points1``
    (default: ``points1``) is where ``Z'`` is read: a diagnostic that separates a tracker's pixel error from the
    wrong depth it makes the lookup read (``evaluation.estimator_eval.depth_lookup_split``).

    Returns:
        (depth lookup with filters, ``P0`` ``N,3`` metres, ``P1`` ``N,3`` metres); rows not in ``keep`` are
        computed anyway and must be ignored.
    """
    td = track_depths(points0, points1 if depth_points1 is None else depth_points1, valid, depth_t, depth_t2,
                      max_abs_dz, lookup, edge_tol_m)
    p0, p1 = (np.asarray(p, np.float64).reshape(-1, 2) for p in (points0, points1))
    p0, p1 = (np.where(np.isfinite(p), p, 0.0) for p in (p0, p1))
    return td, unproject(p0, td.z0.astype(np.float64), K), unproject(p1, td.z1.astype(np.float64), K)
