"""On-the-fly noise model of the estimator's inputs (paper appendix Table 3 + realistic sensor / tracker effects).

A clean simgen sample (depth0, mask, K, flow, depth1, visible) becomes the noisy *observation* a labeler would
build from a depth camera and a point tracker: noisy frame-0 depth with holes and wrong values, noisy pixel
tracks (some reported invalid, some gross outliers), the noisy depth that frame 1 shows at each track's end
(``depth1``), and possibly a subset of the object mask. Every effect is one small transform class registered
under the name of its config block (``AugmentConfig`` fields); an :class:`Augmenter` applies the enabled ones
in a fresh random order per sample, each with its probability, then reads each moved track's frame-1 depth at
its reported end (``AugState.follow_track_ends``, ``track_end_depth``). All randomness comes from the ``rng``
passed in.

Pixel-unit quantities in the config are *native* pixels (the full-resolution camera); ``AugState.px_scale``
(model pixels per native pixel, ``fx_model / native_focal_px``) converts them (1 model px at 64x64 is ~6 mm at 0.5 m).
Smooth random fields use an FFT Gaussian filter (cheap at any resolution).
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Callable, ClassVar

import cv2
import numpy as np
from scipy import fft as sfft

from motionfield.estimator.config import TRANSFORM_FIELDS, AugmentConfig
from motionfield.geometry import sample_on_mask


@dataclass
class AugState:
    """Mutable per-sample state the transforms act on (all ``H,W`` unless noted).

    Attributes:
        mask: bool, the input object mask (may shrink to a subset; the loss uses it too).
        depth0: float32 m, noisy frame-0 depth on the object (0 = hole).
        depth1: float32 m, noisy depth frame 1 shows at each pixel's track end (0 = missing).
        flow: ``2,H,W`` float32 px, noisy pixel tracks (du, dv) at the model's resolution.
        valid: bool, a track exists / the tracker reports it.
        visible: bool, ground truth: the tracked point is visible in frame 1 (read only).
        px_scale: model pixels per native pixel.
        min_mask_pixels: transforms that shrink the mask keep at least this many pixels.
        max_abs_dz: the observation drops tracks with |dz| above this (m; 0 = keep all), like the labeler.
        clean_flow, clean_depth1, object_mask: the clean sample's tracks, frame-1 depth and whole object mask
            (read only; default: copies of ``flow``, ``depth1`` and ``mask`` at construction).
        end_depth_set: tracks whose frame-1 depth was already looked up at their wrong end (``track_outliers``);
            :meth:`follow_track_ends` leaves them.
    """

    mask: np.ndarray
    depth0: np.ndarray
    depth1: np.ndarray
    flow: np.ndarray
    valid: np.ndarray
    visible: np.ndarray
    px_scale: float
    min_mask_pixels: int = 16
    max_abs_dz: float = 0.0
    clean_flow: np.ndarray | None = None
    clean_depth1: np.ndarray | None = None
    object_mask: np.ndarray | None = None
    end_depth_set: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.clean_flow is None:
            self.clean_flow = self.flow.copy()
        if self.clean_depth1 is None:
            self.clean_depth1 = self.depth1.copy()
        if self.object_mask is None:
            self.object_mask = self.mask.copy()
        if self.end_depth_set is None:
            self.end_depth_set = np.zeros(self.mask.shape, bool)

    @property
    def shape(self) -> tuple[int, int]:
        return self.mask.shape

    def px(self, native: float) -> float:
        """A native-pixel length in model pixels."""
        return float(native) * self.px_scale

    @classmethod
    def from_sample(cls, sample: dict, native_focal_px: float, min_mask_pixels: int = 16,
                    max_abs_dz: float = 0.0) -> "AugState":
        """Clean state of a simgen sample dict (keys depth0, mask, K, flow, depth1, visible)."""
        mask = np.asarray(sample["mask"], dtype=bool)
        depth0 = np.where(mask, np.asarray(sample["depth0"], dtype=np.float32), 0.0).astype(np.float32)
        return cls(
            mask=mask.copy(),
            depth0=depth0,
            depth1=np.where(mask, np.asarray(sample["depth1"], dtype=np.float32), 0.0).astype(np.float32),
            flow=np.array(sample["flow"], dtype=np.float32),
            valid=mask.copy(),
            visible=np.asarray(sample["visible"], dtype=bool),
            px_scale=float(np.asarray(sample["K"])[0, 0]) / native_focal_px,
            min_mask_pixels=min_mask_pixels,
            max_abs_dz=max_abs_dz,
        )

    def follow_track_ends(self, bg_shift_m: list[float], rng: np.random.Generator) -> None:
        """Frame-1 depth of every track the transforms moved: what frame 1 shows at its reported end
        (``AugmentConfig.track_end_depth``). With ``e = flow - clean_flow`` and ``q = start + e``:

        - ``q``'s nearest pixel on the object (with a clean frame-1 depth): ``depth1 += d1(q) - d1(start)``,
          ``d1`` the clean frame-1 depth field bilinear over the object's pixels (the depth noise already added
          stays; the depth gradient along the tracking error is added);
        - otherwise (the end left the object): background, U[bg_shift_m] behind the frame-0 depth.

        ``d1`` is indexed by start pixel, so ``d1(start + e)`` is the frame-1 depth of the neighbouring track, which
        equals frame 1's depth at ``end + e`` where the flow is locally a translation (true for the small motions of
        one frame pair); "off the object" is judged on the frame-0 mask. The sensor effects already applied
        (noise, quantisation) stay as they were at the true end. Tracks without a frame-1 depth, clean or noisy
        (e.g. a background value ``occluded_tracks`` filled in), and those in ``end_depth_set``, are left as they
        are.
        """
        e = self.flow - self.clean_flow
        moved = (self.mask & self.valid & (self.depth1 > 0) & (self.clean_depth1 > 0) & ~self.end_depth_set
                 & (np.abs(e).max(axis=0) > 1e-4))
        if not moved.any():
            return
        h, w = self.shape
        ys, xs = np.nonzero(moved)
        qx, qy = xs + e[0, ys, xs].astype(np.float64), ys + e[1, ys, xs].astype(np.float64)
        nx, ny = np.rint(qx).astype(np.int64), np.rint(qy).astype(np.int64)
        d1 = self.clean_depth1.astype(np.float64)
        ok = self.object_mask & (d1 > 0)
        on = (nx >= 0) & (nx < w) & (ny >= 0) & (ny < h)
        on[on] = ok[ny[on], nx[on]]
        at_q = sample_on_mask(d1[None], ok, np.stack([qx[on], qy[on]], 1))[:, 0]
        self.depth1[ys[on], xs[on]] += (at_q - d1[ys[on], xs[on]]).astype(np.float32)
        off_y, off_x = ys[~on], xs[~on]
        z0 = self.depth0[off_y, off_x]
        bg = z0 + rng.uniform(*bg_shift_m, size=off_y.size).astype(np.float32)
        self.depth1[off_y, off_x] = np.where(z0 > 0, bg, 0.0).astype(np.float32)

    def observation(self) -> dict[str, np.ndarray]:
        """The model inputs: depth (H,W) m (0 off-mask / holes), flow (3,H,W) = (du px, dv px, dz m), valid.

        A track is valid where it was reported, is on the mask, both depths exist and |dz| <= max_abs_dz (when
        set); invalid tracks are 0.
        """
        m = self.mask
        depth = np.where(m, self.depth0, 0.0).astype(np.float32)
        valid = (self.valid & m & (depth > 0) & (self.depth1 > 0) & np.isfinite(self.flow).all(axis=0)
                 & np.isfinite(self.depth1) & np.isfinite(depth))
        dz = np.where(valid, self.depth1 - depth, 0.0)
        if self.max_abs_dz > 0:
            valid &= np.abs(dz) <= self.max_abs_dz
            dz = np.where(valid, dz, 0.0)
        flow = np.where(valid[None], np.concatenate([self.flow, dz[None]], axis=0), 0.0).astype(np.float32)
        return {"depth": depth, "flow": flow, "mask": m.copy(), "valid": valid}


# --------------------------------------------------------------------------------------------------- helpers
def log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def smooth_field(shape: tuple[int, int], corr_px: float, rng: np.random.Generator) -> np.ndarray:
    """Zero-mean, unit-std Gaussian random field (H, W) float32 with Gaussian correlation length ``corr_px``
    (filter sigma, pixels): FFT-filtered white noise, drawn on a grid coarsened to ~2 samples per ``corr_px``
    and bilinearly upsampled (cheap at any resolution)."""
    h, w = shape
    f = max(1, int(corr_px // 2))
    hl, wl = (h, w) if f == 1 else (-(-h // f) + 1, -(-w // f) + 1)
    white = rng.standard_normal((hl, wl), dtype=np.float32)
    fy = sfft.fftfreq(hl)[:, None]
    fx = sfft.rfftfreq(wl)[None, :]
    spec = sfft.rfft2(white) * np.exp(-2.0 * (np.pi * corr_px / f) ** 2 * (fx ** 2 + fy ** 2)).astype(np.float32)
    field = sfft.irfft2(spec, s=(hl, wl)).astype(np.float32)
    if f > 1:
        field = cv2.resize(field, (wl * f, hl * f), interpolation=cv2.INTER_LINEAR)[:h, :w]
    field -= field.mean()
    std = field.std()
    return field / std if std > 0 else field


def boundary_band(mask: np.ndarray, width_px: float) -> np.ndarray:
    """Mask pixels within ``width_px`` (>= 1 pixel) of the mask's outside (H, W) bool (the image border counts
    as outside): the mask minus its erosion by a disc of that radius."""
    if not mask.any():
        return mask.copy()
    r = max(1.0, float(width_px))
    k = int(np.floor(r))
    yy, xx = np.mgrid[-k:k + 1, -k:k + 1]
    disc = ((yy ** 2 + xx ** 2) <= r * r).astype(np.uint8)
    inner = cv2.erode(mask.astype(np.uint8), disc, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return mask & (inner == 0)


def shift_bool(mask: np.ndarray, dy: int, dx: int) -> np.ndarray:
    """``out[v, u] = mask[v - dy, u - dx]`` with False shifted in."""
    out = np.zeros_like(mask)
    h, w = mask.shape
    ys, yd = (slice(0, h - dy), slice(dy, h)) if dy >= 0 else (slice(-dy, h), slice(0, h + dy))
    xs, xd = (slice(0, w - dx), slice(dx, w)) if dx >= 0 else (slice(-dx, w), slice(0, w + dx))
    out[yd, xd] = mask[ys, xs]
    return out


def blob(candidates: np.ndarray, n: int, rng: np.random.Generator, roughness: np.ndarray) -> np.ndarray:
    """Flat indices of an irregular blob of ``n`` pixels among ``candidates`` (flat indices into an image of
    the shape of ``roughness``): the ``n`` candidates nearest a random candidate, the distance perturbed by the
    smooth field ``roughness`` (H, W) so that the blob's border is irregular."""
    n = min(int(n), candidates.size)
    if n <= 0:
        return candidates[:0]
    if n == candidates.size:
        return candidates
    w = roughness.shape[1]
    cy, cx = divmod(int(candidates[rng.integers(candidates.size)]), w)
    yy, xx = np.divmod(candidates, w)
    score = np.hypot(yy - cy, xx - cx) * (1.0 + 0.6 * roughness.ravel()[candidates])
    return candidates[np.argpartition(score, n - 1)[:n]]


# --------------------------------------------------------------------------------------------- the registry
TRANSFORMS: dict[str, type["AugTransform"]] = {}


def register(name: str) -> Callable[[type], type]:
    """Register a transform class under the name of its ``AugmentConfig`` block."""
    def deco(cls: type) -> type:
        if name not in TRANSFORM_FIELDS:
            raise ValueError(f"transform {name!r} has no config block in AugmentConfig")
        if name in TRANSFORMS:
            raise ValueError(f"transform {name!r} registered twice")
        cls.name = name
        TRANSFORMS[name] = cls
        return cls
    return deco


class AugTransform(ABC):
    """One atomic augmentation; ``__call__`` mutates the state in place."""

    name: ClassVar[str] = ""

    def __init__(self, cfg):
        self.cfg = cfg

    @property
    def prob(self) -> float:
        return float(self.cfg.prob)

    @abstractmethod
    def __call__(self, s: AugState, rng: np.random.Generator) -> None:
        """Apply the transform to ``s`` in place, drawing from ``rng``."""


# ------------------------------------------------------------------------------------------ depth (Table 3)
@register("depth_white")
class DepthWhite(AugTransform):
    """Frame-0 depth += N(0, sigma), sigma = sigma_m * LogU[log_scale]."""

    def __call__(self, s, rng):
        sigma = self.cfg.sigma_m * log_uniform(rng, *self.cfg.log_scale)
        on = s.depth0 > 0
        s.depth0[on] += (sigma * rng.standard_normal(int(on.sum()))).astype(np.float32)


@register("depth_correlated")
class DepthCorrelated(AugTransform):
    """Frame-0 depth += sigma * smooth field (correlation length LogU[corr_px] native px)."""

    def __call__(self, s, rng):
        sigma = self.cfg.sigma_m * log_uniform(rng, *self.cfg.log_scale)
        f = smooth_field(s.shape, s.px(log_uniform(rng, *self.cfg.corr_px)), rng)
        on = s.depth0 > 0
        s.depth0[on] += sigma * f[on]


@register("depth_boundary")
class DepthBoundary(AugTransform):
    """Frame-0 depth reads 0 in a band of U[width_px] native px along the mask boundary."""

    def __call__(self, s, rng):
        s.depth0[boundary_band(s.mask, s.px(rng.uniform(*self.cfg.width_px)))] = 0.0


class _MaskIter(AugTransform):
    """U{iters} blobs, each U[area] of the remaining candidate area; set to 0 or shifted by +-U[shift_m]."""

    @abstractmethod
    def target(self, s: AugState) -> np.ndarray:
        """The (H, W) float32 array the regions modify in place."""

    @abstractmethod
    def candidates(self, s: AugState) -> np.ndarray:
        """(H, W) bool pixels regions may cover."""

    def partner(self, s: AugState) -> np.ndarray | None:
        """The (H, W) array a persistent shift also moves (None: no persistence)."""
        return None

    def __call__(self, s, rng):
        c = self.cfg
        img = self.target(s)
        remaining = self.candidates(s).ravel().copy()
        rough = smooth_field(s.shape, max(1.0, 0.1 * max(s.shape)), rng)
        flat = img.reshape(-1)
        for _ in range(int(rng.integers(c.iters[0], c.iters[1] + 1))):
            cand = np.flatnonzero(remaining)
            n = int(round(rng.uniform(*c.area) * cand.size))
            region = blob(cand, n, rng, rough)
            if region.size == 0:
                break
            remaining[region] = False
            if rng.random() < c.p_zero:
                flat[region] = 0.0
            else:
                shift = (1.0 if rng.random() < c.p_positive else -1.0) * rng.uniform(*c.shift_m)
                targets = [flat]
                other = self.partner(s)
                if other is not None and rng.random() < c.p_persistent:
                    targets.append(other.reshape(-1))
                for t in targets:
                    t[region] = np.where(t[region] > 0, np.maximum(t[region] + shift, 0.01), 0.0)


@register("depth_mask_iter")
class DepthMaskIter(_MaskIter):
    """Table 3 depth mask iterations on frame-0 depth (40% holes, 60% wrong by 3-50 cm); a wrong region may
    persist into frame 1 (``p_persistent``)."""

    def target(self, s):
        return s.depth0

    def candidates(self, s):
        return s.mask & (s.depth0 > 0)

    def partner(self, s):
        return s.depth1


# ------------------------------------------------------------------------------------- pixel flow (Table 3)
@register("flow_xy_white")
class FlowXYWhite(AugTransform):
    """Tracks += N(0, sigma) px per axis, sigma = sigma_px * LogU[log_scale] native px."""

    def __call__(self, s, rng):
        sigma = s.px(self.cfg.sigma_px * log_uniform(rng, *self.cfg.log_scale))
        s.flow += sigma * rng.standard_normal(s.flow.shape, dtype=np.float32)


@register("flow_z_white")
class FlowZWhite(AugTransform):
    """Frame-1 depth at the tracks += N(0, sigma) (the flow-z noise)."""

    def __call__(self, s, rng):
        sigma = self.cfg.sigma_m * log_uniform(rng, *self.cfg.log_scale)
        on = s.depth1 > 0
        s.depth1[on] += (sigma * rng.standard_normal(int(on.sum()))).astype(np.float32)


@register("flow_z_correlated")
class FlowZCorrelated(AugTransform):
    """Frame-1 depth at the tracks += sigma * smooth field."""

    def __call__(self, s, rng):
        sigma = self.cfg.sigma_m * log_uniform(rng, *self.cfg.log_scale)
        f = smooth_field(s.shape, s.px(log_uniform(rng, *self.cfg.corr_px)), rng)
        on = s.depth1 > 0
        s.depth1[on] += sigma * f[on]


@register("flow_z_mask_iter")
class FlowZMaskIter(_MaskIter):
    """Table 3 flow-z mask iterations: blobs of tracks whose frame-1 depth is off by +-U[1, 50] mm."""

    def target(self, s):
        return s.depth1

    def candidates(self, s):
        return s.mask & s.valid & (s.depth1 > 0)


@register("flow_z_boundary")
class FlowZBoundary(AugTransform):
    """Tracks starting in a boundary band lose their frame-1 depth (invalid)."""

    def __call__(self, s, rng):
        s.depth1[boundary_band(s.mask, s.px(rng.uniform(*self.cfg.width_px)))] = 0.0


# --------------------------------------------------------------------------------- sparse tracks, mask subset
@register("track_dropout")
class TrackDropout(AugTransform):
    """Keep only LogU[keep_frac] of the valid tracks (at least min_tracks): sparse tracker output."""

    def __call__(self, s, rng):
        idx = np.flatnonzero(s.valid & s.mask)
        keep = max(self.cfg.min_tracks, int(round(log_uniform(rng, *self.cfg.keep_frac) * idx.size)))
        if keep >= idx.size:
            return
        drop = rng.choice(idx, size=idx.size - keep, replace=False)
        s.valid.reshape(-1)[drop] = False


def keep_region(idx: np.ndarray, keep: int, shape: tuple[int, int], p_half_plane: float, rng: np.random.Generator,
                keep_blob: bool = False) -> np.ndarray:
    """``keep`` of the flat pixel indices ``idx``: a random half-plane (``p_half_plane``), else an irregular blob
    (``keep_blob``) or what is left after removing one (the same draws either way)."""
    h, w = shape
    if rng.random() < p_half_plane:
        yy, xx = np.divmod(idx, w)
        a = rng.uniform(0, 2 * np.pi)
        return idx[np.argpartition(np.cos(a) * xx + np.sin(a) * yy, keep - 1)[:keep]]
    rough = smooth_field(shape, max(1.0, 0.1 * max(h, w)), rng)
    if keep_blob:
        return blob(idx, keep, rng, rough)
    return np.setdiff1d(idx, blob(idx, idx.size - keep, rng, rough), assume_unique=True)


@register("track_patch")
class TrackPatch(AugTransform):
    """Keep only the valid tracks of one region holding U[keep_frac] of them (at least min_tracks)."""

    def __call__(self, s, rng):
        idx = np.flatnonzero(s.valid & s.mask)
        keep = max(self.cfg.min_tracks, int(round(rng.uniform(*self.cfg.keep_frac) * idx.size)))
        if keep >= idx.size:
            return
        kept = keep_region(idx, keep, s.shape, self.cfg.p_half_plane, rng, keep_blob=True)
        s.valid.reshape(-1)[np.setdiff1d(idx, kept, assume_unique=True)] = False


@register("subset_mask")
class SubsetMask(AugTransform):
    """Keep U[keep_frac] of the object mask: a half-plane cut (p_half_plane) or the removal of a blob."""

    def __call__(self, s, rng):
        idx = np.flatnonzero(s.mask)
        keep = max(s.min_mask_pixels, int(round(rng.uniform(*self.cfg.keep_frac) * idx.size)))
        if keep >= idx.size:
            return
        new = np.zeros(s.shape[0] * s.shape[1], dtype=bool)
        new[keep_region(idx, keep, s.shape, self.cfg.p_half_plane, rng)] = True
        s.mask = new.reshape(s.shape)


# ------------------------------------------------------------------------------------ realistic depth sensor
@register("sensor_noise")
class SensorNoise(AugTransform):
    """Stereo noise sigma(z) = LogU[sigma_ref_m] * (z / z_ref)^2, independently in both frames."""

    def __call__(self, s, rng):
        ref = log_uniform(rng, *self.cfg.sigma_ref_m)
        for d in (s.depth0, s.depth1):
            on = d > 0
            z = d[on]
            d[on] = z + (ref * (z / self.cfg.z_ref_m) ** 2 * rng.standard_normal(z.size)).astype(np.float32)


@register("quantize")
class Quantize(AugTransform):
    """Both frames' depth rounded to step_m (uint16 millimetre depth files)."""

    def __call__(self, s, rng):
        q = self.cfg.step_m
        for d in (s.depth0, s.depth1):
            on = d > 0
            d[on] = np.maximum(np.round(d[on] / q) * q, q)


@register("flying_pixels")
class FlyingPixels(AugTransform):
    """U[frac] of a boundary band read U[offset_m] too far (mixed with the background), both frames."""

    def __call__(self, s, rng):
        band = np.flatnonzero(boundary_band(s.mask, s.px(rng.uniform(*self.cfg.width_px))))
        if band.size == 0:
            return
        frac = rng.uniform(*self.cfg.frac)
        for d in (s.depth0, s.depth1):
            pick = band[rng.random(band.size) < frac]
            flat = d.reshape(-1)
            on = pick[flat[pick] > 0]
            flat[on] += rng.uniform(*self.cfg.offset_m, size=on.size).astype(np.float32)


@register("shadow_holes")
class ShadowHoles(AugTransform):
    """A one-sided (left or right) boundary band reads 0 in frame 0; tracks from a (separately drawn) band
    lose their frame-1 depth."""

    def __call__(self, s, rng):
        side = 1 if rng.random() < 0.5 else -1
        for d in (s.depth0, s.depth1):
            w = max(1, int(round(s.px(rng.uniform(*self.cfg.width_px)))))
            band = s.mask & ~shift_bool(s.mask, 0, side * w)
            d[band] = 0.0


# ----------------------------------------------------------------------------------------- realistic tracker
@register("flow_xy_correlated")
class FlowXYCorrelated(AugTransform):
    """Tracks += sigma * smooth field per axis (spatially correlated tracker drift)."""

    def __call__(self, s, rng):
        sigma = s.px(self.cfg.sigma_px * log_uniform(rng, *self.cfg.log_scale))
        corr = s.px(log_uniform(rng, *self.cfg.corr_px))
        for k in range(2):
            s.flow[k] += sigma * smooth_field(s.shape, corr, rng)


@register("track_outliers")
class TrackOutliers(AugTransform):
    """LogU[frac] of the tracks jump U[offset_px] native px in a random direction. Their frame-1 depth becomes
    what frame 1 shows near the wrong end: the frame-1 depth of the frame-0 pixel at the same offset when that
    is on the object (flow is locally smooth), else background U[bg_shift_m] behind the frame-0 depth."""

    def __call__(self, s, rng):
        idx = np.flatnonzero(s.valid & s.mask)
        n = int(round(log_uniform(rng, *self.cfg.frac) * idx.size))
        if n == 0:
            return
        pick = rng.choice(idx, size=n, replace=False)
        h, w = s.shape
        r = s.px(1.0) * rng.uniform(*self.cfg.offset_px, size=n)
        a = rng.uniform(0, 2 * np.pi, size=n)
        du, dv = r * np.cos(a), r * np.sin(a)
        s.flow[0].reshape(-1)[pick] += du.astype(np.float32)
        s.flow[1].reshape(-1)[pick] += dv.astype(np.float32)
        yy, xx = np.divmod(pick, w)
        qy, qx = np.rint(yy + dv).astype(int), np.rint(xx + du).astype(int)
        inside = (qy >= 0) & (qy < h) & (qx >= 0) & (qx < w)
        on_obj = np.zeros(n, dtype=bool)
        on_obj[inside] = s.mask[qy[inside], qx[inside]]
        d1 = s.depth1.reshape(-1)
        d0 = s.depth0.reshape(-1)
        d1[pick[on_obj]] = s.depth1[qy[on_obj], qx[on_obj]]
        bg = pick[~on_obj]
        d1[bg] = np.where(d0[bg] > 0, d0[bg] + rng.uniform(*self.cfg.bg_shift_m, size=bg.size), 0.0)
        s.end_depth_set.reshape(-1)[pick] = True


@register("occluded_tracks")
class OccludedTracks(AugTransform):
    """Tracks of points hidden in frame 1: dropped (the tracker flags them) with drop_prob; otherwise they drift
    by N(0, U[0, xy_sigma_px]) native px and keep their wrong frame-1 depth; a missing frame-1 depth (the point
    left the object) becomes background U[bg_shift_m] behind with bg_prob."""

    def __call__(self, s, rng):
        occ = s.valid & s.mask & ~s.visible
        if not occ.any():
            return
        if rng.random() < self.cfg.drop_prob:
            s.valid[occ] = False
            return
        sigma = s.px(rng.uniform(0.0, self.cfg.xy_sigma_px))
        n = int(occ.sum())
        for k in range(2):
            s.flow[k][occ] += (sigma * rng.standard_normal(n)).astype(np.float32)
        if rng.random() < self.cfg.bg_prob:
            hole = occ & (s.depth1 <= 0) & (s.depth0 > 0)
            s.depth1[hole] = s.depth0[hole] + rng.uniform(*self.cfg.bg_shift_m, size=int(hole.sum()))



@register("flow_xy_boundary_bias")
class FlowBoundaryBias(AugTransform):
    """Tracks near the outline report their flow times ``1 - s * exp(-d / w)``: a window tracker straddling the
    outline is pulled towards the static background (d = distance to the outside, native px)."""

    def __call__(self, s, rng):
        if not s.mask.any():
            return
        padded = np.pad(s.mask.astype(np.uint8), 1)
        d = cv2.distanceTransform(padded, cv2.DIST_L2, 3)[1:-1, 1:-1]
        shrink = rng.uniform(*self.cfg.shrink)
        factor = 1.0 - shrink * np.exp(-d / s.px(rng.uniform(*self.cfg.width_px)))
        s.flow *= np.where(s.mask, factor, 1.0).astype(np.float32)[None]


# ------------------------------------------------------------------------------------------------ pipeline
class Augmenter:
    """The enabled transforms of an ``AugmentConfig``, applied in a random order per sample, then the frame-1
    depth lookup at the reported track ends (``track_end_depth``)."""

    def __init__(self, cfg: AugmentConfig):
        missing = [n for n in TRANSFORM_FIELDS if n not in TRANSFORMS]
        if missing:
            raise RuntimeError(f"augment config blocks without a transform: {missing}")
        self.cfg = cfg
        self.transforms = [TRANSFORMS[n](getattr(cfg, n)) for n in TRANSFORM_FIELDS if getattr(cfg, n).enabled]

    @property
    def names(self) -> list[str]:
        return [t.name for t in self.transforms]

    def state(self, sample: dict) -> AugState:
        return AugState.from_sample(sample, self.cfg.native_focal_px, self.cfg.min_mask_pixels, self.cfg.max_abs_dz)

    def __call__(self, sample: dict, rng: np.random.Generator) -> AugState:
        """Noisy state of a clean sample (see ``AugState.observation`` for the model inputs)."""
        s = self.state(sample)
        clean = self.cfg.clean_prob > 0 and rng.random() < self.cfg.clean_prob   # no draw when off
        for i in rng.permutation(len(self.transforms)):
            t = self.transforms[i]
            if clean and t.name not in self.cfg.clean_keep:
                continue
            if rng.random() < t.prob:
                t(s, rng)
        return self._end_depths(s, rng)

    def apply_only(self, sample: dict, name: str, rng: np.random.Generator) -> AugState:
        """The clean sample with transform ``name`` alone applied (forced, prob ignored), then the track-end
        depth lookup when enabled; for pictures/tests."""
        s = self.state(sample)
        TRANSFORMS[name](getattr(self.cfg, name))(s, rng)
        return self._end_depths(s, rng)

    def _end_depths(self, s: AugState, rng: np.random.Generator) -> AugState:
        if self.cfg.track_end_depth.enabled:
            s.follow_track_ends(self.cfg.track_end_depth.bg_shift_m, rng)
        return s

