"""The motion-field policy network: the dual-head U-Net of the estimator (``estimator.unet.UNet``) with a
Gaussian (direct regression) or a DDIM diffusion head, and the scaling inside.

Callers pass and get metres (:class:`PolicyModel`): a :class:`~motionfield.policy.data.Batch` of segmented RGBD
frames in, the motion field ``B,4,h,w = [Z, dX, dY, dZ]`` on the object mask out.

Input channels (``encode_obs``): rgb - 0.5 on the union of the object and target masks (3), relative depth
``(depth - z_ref) / depth_scale`` where measured on the masks (1), depth-measured flag (1), object mask (1),
target mask (1), absolute depth ``(z_ref - depth_offset) / abs_depth_scale`` (1), intrinsics map (0-4).
The field in normalised units ("x0", 4 channels): depth residual on the relative input depth, motion /
motion_scale; zero off the object mask.

Heads (registry ``HEADS``):
- ``gaussian``: the U-Net maps the observation to x0 directly; loss = masked Huber (paper Eq. L_pi).
- ``diffusion``: DDIM (``diffusers.DDIMScheduler``); the U-Net sees the observation and the noisy x_t,
  conditioned on t; with ``masked_noise`` the noise (and every reverse-step sample) is zero off the object mask.
  ``prediction = sample``: the U-Net outputs x0 and the same masked Huber loss applies (paper Eq. L_pi);
  ``epsilon``: it outputs the noise, loss = masked Huber on the noise.

Outputs (registry ``OUTPUTS``, ``policy.output``): how the U-Net's heads become x0.
- ``field``: the depth and motion heads are x0 (the paper).
- ``rigid``: a third head votes, at every object pixel, for one twist ``[v, w]`` of the object (v: translation
  of its centroid in motion units, w: rotation vector in ``policy.rigid.rotation_unit_deg``, about the world's
  vertical in ``policy.rigid.vertical_unit_deg``); the masked mean of
  the votes, applied about the object's centroid to every pixel's predicted 3D point, is the motion (plus the
  motion head as a per-pixel residual with ``policy.rigid.residual``). The twist is also supervised directly:
  masked Huber against the twist a weighted Kabsch fits to the label (``policy.rigid.twist_weight``). With
  ``policy.rigid.pooled_channels`` a pooled CNN over the same input (:class:`PooledCNN`) adds its own twist to
  the votes' mean. With ``policy.rigid.yaw_classes.bins`` another pooled CNN classifies the yaw (the rotation
  about the world's vertical) over bins, and its readout replaces the votes' yaw (:class:`YawBins`).
"""
from __future__ import annotations

import math
from abc import ABC, abstractmethod

import torch
from torch import nn
from torch.nn import functional as F

from motionfield.estimator.unet import UNet
from motionfield.geometry import INTRINSICS_MAP_CHANNELS
from motionfield.geometry.batched import hat, rotation_log, unproject_pixels, weighted_kabsch
from motionfield.label.registry import Registry
from motionfield.policy.config import PolicyConfig
from motionfield.policy.data import Batch, Normalizer

FIELD_CHANNELS = 4
OBS_BASE_CHANNELS = 8  # rgb 3, rel depth, depth flag, object mask, target mask, abs depth


def obs_channels(cfg: PolicyConfig) -> int:
    return OBS_BASE_CHANNELS + INTRINSICS_MAP_CHANNELS[cfg.intrinsics_map]


# ---------------------------------------------------------------------------------------------- scaling
class Encoded:
    """Network input of a batch and what (de)normalising the field needs.

    x: B,C,h,w observation channels. z_ref: B median object depth (m). base: B,1,h,w relative input depth
    (0 where not measured). mask: B,1,h,w float object mask (where the field lives). K: B,3,3 of the view.
    up: B,3 float64 the world's up direction in the camera frame.
    """

    def __init__(self, x: torch.Tensor, z_ref: torch.Tensor, base: torch.Tensor, mask: torch.Tensor,
                 K: torch.Tensor, up: torch.Tensor):
        self.x, self.z_ref, self.base, self.mask, self.K, self.up = x, z_ref, base, mask, K, up


def encode_obs(b: Batch, norm: Normalizer, clip: float) -> Encoded:
    """Observation channels of a batch (see module docstring)."""
    mo, mt = b.mask_object.bool(), b.mask_target.bool()
    union = mo | mt
    measured = b.depth > 0
    B = b.depth.shape[0]
    nan = torch.full_like(b.depth, float("nan"))
    z_obj = torch.nanmedian(torch.where(mo & measured, b.depth, nan).reshape(B, -1), dim=1).values
    z_tgt = torch.nanmedian(torch.where(mt & measured, b.depth, nan).reshape(B, -1), dim=1).values
    z_ref = torch.where(torch.isfinite(z_obj), z_obj,
                        torch.where(torch.isfinite(z_tgt), z_tgt, torch.full_like(z_obj, norm.depth_offset_m)))
    dmask = union & measured
    rel = torch.where(dmask, (b.depth - z_ref[:, None, None]) / norm.depth_scale_m, torch.zeros_like(b.depth))
    rel = rel.clamp(-clip, clip)
    absd = ((z_ref - norm.depth_offset_m) / norm.abs_depth_scale_m).clamp(-clip, clip)
    u = union[:, None].float()
    x = torch.cat([(b.rgb - 0.5) * u, rel[:, None], dmask[:, None].float(), mo[:, None].float(),
                   mt[:, None].float(), absd[:, None, None, None].expand(-1, 1, *b.depth.shape[1:]),
                   b.imap.to(b.rgb.dtype)], dim=1)
    base = torch.where(mo & measured, rel, torch.zeros_like(rel))[:, None]
    return Encoded(x=x, z_ref=z_ref, base=base, mask=mo[:, None].float(), K=b.K, up=b.up)


def encode_field(field: torch.Tensor, enc: Encoded, norm: Normalizer) -> torch.Tensor:
    """Label field (B,4,h,w) m -> x0 (B,4,h,w) normalised, zero off the object mask."""
    zr = enc.z_ref[:, None, None, None]
    depth = (field[:, :1] - zr) / norm.depth_scale_m - enc.base
    motion = field[:, 1:] / norm.motion_scale_m
    return torch.cat([depth, motion], dim=1) * enc.mask


def decode_field(x0: torch.Tensor, enc: Encoded, norm: Normalizer) -> torch.Tensor:
    """x0 (B,4,h,w) normalised -> field (B,4,h,w) m, zero off the object mask."""
    zr = enc.z_ref[:, None, None, None]
    depth = zr + (x0[:, :1] + enc.base) * norm.depth_scale_m
    motion = x0[:, 1:] * norm.motion_scale_m
    return torch.cat([depth, motion], dim=1) * enc.mask


def masked_huber(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor, alpha: float,
                 delta: float) -> dict[str, torch.Tensor]:
    """Named loss terms: depth and motion masked Huber (means over the mask's pixels; motion summed over its 3
    channels) and ``total = depth + alpha * motion`` (paper Eq. L_pi). pred, target B,4,h,w; mask B,h,w."""
    m = mask[:, None].to(pred.dtype)
    n = m.sum().clamp_min(1.0)
    h = F.huber_loss(pred.float(), target.float(), reduction="none", delta=delta) * m
    depth = h[:, :1].sum() / n
    motion = h[:, 1:].sum() / n
    return {"depth": depth, "motion": motion, "total": depth + alpha * motion}


# ----------------------------------------------------------------------------------------------- outputs
def _masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of ``x`` (B,C,h,w) over ``mask`` (B,1,h,w) -> B,C (0 for an empty mask)."""
    return (x * mask).sum(dim=(2, 3)) / mask.sum(dim=(2, 3)).clamp_min(1.0)


def rotation_units(up: torch.Tensor, unit: float, vertical_unit: float) -> torch.Tensor:
    """B,3,3 (float64) matrix ``S`` that takes a rotation vector in radians to normalised units: it divides the
    part about the horizontal axes by ``unit`` (radians per unit) and the part about ``up`` (B,3 unit vectors in the
    camera frame) by ``vertical_unit``: ``S = I / unit + (1 / vertical_unit - 1 / unit) up up^T``. Its inverse is
    ``rotation_units(up, 1 / unit, 1 / vertical_unit)``."""
    up = up.to(torch.float64)
    eye = torch.eye(3, dtype=torch.float64, device=up.device).expand(up.shape[0], 3, 3)
    return eye / unit + (1.0 / vertical_unit - 1.0 / unit) * up[:, :, None] * up[:, None, :]


def rigid_field(twist: torch.Tensor, points: torch.Tensor, mask: torch.Tensor, motion_scale: float,
                to_radians: torch.Tensor | float) -> torch.Tensor:
    """The motion (B,3,h,w, motion units) of every point under one SE(3) per object.

    Args:
        twist: B,6 ``[v, w]``: v the translation of the object's centroid in motion units, w the rotation vector
            in normalised units. points: B,3,h,w camera points (m). mask: B,1,h,w object mask.
        motion_scale: metres per motion unit. to_radians: radians per unit of w, a number or B,3,3 matrices
            (the inverse of :func:`rotation_units`).
    Returns ``((R - I)(P - c) + v) / motion_scale``, R = exp(hat(w in radians)), c the masked centroid; 0 off the
    mask.
    """
    dt = torch.float64
    P, m = points.to(dt), mask.to(dt)
    c = _masked_mean(P, m)[:, :, None, None]
    w = twist[:, 3:].to(dt)
    if isinstance(to_radians, torch.Tensor):
        w = torch.einsum("bij,bj->bi", to_radians.to(dt), w)
    else:
        w = w * float(to_radians)
    R = torch.linalg.matrix_exp(hat(w)) - torch.eye(3, dtype=dt, device=twist.device)
    motion = torch.einsum("bij,bjhw->bihw", R, P - c) / motion_scale + twist[:, :3].to(dt)[:, :, None, None]
    return (motion * m).to(twist.dtype)


class FieldOutput(ABC):
    """Turns the U-Net's named outputs into x0 (B,4,h,w normalised, see ``encode_field``)."""

    def __init__(self, cfg: PolicyConfig, norm: Normalizer):
        self.cfg, self.norm = cfg, norm

    @property
    def heads(self) -> dict[str, int]:
        """The U-Net heads this output needs (name -> channels)."""
        return {"depth": 1, "motion": 3}

    @abstractmethod
    def __call__(self, raw: dict[str, torch.Tensor], enc: Encoded, inference: bool = False) -> torch.Tensor:
        """x0 (B,4,h,w) float32 of the U-Net's outputs ``raw`` (``inference``: at prediction time, not in the
        loss)."""

    def loss_terms(self, terms: dict[str, torch.Tensor], raw: dict[str, torch.Tensor], enc: Encoded,
                   x0: torch.Tensor, loss_mask: torch.Tensor) -> dict[str, torch.Tensor]:
        """The field loss ``terms`` plus this output's own terms (added to ``total``) for label x0."""
        return terms


OUTPUTS: Registry[FieldOutput] = Registry("policy output")


@OUTPUTS.register("field")
class DenseOutput(FieldOutput):
    """The depth and motion heads are x0 (the paper)."""

    def __call__(self, raw, enc, inference=False):
        return torch.cat([raw["depth"], raw["motion"]], dim=1).float()


@OUTPUTS.register("rigid")
class RigidOutput(FieldOutput):
    """Motion = the rigid field of the pooled twist votes at the predicted points (+ the per-pixel residual);
    trained with the field loss plus a twist loss against the twist Kabsch fits to the label."""

    def __init__(self, cfg: PolicyConfig, norm: Normalizer):
        super().__init__(cfg, norm)
        self.rotation_unit = math.radians(cfg.rigid.rotation_unit_deg)
        self.vertical_unit = math.radians(cfg.rigid.vertical_unit_deg or cfg.rigid.rotation_unit_deg)
        yc = cfg.rigid.yaw_classes
        self.yaw_bins = YawBins(yc.bins, math.radians(yc.range_deg) / self.vertical_unit) if yc.bins else None

    def to_units(self, enc: Encoded) -> torch.Tensor:
        """B,3,3: rotation vector (radians, camera frame) -> normalised units (:func:`rotation_units`)."""
        return rotation_units(enc.up, self.rotation_unit, self.vertical_unit)

    def to_radians(self, enc: Encoded) -> torch.Tensor:
        """B,3,3: normalised units -> rotation vector in radians (the inverse of :meth:`to_units`)."""
        return rotation_units(enc.up, 1.0 / self.rotation_unit, 1.0 / self.vertical_unit)

    @property
    def heads(self) -> dict[str, int]:
        """Depth, the twist votes and, with a residual, the per-pixel motion (no unused head: DDP needs every
        parameter to get a gradient)."""
        return {"depth": 1, "twist": 6, **({"motion": 3} if self.cfg.rigid.residual else {})}

    def _points(self, depth_x0: torch.Tensor, enc: Encoded) -> torch.Tensor:
        """B,3,h,w camera points (m, float64) at the x0 depth channel (z_ref off the mask); not differentiated."""
        with torch.no_grad():
            zr = enc.z_ref[:, None, None, None]
            z = torch.where(enc.mask > 0, zr + (depth_x0.float() + enc.base) * self.norm.depth_scale_m, zr)[:, 0]
            return unproject_pixels(z, enc.K)

    def upright(self, twist: torch.Tensor, enc: Encoded) -> torch.Tensor:
        """``twist`` (B,6) with its rotation kept about the world's vertical only when ``policy.rigid.tilt`` is
        false (the unit matrix is diagonal in the vertical / horizontal split, so projecting units is exact)."""
        if self.cfg.rigid.tilt:
            return twist
        return torch.cat([twist[:, :3], self._yaw(twist, enc)[:, None] * enc.up.to(twist.dtype)], dim=1)

    @staticmethod
    def _yaw(twist: torch.Tensor, enc: Encoded) -> torch.Tensor:
        """B: the rotation of ``twist`` (B,6) about the vertical, in vertical units."""
        return (twist[:, 3:] * enc.up.to(twist.dtype)).sum(1)

    def _set_yaw(self, twist: torch.Tensor, yaw: torch.Tensor, enc: Encoded) -> torch.Tensor:
        """``twist`` (B,6) with its rotation about the vertical replaced by ``yaw`` (B, in vertical units)."""
        change = (yaw - self._yaw(twist, enc))[:, None] * enc.up.to(twist.dtype)
        return torch.cat([twist[:, :3], twist[:, 3:] + change], dim=1)

    def _without_yaw(self, twist: torch.Tensor, enc: Encoded) -> tuple[torch.Tensor, torch.Tensor]:
        """``twist`` (B,6) with its rotation about the vertical removed, and that yaw (B, in vertical units)."""
        yaw = self._yaw(twist, enc)
        return self._set_yaw(twist, torch.zeros_like(yaw), enc), yaw

    def twist(self, raw: dict[str, torch.Tensor], enc: Encoded, inference: bool = False) -> torch.Tensor:
        """B,6 predicted twist: the votes' masked mean (+ the pooled encoder's twist), kept upright. With a yaw
        classifier its readout (``mode`` only when ``inference``) replaces the yaw of both."""
        twist = _masked_mean(raw["twist"].float(), enc.mask)
        if "twist_pooled" in raw:
            twist = twist + raw["twist_pooled"].float()
        if self.yaw_bins is not None:
            mode = inference and self.cfg.rigid.yaw_classes.readout == "mode"
            twist = self._set_yaw(twist, self.yaw_bins.readout(raw["yaw_logits"].float(), mode), enc)
        return self.upright(twist, enc)

    def __call__(self, raw, enc, inference=False):
        depth = raw["depth"].float()
        twist = self.twist(raw, enc, inference)
        motion = rigid_field(twist, self._points(depth, enc), enc.mask, self.norm.motion_scale_m,
                             self.to_radians(enc))
        if self.cfg.rigid.residual:
            motion = motion + raw["motion"].float()
        return torch.cat([depth, motion], dim=1)

    def label_twist(self, x0: torch.Tensor, enc: Encoded, loss_mask: torch.Tensor, depth_x0: torch.Tensor
                    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The twist (B,6, normalised as the votes) of the label x0 about the prediction's centroid, and which
        samples have one (B bool: at least 3 labeled pixels)."""
        with torch.no_grad():
            B = x0.shape[0]
            P0 = self._points(x0[:, :1], enc).reshape(B, 3, -1).transpose(1, 2)
            M = (x0[:, 1:].double() * self.norm.motion_scale_m).reshape(B, 3, -1).transpose(1, 2)
            w = loss_mask.reshape(B, -1).double()
            R, t = weighted_kabsch(P0, P0 + M, w)
            c = _masked_mean(self._points(depth_x0, enc), enc.mask.double())
            v = (R @ c[..., None])[..., 0] + t - c
            rot = torch.einsum("bij,bj->bi", self.to_units(enc), rotation_log(R))
            twist = torch.cat([v / self.norm.motion_scale_m, rot], 1)
            return twist.float(), w.sum(1) >= 3

    def loss_terms(self, terms, raw, enc, x0, loss_mask):
        """+ ``twist`` (masked Huber of the twist, without its yaw when the yaw is classified) and ``yaw_ce`` (the
        yaw classifier's cross-entropy), each weighted into ``total``; samples without a label twist count in
        neither."""
        yc = self.cfg.rigid.yaw_classes
        if self.cfg.rigid.twist_weight == 0 and (self.yaw_bins is None or yc.weight == 0):
            return terms
        pred = self.twist(raw, enc)
        target, ok = self.label_twist(x0, enc, loss_mask, raw["depth"])
        target = self.upright(target, enc)
        n = ok.sum().clamp_min(1)
        out = dict(terms)
        if self.yaw_bins is not None:
            (pred, _), (target, yaw) = self._without_yaw(pred, enc), self._without_yaw(target, enc)
            out["yaw_ce"] = (self.yaw_bins.cross_entropy(raw["yaw_logits"].float(), yaw) * ok).sum() / n
            out["total"] = out["total"] + yc.weight * out["yaw_ce"]
        h = F.huber_loss(pred, target, reduction="none", delta=self.cfg.loss.huber_delta).sum(1)
        out["twist"] = (h * ok).sum() / n
        out["total"] = out["total"] + self.cfg.rigid.twist_weight * out["twist"]
        return out


class YawBins:
    """Yaw as classification over ``bins`` bins centred evenly on ``[-half_range, half_range]`` (vertical units):
    soft "HL-Gauss" targets and the readouts (``policy.rigid.yaw_classes``)."""

    #: the targets' Gaussian std, in bin widths (Farebrother et al. 2024)
    SIGMA_BINS = 0.75

    def __init__(self, bins: int, half_range: float):
        self.centres = torch.linspace(-half_range, half_range, bins, dtype=torch.float64)
        self.width = 2.0 * half_range / (bins - 1)
        self.edges = torch.cat([self.centres - self.width / 2, self.centres[-1:] + self.width / 2])

    def targets(self, yaw: torch.Tensor) -> torch.Tensor:
        """B,bins: the mass of N(yaw, (SIGMA_BINS x width)^2) in each bin, renormalised over the bins (a yaw
        beyond the range is clamped to it first)."""
        lo, hi = float(self.edges[0]), float(self.edges[-1])
        y = yaw.double().clamp(lo, hi)[:, None]
        cdf = torch.special.ndtr((self.edges.to(y.device)[None] - y) / (self.SIGMA_BINS * self.width))
        p = cdf[:, 1:] - cdf[:, :-1]
        return p / p.sum(1, keepdim=True).clamp_min(1e-12)

    def cross_entropy(self, logits: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
        """B: cross-entropy of ``logits`` (B,bins) against the soft targets of ``yaw`` (B)."""
        return -(self.targets(yaw).to(logits.dtype) * F.log_softmax(logits, dim=1)).sum(1)

    def readout(self, logits: torch.Tensor, mode: bool = False) -> torch.Tensor:
        """B yaw: the distribution's mean (differentiable) or, with ``mode``, the likeliest bin's centre (of tied
        bins the one nearest 0, so a uniform distribution, the zero-initialised classifier's, means no turn)."""
        c = self.centres.to(device=logits.device, dtype=logits.dtype)
        if not mode:
            return F.softmax(logits, dim=1) @ c
        best = logits == logits.amax(1, keepdim=True)
        return c[torch.where(best, -c.abs()[None], torch.full_like(logits, -math.inf)).argmax(1)]


# ------------------------------------------------------------------------------------------------- heads
class PooledCNN(nn.Module):
    """A CNN from the U-Net's input to ``out_features`` numbers: per entry of ``channels`` a 3x3 conv,
    GroupNorm(8), SiLU and a 2x max-pool, then global average pooling and a linear layer initialised at zero
    (``policy.rigid.pooled_channels``: one twist, B,6; ``policy.rigid.yaw_classes``: the yaw bins' logits)."""

    def __init__(self, in_channels: int, channels: list[int], out_features: int = 6):
        super().__init__()
        layers: list[nn.Module] = []
        c_in = in_channels
        for c in channels:
            layers += [nn.Conv2d(c_in, c, 3, padding=1), nn.GroupNorm(8, c), nn.SiLU(), nn.MaxPool2d(2)]
            c_in = c
        self.features = nn.Sequential(*layers, nn.AdaptiveAvgPool2d(1), nn.Flatten())
        self.out = nn.Linear(c_in, out_features)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(self.features(x))


class PolicyHead(nn.Module, ABC):
    """A way to turn the observation channels into the normalised field x0."""

    def __init__(self, cfg: PolicyConfig, in_channels: int, output: FieldOutput):
        super().__init__()
        self.cfg = cfg
        self.output = output
        rigid = cfg.output == "rigid"
        pooled = cfg.rigid.pooled_channels if rigid else []
        yc = cfg.rigid.yaw_classes
        self.pooled = PooledCNN(self.unet_in_channels(in_channels), pooled) if pooled else None
        self.yaw_cls = (PooledCNN(self.unet_in_channels(in_channels), yc.channels, yc.bins)
                        if rigid and yc.bins else None)

    def unet_in_channels(self, in_channels: int) -> int:
        """Channels of the U-Net's input (the observation's, plus x_t for diffusion)."""
        return in_channels

    def backbone(self, x: torch.Tensor, t: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """The U-Net's named outputs of its input ``x`` (+ ``twist_pooled`` B,6 with the pooled encoder,
        ``yaw_logits`` B,bins with the yaw classifier)."""
        raw = self.unet(x) if t is None else self.unet(x, t)
        if self.pooled is not None:
            raw["twist_pooled"] = self.pooled(x)
        if self.yaw_cls is not None:
            raw["yaw_logits"] = self.yaw_cls(x)
        return raw

    @abstractmethod
    def loss(self, enc: Encoded, x0: torch.Tensor, loss_mask: torch.Tensor,
             generator: torch.Generator | None) -> dict[str, torch.Tensor]:
        """Named loss terms (``total`` is optimised) of a training batch; x0 the normalised label."""

    @abstractmethod
    def sample(self, enc: Encoded, generator: torch.Generator | None) -> torch.Tensor:
        """Predicted x0 (B,4,h,w), zero off the object mask; deterministic given the generator's state."""


HEADS: Registry[PolicyHead] = Registry("policy head")


@HEADS.register("gaussian")
class GaussianHead(PolicyHead):
    """Direct regression of x0 (the mean of a fixed-variance Gaussian)."""

    def __init__(self, cfg: PolicyConfig, in_channels: int, output: FieldOutput):
        super().__init__(cfg, in_channels, output)
        self.unet = UNet(in_channels, output.heads, cfg.model)

    def loss(self, enc, x0, loss_mask, generator):
        raw = self.backbone(enc.x)
        terms = masked_huber(self.output(raw, enc), x0, loss_mask, self.cfg.loss.alpha, self.cfg.loss.huber_delta)
        return self.output.loss_terms(terms, raw, enc, x0, loss_mask)

    def sample(self, enc, generator):
        return self.output(self.backbone(enc.x), enc, inference=True) * enc.mask


def _randn(shape: tuple[int, ...], generator: torch.Generator | None, device: torch.device) -> torch.Tensor:
    """Standard normal noise drawn on the generator's device (CPU generators: same numbers on every device)."""
    gdev = generator.device if generator is not None else torch.device("cpu")
    return torch.randn(shape, generator=generator, device=gdev).to(device)


@HEADS.register("diffusion")
class DiffusionHead(PolicyHead):
    """DDIM over x0, conditioned on the observation (concatenated) and the timestep (U-Net time embedding)."""

    def __init__(self, cfg: PolicyConfig, in_channels: int, output: FieldOutput):
        super().__init__(cfg, in_channels, output)
        from diffusers import DDIMScheduler

        d = cfg.diffusion
        self.unet = UNet(in_channels + FIELD_CHANNELS, output.heads, cfg.model, time_embedding=True)
        self.scheduler = DDIMScheduler(num_train_timesteps=d.train_steps, beta_schedule=d.beta_schedule,
                                       clip_sample=d.clip_sample, prediction_type=d.prediction,
                                       timestep_spacing=d.timestep_spacing, set_alpha_to_one=True)
        self.register_buffer("alphas_cumprod", self.scheduler.alphas_cumprod.clone().float(), persistent=False)

    def unet_in_channels(self, in_channels: int) -> int:
        return in_channels + FIELD_CHANNELS

    def _noise_mask(self, enc: Encoded) -> torch.Tensor:
        return enc.mask if self.cfg.diffusion.masked_noise else torch.ones_like(enc.mask)

    def _raw(self, enc: Encoded, x_t: torch.Tensor, t: torch.Tensor) -> dict[str, torch.Tensor]:
        return self.backbone(torch.cat([enc.x, x_t.to(enc.x.dtype)], dim=1), t)

    def _denoise(self, enc: Encoded, x_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        return self.output(self._raw(enc, x_t, t), enc, inference=True)

    def loss(self, enc, x0, loss_mask, generator):
        B = x0.shape[0]
        dev = x0.device
        m = self._noise_mask(enc)
        t = torch.randint(0, self.cfg.diffusion.train_steps, (B,), generator=generator,
                          device=generator.device if generator is not None else "cpu").to(dev)
        eps = _randn(tuple(x0.shape), generator, dev) * m
        a = self.alphas_cumprod.to(dev)[t][:, None, None, None]
        x_t = (a.sqrt() * x0 + (1.0 - a).sqrt() * eps) * m
        raw = self._raw(enc, x_t, t)
        if self.cfg.diffusion.prediction == "epsilon":
            return masked_huber(self.output(raw, enc), eps, loss_mask, self.cfg.loss.alpha, self.cfg.loss.huber_delta)
        terms = masked_huber(self.output(raw, enc), x0, loss_mask, self.cfg.loss.alpha, self.cfg.loss.huber_delta)
        return self.output.loss_terms(terms, raw, enc, x0, loss_mask)

    def sample(self, enc, generator):
        B, _, h, w = enc.x.shape
        m = self._noise_mask(enc)
        x = _randn((B, FIELD_CHANNELS, h, w), generator, enc.x.device) * m
        self.scheduler.set_timesteps(self.cfg.diffusion.inference_steps)
        for t in self.scheduler.timesteps:
            tt = torch.full((B,), int(t), device=enc.x.device, dtype=torch.long)
            out = self._denoise(enc, x, tt)
            x = self.scheduler.step(out, int(t), x).prev_sample.float() * m
        return x * enc.mask


# ------------------------------------------------------------------------------------------------- model
class PolicyModel(nn.Module):
    """Head + scaling. ``forward(batch, generator)`` -> loss terms (training, DDP-friendly);
    ``predict(batch, generator)`` -> field B,4,h,w metres on the object mask."""

    def __init__(self, cfg: PolicyConfig, norm: Normalizer):
        super().__init__()
        self.cfg, self.norm = cfg, norm
        self.head = HEADS.get(cfg.head)(cfg, obs_channels(cfg), OUTPUTS.get(cfg.output)(cfg, norm))

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    def encode(self, batch: Batch) -> Encoded:
        return encode_obs(batch, self.norm, self.cfg.norm.clip)

    def forward(self, batch: Batch, generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        if batch.field is None or batch.loss_mask is None:
            raise ValueError("training batches need field and loss_mask")
        enc = self.encode(batch)
        x0 = encode_field(batch.field, enc, self.norm)
        return self.head.loss(enc, x0, batch.loss_mask, generator)

    @torch.no_grad()
    def predict(self, batch: Batch, generator: torch.Generator | None = None) -> torch.Tensor:
        enc = self.encode(batch)
        return decode_field(self.head.sample(enc, generator), enc, self.norm)

