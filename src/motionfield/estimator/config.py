"""Typed config of the Phase I 3D motion field estimator (group ``estimator``).

Units: lengths in metres, pixel quantities of the noise model in *native* pixels (pixels of the full-resolution
camera the crop was taken from; converted per sample with ``fx_model / augment.native_focal_px``: 1 px at 64x64
is ~6 mm at 0.5 m).
The defaults are the tiny preset; ``conf/estimator/default.yaml`` mirrors them field by field.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from motionfield.config import check, register_group
from motionfield.config.training import AdamWConfig, HuberLossConfig, check_adamw, check_loss

INTRINSICS_VARIANTS: tuple[str, ...] = ("full", "coords", "inv_focal", "none")
#: Pixel-flow input scalings (implemented in ``model.FLOW_SCALINGS``).
FLOW_SCALING_NAMES: tuple[str, ...] = ("focal", "pixels")
#: ``motionfield.estimator.motion_base.MOTION_BASES`` names (a test keeps them equal).
MOTION_BASE_NAMES: tuple[str, ...] = ("none", "median", "affine", "rigid", "learned_rigid")


def _pair(key: str, value: list, lo: float | None = 0.0, hi: float | None = None, strict_lo: bool = False) -> None:
    """``value`` must be a ``[low, high]`` pair with ``lo <= low <= high <= hi``."""
    check(len(value) == 2, key, value, "must be a [low, high] pair")
    ok = value[0] <= value[1]
    if lo is not None:
        ok = ok and (value[0] > lo if strict_lo else value[0] >= lo)
    if hi is not None:
        ok = ok and value[1] <= hi
    bounds = f"{lo if lo is not None else '-inf'} {'<' if strict_lo else '<='} low <= high"
    check(ok, key, value, f"must satisfy {bounds}" + (f" <= {hi}" if hi is not None else ""))


def _prob(key: str, p: float) -> None:
    check(0.0 <= p <= 1.0, key, p, "must be a probability in [0, 1]")


# ---------------------------------------------------------------------------------------------------------------
# Augmentation (paper appendix Table 3 + realistic sensor / tracker effects). Each block is one transform of
# ``motionfield.estimator.augment``; ``enabled`` switches it off, ``prob`` is the chance it runs on a sample.
# ---------------------------------------------------------------------------------------------------------------
@dataclass
class WhiteNoiseConfig:
    """Per-pixel Gaussian noise, sigma = sigma_m * LogU[log_scale] (Table 3: 0.2 mm x LogU[0.01, 1])."""

    enabled: bool = True
    prob: float = 1.0
    sigma_m: float = 0.0002
    log_scale: list[float] = field(default_factory=lambda: [0.01, 1.0])


@dataclass
class CorrelatedNoiseConfig:
    """Smooth (Gaussian-filtered) noise, sigma = sigma_m * LogU[log_scale], correlation length
    LogU[corr_px] native pixels (Table 3: 2 mm x LogU[0.01, 1])."""

    enabled: bool = True
    prob: float = 1.0
    sigma_m: float = 0.002
    log_scale: list[float] = field(default_factory=lambda: [0.01, 1.0])
    corr_px: list[float] = field(default_factory=lambda: [4.0, 40.0])


@dataclass
class BoundaryMaskConfig:
    """Drop a band of width U[width_px] native pixels along the mask boundary (Table 3: prob 20%)."""

    enabled: bool = True
    prob: float = 0.2
    width_px: list[float] = field(default_factory=lambda: [1.0, 4.0])


@dataclass
class MaskIterConfig:
    """U{iters} blob regions, each U[area] of the remaining area; a region is set to 0 (hole) with
    ``p_zero``, otherwise shifted by +-U[shift_m] (positive = farther with ``p_positive``).

    ``p_persistent`` (frame-0 depth only): a shifted region is a sensor artefact seen in both frames with this
    probability (the frame-1 depth of its tracks is shifted too, so dz keeps its value); otherwise it is wrong
    in frame 0 only and dz = depth1 - depth0 inherits the error.
    """

    enabled: bool = True
    prob: float = 0.5
    iters: list[int] = field(default_factory=lambda: [0, 15])
    area: list[float] = field(default_factory=lambda: [0.03, 0.15])
    p_zero: float = 0.4
    shift_m: list[float] = field(default_factory=lambda: [0.03, 0.50])
    p_positive: float = 0.7
    p_persistent: float = 0.5


def _flow_z_mask_iter() -> MaskIterConfig:
    return MaskIterConfig(prob=0.5, area=[0.05, 0.10], p_zero=0.0, shift_m=[0.001, 0.05], p_positive=0.5,
                          p_persistent=0.0)


@dataclass
class FlowWhiteConfig:
    """Per-track Gaussian pixel-flow noise, sigma = sigma_px * LogU[log_scale] native pixels."""

    enabled: bool = True
    prob: float = 1.0
    sigma_px: float = 1.0
    log_scale: list[float] = field(default_factory=lambda: [0.05, 1.0])


@dataclass
class FlowCorrelatedConfig:
    """Smooth pixel-flow error (tracker drift), sigma = sigma_px * LogU[log_scale] native pixels."""

    enabled: bool = True
    prob: float = 0.5
    sigma_px: float = 0.5
    log_scale: list[float] = field(default_factory=lambda: [0.05, 1.0])
    corr_px: list[float] = field(default_factory=lambda: [8.0, 64.0])


@dataclass
class TrackDropoutConfig:
    """Sparse tracks: keep LogU[keep_frac] of the valid tracks (at least ``min_tracks``)."""

    enabled: bool = True
    prob: float = 0.5
    keep_frac: list[float] = field(default_factory=lambda: [0.02, 1.0])
    min_tracks: int = 8


@dataclass
class TrackPatchConfig:
    """Tracks that survive in a patch: keep only the valid tracks in one region (a half-plane with prob
    ``p_half_plane``, else an irregular blob) holding U[keep_frac] of them (at least ``min_tracks``), as a
    window tracker on background-filled frames loses a fast object's tracks in patches (README "Few tracks")."""

    enabled: bool = False
    prob: float = 0.2
    keep_frac: list[float] = field(default_factory=lambda: [0.03, 0.3])
    p_half_plane: float = 0.5
    min_tracks: int = 8


@dataclass
class SubsetMaskConfig:
    """Keep a random subset U[keep_frac] of the object mask (half-plane cut or blob removal); inputs and the
    loss use the subset."""

    enabled: bool = True
    prob: float = 0.3
    keep_frac: list[float] = field(default_factory=lambda: [0.4, 0.9])
    p_half_plane: float = 0.5


@dataclass
class SensorNoiseConfig:
    """Stereo depth noise growing with z^2: sigma(z) = LogU[sigma_ref_m] * (z / z_ref_m)^2, independent in
    frame 0 and frame 1."""

    enabled: bool = True
    prob: float = 0.7
    sigma_ref_m: list[float] = field(default_factory=lambda: [0.0002, 0.002])
    z_ref_m: float = 0.5


@dataclass
class QuantizeConfig:
    """Depth quantisation to ``step_m`` (uint16 millimetre files), both frames."""

    enabled: bool = True
    prob: float = 0.5
    step_m: float = 0.001


@dataclass
class FlyingPixelsConfig:
    """Edge pixels mixed with the background: U[frac] of a width_px boundary band pushed U[offset_m] farther,
    independently in both frames."""

    enabled: bool = True
    prob: float = 0.5
    width_px: list[float] = field(default_factory=lambda: [1.0, 3.0])
    frac: list[float] = field(default_factory=lambda: [0.05, 0.5])
    offset_m: list[float] = field(default_factory=lambda: [0.005, 0.15])


@dataclass
class ShadowHolesConfig:
    """Stereo shadow: a one-sided band of U[width_px] native pixels on the left or right boundary reads zero
    (frame 0) and the tracks starting there lose their frame-1 depth."""

    enabled: bool = True
    prob: float = 0.5
    width_px: list[float] = field(default_factory=lambda: [1.0, 8.0])


@dataclass
class TrackOutliersConfig:
    """Gross tracker failures: LogU[frac] of the tracks jump U[offset_px] native pixels; their frame-1 depth
    becomes what frame 1 shows there (a neighbour's, or background U[bg_shift_m] behind)."""

    enabled: bool = True
    prob: float = 0.5
    frac: list[float] = field(default_factory=lambda: [0.002, 0.05])
    offset_px: list[float] = field(default_factory=lambda: [2.0, 30.0])
    bg_shift_m: list[float] = field(default_factory=lambda: [0.01, 0.3])


@dataclass
class OccludedTracksConfig:
    """Tracks of points hidden in frame 1 (``visible`` False): with ``drop_prob`` the tracker reports them
    (dropped), otherwise they stay with their wrong frame-1 depth plus U[0, xy_sigma_px] pixel drift; missing
    frame-1 depth becomes background U[bg_shift_m] behind with ``bg_prob``."""

    enabled: bool = True
    prob: float = 1.0
    drop_prob: float = 0.3
    xy_sigma_px: float = 2.0
    bg_prob: float = 0.5
    bg_shift_m: list[float] = field(default_factory=lambda: [0.01, 0.3])


@dataclass
class FlowBoundaryBiasConfig:
    """Window trackers (LK, patch matching) whose window straddles the object's outline are pulled towards the
    static background: a track at distance d (native pixels) from the outside reports its flow times
    ``1 - s * exp(-d / w)``, s = U[shrink], w = U[width_px] (measured on the sim waving set with LK, 15-px
    window at 160x120: motion under-estimated by 18-24% on average, concentrated at the outline)."""

    enabled: bool = True
    prob: float = 0.5
    shrink: list[float] = field(default_factory=lambda: [0.1, 0.7])
    width_px: list[float] = field(default_factory=lambda: [8.0, 40.0])


@dataclass
class TrackEndDepthConfig:
    """Frame-1 depth follows the reported track end (applied after every transform, not a random one).

    A track reported ``e`` pixels off its true end reads frame 1's depth *there*, as the labelers' lookup
    (``label.lifting.track_depths``) does at test time: the frame-1 depth of each moved track changes by the
    clean frame-1 depth field's difference between ``start + e`` and ``start`` (bilinear over the object), so
    pixel-flow noise carries the depth gradient into dz; an end that leaves the object reads background
    U[bg_shift_m] behind the frame-0 depth. Without it, dz would stay exact under any pixel-flow error (measured
    on the sim waving set with LK: the tracker's share of the direct method's camera-z translation error is
    0.32 of 0.39 mm^2, all of it through this lookup). Tracks ``track_outliers`` moved keep its own lookup.
    """

    enabled: bool = True
    bg_shift_m: list[float] = field(default_factory=lambda: [0.01, 0.3])


@dataclass
class AugmentConfig:
    """The on-the-fly noise model: every enabled transform, in a fresh random order per sample.

    Attributes:
        native_focal_px: focal length (px) of the full-resolution camera the crops come from; pixel-unit noise
            is scaled by ``fx_model / native_focal_px`` (simgen: 640x480 at 40-55 deg -> fy 460-660).
        min_mask_pixels: transforms that shrink the mask never leave fewer pixels than this.
        max_abs_dz: tracks with |dz| above this (metres) are dropped from the input, as the labeler's General Flow
            filter drops them (``labeler.*.max_abs_dz``); 0 = keep all.
        track_end_depth: the frame-1 depth lookup at each reported (noisy) track end, after the transforms.
        clean_prob: the fraction of samples that get only the ``clean_keep`` transforms (each still at its own
            prob): inputs as a good sensor and tracker give them, on which the motion residual should be ~0.
        clean_keep: the transforms a clean sample keeps (names of the blocks above).
    """

    native_focal_px: float = 560.0
    clean_prob: float = 0.25
    clean_keep: list[str] = field(default_factory=lambda: ["quantize", "sensor_noise"])
    min_mask_pixels: int = 16
    max_abs_dz: float = 0.1
    depth_white: WhiteNoiseConfig = field(default_factory=WhiteNoiseConfig)
    depth_correlated: CorrelatedNoiseConfig = field(default_factory=CorrelatedNoiseConfig)
    depth_boundary: BoundaryMaskConfig = field(default_factory=BoundaryMaskConfig)
    depth_mask_iter: MaskIterConfig = field(default_factory=MaskIterConfig)
    flow_xy_white: FlowWhiteConfig = field(default_factory=FlowWhiteConfig)
    flow_z_white: WhiteNoiseConfig = field(default_factory=WhiteNoiseConfig)
    flow_z_correlated: CorrelatedNoiseConfig = field(default_factory=CorrelatedNoiseConfig)
    flow_z_mask_iter: MaskIterConfig = field(default_factory=_flow_z_mask_iter)
    flow_z_boundary: BoundaryMaskConfig = field(default_factory=BoundaryMaskConfig)
    track_dropout: TrackDropoutConfig = field(default_factory=TrackDropoutConfig)
    track_patch: TrackPatchConfig = field(default_factory=TrackPatchConfig)
    subset_mask: SubsetMaskConfig = field(default_factory=SubsetMaskConfig)
    sensor_noise: SensorNoiseConfig = field(default_factory=SensorNoiseConfig)
    quantize: QuantizeConfig = field(default_factory=QuantizeConfig)
    flying_pixels: FlyingPixelsConfig = field(default_factory=FlyingPixelsConfig)
    shadow_holes: ShadowHolesConfig = field(default_factory=ShadowHolesConfig)
    flow_xy_correlated: FlowCorrelatedConfig = field(default_factory=FlowCorrelatedConfig)
    track_outliers: TrackOutliersConfig = field(default_factory=TrackOutliersConfig)
    occluded_tracks: OccludedTracksConfig = field(default_factory=OccludedTracksConfig)
    flow_xy_boundary_bias: FlowBoundaryBiasConfig = field(default_factory=FlowBoundaryBiasConfig)
    track_end_depth: TrackEndDepthConfig = field(default_factory=TrackEndDepthConfig)

    def __post_init__(self) -> None:
        p = "estimator.augment"
        check(self.native_focal_px > 0, f"{p}.native_focal_px", self.native_focal_px, "must be > 0")
        check(self.min_mask_pixels >= 1, f"{p}.min_mask_pixels", self.min_mask_pixels, "must be >= 1")
        check(self.max_abs_dz >= 0, f"{p}.max_abs_dz", self.max_abs_dz, "must be >= 0 (0 = off)")
        check(0.0 <= self.clean_prob <= 1.0, f"{p}.clean_prob", self.clean_prob, "must be in [0, 1]")
        check(all(n in TRANSFORM_FIELDS for n in self.clean_keep), f"{p}.clean_keep", self.clean_keep,
              f"must name transforms among {list(TRANSFORM_FIELDS)}")
        for name in TRANSFORM_FIELDS:
            _check_transform(f"{p}.{name}", getattr(self, name))
        _check_transform(f"{p}.track_end_depth", self.track_end_depth)


#: AugmentConfig fields that configure one transform each (the registry in augment.py uses the same names).
TRANSFORM_FIELDS: tuple[str, ...] = (
    "depth_white", "depth_correlated", "depth_boundary", "depth_mask_iter", "flow_xy_white", "flow_z_white",
    "flow_z_correlated", "flow_z_mask_iter", "flow_z_boundary", "track_dropout", "subset_mask", "sensor_noise",
    "quantize", "flying_pixels", "shadow_holes", "flow_xy_correlated", "track_outliers", "occluded_tracks",
    "flow_xy_boundary_bias", "track_patch",
)

_POSITIVE_PAIRS = {"log_scale", "corr_px", "width_px", "keep_frac", "sigma_ref_m", "offset_px"}
_NONNEG_PAIRS = {"shift_m", "offset_m", "bg_shift_m"}
_UNIT_PAIRS = {"area", "frac", "keep_frac", "shrink"}
_PROBS = {"prob", "p_zero", "p_positive", "p_half_plane", "drop_prob", "bg_prob", "p_persistent"}


def _check_transform(key: str, t: object) -> None:
    """Generic checks by field name: probabilities, positive / unit-interval ranges, positive scalars."""
    for name, value in vars(t).items():
        k = f"{key}.{name}"
        if name in _PROBS:
            _prob(k, value)
        elif name == "iters":
            _pair(k, value, lo=0)
        elif name in _UNIT_PAIRS:
            _pair(k, value, lo=0.0, hi=1.0, strict_lo=True)
        elif name in _POSITIVE_PAIRS:
            _pair(k, value, lo=0.0, strict_lo=True)
        elif name in _NONNEG_PAIRS:
            _pair(k, value, lo=0.0)
        elif name in {"sigma_m", "sigma_px", "z_ref_m", "step_m"}:
            check(value > 0, k, value, "must be > 0")
        elif name in {"xy_sigma_px"}:
            check(value >= 0, k, value, "must be >= 0")
        elif name == "min_tracks":
            check(value >= 1, k, value, "must be >= 1")


# ---------------------------------------------------------------------------------------------------------------
# Model, normalisation, loss, optimisation, training loop.
# ---------------------------------------------------------------------------------------------------------------
@dataclass
class UNetConfig:
    """U-Net of appendix A (shared with the Phase II policy).

    Attributes:
        base_channels: channels of the first level (paper 48); a multiple of ``group_size``.
        channel_mults: channels per level relative to ``base_channels``; ``len - 1`` downsamples (paper 4).
        separate_up_blocks: the last this-many upsample blocks are duplicated per head (paper: 2, "split at the
            second-last upsample block"); 0 = shared decoder with one 1x1 output conv per head.
        group_size: channels per GroupNorm group (paper 8).

    The owner config calls ``validate("<its key>.model")`` so an error names the full key.
    """

    base_channels: int = 16
    channel_mults: list[int] = field(default_factory=lambda: [1, 2, 4, 8, 16])
    separate_up_blocks: int = 2
    group_size: int = 8

    def validate(self, key: str) -> None:
        check(self.group_size >= 1, f"{key}.group_size", self.group_size, "must be >= 1")
        check(self.base_channels >= 1 and self.base_channels % self.group_size == 0, f"{key}.base_channels",
              self.base_channels, f"must be a positive multiple of group_size={self.group_size}")
        check(len(self.channel_mults) >= 2 and all(m >= 1 for m in self.channel_mults), f"{key}.channel_mults",
              self.channel_mults, "must list >= 2 positive multipliers (levels)")
        n_up = len(self.channel_mults) - 1
        check(0 <= self.separate_up_blocks <= n_up, f"{key}.separate_up_blocks", self.separate_up_blocks,
              f"must be in [0, {n_up}] (number of upsample blocks)")

    @property
    def multiple(self) -> int:
        """Input height and width must be multiples of this (2 ** downsamples)."""
        return 2 ** (len(self.channel_mults) - 1)


@dataclass
class NormConfig:
    """Scaling inside the model (inputs and outputs relative to the object's median input depth Z_ref).

    Attributes:
        depth_unit: the depth head predicts (Z / Z_ref - base) / depth_unit, base = masked input depth / Z_ref
            (1 where the input has a hole).
        motion_unit: the motion head predicts F_motion / (Z_ref * motion_unit); the dz input uses the same unit.
        flow_scaling: how the pixel-flow input is scaled: ``focal`` = du / (fx * motion_unit), the angular flow
            in motion units (then dX / Z_ref ~ du / fx needs no multiplication by 1/f inside the network; trains
            several times faster); ``pixels`` = du / flow_px_unit, the paper's parameterisation (the network must
            combine it with the intrinsics map's inverse-focal channels; use it for the intrinsics-map ablation).
        flow_px_unit: pixels per unit of the ``pixels`` scaling (pixels of the model's input).
        input_clip: scaled flow inputs are clipped to +-input_clip.
        default_depth_m: Z_ref of a sample whose input depth is all holes.
        motion_base: the motion head predicts a residual on this estimate from the input tracks
            (``motionfield.estimator.motion_base``): ``none`` (the paper: the whole field), ``median`` (robust
            mean of the lifted tracks), ``affine`` (robust first-order fit), ``rigid`` (robust SE(3) fit of the
            lifted tracks) or ``learned_rigid`` (the same fit with per-track weights the network predicts, learnt
            through the differentiable fit).
    """

    depth_unit: float = 0.01
    motion_unit: float = 0.002
    flow_scaling: str = "focal"
    flow_px_unit: float = 0.25
    input_clip: float = 50.0
    default_depth_m: float = 0.5
    motion_base: str = "rigid"

    def __post_init__(self) -> None:
        for k in ("depth_unit", "motion_unit", "flow_px_unit", "input_clip", "default_depth_m"):
            check(getattr(self, k) > 0, f"estimator.norm.{k}", getattr(self, k), "must be > 0")
        check(self.flow_scaling in FLOW_SCALING_NAMES, "estimator.norm.flow_scaling", self.flow_scaling,
              f"must be one of {list(FLOW_SCALING_NAMES)}")
        check(self.motion_base in MOTION_BASE_NAMES, "estimator.norm.motion_base", self.motion_base,
              f"must be one of {list(MOTION_BASE_NAMES)}")


@dataclass
class LossConfig(HuberLossConfig):
    """Masked Huber on the normalised outputs: depth + alpha * motion (paper Eq. 2, alpha = 3).

    Attributes:
        base_alpha: with ``norm.motion_base: learned_rigid``, + base_alpha * the same motion loss of the learnt
            rigid base alone (deep supervision of the track weights; 0 = off). Ignored by the other bases.
    """

    base_alpha: float = 1.0

    def __post_init__(self) -> None:
        check_loss("estimator.loss", self)
        check(self.base_alpha >= 0, "estimator.loss.base_alpha", self.base_alpha, "must be >= 0")


@dataclass
class OptimConfig(AdamWConfig):
    """AdamW with linear warm-up then cosine decay to ``min_lr_ratio * lr``; gradient-norm clipping; EMA."""

    def __post_init__(self) -> None:
        check_adamw("estimator.optim", self)


@dataclass
class TrainConfig:
    """Training loop.

    Attributes:
        epochs: passes over the train split (validation after each).
        batch_size: samples per step per process (paper 48 per GPU).
        val_batch_size: samples per validation step.
        val_max_samples: validate on the first this-many val samples (0 = all).
        num_workers: DataLoader worker processes (0 = in the main process).
        checkpoint_every_steps: also write the resume checkpoint every this-many steps (0 = epoch ends only).
        log_every_steps: per-step losses to MLflow every this-many steps.
        figures: validation samples drawn in the input / prediction / ground-truth figure (0 = none).
        amp: bfloat16 autocast on CUDA (ignored on CPU).
        resume: continue from the resume checkpoint of an interrupted run with the same config and data.
    """

    epochs: int = 4
    batch_size: int = 16
    val_batch_size: int = 32
    val_max_samples: int = 0
    num_workers: int = 0
    checkpoint_every_steps: int = 100
    log_every_steps: int = 10
    figures: int = 4
    amp: bool = True
    resume: bool = True

    def __post_init__(self) -> None:
        p = "estimator.train"
        check(self.epochs >= 1, f"{p}.epochs", self.epochs, "must be >= 1")
        check(self.batch_size >= 1, f"{p}.batch_size", self.batch_size, "must be >= 1")
        check(self.val_batch_size >= 1, f"{p}.val_batch_size", self.val_batch_size, "must be >= 1")
        for k in ("val_max_samples", "num_workers", "checkpoint_every_steps", "figures"):
            check(getattr(self, k) >= 0, f"{p}.{k}", getattr(self, k), "must be >= 0")
        check(self.log_every_steps >= 1, f"{p}.log_every_steps", self.log_every_steps, "must be >= 1")


@dataclass
class EstimatorConfig:
    """The Phase I estimator: data, model, training.

    Attributes:
        data_dir: repo-relative simgen output (shards + manifest).
        out_dir: repo-relative output folder: ``best.pt`` (EMA weights of the best validation epoch), ``last.pt``,
            ``metrics.json``.
        resume_dir: repo-relative folder of resume checkpoints, one sub-folder per (config, data) key; removed
            when a run completes. Not a DVC output, so it survives DVC deleting ``out_dir`` before a re-run.
        intrinsics_map: intrinsics-map input variant (paper ablation): full / coords / inv_focal / none.
        f_ref: reference focal length (px) normalising the inverse-focal channels of the intrinsics map (about
            the median focal length of the crops: ~200 px at 64x64, ~800 px at 256x256).
    """

    data_dir: str = "data/simgen"
    out_dir: str = "models/estimator"
    resume_dir: str = "models/estimator_resume"
    intrinsics_map: str = "full"
    f_ref: float = 200.0
    model: UNetConfig = field(default_factory=UNetConfig)
    norm: NormConfig = field(default_factory=NormConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)

    def __post_init__(self) -> None:
        check(self.intrinsics_map in INTRINSICS_VARIANTS, "estimator.intrinsics_map", self.intrinsics_map,
              f"must be one of {list(INTRINSICS_VARIANTS)}")
        check(self.f_ref > 0, "estimator.f_ref", self.f_ref, "must be > 0")
        for k in ("data_dir", "out_dir", "resume_dir"):
            check(bool(getattr(self, k)), f"estimator.{k}", getattr(self, k), "must be a non-empty path")
        self.model.validate("estimator.model")


register_group("estimator", EstimatorConfig)
