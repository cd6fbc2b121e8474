"""The Phase I 3D motion field estimator: dual-head U-Net with the input / output scaling inside.

Callers pass physical units and get physical units:
    depth (H,W) m (0 = hole), flow (3,H,W) = (du px, dv px, dz m) with dz = depth frame 1 shows at the track end
    minus the frame-0 depth (NaN or ``track_valid`` False where unknown), mask (H,W) bool, K (3,3)
    -> F_depth (H,W) m, F_motion (3,H,W) m (frame-0 camera frame), 0 off the mask.
Inside: depths and motions are divided by the object's median input depth Z_ref; the depth head predicts a
residual on the masked input depth (a prototype's depth error: 4.1 against 7.0 mm without); inputs are padded
to a multiple of 16 (2^downsamples).
Input channels: mask, mask * depth / Z_ref, track validity, du, dv (scaled by ``norm.flow_scaling``),
dz / (Z_ref motion_unit), then the intrinsics map (``estimator.intrinsics_map`` variant).
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException
from torch import nn
from torch.nn import functional as F

from motionfield.config import ConfigError
from motionfield.estimator.config import EstimatorConfig, NormConfig
from motionfield.estimator.motion_base import LEARNED_BASES, MOTION_BASES
from motionfield.estimator.unet import UNet
from motionfield.geometry import DEPTH_LOOKUPS, INTRINSICS_MAP_CHANNELS, edge_aware_bilinear, intrinsics_map
from motionfield.train_utils import CheckpointFileError, load_checkpoint

CHECKPOINT_FORMAT = "motionfield.estimator"
CHECKPOINT_VERSION = 1
HEADS = {"depth": 1, "motion": 3}
BASE_CHANNELS = 6  # mask, depth, valid, du, dv, dz
WEIGHT_FLOOR = 1e-3  # learned track weights are WEIGHT_FLOOR + (1 - WEIGHT_FLOOR) * sigmoid(logit)


def _flow_focal(duv: torch.Tensor, K: torch.Tensor, n: NormConfig) -> torch.Tensor:
    """(du / fx, dv / fy) in motion units: ~ (dX, dY) / Z."""
    f = torch.stack([K[:, 0, 0], K[:, 1, 1]], dim=1).to(duv.dtype)
    return duv / (f[:, :, None, None] * n.motion_unit)


def _flow_pixels(duv: torch.Tensor, K: torch.Tensor, n: NormConfig) -> torch.Tensor:
    """(du, dv) / flow_px_unit (the paper's pixel flow input)."""
    return duv / n.flow_px_unit


#: ``norm.flow_scaling`` name -> (du, dv) (B,2,H,W) px, K (B,3,3) -> scaled (B,2,H,W).
FLOW_SCALINGS = {"focal": _flow_focal, "pixels": _flow_pixels}


class CheckpointError(CheckpointFileError):
    """A checkpoint file is unreadable, not an estimator checkpoint, or incompatible with this code."""


@dataclass
class Encoded:
    """Network input plus what decoding needs (all on the model's device).

    Attributes:
        x: ``B,C,Hp,Wp`` network input (padded).
        z_ref: ``B`` median input depth (m).
        base: ``B,1,Hp,Wp`` depth residual base (input depth / Z_ref where present, else 1).
        hw: the unpadded (H, W).
        motion_base: ``B,3,Hp,Wp`` motion residual base in motion units (``norm.motion_base``; zeros for ``none``,
            None for a learned base).
        lift: what a learned base needs (unpadded depth, masked flow, track validity, K): it is computed from the
            network's track weights when decoding (None for the other bases).
        learned_cache: (weight logits, learned base) of the last computation, so that the loss and the decoding of
            the same outputs fit once.
    """

    x: torch.Tensor
    z_ref: torch.Tensor
    base: torch.Tensor
    hw: tuple[int, int]
    motion_base: torch.Tensor | None = None
    lift: tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor] | None = None
    learned_cache: tuple[torch.Tensor, torch.Tensor] | None = None


def intrinsics_channels(K: np.ndarray, H: int, W: int, variant: str, f_ref: float) -> np.ndarray:
    """Intrinsics maps (B, C, H, W) float32 of intrinsics K (B, 3, 3)."""
    K = np.asarray(K, dtype=np.float64).reshape(-1, 3, 3)
    return np.stack([intrinsics_map(k, H, W, variant, f_ref) for k in K]).astype(np.float32)


def flow3d_from_frames(depth0: np.ndarray, depth1_frame: np.ndarray, flow_uv: np.ndarray,
                       track_valid: np.ndarray | None = None, lookup: str = "bilinear", edge_tol_m: float = 0.01
                       ) -> tuple[np.ndarray, np.ndarray]:
    """The estimator's flow input from two depth frames and pixel tracks.

    Args:
        depth0: ``H,W`` frame-0 depth (m, 0 = hole). depth1_frame: ``H1,W1`` frame-1 depth (m, 0 = hole).
        flow_uv: ``2,H,W`` pixel tracks (du, dv) from frame 0 to frame 1 (px). track_valid: ``H,W`` bool or None.
        lookup: how the frame-1 depth is read at the track end: ``bilinear`` (edge-aware, within ``edge_tol_m`` of
            the nearest pixel's depth; the estimator labeler's default) or ``nearest``.
    Returns:
        flow (3,H,W) float32 = (du, dv, dz) with dz = frame-1 depth at the track end minus depth0 (0 where
        invalid), and valid (H,W) bool: the track is valid, both depths exist, the end (its nearest pixel) is
        inside.
    """
    if lookup not in DEPTH_LOOKUPS:
        raise ValueError(f"depth lookup {lookup!r}: must be one of {DEPTH_LOOKUPS}")
    depth0 = np.asarray(depth0, dtype=np.float32)
    d1 = np.asarray(depth1_frame, dtype=np.float32)
    flow_uv = np.asarray(flow_uv, dtype=np.float32)
    H, W = depth0.shape
    v, u = np.mgrid[0:H, 0:W]
    finite = np.isfinite(flow_uv).all(axis=0)
    fu = np.where(finite, flow_uv[0], 0.0)
    fv = np.where(finite, flow_uv[1], 0.0)
    u1, v1 = np.rint(u + fu).astype(np.int64), np.rint(v + fv).astype(np.int64)
    inside = (u1 >= 0) & (u1 < d1.shape[1]) & (v1 >= 0) & (v1 < d1.shape[0])
    z1 = np.zeros((H, W), dtype=np.float32)
    z1[inside] = d1[v1[inside], u1[inside]]
    if lookup == "bilinear":
        ends = np.stack([(u + fu)[inside], (v + fv)[inside]], 1)
        z1[inside] = edge_aware_bilinear(ends, d1, z1[inside], edge_tol_m)
    valid = finite & inside & (depth0 > 0) & (z1 > 0)
    if track_valid is not None:
        valid &= np.asarray(track_valid, dtype=bool)
    flow = np.stack([fu, fv, z1 - depth0]) * valid
    return flow.astype(np.float32), valid


def _pad_to(t: torch.Tensor, hp: int, wp: int) -> torch.Tensor:
    h, w = t.shape[-2:]
    return t if (h, w) == (hp, wp) else F.pad(t, (0, wp - w, 0, hp - h))


class MotionFieldEstimator(nn.Module):
    """Dual-head U-Net estimator. ``predict`` / ``predict_batch`` for users; ``encode`` / ``forward`` /
    ``decode`` / ``targets`` for training (the same scaling code on both paths).

    ``residual_gain`` (1; not saved) scales the motion head's residual in :meth:`decode`: 0 gives the motion base
    alone, which diagnoses what the network adds to its classical base (``eval_estimator``
    ``waving.decomposition.estimator_base_only``)."""

    residual_gain: float = 1.0

    def __init__(self, cfg: EstimatorConfig):
        super().__init__()
        self.cfg = cfg
        self.in_channels = BASE_CHANNELS + INTRINSICS_MAP_CHANNELS[cfg.intrinsics_map]
        self.learned_base = cfg.norm.motion_base in LEARNED_BASES
        heads = dict(HEADS, motion=HEADS["motion"] + 1) if self.learned_base else HEADS  # + track-weight logits
        self.net = UNet(self.in_channels, heads, cfg.model)

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    def padded_size(self, H: int, W: int) -> tuple[int, int]:
        """(H, W) rounded up to the U-Net's multiple (16 for 4 downsamples)."""
        m = self.cfg.model.multiple
        return -(-H // m) * m, -(-W // m) * m

    # ------------------------------------------------------------------------------------------- scaling
    def encode(self, depth: torch.Tensor, flow: torch.Tensor, mask: torch.Tensor, valid: torch.Tensor,
               K: torch.Tensor, imap: torch.Tensor) -> Encoded:
        """Scaled, padded network input.

        Args:
            depth: ``B,H,W`` m (0 = hole). flow: ``B,3,H,W`` (du px, dv px, dz m). mask, valid: ``B,H,W`` bool.
            K: ``B,3,3`` intrinsics.
            imap: ``B,C,Hp,Wp`` intrinsics map of the padded size (padding is at the bottom / right, so it is the
                map of the same K; ``padded_size`` gives Hp, Wp).
        """
        n = self.cfg.norm
        B, H, W = depth.shape
        m = mask.bool()
        dvalid = m & (depth > 0) & torch.isfinite(depth)
        tvalid = valid.bool() & m & dvalid & torch.isfinite(flow).all(dim=1)
        d = torch.where(dvalid, depth, torch.full_like(depth, float("nan"))).reshape(B, -1)
        z_ref = torch.nanmedian(d, dim=1).values
        z_ref = torch.where(torch.isfinite(z_ref), z_ref, torch.full_like(z_ref, n.default_depth_m))
        zr = z_ref[:, None, None]
        d_n = torch.where(dvalid, depth / zr, torch.zeros_like(depth))
        fl = torch.where(tvalid[:, None], flow, torch.zeros_like(flow))
        du = FLOW_SCALINGS[n.flow_scaling](fl[:, :2], K, n)
        dz = fl[:, 2:] / (zr[:, None] * n.motion_unit)
        scaled = torch.cat([du, dz], dim=1).clamp(-n.input_clip, n.input_clip)
        x = torch.cat([m[:, None].float(), d_n[:, None], tvalid[:, None].float(), scaled], dim=1)
        hp, wp = self.padded_size(H, W)
        x = _pad_to(x, hp, wp)
        if imap.shape[1]:
            if tuple(imap.shape[-2:]) != (hp, wp):
                raise ValueError(f"intrinsics map {tuple(imap.shape[-2:])} must be of the padded size {(hp, wp)}")
            x = torch.cat([x, imap.to(x.dtype)], dim=1)
        base = _pad_to(torch.where(dvalid, d_n, torch.ones_like(d_n))[:, None], hp, wp)
        if self.learned_base:
            return Encoded(x=x, z_ref=z_ref, base=base, hw=(H, W), lift=(depth, fl, tvalid, K))
        with torch.no_grad():
            mb = MOTION_BASES[n.motion_base](depth, fl, tvalid, K, z_ref, n.motion_unit)
        return Encoded(x=x, z_ref=z_ref, base=base, hw=(H, W), motion_base=_pad_to(mb, hp, wp))

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """Raw normalised head outputs {"depth": B,1,Hp,Wp, "motion": B,3,Hp,Wp} (+ "weight": B,1,Hp,Wp track-weight
        logits with a learned motion base)."""
        raw = self.net(x)
        if self.learned_base:
            mo = raw.pop("motion")
            raw["motion"], raw["weight"] = mo[:, :3], mo[:, 3:]
        return raw

    def learned_motion_base(self, raw: dict[str, torch.Tensor], enc: Encoded) -> torch.Tensor | None:
        """``B,3,Hp,Wp`` the learned base (motion units) from the raw outputs' track weights; None for the
        other bases."""
        if enc.lift is None:
            return None
        if enc.learned_cache is not None and enc.learned_cache[0] is raw["weight"]:
            return enc.learned_cache[1]
        H, W = enc.hw
        depth, fl, tvalid, K = enc.lift
        # floored: the fit is invariant to a common scale of the weights, so its gradient grows as 1 / sum(w)
        weight = WEIGHT_FLOOR + (1.0 - WEIGHT_FLOOR) * torch.sigmoid(raw["weight"][:, 0, :H, :W].double())
        mb = LEARNED_BASES[self.cfg.norm.motion_base](depth, fl, tvalid, K, enc.z_ref, self.cfg.norm.motion_unit,
                                                       weight=weight)
        enc.learned_cache = (raw["weight"], _pad_to(mb, *enc.x.shape[-2:]))
        return enc.learned_cache[1]

    def decode(self, raw: dict[str, torch.Tensor], enc: Encoded) -> tuple[torch.Tensor, torch.Tensor]:
        """Physical outputs (F_depth ``B,H,W`` m, F_motion ``B,3,H,W`` m) of the raw outputs (not masked)."""
        n = self.cfg.norm
        H, W = enc.hw
        zr = enc.z_ref[:, None, None, None]
        depth = zr * (enc.base + n.depth_unit * raw["depth"].float())
        motion = zr * n.motion_unit * (self.residual_gain * raw["motion"].float() + self._motion_base(enc, raw))
        return depth[:, 0, :H, :W], motion[:, :, :H, :W]

    def targets(self, gt_depth: torch.Tensor, gt_motion: torch.Tensor, enc: Encoded) -> dict[str, torch.Tensor]:
        """Ground truth (``B,H,W`` m, ``B,3,H,W`` m) in the heads' normalised units, padded (the motion relative to
        a fixed base; the whole motion with a learned one, whose base depends on the outputs)."""
        n = self.cfg.norm
        hp, wp = enc.x.shape[-2:]
        zr = enc.z_ref[:, None, None, None]
        d = (_pad_to(gt_depth[:, None], hp, wp) / zr - enc.base) / n.depth_unit
        mo = _pad_to(gt_motion, hp, wp) / (zr * n.motion_unit)
        return {"depth": d, "motion": mo if enc.motion_base is None else mo - enc.motion_base.to(mo.dtype)}

    def _motion_base(self, enc: Encoded, raw: dict[str, torch.Tensor]) -> torch.Tensor:
        """The base the motion head's residual is added to (motion units; 0 for ``none``)."""
        if enc.motion_base is not None:
            return enc.motion_base.float()
        learned = self.learned_motion_base(raw, enc)
        return torch.zeros_like(raw["motion"].float()) if learned is None else learned.float()

    # --------------------------------------------------------------------------------------------- predict
    @torch.no_grad()
    def predict_batch(self, depth, flow, mask, K, track_valid=None, batch_size: int = 64
                      ) -> tuple[np.ndarray, np.ndarray]:
        """Motion fields of a batch: depth (B,H,W) m, flow (B,3,H,W) (du px, dv px, dz m), mask (B,H,W),
        K (B,3,3) or (3,3), track_valid (B,H,W) bool or None (= every finite track on the mask)
        -> (F_depth (B,H,W) m, F_motion (B,3,H,W) m) float32 numpy, 0 off the mask."""
        depth = np.asarray(depth, dtype=np.float32)
        flow = np.asarray(flow, dtype=np.float32)
        mask = np.asarray(mask, dtype=bool)
        if depth.ndim != 3 or flow.shape != (depth.shape[0], 3, *depth.shape[1:]) or mask.shape != depth.shape:
            raise ValueError(f"predict_batch: expected depth (B,H,W), flow (B,3,H,W), mask (B,H,W); got "
                             f"{depth.shape}, {flow.shape}, {mask.shape}")
        B, H, W = depth.shape
        K = np.array(np.broadcast_to(np.asarray(K, dtype=np.float64), (B, 3, 3)))
        valid = mask if track_valid is None else np.asarray(track_valid, dtype=bool) & mask
        if valid.shape != depth.shape:
            raise ValueError(f"predict_batch: track_valid shape {valid.shape} != depth shape {depth.shape}")
        hp, wp = self.padded_size(H, W)
        was_training = self.training
        self.eval()
        out_d, out_m = [], []
        dev = self.device
        try:
            for s in range(0, B, batch_size):
                sl = slice(s, s + batch_size)
                imap = intrinsics_channels(K[sl], hp, wp, self.cfg.intrinsics_map, self.cfg.f_ref)
                t = [torch.from_numpy(np.ascontiguousarray(a)).to(dev)
                     for a in (depth[sl], flow[sl], mask[sl], valid[sl], K[sl], imap)]
                enc = self.encode(*t)
                d, m = self.decode(self(enc.x), enc)
                keep = t[2][:, None].float()
                out_d.append((d * keep[:, 0]).cpu().numpy())
                out_m.append((m * keep).cpu().numpy())
        finally:
            self.train(was_training)
        return np.concatenate(out_d).astype(np.float32), np.concatenate(out_m).astype(np.float32)

    def predict(self, depth, flow, mask, K, track_valid=None) -> tuple[np.ndarray, np.ndarray]:
        """Motion field of one frame pair: depth (H,W) m, flow (3,H,W) (du px, dv px, dz m), mask (H,W) bool,
        K (3,3), track_valid (H,W) bool or None -> (F_depth (H,W) m, F_motion (3,H,W) m), 0 off the mask."""
        tv = None if track_valid is None else np.asarray(track_valid)[None]
        d, m = self.predict_batch(np.asarray(depth)[None], np.asarray(flow)[None], np.asarray(mask)[None],
                                  np.asarray(K)[None], tv)
        return d[0], m[0]

    # ---------------------------------------------------------------------------------------------- files
    @classmethod
    def load(cls, path: str | os.PathLike, map_location: str | torch.device = "cpu") -> "MotionFieldEstimator":
        """The estimator of a checkpoint written by training (its EMA weights), in eval mode."""
        ckpt = read_checkpoint(path, map_location)
        cfg = estimator_config_from_dict(ckpt["estimator_config"], path)
        model = cls(cfg)
        try:
            model.load_state_dict(ckpt["model"])
        except (RuntimeError, KeyError) as err:
            raise CheckpointError(f"{path}: weights do not fit the model of its own config "
                                  f"({str(err).splitlines()[0]})") from None
        return model.to(map_location).eval()


def read_checkpoint(path: str | os.PathLike, map_location: Any = "cpu") -> dict[str, Any]:
    """A checkpoint dict, checked to be an estimator checkpoint of this format version."""
    return load_checkpoint(path, CHECKPOINT_FORMAT, CHECKPOINT_VERSION, map_location, what="estimator checkpoint",
                           error=CheckpointError)


def estimator_config_from_dict(d: dict, path: str | os.PathLike = "<dict>") -> EstimatorConfig:
    """Typed ``EstimatorConfig`` of a plain dict (e.g. from a checkpoint); CheckpointError if incompatible."""
    try:
        return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(EstimatorConfig), d))
    except (ConfigError, OmegaConfBaseException) as err:
        raise CheckpointError(f"{path}: written with an estimator config this code cannot use "
                              f"({str(err).splitlines()[0]})") from None
