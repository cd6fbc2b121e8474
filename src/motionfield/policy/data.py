"""Policy data: labeled videos -> frames at the policy resolution, the episode split, normalisation,
augmentation and batches.

Preprocessing is shared by training and ``Policy.predict``: :func:`view_box` frames the observation (the whole
image or a box around the object and target), :func:`crop_observation` cuts and resizes it to the policy
resolution (K updated with ``geometry.crop_resize_K``), :func:`intrinsics_channels` gives its intrinsics map.

Randomness is stateless: the frames of training step ``s`` (rank ``r``) and their augmentation are functions of
(seed, s, r) only (:func:`step_positions`, :func:`augment_rng`), so a resumed run sees exactly the batches an
uninterrupted one would have seen.
"""
from __future__ import annotations

import dataclasses
import functools
from dataclasses import asdict, dataclass
from typing import Any, Callable, Sequence

import cv2
import numpy as np
import torch
from scipy import ndimage

from motionfield.geometry import (GeometryError, crop_resize, crop_resize_K, intrinsics_map, kabsch, project,
                                  unproject)
from motionfield.label.dataset import LabeledVideo
from motionfield.policy.config import HORIZON_COMPOSE, AugmentConfig, NormConfig, PolicyConfig

_SPLIT_STREAM, _ORDER_STREAM, _AUG_STREAM = 3, 11, 13


class PolicyDataError(ValueError):
    """The labeled data cannot train a policy (no usable frames, empty split); the message says where."""


# ------------------------------------------------------------------------------------------ preprocessing
Box = tuple[int, int, int, int]


def _full_box(mask_object: np.ndarray, mask_target: np.ndarray, out_hw: tuple[int, int], margin: float,
              min_px: int) -> Box:
    H, W = mask_object.shape
    return 0, 0, W, H


def _crop_box(mask_object: np.ndarray, mask_target: np.ndarray, out_hw: tuple[int, int], margin: float,
              min_px: int) -> Box:
    """Integer box (pixel edges) around the union of the masks: ``margin`` of its size on each side, widened to
    the policy's aspect ratio w/h, at least ``min_px`` high; may extend past the image (zero padded)."""
    union = mask_object | mask_target
    rows, cols = np.flatnonzero(union.any(axis=1)), np.flatnonzero(union.any(axis=0))
    if rows.size == 0:
        return _full_box(mask_object, mask_target, out_hw, margin, min_px)
    y0, y1, x0, x1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    aspect = out_hw[1] / out_hw[0]
    bh, bw = (y1 - y0) * (1 + 2 * margin), (x1 - x0) * (1 + 2 * margin)
    bh = max(bh, bw / aspect, float(min_px))
    bh_i = int(np.ceil(bh - 1e-9))
    bw_i = max(1, int(round(bh_i * aspect)))
    bx0 = int(np.floor((x0 + x1 - bw_i) / 2.0 + 0.5))
    by0 = int(np.floor((y0 + y1 - bh_i) / 2.0 + 0.5))
    return bx0, by0, bx0 + bw_i, by0 + bh_i


#: How the policy frames an observation: the whole image, or a box around the object and the target (the
#: intrinsics map carries the crop's K, so the geometry is unchanged and the model sees more object pixels).
VIEWS: dict[str, Callable[..., Box]] = {"full": _full_box, "crop": _crop_box}


def view_box(cfg: PolicyConfig, mask_object: np.ndarray, mask_target: np.ndarray) -> Box:
    """The box (x0, y0, x1, y1), pixel edges, the policy sees of a frame with these masks."""
    return VIEWS[cfg.view](np.asarray(mask_object, bool), np.asarray(mask_target, bool), (cfg.height, cfg.width),
                           cfg.crop_margin, cfg.crop_min_px)


def crop_observation(rgb: np.ndarray, depth: np.ndarray, mask_object: np.ndarray, mask_target: np.ndarray,
                     K: np.ndarray, box: Box, out_hw: tuple[int, int]) -> dict[str, np.ndarray]:
    """One frame cut to ``box`` and resized to the policy resolution ``out_hw`` = (h, w).

    Args: rgb (H,W,3) uint8, depth (H,W) float32 m (0 = hole), masks (H,W) bool, K (3,3).
    Returns dict rgb (h,w,3) uint8 (bilinear), depth (h,w) float32 (nearest: no mixing across edges or holes),
    mask_object / mask_target (h,w) bool (nearest), K (3,3) of the output (``geometry.crop_resize_K``).
    Outside the image: zeros (no measurement, off the masks).
    """
    near = "nearest"
    return {
        "rgb": crop_resize(np.ascontiguousarray(rgb), box, out_hw, "linear"),
        "depth": crop_resize(np.ascontiguousarray(depth, dtype=np.float32), box, out_hw, near),
        "mask_object": crop_resize(np.asarray(mask_object, bool), box, out_hw, near),
        "mask_target": crop_resize(np.asarray(mask_target, bool), box, out_hw, near),
        "K": crop_resize_K(K, box, out_hw),
    }


def crop_labels(field: np.ndarray, valid: np.ndarray, box: Box, out_hw: tuple[int, int]
                ) -> tuple[np.ndarray, np.ndarray]:
    """Label field (4,H,W) m and validity (H,W) cut and resized like the depth (nearest)."""
    f = crop_resize(np.ascontiguousarray(field.transpose(1, 2, 0), dtype=np.float32), box, out_hw, "nearest")
    return f.transpose(2, 0, 1).copy(), crop_resize(np.asarray(valid, bool), box, out_hw, "nearest")


def intrinsics_channels(K: np.ndarray, hw: tuple[int, int], variant: str, f_ref: float) -> np.ndarray:
    """Intrinsics maps (B,C,h,w) float32 of intrinsics K (B,3,3) at the policy resolution."""
    K = np.asarray(K, np.float64).reshape(-1, 3, 3)
    return np.stack([intrinsics_map(k, hw[0], hw[1], variant, f_ref) for k in K])


# ---------------------------------------------------------------------------------------------- horizon
def nearest_labeled(valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For every pixel of each label (J,H,W bool validity): the distance (J,H,W float32 px, inf where a label
    has no pixel) to the nearest labeled pixel and that pixel's flat index (J,H,W int64)."""
    J, H, W = valid.shape
    dist = np.full((J, H, W), np.inf, np.float32)
    flat = np.zeros((J, H, W), np.int64)
    for j in range(J):
        if valid[j].any():
            d, (iv, iu) = ndimage.distance_transform_edt(~valid[j], return_indices=True)
            dist[j], flat[j] = d, iv * W + iu
    return dist, flat


def compose_fields(fields: np.ndarray, valid: np.ndarray, K: np.ndarray, snap_px: float = 0.0,
                   nearest: tuple[np.ndarray, np.ndarray] | None = None,
                   motions: Sequence[np.ndarray | None] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The motion over a chain of consecutive labels: label 0 spans frame t -> t + s, label j frame
    t + j s -> t + (j + 1) s (``s`` = the labels' stride).

    Each labeled pixel p of label 0 is followed: P_0 = unproject(p, Z_0(p)), P_{j+1} = P_j + F_motion_j(q_j),
    q_j = the nearest pixel of ``project(P_j)`` in label j (q_0 = p). Where that pixel has no label, q_j is the
    nearest labeled pixel of label j within ``snap_px`` pixels (0 = the pixel itself only): a sparse label
    (the direct method's, on ~36% of the mask) would otherwise lose a chained track at every hop that lands
    between two of its tracks. A pixel whose track leaves the image or lands farther than ``snap_px`` from label
    j's validity is dropped (off the mask). A point that lands on the object away from its visible surface
    (turned out of view, or drifted in depth) is not: it reads the motion of the surface at that pixel. With the
    simulator's exact labels that costs 1-3% of the turn on the tiny preset's rotate, push, track and insert
    demos (up to 4.6 deg on one 5-frame label); the estimator's labels lose more, see :func:`compose_rigid`.

    ``motions`` (the lever composition, ``policy.horizon_compose=lever``): the J labels' rigid motions
    (:func:`label_rigid_motion`; None for a label without one: no correction there). A chained point P that lands
    at pixel q, where label j sees the surface point X_q, then moves by F_motion_j(q) + (R_j - I)(P - X_q): the
    motion of X_q plus label j's rotation of the lever arm X_q -> P, which is P's own motion when the object moves
    rigidly. Exact for a rigid object's exact labels wherever the chain stays on the labels (also for the rounding
    to pixel q), where the plain chain moves P as X_q.

    Args: fields (J,4,H,W) float32 [Z, dX, dY, dZ] m of the J labels, each in its own frame's camera frame (a
    fixed camera: all the same frame); valid (J,H,W) bool; K (3,3); nearest: :func:`nearest_labeled` of
    ``valid`` (computed here when None and ``snap_px`` > 0).
    Returns field (4,H,W) float32 = [Z_0, P_J - P_0] on the kept pixels (0 elsewhere), valid (H,W) bool.
    """
    J, _, H, W = fields.shape
    if snap_px > 0 and nearest is None:
        nearest = nearest_labeled(valid)
    vs, us, P0 = labeled_points(fields[0], valid[0], K)
    P = P0 + fields[0, 1:, vs, us].astype(np.float64)
    keep = np.arange(vs.size)
    for j in range(1, J):
        q = np.rint(project(P, K)).astype(np.int64) if P.shape[0] else np.zeros((0, 2), np.int64)
        ok = (q[:, 0] >= 0) & (q[:, 0] < W) & (q[:, 1] >= 0) & (q[:, 1] < H)
        if snap_px > 0:
            ok[ok] = nearest[0][j, q[ok, 1], q[ok, 0]] <= snap_px
        else:
            ok[ok] = valid[j, q[ok, 1], q[ok, 0]]
        q, P, keep = q[ok], P[ok], keep[ok]
        if snap_px > 0:                                  # read the motion at the nearest labeled pixel
            f = nearest[1][j, q[:, 1], q[:, 0]]
            q = np.stack([f % W, f // W], axis=1)
        move = fields[j, 1:, q[:, 1], q[:, 0]].astype(np.float64)
        if motions is not None and motions[j] is not None:   # the lever arm from the surface seen at q to P
            X = unproject(q.astype(np.float64), fields[j, 0, q[:, 1], q[:, 0]].astype(np.float64), K)
            move += (P - X) @ (motions[j][:3, :3] - np.eye(3)).T
        P = P + move
    out = np.zeros((4, H, W), np.float32)
    ok_mask = np.zeros((H, W), bool)
    kv, ku = vs[keep], us[keep]
    ok_mask[kv, ku] = True
    out[0, kv, ku] = fields[0, 0, kv, ku]
    out[1:, kv, ku] = (P - P0[keep]).T.astype(np.float32)
    return out, ok_mask


def labeled_points(field: np.ndarray, valid: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A label's labeled pixels with a depth (field (4,H,W), valid (H,W)): rows vs, columns us and their 3D points
    (N,3 float64 m) at the label's depth Z."""
    vs, us = np.nonzero(valid & (field[0] > 0))
    return vs, us, unproject(np.stack([us, vs], axis=1).astype(np.float64), field[0, vs, us].astype(np.float64), K)


def label_rigid_motion(field: np.ndarray, valid: np.ndarray, K: np.ndarray) -> np.ndarray | None:
    """A label's own rigid motion: the least-squares Kabsch fit (4,4) of its labeled points (field (4,H,W) at its
    depth Z) to their moved points; None when fewer than 3 pixels are labeled or they are collinear."""
    vs, us, X = labeled_points(field, valid, K)
    if vs.size < 3:
        return None
    try:
        return kabsch(X, X + field[1:, vs, us].T.astype(np.float64))
    except GeometryError:  # collinear / coincident points: the rotation is undetermined
        return None


def compose_rigid(fields: np.ndarray, valid: np.ndarray, K: np.ndarray,
                  motions: Sequence[np.ndarray | None] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The motion over a chain of consecutive labels (as :func:`compose_fields`) as the product of each label's
    own rigid motion (:func:`label_rigid_motion`, or ``motions``: those of the J labels, computed once per video
    by :func:`horizon_labels`): T = T_{J-1} ... T_0, applied to every labeled pixel of label 0.

    Returns field (4,H,W) float32 = [Z_0, T P_0 - P_0] on label 0's labeled pixels (0 elsewhere) and valid (H,W)
    bool; nothing is valid when a label of the chain has no rigid motion (fewer than 3 labeled pixels, collinear).

    Exact for a rigid object's exact labels; :func:`compose_fields` moves a chained point that lands away from the
    visible surface by that surface's motion. On the tiny preset's demos (``policy.horizon_compose=rigid``, README
    Horizon) it keeps the estimator's turn that the chain loses on push and insert (yaw gain against the
    simulator's labels 0.68 -> 0.82 and 0.51 -> 0.76). A least-squares fit per label is ill-conditioned on a
    thin object (the wrench's handle), where one bad label spoils the product: there the chain is the better
    composition.
    """
    J, _, H, W = fields.shape
    out = np.zeros((4, H, W), np.float32)
    if motions is None:
        motions = [label_rigid_motion(fields[j], valid[j], K) for j in range(J)]
    if any(T is None for T in motions):
        return out, np.zeros((H, W), bool)
    T = np.eye(4)
    for Tj in motions:
        T = Tj @ T
    vs, us, P0 = labeled_points(fields[0], valid[0], K)
    ok = np.zeros((H, W), bool)
    ok[vs, us] = True
    out[0, vs, us] = fields[0, 0, vs, us]
    out[1:, vs, us] = (P0 @ T[:3, :3].T + T[:3, 3] - P0).T.astype(np.float32)
    return out, ok


def horizon_labels(lv: LabeledVideo, stride: int, horizon: int, snap_px: float = 0.0, compose: str = "chain"
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Labels of ``lv`` over ``horizon`` consecutive label spans (``horizon * stride`` frames ahead):
    (field T,4,H,W float32, valid T,H,W bool), one per labeled frame t, composed with :func:`compose_fields`
    from the labels of frames t, t + stride, ... that exist; the chain stops at the first missing one (the
    video's end: the demonstrator's object is at rest after it), so every frame keeps a label.
    ``compose`` ``rigid`` composes each chain with :func:`compose_rigid` instead (``snap_px`` unused); ``lever``
    is the chain with each hop's lever-arm correction (:func:`compose_fields` with the labels' rigid motions).
    ``horizon`` 1 returns the labels themselves."""
    if compose not in HORIZON_COMPOSE:
        raise ValueError(f"horizon composition {compose!r}: must be one of {list(HORIZON_COMPOSE)}")
    if horizon == 1:
        return lv.field, lv.valid
    index = {int(f): i for i, f in enumerate(lv.frame)}
    fields, valids = np.empty_like(lv.field), np.empty_like(lv.valid)
    nearest = nearest_labeled(np.asarray(lv.valid, bool)) if snap_px > 0 and compose != "rigid" else None
    motions = ([label_rigid_motion(f, v, lv.K) for f, v in zip(lv.field, lv.valid)] if compose in ("rigid", "lever")
               else None)
    for i, f in enumerate(lv.frame):
        chain = [i]
        for j in range(1, horizon):
            nxt = index.get(int(f) + j * stride)
            if nxt is None:
                break
            chain.append(nxt)
        if compose == "rigid":
            fields[i], valids[i] = compose_rigid(lv.field[chain], lv.valid[chain], lv.K, [motions[c] for c in chain])
            continue
        near = (nearest[0][chain], nearest[1][chain]) if nearest is not None else None
        fields[i], valids[i] = compose_fields(lv.field[chain], lv.valid[chain], lv.K, snap_px, near,
                                              [motions[c] for c in chain] if motions is not None else None)
    return fields, valids


# ------------------------------------------------------------------------------------------------ frames
@dataclass
class FrameSet:
    """Labeled frames as the policy sees them (N frames of V videos), at the policy resolution h,w.

    Attributes:
        rgb: N,h,w,3 uint8. depth: N,h,w float32 m. mask_object, mask_target, valid: N,h,w bool.
        field: N,4,h,w float32 label [Z, dX, dY, dZ] m. K: N,3,3 of each frame's view (crop + resize).
        up: N,3 float64 the world's up direction (z of the video's ``T_bc``) in the camera frame.
        box: N,4 the view box in the source frame. video: N index into ``names``. frame: N source frame index.
        names: V video names.
    """

    rgb: np.ndarray
    depth: np.ndarray
    mask_object: np.ndarray
    mask_target: np.ndarray
    field: np.ndarray
    valid: np.ndarray
    K: np.ndarray
    up: np.ndarray
    box: np.ndarray
    video: np.ndarray
    frame: np.ndarray
    names: list[str]

    def __len__(self) -> int:
        return int(self.rgb.shape[0])

    @property
    def hw(self) -> tuple[int, int]:
        return tuple(self.depth.shape[1:])

    def subset(self, keep: np.ndarray) -> "FrameSet":
        """The frames where ``keep`` (N bool, or indices) holds; the same videos (``names``)."""
        per_frame = {f.name: getattr(self, f.name)[keep] for f in dataclasses.fields(self) if f.name != "names"}
        return dataclasses.replace(self, **per_frame)


_EMPTY_DTYPES = {"rgb": np.uint8, "depth": np.float32, "field": np.float32, "K": np.float64, "up": np.float64,
                 "box": np.int64}


def camera_up(T_bc: np.ndarray | None) -> np.ndarray:
    """The world's up direction (base-frame z) in the camera frame of a camera at pose ``T_bc`` (4,4; None =
    unknown = identity, so the optical axis)."""
    if T_bc is None:
        return np.array([0.0, 0.0, 1.0])
    return np.asarray(T_bc, np.float64)[2, :3].copy()


def build_frameset(videos: Sequence[LabeledVideo], cfg: PolicyConfig, stride: int = 1) -> FrameSet:
    """All frames of ``videos`` framed by ``cfg.view`` with at least ``cfg.train.min_valid_pixels`` labeled
    object pixels at the policy resolution; the label of a frame is the motion over ``cfg.horizon`` label
    spans of ``stride`` frames (:func:`horizon_labels`)."""
    hw = (cfg.height, cfg.width)
    keys = ("rgb", "depth", "mask_object", "mask_target", "field", "valid", "K", "up", "box")
    cols: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    vid, frm, names = [], [], []
    for vi, lv in enumerate(videos):                     # one video in memory at a time (a lazy sequence)
        names.append(lv.name)
        h_field, h_valid = horizon_labels(lv, stride, cfg.horizon, cfg.horizon_snap_px, cfg.horizon_compose)
        for t in range(len(lv)):
            box = view_box(cfg, lv.mask_object[t], lv.mask_target[t])
            obs = crop_observation(lv.rgb[t], lv.depth[t], lv.mask_object[t], lv.mask_target[t], lv.K, box, hw)
            field, valid = crop_labels(h_field[t], h_valid[t], box, hw)
            valid &= obs["mask_object"]
            if int(valid.sum()) < cfg.train.min_valid_pixels:
                continue
            for k in ("rgb", "depth", "mask_object", "mask_target", "K"):
                cols[k].append(obs[k])
            cols["field"].append(field * valid[None])
            cols["valid"].append(valid)
            cols["up"].append(camera_up(lv.T_bc))
            cols["box"].append(np.asarray(box, np.int64))
            vid.append(vi)
            frm.append(int(lv.frame[t]))
    h, w = hw
    shapes = {"rgb": (h, w, 3), "field": (4, h, w), "K": (3, 3), "up": (3,), "box": (4,)}
    arr = {k: np.stack(v) if v else np.zeros((0, *shapes.get(k, (h, w))), _EMPTY_DTYPES.get(k, bool))
           for k, v in cols.items()}
    return FrameSet(**arr, video=np.asarray(vid, np.int64), frame=np.asarray(frm, np.int64),
                    names=names)


def split_by_episode(names: Sequence[str], val_fraction: float, seed: int) -> tuple[list[str], list[str]]:
    """Videos (episodes) -> (train names, val names): a seeded choice of round(val_fraction * V) videos, at least
    one when ``val_fraction > 0`` and there are two or more videos, never all of them. Order as in ``names``."""
    names = list(names)
    n_val = int(round(val_fraction * len(names)))
    if val_fraction > 0 and len(names) >= 2:
        n_val = min(max(n_val, 1), len(names) - 1)
    else:
        n_val = 0
    rng = np.random.default_rng([int(seed), _SPLIT_STREAM])
    val = set(rng.permutation(sorted(names))[:n_val].tolist())
    return [n for n in names if n not in val], [n for n in names if n in val]


def evenly_spaced(n: int, k: int) -> np.ndarray:
    """``min(n, k)`` indices spread evenly over ``range(n)`` (all when ``k`` is 0)."""
    if k <= 0 or k >= n:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, k).round().astype(np.int64))


# --------------------------------------------------------------------------------------------- normaliser
@dataclass
class Normalizer:
    """Scaling inside the model, measured on the training frames; saved in the checkpoint.

    Network input depth: ``(depth - z_ref) / depth_scale_m`` on the masks (z_ref = the object's median input
    depth per frame) and the absolute channel ``(z_ref - depth_offset_m) / abs_depth_scale_m``; the depth head
    predicts ``(Z - z_ref) / depth_scale_m`` minus the (relative) input depth where present; the motion head
    ``F_motion / motion_scale_m``. ``f_ref`` normalises the intrinsics map's inverse-focal channels.
    """

    depth_offset_m: float
    abs_depth_scale_m: float
    depth_scale_m: float
    motion_scale_m: float
    f_ref: float

    @classmethod
    def fit(cls, fs: FrameSet, cfg: NormConfig) -> "Normalizer":
        if len(fs) == 0:
            raise PolicyDataError("cannot fit the normalisation on an empty training set")
        z_refs, rel, motion = [], [], []
        for i in range(len(fs)):
            z = object_depth_ref(fs.depth[i], fs.mask_object[i], fs.mask_target[i])
            if z is None:
                continue
            z_refs.append(z)
            v = fs.valid[i]
            rel.append(fs.field[i, 0][v] - z)
            motion.append(fs.field[i, 1:, v].ravel())
        z_arr = np.asarray(z_refs) if z_refs else np.asarray([0.5])
        rel_a = np.concatenate(rel) if rel else np.zeros(1)
        mot_a = np.concatenate(motion) if motion else np.zeros(1)
        return cls(
            depth_offset_m=float(np.median(z_arr)),
            abs_depth_scale_m=max(float(z_arr.std()), cfg.min_abs_depth_scale_m),
            depth_scale_m=max(float(np.sqrt(np.mean(rel_a ** 2))), cfg.min_depth_scale_m),
            motion_scale_m=max(float(np.sqrt(np.mean(mot_a ** 2))), cfg.min_motion_scale_m),
            f_ref=float(np.median(np.concatenate([fs.K[:, 0, 0], fs.K[:, 1, 1]]))),  # the views' focal lengths
        )

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Normalizer":
        return cls(**{k: float(d[k]) for k in cls.__dataclass_fields__})


def object_depth_ref(depth: np.ndarray, mask_object: np.ndarray, mask_target: np.ndarray) -> float | None:
    """Median measured depth (m) on the object's mask, else on the target's, else None."""
    for m in (mask_object, mask_target):
        d = depth[m & (depth > 0)]
        if d.size:
            return float(np.median(d))
    return None


# ------------------------------------------------------------------------------------------- augmentation
def occlude_mask(mask: np.ndarray, rng: np.random.Generator, cfg: AugmentConfig) -> np.ndarray:
    """Hide parts of a bool mask (h,w) under random rotated ellipses / rectangles placed on the object (a hand's
    or gripper's fingers), never more than ``cfg.max_drop_frac`` of it."""
    area = int(mask.sum())
    if area == 0:
        return mask
    ys, xs = np.nonzero(mask)
    side = float(max(ys.max() - ys.min() + 1, xs.max() - xs.min() + 1))
    h, w = mask.shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    keep_min = (1.0 - cfg.max_drop_frac) * area
    out = mask.copy()
    for _ in range(int(rng.integers(cfg.occluders[0], cfg.occluders[1] + 1))):
        j = int(rng.integers(ys.size))
        cy, cx = ys[j] + rng.uniform(-0.25, 0.25) * side, xs[j] + rng.uniform(-0.25, 0.25) * side
        a, b = (max(1.0, rng.uniform(*cfg.occluder_size) * side) for _ in range(2))
        th = rng.uniform(0.0, np.pi)
        u = (xx - cx) * np.cos(th) + (yy - cy) * np.sin(th)
        v = -(xx - cx) * np.sin(th) + (yy - cy) * np.cos(th)
        shape = (u / a) ** 2 + (v / b) ** 2 <= 1.0 if rng.random() < 0.5 else \
            np.maximum(np.abs(u) / a, np.abs(v) / b) <= 1.0
        cand = out & ~shape
        if cand.sum() >= keep_min:
            out = cand
    return out


def jitter_edge(mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """1-pixel erosion or dilation (3x3) of a bool mask; an erosion that would empty it is skipped."""
    k = np.ones((3, 3), np.uint8)
    if rng.random() < 0.5:
        er = cv2.erode(mask.astype(np.uint8), k).astype(bool)
        return er if er.any() else mask
    return cv2.dilate(mask.astype(np.uint8), k).astype(bool)


def jitter_color(rgb: np.ndarray, rng: np.random.Generator, cfg: AugmentConfig) -> np.ndarray:
    """Hue shift (uniform +-hue_deg) and brightness gain (uniform 1 +- brightness) of an (h,w,3) uint8 image."""
    out = rgb
    if cfg.hue_deg > 0:
        hsv = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2HSV)  # OpenCV hue: 0..179 = 0..358 deg
        shift = rng.uniform(-cfg.hue_deg, cfg.hue_deg) / 2.0
        hsv[..., 0] = np.mod(hsv[..., 0].astype(np.float32) + shift, 180.0).astype(np.uint8)
        out = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
    if cfg.brightness > 0:
        gain = rng.uniform(1.0 - cfg.brightness, 1.0 + cfg.brightness)
        out = np.clip(out.astype(np.float32) * gain, 0, 255).astype(np.uint8)
    return out


def augment_frame(rgb: np.ndarray, mask_object: np.ndarray, mask_target: np.ndarray, rng: np.random.Generator,
                  cfg: AugmentConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Augmented (rgb, mask_object, mask_target) of one frame (policy resolution)."""
    mo, mt = mask_object, mask_target
    if cfg.mask:
        if rng.random() < cfg.mask_prob:
            mo = occlude_mask(mo, rng, cfg)
        if rng.random() < cfg.edge_prob:
            mo = jitter_edge(mo, rng)
        if mt.any() and rng.random() < cfg.target_mask_prob:
            mt = occlude_mask(mt, rng, cfg)
    return jitter_color(rgb, rng, cfg), mo, mt


def mirror_frames(sel: np.ndarray, rgb: np.ndarray, depth: np.ndarray, mask_object: np.ndarray,
                  mask_target: np.ndarray, field: np.ndarray, valid: np.ndarray, K: np.ndarray, up: np.ndarray
                  ) -> tuple[np.ndarray, ...]:
    """Copies of B frames with the frames ``sel`` (B bool) mirrored about the camera's vertical plane x = 0.

    Images (rgb B,h,w,3; depth, masks, valid B,h,w; field B,4,h,w) are flipped left-right, so pixel u shows what
    pixel w - 1 - u did: the principal point moves to ``cx' = w - 1 - cx`` (K B,3,3), and the x of every camera
    vector is negated (the field's dX; the world's up ``up`` B,3). A point (x, y, z) of the scene is at (-x, y, z)
    in the mirrored one and every pixel unprojects there; a rotation vector (wx, wy, wz) of the label becomes
    (wx, -wy, -wz), so every turn about the (mirrored) vertical goes the other way.
    """
    sel = np.asarray(sel, bool)
    w = depth.shape[-1]
    out = [a.copy() for a in (rgb, depth, mask_object, mask_target, field, valid, K, up)]
    rgb, depth, mo, mt, fld, val, K, up = out
    rgb[sel] = rgb[sel][:, :, ::-1]
    for a in (depth, mo, mt, val):
        a[sel] = a[sel][..., ::-1]
    fld[sel] = fld[sel][..., ::-1]
    fld[sel, 1] *= -1.0
    K[sel, 0, 2] = (w - 1) - K[sel, 0, 2]
    up[sel, 0] *= -1.0
    return tuple(out)


# ------------------------------------------------------------------------------------------------ batches
def step_positions(step: int, batch_size: int, rank: int, world: int) -> np.ndarray:
    """Positions (in the endless sequence of shuffled epochs) of the samples rank ``rank`` trains on at
    ``step``: global batch ``step`` is positions [step * B * world, (step + 1) * B * world)."""
    start = (step * world + rank) * batch_size
    return np.arange(start, start + batch_size, dtype=np.int64)


@functools.lru_cache(maxsize=4)
def _epoch_perm(n: int, seed: int, epoch: int) -> np.ndarray:
    return np.random.default_rng([seed, _ORDER_STREAM, epoch]).permutation(n)


def positions_to_indices(positions: np.ndarray, n: int, seed: int) -> np.ndarray:
    """Frame indices of sequence positions: epoch ``p // n`` is a seeded permutation of the ``n`` frames."""
    return np.asarray([_epoch_perm(n, seed, int(p // n))[int(p % n)] for p in positions], np.int64)


def augment_rng(seed: int, position: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), _AUG_STREAM, int(position)])


@dataclass
class Batch:
    """Model-ready tensors of B frames (policy resolution h,w).

    rgb: B,3,h,w float in [0,1]. depth: B,h,w m. mask_object, mask_target: B,h,w bool (possibly augmented).
    imap: B,C,h,w intrinsics map. K: B,3,3 float64 intrinsics of the view. up: B,3 float64 the world's up
    direction in the camera frame (:func:`camera_up`). field: B,4,h,w label m (None at inference).
    loss_mask: B,h,w bool = label validity on the (augmented) object mask (None at inference).
    """

    rgb: torch.Tensor
    depth: torch.Tensor
    mask_object: torch.Tensor
    mask_target: torch.Tensor
    imap: torch.Tensor
    K: torch.Tensor
    up: torch.Tensor
    field: torch.Tensor | None = None
    loss_mask: torch.Tensor | None = None

    def to(self, device: torch.device) -> "Batch":
        return Batch(**{k: (v.to(device, non_blocking=True) if v is not None else None)
                        for k, v in self.__dict__.items()})

    def __len__(self) -> int:
        return int(self.rgb.shape[0])


def make_batch(rgb: np.ndarray, depth: np.ndarray, mask_object: np.ndarray, mask_target: np.ndarray,
               imap: np.ndarray, K: np.ndarray, up: np.ndarray, field: np.ndarray | None = None,
               valid: np.ndarray | None = None) -> Batch:
    """Numpy frames (B,h,w,3 uint8 / B,h,w / B,C,h,w / B,3,3 / B,3 / B,4,h,w) -> :class:`Batch`."""
    t = torch.from_numpy
    mo = t(np.ascontiguousarray(mask_object, dtype=bool))
    up = np.reshape(np.asarray(up, np.float64), (-1, 3))
    return Batch(
        rgb=t(np.ascontiguousarray(rgb.transpose(0, 3, 1, 2))).float() / 255.0,
        depth=t(np.ascontiguousarray(depth, dtype=np.float32)),
        mask_object=mo,
        mask_target=t(np.ascontiguousarray(mask_target, dtype=bool)),
        imap=t(np.ascontiguousarray(imap, dtype=np.float32)),
        K=t(np.ascontiguousarray(np.reshape(K, (-1, 3, 3)), dtype=np.float64)),
        up=t(np.ascontiguousarray(up / np.linalg.norm(up, axis=1, keepdims=True).clip(1e-12))),
        field=None if field is None else t(np.ascontiguousarray(field, dtype=np.float32)),
        loss_mask=None if valid is None else t(np.ascontiguousarray(valid, dtype=bool)) & mo,
    )


class FrameBatcher:
    """Batches of a :class:`FrameSet` (intrinsics maps computed per batch from each frame's K)."""

    def __init__(self, fs: FrameSet, variant: str, f_ref: float, repeats: np.ndarray | None = None):
        self.fs, self.variant, self.f_ref = fs, variant, float(f_ref)
        #: the frames of one training epoch: frame i ``repeats[i]`` times (default once each)
        self.epoch = np.arange(len(fs)) if repeats is None else np.repeat(np.arange(len(fs)), repeats)

    def batch(self, indices: np.ndarray, augment: AugmentConfig | None = None,
              rngs: Sequence[np.random.Generator] | None = None) -> Batch:
        """Frames ``indices``; augmented with ``augment`` (one rng per frame) when given."""
        fs, idx = self.fs, np.asarray(indices, np.int64)
        rgb, mo, mt = fs.rgb[idx], fs.mask_object[idx], fs.mask_target[idx]
        depth, K, up, fld, valid = fs.depth[idx], fs.K[idx], fs.up[idx], fs.field[idx], fs.valid[idx]
        if augment is not None:
            if rngs is None or len(rngs) != len(idx):
                raise ValueError("augmented batches need one rng per frame")
            rgb, mo, mt = rgb.copy(), mo.copy(), mt.copy()
            flip = np.zeros(len(idx), bool)
            for j, rng in enumerate(rngs):
                rgb[j], mo[j], mt[j] = augment_frame(rgb[j], mo[j], mt[j], rng, augment)
                flip[j] = augment.mirror_prob > 0 and rng.random() < augment.mirror_prob   # no draw when off
            if flip.any():
                rgb, depth, mo, mt, fld, valid, K, up = mirror_frames(flip, rgb, depth, mo, mt, fld, valid, K, up)
        imap = intrinsics_channels(K, fs.hw, self.variant, self.f_ref)
        return make_batch(rgb, depth, mo, mt, imap, K, up, fld, valid)

    def train_batch(self, step: int, batch_size: int, rank: int, world: int, seed: int,
                    augment: AugmentConfig) -> Batch:
        """The augmented batch of training step ``step`` on rank ``rank`` (stateless: resumable)."""
        pos = step_positions(step, batch_size, rank, world)
        idx = self.epoch[positions_to_indices(pos, len(self.epoch), seed)]
        return self.batch(idx, augment, [augment_rng(seed, p) for p in pos])
