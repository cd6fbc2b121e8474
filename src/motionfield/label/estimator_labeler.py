"""The ``estimator`` labeler (ours, paper sec. 4): noisy tracks + raw depth -> the learned 3D motion field.

Per frame pair t -> t2 and object mask of frame t:

1. an object-centric square crop around the mask (``geometry.square_box_around_mask``), resized to the
   estimator's resolution with K updated (``geometry.crop_resize_K``; the intrinsics map carries the crop);
2. the tracker's tracks, filtered as General Flow does (zero depth at either end, ``|dz| > max_abs_dz``), are
   moved into the crop's pixels and rasterised into the model input: pixel flow (du, dv) in CROP pixels,
   ``dz = raw depth of t2 at the track end - raw depth of t at the start`` (full-resolution lookups, edge-aware
   bilinear by default: ``depth_lookup``), and a track-validity channel; several tracks falling on one crop pixel
   are averaged;
3. ``MotionFieldEstimator.predict`` on the crop;
4. the crop's outputs are sampled back at every full-resolution mask pixel (bilinear over the crop's mask
   pixels only, nearest crop mask pixel where none of the four neighbours is on the mask).
5. ``align: depth`` (the default): the field's rigid part (its Kabsch fit) is refined so that every mask point,
   moved, lies on frame t2's raw depth where it projects, and the tracked points project where the tracker ends
   them (``geometry.align.align_to_depth``); the network's non-rigid residual is kept. The dz of step 2 reads
   frame t2's depth where the *tracker* ends, which a window tracker pulls short at the outline: the fit of that
   field under-states fast rotations (waving set, tiny: rotation gain 0.72 -> 0.86, translation MSE 0.469 ->
   0.162 mm^2). The refinement is skipped where frame t2's depth is too rough or patchy to differentiate, and
   refused when it would move the points more than 2 cm on average (a divergence on thin objects).

The field is defined on the whole mask (also where the sensor has holes or no track starts).

Few tracks (``min_tracks``, ``min_kept_fraction``): a crop where fewer tracks survive than that, or too small a
fraction of the tracked points (a fast, large object whose tracks LK loses in patches) gives the network little
to denoise, and it extrapolates a field from a patch (waving set, background-filled tracking:
over 1000 mm^2 of translation error on pairs where RANSAC on the same tracks is within 12). There the labeler
keeps the network's depth but labels the mask with the rigid motion RANSAC + Kabsch fits to the kept tracks'
lifted points (``rigid_fallback_*``: the direct method's fit, made dense on the mask), and no motion when fewer
than ``rigid_fallback_min_tracks`` tracks are left or the fit fails; the label's stats say which
(``rigid_fallback``, ``no_motion``).
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motionfield.config import check
from motionfield.geometry import (crop_resize, crop_resize_K, kabsch, ransac_kabsch_or_none, sample_on_mask,
                                  square_box_around_mask, transform_points, unproject)
from motionfield.geometry.align import align_to_depth
from motionfield.label.labelers import LABELERS, Labeler, MotionFieldLabel, _check_pair, check_depth_lookup
from motionfield.label.lifting import lift_tracks
from motionfield.label.trackers import Tracks
from motionfield.video.types import Video


#: ``labeler.estimator.align`` / ``align_points`` choices.
ALIGNS = ("depth", "none")
ALIGN_POINTS = ("network", "raw")


@dataclass
class EstimatorLabelerConfig:
    """The learned labeler.

    Attributes:
        checkpoint: estimator checkpoint (repo-relative or absolute), e.g. ``models/estimator/best.pt``.
        resolution: side of the square crop fed to the model (pixels); 0 = the resolution the checkpoint
            was trained at.
        crop_margin: margin of the square crop around the mask's bounding box, as a fraction of its side on
            each side (simgen's ``camera.crop_margin``: train on the crops you label with).
        min_crop_px: smallest crop side in full-resolution pixels.
        max_abs_dz: tracks whose raw depth changes by more than this are not fed to the model (metres).
        depth_lookup: how dz reads the raw depth at a track's sub-pixel end: ``bilinear`` (edge-aware, the
            default: the nearest pixel's half-pixel error is a structured error the model does not undo; waving
            set, tiny: translation MSE 0.604 -> 0.561 mm^2 with the same checkpoint) or ``nearest`` (as direct).
        depth_edge_tol_m: the bilinear lookup mixes only neighbours within this of the nearest pixel's depth.
        dense: ask the stage for dense tracks (every eroded-mask pixel) rather than the sparse set.
        min_tracks: fewer kept tracks than this -> the rigid fallback (module docstring); 0 = no such floor.
        min_kept_fraction: fewer kept tracks than this fraction of the tracked points -> the rigid fallback; 0 = no
            such floor. (A fraction of the tracked points, not of the mask: the dense sampling skips the outline,
            all of a thin object's mask, and small crops are upsampled.)
        rigid_fallback_min_tracks: the fallback fit needs this many kept tracks, else no motion (as
            ``eval_estimator.fit.min_points``: a fit of fewer tracks is more often wrong than right). With
            ``min_tracks`` at or below it, frames with fewer than ``min_tracks`` tracks get no motion label.
        rigid_fallback_iters: RANSAC hypotheses of the fallback fit.
        rigid_fallback_threshold_m: inlier residual of the fallback fit (metres).
        align: ``depth`` (the default): refine the field's rigid part against frame t2's depth surface where the
            motion takes each mask point, and against the tracks' ends (``geometry.align.align_to_depth``), then
            add the network's non-rigid residual back; ``none``: the network's field as it is (module docstring).
        align_points: the depth term's points at t: ``network`` (the network's depth on the whole mask) or ``raw``
            (the sensor's depth where it has one, the network's in its holes).
        align_sigma_px, align_sigma_z_m, align_iters: the alignment's track-end noise (pixels), depth noise
            (metres) and Gauss-Newton steps.
        device: torch device of the model (``auto`` = cuda when available).
        batch_size: crops per forward pass in :meth:`EstimatorLabeler.label_many`.
    """

    checkpoint: str = "models/estimator/best.pt"
    resolution: int = 0
    crop_margin: float = 0.15
    min_crop_px: int = 16
    max_abs_dz: float = 0.1
    depth_lookup: str = "bilinear"
    depth_edge_tol_m: float = 0.01
    dense: bool = True
    min_tracks: int = 0
    min_kept_fraction: float = 0.0
    rigid_fallback_min_tracks: int = 10
    rigid_fallback_iters: int = 256
    rigid_fallback_threshold_m: float = 0.005
    align: str = "depth"
    align_points: str = "raw"
    align_sigma_px: float = 0.6
    align_sigma_z_m: float = 0.0005
    align_iters: int = 10
    device: str = "auto"
    batch_size: int = 32

    def align_options(self) -> dict[str, float]:
        """Keyword arguments of ``geometry.align.align_to_depth`` from these settings (shared with the
        evaluation's like-for-like direct + alignment)."""
        return {"sigma_px": self.align_sigma_px, "sigma_z_m": self.align_sigma_z_m, "iters": self.align_iters,
                "edge_tol_m": self.depth_edge_tol_m}

    def __post_init__(self) -> None:
        p = "labeler.estimator"
        check(bool(self.checkpoint), f"{p}.checkpoint", self.checkpoint, "must name an estimator checkpoint")
        check(self.resolution == 0 or self.resolution >= 8, f"{p}.resolution", self.resolution,
              "must be 0 (from the checkpoint) or >= 8")
        check(0.0 <= self.crop_margin < 1.0, f"{p}.crop_margin", self.crop_margin, "must be in [0, 1)")
        check(self.min_crop_px >= 4, f"{p}.min_crop_px", self.min_crop_px, "must be >= 4")
        check_depth_lookup(self, p)
        check(self.min_tracks >= 0, f"{p}.min_tracks", self.min_tracks, "must be >= 0 (0 = no fallback)")
        check(0.0 <= self.min_kept_fraction <= 1.0, f"{p}.min_kept_fraction", self.min_kept_fraction,
              "must be in [0, 1] (0 = no floor)")
        check(self.rigid_fallback_min_tracks >= 3, f"{p}.rigid_fallback_min_tracks", self.rigid_fallback_min_tracks,
              "must be >= 3 (a rigid fit needs 3 points)")
        check(self.rigid_fallback_iters >= 1, f"{p}.rigid_fallback_iters", self.rigid_fallback_iters, "must be >= 1")
        check(self.rigid_fallback_threshold_m > 0, f"{p}.rigid_fallback_threshold_m", self.rigid_fallback_threshold_m,
              "must be > 0 (metres)")
        check(self.align in ALIGNS, f"{p}.align", self.align, f"must be one of {', '.join(ALIGNS)}")
        check(self.align_points in ALIGN_POINTS, f"{p}.align_points", self.align_points,
              f"must be one of {', '.join(ALIGN_POINTS)}")
        check(self.align_sigma_px > 0, f"{p}.align_sigma_px", self.align_sigma_px, "must be > 0 (pixels)")
        check(self.align_sigma_z_m > 0, f"{p}.align_sigma_z_m", self.align_sigma_z_m, "must be > 0 (metres)")
        check(self.align_iters >= 1, f"{p}.align_iters", self.align_iters, "must be >= 1")
        check(self.device == "auto" or self.device == "cpu" or self.device.startswith("cuda"),
              f"{p}.device", self.device, "must be auto, cpu or cuda[:N]")
        check(self.batch_size >= 1, f"{p}.batch_size", self.batch_size, "must be >= 1")


# ------------------------------------------------------------------------------------------ crop geometry
@dataclass(frozen=True)
class Crop:
    """A square crop ``box`` = (x0, y0, x1, y1) (integer pixel edges) of a frame resized to ``size`` x ``size``.

    Attributes:
        box: the crop in full-frame pixel edges (may extend past the image; zero-padded there).
        size: output side (pixels).
        K: ``3,3`` intrinsics of the crop (``crop_resize_K``).
    """

    box: tuple[int, int, int, int]
    size: int
    K: np.ndarray

    @classmethod
    def around(cls, mask: np.ndarray, K: np.ndarray, size: int, margin: float, min_px: int) -> "Crop":
        box = square_box_around_mask(mask, margin=margin, min_size=min_px)
        return cls(box=tuple(int(b) for b in box), size=int(size), K=crop_resize_K(K, box, (size, size)))

    @property
    def scale(self) -> float:
        """Crop pixels per full-frame pixel."""
        return self.size / float(self.box[2] - self.box[0])

    def to_crop(self, uv: np.ndarray) -> np.ndarray:
        """Full-frame pixel coordinates ``N,2`` (u, v) -> crop pixel coordinates (the ``crop_resize`` convention)."""
        uv = np.asarray(uv, np.float64)
        s = self.scale
        return np.stack([(uv[:, 0] - self.box[0] + 0.5) * s - 0.5, (uv[:, 1] - self.box[1] + 0.5) * s - 0.5], 1)

    def image(self, img: np.ndarray, interp: str = "nearest") -> np.ndarray:
        return crop_resize(img, self.box, (self.size, self.size), interp)


def rasterize_in_crop(crop: Crop, uv0: np.ndarray, duv: np.ndarray, dz: np.ndarray, mask_crop: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Tracks -> the model's "3D pixel flow" input on the crop.

    Args:
        crop: the crop.
        uv0: ``N,2`` full-frame start pixels of the kept tracks.
        duv: ``N,2`` full-frame pixel displacements.
        dz: ``N`` metres, raw depth change along each track.
        mask_crop: ``S,S`` bool object mask on the crop; tracks starting off it are ignored.

    Returns:
        flow ``3,S,S`` float32 (du, dv in crop pixels, dz m; averaged over the tracks starting in each crop
        pixel, 0 elsewhere) and valid ``S,S`` bool.
    """
    S = crop.size
    flow = np.zeros((3, S, S), np.float32)
    valid = np.zeros((S, S), bool)
    if len(uv0) == 0:
        return flow, valid
    c = np.rint(crop.to_crop(uv0)).astype(np.int64)
    inside = (c[:, 0] >= 0) & (c[:, 0] < S) & (c[:, 1] >= 0) & (c[:, 1] < S)
    c, duv, dz = c[inside], np.asarray(duv, np.float64)[inside], np.asarray(dz, np.float64)[inside]
    on = mask_crop[c[:, 1], c[:, 0]]
    c, duv, dz = c[on], duv[on], dz[on]
    flat = c[:, 1] * S + c[:, 0]
    count = np.bincount(flat, minlength=S * S).astype(np.float64)
    vals = np.stack([duv[:, 0] * crop.scale, duv[:, 1] * crop.scale, dz])
    sums = np.stack([np.bincount(flat, weights=v, minlength=S * S) for v in vals])
    hit = count > 0
    flow.reshape(3, -1)[:, hit] = (sums[:, hit] / count[hit]).astype(np.float32)
    valid.reshape(-1)[hit] = True
    return flow, valid


# ---------------------------------------------------------------------------------------------- labeler
def resolve_device(name: str) -> str:
    import torch

    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    return name


def checkpoint_resolution(path: str | os.PathLike) -> int:
    """The square input side an estimator checkpoint was trained at (from its recorded data resolution)."""
    from motionfield.estimator.model import read_checkpoint

    ckpt = read_checkpoint(path)
    full = ckpt.get("config") if isinstance(ckpt.get("config"), dict) else {}
    for info in (ckpt.get("data"), full.get("simgen")):  # the data it saw, else the simgen config of its run
        if isinstance(info, dict) and "height" in info and "width" in info:
            h, w = int(info["height"]), int(info["width"])
            if h != w:
                raise ValueError(f"{path}: the estimator was trained on {h}x{w} inputs; the estimator labeler "
                                 "feeds square crops, set labeler.estimator.resolution")
            return h
    raise ValueError(f"{path}: the checkpoint does not record its training resolution; "
                     "set labeler.estimator.resolution")


@dataclass
class _Prepared:
    """One frame pair's model input on its crop."""

    crop: Crop
    depth: np.ndarray
    flow: np.ndarray
    mask: np.ndarray
    valid: np.ndarray
    mask_full: np.ndarray
    stats: dict[str, float]
    K: np.ndarray  # 3,3 intrinsics of the full frame
    rigid: np.ndarray | None  # 4,4 fallback motion (camera frame, t -> t2) when stats rigid_fallback, else None
    depth_t: np.ndarray  # H,W raw depth of frames t and t2 (for the alignment)
    depth_t2: np.ndarray
    track_uv0: np.ndarray  # N,2 int start pixels and N,2 end pixels of the kept tracks (full frame)
    track_uv1: np.ndarray


@LABELERS.register("estimator")
class EstimatorLabeler(Labeler):
    """Ours: the Phase I estimator applied on an object-centric crop (see the module docstring)."""

    def __init__(self, cfg: EstimatorLabelerConfig | None = None, model=None):
        """Load ``cfg.checkpoint``, or use ``model`` (a ``MotionFieldEstimator``; then ``cfg.resolution`` must be
        set) as it is."""
        from motionfield.estimator.model import MotionFieldEstimator

        self.cfg = cfg or EstimatorLabelerConfig()
        self.dense_tracks = self.cfg.dense
        if model is not None:
            if not self.cfg.resolution:
                raise ValueError("EstimatorLabeler(model=...): set labeler.estimator.resolution")
            self.model, self.size = model.eval(), self.cfg.resolution
            return
        path = Path(self.cfg.checkpoint)
        self.model = MotionFieldEstimator.load(path, map_location=resolve_device(self.cfg.device))
        self.size = self.cfg.resolution or checkpoint_resolution(path)

    def prepare(self, video: Video, t: int, t2: int, mask_t: np.ndarray, tracks: Tracks | None) -> _Prepared:
        """The crop and the rasterised model input of one frame pair."""
        mask = _check_pair(video, t, t2, mask_t)
        if tracks is None:
            raise ValueError(f"video {video.name!r}: the estimator labeler needs tracks")
        if not mask.any():
            raise ValueError(f"video {video.name!r} frame {t}: empty object mask")
        c = self.cfg
        crop = Crop.around(mask, video.K, self.size, c.crop_margin, c.min_crop_px)
        d0, d1 = video.depth[t], video.depth[t2]
        td, P0, P1 = lift_tracks(tracks.points0, tracks.points1, tracks.valid, d0, d1, video.K, c.max_abs_dz,
                                 lookup=c.depth_lookup, edge_tol_m=c.depth_edge_tol_m)
        keep = td.keep & mask[td.v0, td.u0]
        mask_c = crop.image(mask)
        uv0 = np.stack([td.u0, td.v0], 1)[keep].astype(np.float64)
        duv = np.asarray(tracks.points1, np.float64)[keep] - uv0
        flow, valid = rasterize_in_crop(crop, uv0, duv, (td.z1 - td.z0)[keep], mask_c)
        depth_c = np.where(mask_c, crop.image(np.asarray(d0, np.float32)), 0.0).astype(np.float32)
        stats = {"tracks": float(len(tracks)), "tracks_valid": float(np.count_nonzero(tracks.valid)),
                 "tracks_kept": float(np.count_nonzero(keep)),
                 "dropped_zero_depth": float(np.count_nonzero(td.dropped_zero_depth)),
                 "dropped_dz": float(np.count_nonzero(td.dropped_dz)),
                 "mask_pixels": float(np.count_nonzero(mask)), "crop_side_px": float(crop.box[2] - crop.box[0]),
                 "crop_mask_pixels": float(np.count_nonzero(mask_c)),
                 "crop_track_pixels": float(np.count_nonzero(valid))}
        kept = np.count_nonzero(keep)
        rigid, fallback = None, bool(kept < c.min_tracks or kept < c.min_kept_fraction * len(tracks))
        if fallback:
            rigid = ransac_kabsch_or_none(P0[keep], P1[keep], min_points=c.rigid_fallback_min_tracks,
                                          iters=c.rigid_fallback_iters, threshold=c.rigid_fallback_threshold_m, rng=0)
        stats.update(rigid_fallback=float(fallback), no_motion=float(fallback and rigid is None))
        return _Prepared(crop=crop, depth=depth_c, flow=flow, mask=mask_c, valid=valid, mask_full=mask, stats=stats,
                         K=np.asarray(video.K, np.float64), rigid=rigid, depth_t=d0, depth_t2=d1,
                         track_uv0=np.stack([td.u0, td.v0], 1)[keep], track_uv1=uv0 + duv)

    def finish(self, p: _Prepared, f_depth: np.ndarray, f_motion: np.ndarray) -> MotionFieldLabel:
        """Map the crop's outputs back onto the full-frame mask pixels."""
        h, w = p.mask_full.shape
        out = np.zeros((4, h, w), np.float32)
        valid = p.mask_full.copy()
        if p.mask.any():
            vs, us = np.nonzero(p.mask_full)
            uv = p.crop.to_crop(np.stack([us, vs], 1))
            vals = sample_on_mask(np.concatenate([f_depth[None], f_motion]).astype(np.float64), p.mask, uv)
            out[:, vs, us] = vals.T.astype(np.float32)
            valid[vs, us] = vals[:, 0] > 0
        else:  # the object is thinner than a crop pixel: nothing the model saw
            valid[:] = False
        out[:, ~valid] = 0.0
        depth_valid = valid.copy()
        if p.stats["rigid_fallback"]:  # the rigid motion of the tracks at the network's depth, or none
            if p.rigid is None:
                valid[:] = False
                out[1:] = 0.0
            else:
                vs, us = np.nonzero(valid)
                X = unproject(np.stack([us, vs], 1).astype(np.float64), out[0, vs, us].astype(np.float64), p.K)
                out[1:, vs, us] = (transform_points(p.rigid, X) - X).T.astype(np.float32)
        if self.cfg.align != "none" and valid.any():
            self.align(p, out, valid)
        return MotionFieldLabel(field=out, valid=valid, depth_valid=depth_valid, stats=dict(p.stats))

    def align(self, p: _Prepared, out: np.ndarray, valid: np.ndarray) -> None:
        """Replace the rigid part of the field ``out`` (4,H,W, in place, on ``valid``) by its alignment to frame
        t2's depth and the tracks' ends (``align_to_depth``); the network's non-rigid residual is kept. Unchanged
        with fewer than 3 field points or 10 residuals."""
        c = self.cfg
        vs, us = np.nonzero(valid)
        if len(vs) < 3:
            return
        uv = np.stack([us, vs], 1).astype(np.float64)
        X = unproject(uv, out[0, vs, us].astype(np.float64), p.K)
        T0 = kabsch(X, X + out[1:, vs, us].T.astype(np.float64))
        z = out[0].astype(np.float64)
        if c.align_points == "raw":
            z = np.where(p.depth_t > 0, p.depth_t, z)
        on = valid[p.track_uv0[:, 1], p.track_uv0[:, 0]]
        t0 = p.track_uv0[on]
        Pt = unproject(t0.astype(np.float64), z[t0[:, 1], t0[:, 0]], p.K)
        T = align_to_depth(unproject(uv, z[vs, us], p.K), p.depth_t2, p.K, T0, Pt, p.track_uv1[on],
                           **c.align_options())
        out[1:, vs, us] += (transform_points(T, X) - transform_points(T0, X)).T.astype(np.float32)

    def label(self, video: Video, t: int, t2: int, mask_t: np.ndarray, tracks: Tracks | None,
              obj: str | None = None) -> MotionFieldLabel:
        return self.label_many(video, [(t, t2, mask_t, tracks)])[0]

    def label_many(self, video: Video, pairs: list[tuple[int, int, np.ndarray, Tracks | None]]
                   ) -> list[MotionFieldLabel]:
        """Label several frame pairs of one video with batched forward passes (same result as one by one)."""
        prepared = [self.prepare(video, t, t2, m, tr) for t, t2, m, tr in pairs]
        if not prepared:
            return []
        fd, fm = self.model.predict_batch(
            np.stack([p.depth for p in prepared]), np.stack([p.flow for p in prepared]),
            np.stack([p.mask for p in prepared]), np.stack([p.crop.K for p in prepared]),
            np.stack([p.valid for p in prepared]), batch_size=self.cfg.batch_size)
        return [self.finish(p, d, m) for p, d, m in zip(prepared, fd, fm)]
