"""Labelers (registered, chosen by ``labeler.name``): a frame pair -> the 3D motion field of one object.

Common interface (the ``label`` stage calls it for each video, object and frame pair t -> t2, usually on an
object-centric crop with K updated)::

    lab = labeler.label(video, t, t2, mask_t, tracks, obj="object")   # -> MotionFieldLabel

``tracks`` comes from a tracker run on the points sampled on ``mask_t`` (``None`` is fine for labelers whose
``needs_tracks`` is False). ``dense_tracks`` tells the stage to sample every eroded-mask pixel instead of the
sparse ``max(400, 0.5%)`` set. Adding a labeler: one class with ``@LABELERS.register("name")`` taking its
sub-config, plus a field ``name: <Config>`` in :class:`LabelerConfig`.

Backends here: ``direct`` (General Flow lifting of tracks with raw depth) and ``oracle`` (simulator ground truth
from ``video.poses`` and ``video.depth_clean``).
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from motionfield.config import check
from motionfield.geometry import depth_to_points, invert, transform_points
from motionfield.label.lifting import LOOKUPS, lift_tracks
from motionfield.label.registry import Registry
from motionfield.label.trackers import Tracks
from motionfield.video.types import Video


@dataclass
class MotionFieldLabel:
    """The label of one object between frames t and t2.

    Attributes:
        field: ``4,H,W`` float32 ``[Z, dX, dY, dZ]`` metres in the camera frame of frame t; 0 where undefined.
        valid: ``H,W`` bool, pixels where the motion channels are defined (a subset of the mask).
        depth_valid: ``H,W`` bool, pixels where the ``Z`` channel is defined (superset of ``valid``).
        stats: named counts (tracks in, tracks kept, drop reasons, ...), for logging.
    """

    field: np.ndarray
    valid: np.ndarray
    depth_valid: np.ndarray
    stats: dict[str, float] = field(default_factory=dict)


class Labeler(ABC):
    """Computes a :class:`MotionFieldLabel` for one object and frame pair."""

    needs_tracks: bool = True
    dense_tracks: bool = False

    @abstractmethod
    def label(self, video: Video, t: int, t2: int, mask_t: np.ndarray, tracks: Tracks | None,
              obj: str | None = None) -> MotionFieldLabel:
        """Label frames ``t -> t2`` of ``video`` on the ``H,W`` bool object mask ``mask_t`` of frame ``t``."""


LABELERS: Registry[Labeler] = Registry("labeler")


# ------------------------------------------------------------------------------------------------ configs
@dataclass
class DirectConfig:
    """General Flow's direct lifting.

    Attributes:
        max_abs_dz: drop tracks whose raw depth changes by more than this (metres; the authors' parser: 0.1).
        dense: ask the stage for dense tracks (every eroded-mask pixel) rather than the sparse set.
        depth_lookup: ``nearest`` (the authors' parser) or ``bilinear`` (edge-aware, ``label.lifting``): how the
            raw depth is read at a track's sub-pixel end.
        depth_edge_tol_m: the bilinear lookup mixes only neighbours within this of the nearest pixel's depth.
    """

    max_abs_dz: float = 0.1
    dense: bool = True
    depth_lookup: str = "nearest"
    depth_edge_tol_m: float = 0.01

    def __post_init__(self) -> None:
        check_depth_lookup(self, "labeler.direct")


def check_depth_lookup(cfg, p: str) -> None:
    """Validate the ``max_abs_dz`` / ``depth_lookup`` / ``depth_edge_tol_m`` fields a lifting labeler shares."""
    check(cfg.max_abs_dz > 0, f"{p}.max_abs_dz", cfg.max_abs_dz, "must be > 0 (metres)")
    check(cfg.depth_lookup in LOOKUPS, f"{p}.depth_lookup", cfg.depth_lookup, f"must be one of {list(LOOKUPS)}")
    check(cfg.depth_edge_tol_m > 0, f"{p}.depth_edge_tol_m", cfg.depth_edge_tol_m, "must be > 0 (metres)")


@dataclass
class LabelerConfig:
    """Which labeler and the settings of each (``oracle`` has none)."""

    name: str = "direct"
    direct: DirectConfig = field(default_factory=DirectConfig)

    def __post_init__(self) -> None:
        check(self.name in LABELERS, "labeler.name", self.name, f"must be one of {LABELERS.names()}")


def build_labeler(cfg: LabelerConfig) -> Labeler:
    """The configured labeler, given its own sub-config ``cfg.<name>`` when it has one."""
    sub = getattr(cfg, cfg.name, None)
    cls = LABELERS.get(cfg.name)
    return cls(sub) if sub is not None else cls()


def _check_pair(video: Video, t: int, t2: int, mask_t: np.ndarray) -> np.ndarray:
    if not (0 <= t < video.num_frames and 0 <= t2 < video.num_frames):
        raise IndexError(f"video {video.name!r}: frames {t}, {t2} out of range 0..{video.num_frames - 1}")
    mask = np.asarray(mask_t, bool)
    if mask.shape != video.hw:
        raise ValueError(f"video {video.name!r}: mask shape {mask.shape} != frame size {video.hw}")
    return mask


# ------------------------------------------------------------------------------------------------ backends
@LABELERS.register("direct")
class DirectLabeler(Labeler):
    """General Flow: ``Z`` = raw depth, ``F = unproject(u', v', Z') - unproject(u, v, Z)`` at each kept track.

    Defined only at the (nearest) start pixels of kept tracks, averaged where several start on one pixel (dense
    when the stage tracks every mask pixel); ``Z`` is the raw depth on the whole mask where it is non-zero.
    """

    def __init__(self, cfg: DirectConfig | None = None):
        self.cfg = cfg or DirectConfig()
        self.dense_tracks = self.cfg.dense

    def label(self, video: Video, t: int, t2: int, mask_t: np.ndarray, tracks: Tracks | None,
              obj: str | None = None) -> MotionFieldLabel:
        mask = _check_pair(video, t, t2, mask_t)
        if tracks is None:
            raise ValueError(f"video {video.name!r}: the direct labeler needs tracks")
        d0, d1 = video.depth[t], video.depth[t2]
        td, P0, P1 = lift_tracks(tracks.points0, tracks.points1, tracks.valid, d0, d1, video.K,
                                 self.cfg.max_abs_dz, lookup=self.cfg.depth_lookup,
                                 edge_tol_m=self.cfg.depth_edge_tol_m)
        keep = td.keep & mask[td.v0, td.u0]
        h, w = video.hw
        out = np.zeros((4, h, w), np.float32)
        depth_valid = mask & (d0 > 0)
        out[0][depth_valid] = d0[depth_valid]
        flat = td.v0[keep] * w + td.u0[keep]  # several tracks on one pixel (a downsizing crop): their mean
        count = np.bincount(flat, minlength=h * w)
        valid = (count > 0).reshape(h, w)
        for c in range(3):
            total = np.bincount(flat, weights=(P1 - P0)[keep, c], minlength=h * w)
            out[1 + c][valid] = (total[count > 0] / count[count > 0]).astype(np.float32)
        n = len(tracks)
        stats = {"tracks": float(n), "tracks_valid": float(np.count_nonzero(tracks.valid)),
                 "tracks_kept": float(np.count_nonzero(keep)),
                 "dropped_zero_depth": float(np.count_nonzero(td.dropped_zero_depth)),
                 "dropped_dz": float(np.count_nonzero(td.dropped_dz)),
                 "mask_pixels": float(np.count_nonzero(mask))}
        return MotionFieldLabel(field=out, valid=valid, depth_valid=depth_valid | valid, stats=stats)


def resolve_object(video: Video, obj: str | None) -> str:
    """The posed object to use: ``obj`` itself, or the only one the video carries."""
    if obj is not None:
        if obj not in video.poses:
            raise KeyError(f"video {video.name!r}: no ground-truth pose for object {obj!r} "
                           f"(has {sorted(video.poses)})")
        return obj
    if len(video.poses) != 1:
        raise ValueError(f"video {video.name!r}: name the object, it carries poses for {sorted(video.poses)}")
    return next(iter(video.poses))


def gt_object_motion(video: Video, obj: str | None, t: int, t2: int) -> np.ndarray:
    """Ground-truth rigid motion of ``obj`` from t to t2 in the camera frame of t:
    ``T_co(t2) @ inv(T_co(t))`` (``4,4`` float64; maps a point at t to where it is at t2)."""
    poses = video.poses[resolve_object(video, obj)]
    return poses[t2] @ invert(poses[t])


@LABELERS.register("oracle")
class OracleLabeler(Labeler):
    """Simulator ground truth: each mask pixel's surface point (clean depth) moved by the object's true motion.

    Needs ``video.poses[obj]`` (``T_co`` per frame) and ``video.depth_clean``; no tracks. Feed it the
    simulator's masks (a mask pixel that is not on the object would be moved with the object).
    """

    needs_tracks = False

    def label(self, video: Video, t: int, t2: int, mask_t: np.ndarray, tracks: Tracks | None,
              obj: str | None = None) -> MotionFieldLabel:
        mask = _check_pair(video, t, t2, mask_t)
        if video.depth_clean is None:
            raise ValueError(f"video {video.name!r}: the oracle labeler needs simulator ground truth "
                             "(depth_clean), the video carries none")
        T = gt_object_motion(video, obj, t, t2)
        z = np.asarray(video.depth_clean[t], np.float32)
        valid = mask & (z > 0)
        P0 = depth_to_points(z, video.K)[valid]
        motion = (transform_points(T, P0) - P0).astype(np.float32)
        h, w = video.hw
        out = np.zeros((4, h, w), np.float32)
        out[0][valid] = z[valid]
        out[1:, valid] = motion.T
        stats = {"mask_pixels": float(np.count_nonzero(mask)), "valid_pixels": float(np.count_nonzero(valid))}
        return MotionFieldLabel(field=out, valid=valid, depth_valid=valid.copy(), stats=stats)
