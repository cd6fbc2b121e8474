"""Typed config of the Phase II motion-field policy (group ``policy``).

Units: lengths in metres, image sizes in pixels of the policy's input. The defaults are the tiny preset;
``conf/policy/default.yaml`` mirrors them field by field.

One training = one (task, labeler, head, variant): ``policy.task``, ``policy.labeler``, ``policy.head`` pick the
data and the head; ``policy.variant`` names a set of dotted overrides from ``policy.variants`` (the paper's
ablations, e.g. ``no_masked_noise: [diffusion.masked_noise=false]``), applied by :meth:`PolicyConfig.effective`.
Keeping the variants in config (not in code) puts them in ``params.yaml``, so DVC re-runs a stage when a
variant's definition changes.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from motionfield.config import ConfigError, check, register_check, register_group
from motionfield.config.training import AdamWConfig, HuberLossConfig, check_adamw, check_loss
from motionfield.estimator.config import INTRINSICS_VARIANTS, UNetConfig

#: Registered heads (``motionfield.policy.model.HEADS``; a test keeps the two equal).
HEAD_NAMES: tuple[str, ...] = ("gaussian", "diffusion")
#: Framings (``motionfield.policy.data.VIEWS``; a test keeps the two equal).
VIEW_NAMES: tuple[str, ...] = ("crop", "full")
#: The variant without overrides.
FULL_VARIANT = "full"
PREDICTION_TYPES: tuple[str, ...] = ("sample", "epsilon")
BETA_SCHEDULES: tuple[str, ...] = ("linear", "scaled_linear", "squaredcos_cap_v2")
TIMESTEP_SPACINGS: tuple[str, ...] = ("leading", "trailing", "linspace")
LR_SCHEDULES: tuple[str, ...] = ("cosine", "constant")
#: How the head's output becomes the motion field (``motionfield.policy.model.OUTPUTS``; a test keeps them equal).
OUTPUT_NAMES: tuple[str, ...] = ("field", "rigid")
#: How the horizon's labels are composed (``motionfield.policy.data.horizon_labels``).
HORIZON_COMPOSE: tuple[str, ...] = ("chain", "rigid", "lever")


def _prob(key: str, p: float) -> None:
    check(0.0 <= p <= 1.0, key, p, "must be a probability in [0, 1]")


def _pair(key: str, v: list[float], lo: float, hi: float) -> None:
    check(len(v) == 2 and lo <= v[0] <= v[1] <= hi, key, v, f"must be [low, high] with {lo} <= low <= high <= {hi}")


@dataclass
class DiffusionConfig:
    """DDIM head (``diffusers.DDIMScheduler``; paper appendix A).

    Attributes:
        train_steps: diffusion steps of training (paper 100).
        inference_steps: DDIM sampling steps in ``predict`` (paper 12).
        beta_schedule: noise schedule (paper ``squaredcos_cap_v2``).
        prediction: what the U-Net outputs: ``sample`` (the clean field x0, so the paper's regression loss
            Eq. L_pi applies to the output directly) or ``epsilon`` (the noise; loss on the noise).
        timestep_spacing: DDIM timestep spacing; ``trailing`` starts sampling at t = train_steps - 1 (pure
            noise, the state the sampler actually starts from), ``leading`` is the diffusers default.
        masked_noise: noise only the object's pixels and re-mask the sample after every reverse step (paper's
            "masked noise sample"); false = noise everywhere (the paper's "w/o Diff. Masking" ablation).
        clip_sample: clip the predicted x0 (paper: no).
    """

    train_steps: int = 100
    inference_steps: int = 12
    beta_schedule: str = "squaredcos_cap_v2"
    prediction: str = "sample"
    timestep_spacing: str = "trailing"
    masked_noise: bool = True
    clip_sample: bool = False

    def __post_init__(self) -> None:
        p = "policy.diffusion"
        check(self.train_steps >= 2, f"{p}.train_steps", self.train_steps, "must be >= 2")
        check(1 <= self.inference_steps <= self.train_steps, f"{p}.inference_steps", self.inference_steps,
              f"must be in [1, train_steps={self.train_steps}]")
        check(self.beta_schedule in BETA_SCHEDULES, f"{p}.beta_schedule", self.beta_schedule,
              f"must be one of {list(BETA_SCHEDULES)}")
        check(self.prediction in PREDICTION_TYPES, f"{p}.prediction", self.prediction,
              f"must be one of {list(PREDICTION_TYPES)}")
        check(self.timestep_spacing in TIMESTEP_SPACINGS, f"{p}.timestep_spacing", self.timestep_spacing,
              f"must be one of {list(TIMESTEP_SPACINGS)}")


@dataclass
class AugmentConfig:
    """Training-time augmentation of the observation (paper sec. 4 and appendix A). No random shift: it would
    move the camera centre the intrinsics map describes.

    Attributes:
        mask: random object-mask augmentation on/off (the paper's "w/o Masking Data Aug." ablation = false).
        mask_prob: probability that a sample's object mask is occluded.
        occluders: number of occluders drawn, uniform integer in [low, high].
        occluder_size: occluder half-extent relative to the object's bounding-box side, uniform in [low, high].
        max_drop_frac: occlusions never hide more than this fraction of the object mask.
        target_mask_prob: probability that the target's mask is occluded the same way.
        edge_prob: probability of a 1-pixel erosion or dilation of the object mask (silhouette jitter).
        brightness: RGB gain uniform in [1 - brightness, 1 + brightness].
        hue_deg: hue shift uniform in [-hue_deg, hue_deg] degrees.
        mirror_prob: probability that a sample is mirrored about the camera's vertical plane (x = 0): every image
            flipped left-right, the principal point and the label's and up vector's x negated. Exact for a camera
            without roll (the world's up has no x component), and a valid demo of the mirrored scene for every task
            whose goal has no handedness: it doubles the layouts and pairs every turn with its opposite, so the
            yaw must come from the object and target's relative pose. 0 = off (no extra draw).
        mirror_skip_tasks: tasks never mirrored: those whose motion has a handedness (the wrench tightens a
            right-hand thread, so its mirror is a demo of loosening).
    """

    mask: bool = True
    mask_prob: float = 0.5
    occluders: list[int] = field(default_factory=lambda: [1, 3])
    occluder_size: list[float] = field(default_factory=lambda: [0.1, 0.35])
    max_drop_frac: float = 0.4
    target_mask_prob: float = 0.2
    edge_prob: float = 0.3
    brightness: float = 0.2
    hue_deg: float = 8.0
    mirror_prob: float = 0.0
    mirror_skip_tasks: list[str] = field(default_factory=lambda: ["wrench"])

    def __post_init__(self) -> None:
        p = "policy.augment"
        for k in ("mask_prob", "target_mask_prob", "edge_prob", "mirror_prob"):
            _prob(f"{p}.{k}", getattr(self, k))
        check(len(self.occluders) == 2 and 1 <= self.occluders[0] <= self.occluders[1], f"{p}.occluders",
              self.occluders, "must be [low, high] with 1 <= low <= high")
        _pair(f"{p}.occluder_size", self.occluder_size, 0.0, 2.0)
        check(0.0 < self.max_drop_frac < 1.0, f"{p}.max_drop_frac", self.max_drop_frac, "must be in (0, 1)")
        check(0.0 <= self.brightness < 1.0, f"{p}.brightness", self.brightness, "must be in [0, 1)")
        check(0.0 <= self.hue_deg <= 180.0, f"{p}.hue_deg", self.hue_deg, "must be in [0, 180] degrees")


@dataclass
class NormConfig:
    """Scaling inside the model. The scales themselves are measured on the training split (stored in the
    checkpoint, see ``motionfield.policy.data.Normalizer``); these are their floors and fixed parts.

    Attributes:
        min_depth_scale_m: floor of the relative-depth unit (object depth minus its median depth).
        min_motion_scale_m: floor of the motion unit (RMS of the labels' motion components).
        min_abs_depth_scale_m: floor of the spread of the objects' median depths (the absolute-depth channel).
        clip: normalised inputs are clipped to +-clip.
    """

    min_depth_scale_m: float = 0.005
    min_motion_scale_m: float = 0.0005
    min_abs_depth_scale_m: float = 0.05
    clip: float = 20.0

    def __post_init__(self) -> None:
        for k in ("min_depth_scale_m", "min_motion_scale_m", "min_abs_depth_scale_m", "clip"):
            check(getattr(self, k) > 0, f"policy.norm.{k}", getattr(self, k), "must be > 0")


@dataclass
class LossConfig(HuberLossConfig):
    """Masked Huber on the normalised field: depth + alpha * motion (paper Eq. L_pi, alpha = 3)."""

    def __post_init__(self) -> None:
        check_loss("policy.loss", self)


@dataclass
class OptimConfig(AdamWConfig):
    """AdamW (paper: lr 1e-4, weight decay 0.01, batch 48, 1000 epochs), warm-up + cosine, EMA.

    Attributes:
        steps: optimisation steps; 0 = derive from ``epochs`` (ceil(epochs * train frames / global batch)).
        epochs: passes over the training frames when ``steps`` is 0.
        batch_size: samples per step per process.
        ema_decay: EMA of the weights (used by ``predict``), decay warmed up as min(decay, (1+s)/(10+s)).
    """

    lr: float = 2e-3
    batch_size: int = 8
    steps: int = 600
    epochs: float = 0.0
    warmup_steps: int = 30
    schedule: str = "cosine"
    min_lr_ratio: float = 0.05
    ema_decay: float = 0.99

    def __post_init__(self) -> None:
        p = "policy.optim"
        check_adamw(p, self)
        check(self.batch_size >= 1, f"{p}.batch_size", self.batch_size, "must be >= 1")
        check(self.steps >= 0, f"{p}.steps", self.steps, "must be >= 0 (0 = from epochs)")
        check(self.epochs >= 0, f"{p}.epochs", self.epochs, "must be >= 0")
        check((self.steps > 0) != (self.epochs > 0), f"{p}.steps", self.steps,
              f"set exactly one of policy.optim.steps and policy.optim.epochs (epochs={self.epochs})")
        check(self.schedule in LR_SCHEDULES, f"{p}.schedule", self.schedule, f"must be one of {list(LR_SCHEDULES)}")


#: How a yaw classifier's distribution becomes the predicted yaw (``policy.rigid.yaw_classes.readout``).
YAW_READOUTS: tuple[str, ...] = ("mean", "mode")


@dataclass
class YawClassesConfig:
    """Yaw as classification (``policy.rigid.yaw_classes``): the rigid output's rotation about the world's vertical
    comes from a pooled CNN's distribution over yaw bins instead of the votes' regression.

    Why: a pooled CNN tells the sign of insert's turn from the view (right on 0.77 of held-out turning frames
    after 48k samples), while the policy's regressed yaw stays near zero. Trained as classification against soft
    "HL-Gauss" targets (a Gaussian of ``sigma = 0.75`` bin widths about the label's yaw, integrated over each bin;
    Farebrother et al. 2024, "Stop regressing"), the loss scores the turn's sign, not its size against a Huber
    dominated by still frames. Measured on insert, it leaves the same plateau after ~50-100k samples and then
    learns more of the turn than the regression (README, Policy). The votes still give the translation (and the
    tilt); the twist loss then leaves the yaw to this cross-entropy.

    Attributes:
        bins: number of bins, centred evenly on ``[-range_deg, range_deg]``, odd (so one bin is "no turn");
            0 = off (the votes regress the yaw). Ignored by the ``field`` output.
        range_deg: the largest yaw per prediction (deg; labels beyond it fall in the end bins): a bin or two above
            a task's fastest turn over the policy's horizon (insert and rotate under 45 deg, the wrench up to
            180), since the soft targets' mean is pulled inwards within ~1.5 bins of the ends. The bins do not
            wrap: at 180, +-180 deg (one rotation) fall in opposite end bins.
        channels: the classifier's CNN over the U-Net's input (per entry a 3x3 conv, GroupNorm(8), SiLU, 2x
            max-pool; then global average pooling and a zero-initialised linear layer, so training starts from
            a uniform distribution, i.e. no yaw). Each entry a multiple of 8. With ``pooled_channels`` as well,
            the classifier's yaw replaces the pooled twist's too.
        weight: weight of the cross-entropy, added to the loss.
        readout: at prediction time, ``mode`` (the most likely bin's centre) or ``mean`` (the distribution's
            expected yaw, which is what training's field loss sees; the twist loss leaves the yaw to the
            cross-entropy). Why ``mode``: an unsure classifier's mean is pulled towards no turn; measured on
            insert's closed loop (oracle labels, 200 demos): median yaw left 15 deg with the mode, 20 with the mean
            (README, Policy).
    """

    bins: int = 0
    range_deg: float = 45.0
    channels: list[int] = field(default_factory=lambda: [32, 64, 128, 128])
    weight: float = 1.0
    readout: str = "mode"

    def __post_init__(self) -> None:
        p = "policy.rigid.yaw_classes"
        check(self.bins == 0 or (self.bins >= 3 and self.bins % 2 == 1), f"{p}.bins", self.bins,
              "must be 0 (off) or odd and >= 3 (one bin at no turn)")
        check(0.0 < self.range_deg <= 180.0, f"{p}.range_deg", self.range_deg, "must be in (0, 180] degrees")
        check(len(self.channels) >= 1 and all(int(c) > 0 and int(c) % 8 == 0 for c in self.channels),
              f"{p}.channels", self.channels, "must be a non-empty list of positive multiples of 8")
        check(self.weight >= 0, f"{p}.weight", self.weight, "must be >= 0")
        check(self.readout in YAW_READOUTS, f"{p}.readout", self.readout, f"must be one of {list(YAW_READOUTS)}")


@dataclass
class RigidConfig:
    """The rigid output (``policy.output=rigid``): one twist ``[v, w]`` per object instead of a free field.

    Why: the per-pixel field loss barely sees rotation (5 deg about a 2 cm radius moves a pixel by under 2 mm, a
    fraction of a 10-30 mm field error), so a free field carries several degrees of rotation noise per prediction
    that the RANSAC + Kabsch fit turns into actions, and the closed loop accumulates it past the tasks' tilt
    tolerances. The rigid output makes the field exactly one SE(3) (plus an optional residual) and supervises
    its twist directly with the twist Kabsch fits to the label.

    Attributes:
        rotation_unit_deg: the rotation of one normalised unit of ``w`` (the scale of the labels' rotation per
            prediction; translation uses the motion unit); with ``vertical_unit_deg`` the unit of the rotation
            about the horizontal axes (tilt).
        vertical_unit_deg: the unit of the rotation about the world's vertical axis (yaw), 0 = ``rotation_unit_deg``.
            Why: a small unit keeps the noise of the labels' tilt out of the predictions, but the loss then treats
            a task's yaw (tens of degrees per prediction, in a few segments of a demo) as outliers, and the
            policy learns no yaw. The vertical comes from each video's camera pose ``T_bc`` (world z up); a video
            without one (identity ``T_bc``) takes the camera's optical axis as vertical.
        twist_weight: weight of the masked-Huber loss on the twist (normalised units) against the label's twist,
            added to the field loss (0 = field loss only).
        residual: add the per-pixel motion head to the rigid field (non-rigid parts; false = exactly rigid).
        tilt: predict the rotation about the horizontal axes too (true: SE(3)); false = translation and yaw only
            (4 DoF, x y z and the turn about the world's vertical, as every tabletop task here moves its object):
            the twist's tilt is zero in the prediction and left out of the twist loss, so the labels' tilt noise
            (1-3 deg per prediction from the estimator / direct labels, against 0.2 for the simulator's) is no
            target of the twist and cannot tilt the object (with ``residual`` the per-pixel head still can; with
            ``loss.alpha > 0`` the pixel loss still sees the tilted label motion). Ignored by the ``field``
            output. The vertical is each video's ``T_bc`` z axis (a video without one: the optical axis), as for
            ``vertical_unit_deg``; ``Policy.predict`` then needs ``T_bc``.
        pooled_channels: a second path to the twist, added to the votes' mean: a small CNN over the U-Net's
            input (per entry a 3x3 conv of that many channels, GroupNorm, SiLU, 2x max-pool), global average
            pooling and a zero-initialised linear layer to the 6 twist units (so training starts from the votes
            alone). ``[]`` = off. Why: the policy's U-Net is narrow (8 base channels at the tiny scale) and reads
            the twist as a mean of per-pixel votes; a wider pooled encoder reads a relation between two objects
            (insert's peg against its slot, modulo 90 deg) from the whole view. Each entry a multiple of 8. The
            diffusion head feeds it the U-Net's input too (observation and x_t, without the timestep). Measured on
            insert: a sharper field, not the turn (README, Policy).
        yaw_classes: the yaw as classification (:class:`YawClassesConfig`; ``bins: 0`` = off).
    """

    rotation_unit_deg: float = 0.5
    vertical_unit_deg: float = 0.0
    twist_weight: float = 1.0
    residual: bool = False
    tilt: bool = True
    pooled_channels: list[int] = field(default_factory=list)
    yaw_classes: YawClassesConfig = field(default_factory=lambda: YawClassesConfig())

    def __post_init__(self) -> None:
        check(self.rotation_unit_deg > 0, "policy.rigid.rotation_unit_deg", self.rotation_unit_deg, "must be > 0")
        check(self.vertical_unit_deg >= 0, "policy.rigid.vertical_unit_deg", self.vertical_unit_deg,
              "must be >= 0 (0 = rotation_unit_deg)")
        check(self.twist_weight >= 0, "policy.rigid.twist_weight", self.twist_weight, "must be >= 0")
        check(all(int(c) > 0 and int(c) % 8 == 0 for c in self.pooled_channels), "policy.rigid.pooled_channels",
              self.pooled_channels, "must be positive multiples of 8 (GroupNorm of 8 groups), [] = off")


@dataclass
class TrainConfig:
    """Training loop and validation.

    Attributes:
        val_fraction: fraction of the videos (episodes) held out for validation (at least one video when there
            are two or more).
        val_max_frames: validate on at most this many frames (evenly spaced; 0 = all).
        val_batch_size: frames per validation batch.
        val_every_steps: validation (EMA weights) every this-many steps and at the end (0 = at the end only).
        min_valid_pixels: frames with fewer labeled object pixels at the policy resolution are skipped.
        checkpoint_every_steps: resume checkpoint every this-many steps (0 = never; no resume).
        log_every_steps: training losses to MLflow every this-many steps.
        figures: validation frames drawn in the prediction figure (0 = none).
        resume: continue an interrupted run with the same config and data from its resume checkpoint.
        amp: bfloat16 autocast on CUDA (ignored on CPU).
        turn_oversample: every training frame whose label turns about the world's vertical by more than
            ``policy.diagnostics.YAWING_DEG`` (3 deg) appears this many times per epoch (1 = off: each frame once). The
            turning segments of a demo are short; this is how often the policy sees them. ``optim.epochs`` counts
            these longer epochs (so with ``steps: 0`` oversampling also trains longer).
    """

    val_fraction: float = 0.2
    val_max_frames: int = 64
    val_batch_size: int = 32
    val_every_steps: int = 0
    min_valid_pixels: int = 8
    checkpoint_every_steps: int = 50
    log_every_steps: int = 10
    figures: int = 4
    resume: bool = True
    amp: bool = True
    turn_oversample: int = 1

    def __post_init__(self) -> None:
        p = "policy.train"
        check(0.0 <= self.val_fraction < 1.0, f"{p}.val_fraction", self.val_fraction, "must be in [0, 1)")
        for k in ("val_max_frames", "val_every_steps", "checkpoint_every_steps", "figures"):
            check(getattr(self, k) >= 0, f"{p}.{k}", getattr(self, k), "must be >= 0")
        for k in ("val_batch_size", "min_valid_pixels", "log_every_steps", "turn_oversample"):
            check(getattr(self, k) >= 1, f"{p}.{k}", getattr(self, k), "must be >= 1")


@dataclass
class PolicyConfig:
    """The Phase II policy: data, model, head, training.

    Attributes:
        task, labeler: train on ``<labels_dir>/<task>/<labeler>/`` (the label stage's output).
        head: ``gaussian`` (direct regression) or ``diffusion`` (DDIM).
        variant: ``full`` or a key of ``variants``.
        variants: name -> dotted overrides of this group (keys relative to ``policy.``), e.g.
            ``[diffusion.masked_noise=false]``.
        task_overrides: task -> dotted overrides of this group applied to that task's trainings only (before
            the variant's), for a setting one task needs and the others do not: e.g. ``{track:
            [rigid.tilt=true]}`` where ``rigid.tilt`` is false (the pen pitches 40-60 deg on track, the other
            tasks' objects stay upright). Like the variants they live in config, so ``params.yaml`` carries them.
        labels_dir: repo-relative root of the labeled datasets.
        out_dir: repo-relative root of the trained policies; one folder per training, see :meth:`model_dir`.
        resume_dir: repo-relative root of resume checkpoints (not a DVC output, so it survives DVC deleting the
            output before a re-run); removed when a training completes.
        height, width: policy input resolution (multiples of ``2 ** (len(model.channel_mults) - 1)``); frames
            are resized to it (K updated) and predictions mapped back to the observation's resolution.
        view: how a frame is framed for the policy (``policy.data.VIEWS``): ``full`` = the whole image resized
            (the paper), or ``crop`` = a box around the object and target masks (widened by ``crop_margin`` of
            its size on each side, to the policy's aspect ratio, at least ``crop_min_px`` source pixels high; the
            intrinsics map carries the crop, so no geometry is lost: everything else is masked out anyway).
        intrinsics_map: intrinsics-map input variant (``geometry.intrinsics_map``).
        horizon: the policy predicts the motion to the frame ``horizon * label stride`` frames ahead, composed
            from that many consecutive labels (``policy.data.horizon_labels``); the controller executes
            ``1 / (horizon * stride)`` of it per control step (``evaluate.control.gain`` = 1 replays the human's
            speed). A demonstration stands still for a few frames at every via point of its path; one-frame
            labels are ~0 there, so a policy of the current state stalls the robot where the human paused.
            Labels farther ahead keep a direction there and average out the per-step noise of the labels.
        horizon_snap_px: composing the horizon, a chained track that lands on a pixel without a label takes the
            motion of the nearest labeled pixel within this many pixels of the labels' resolution (0 = the
            landing pixel only, the behaviour before session 23). The direct method labels only the ~36% of the
            mask where its tracks pass the checks, so with 0 most of its chained tracks die between two tracks
            and its frames fall under ``train.min_valid_pixels``, the fast ones first (the small preset's 200 push
            demos: the direct labels cover 5634 of 12,450 frames with 0, ~11,730 with 2 px; the estimator's dense
            labels all of them either way).
        horizon_compose: how the horizon's labels are composed (:data:`HORIZON_COMPOSE`): ``chain``
            follows each labeled pixel through the labels, reading each label's motion at the pixel the chained
            point lands on (a pixel whose chain leaves the labels is dropped); ``rigid`` composes the labels'
            own rigid motions (each label's least-squares Kabsch fit at its depth; a frame with a label of fewer
            than 3 labeled pixels in its horizon is dropped) and moves every labeled pixel of the first by the
            product. In the chain, a point that lands on the object away from its visible surface (turned out of
            view, or drifted in depth) reads the motion of the surface at that pixel; on the tiny preset's push
            and insert demos it is the chain, not the labels, that puts the estimator's yaw gain below the direct
            method's (README, Horizon). On a thin object (the wrench's handle) a per-label fit is ill-conditioned
            and the chain is the better composition. ``lever`` is the chain that moves a point landing away from
            the surface by its lever arm from that surface under the label's rigid rotation (its own motion when
            the object is rigid; ``policy.data.compose_fields``): most of the turn the chain loses, kept on the
            wrench too.
        output: how the U-Net's output becomes the motion (``policy.model.OUTPUTS``): ``field`` = it predicts
            every pixel's motion (the paper); ``rigid`` = it predicts, at every object pixel, a vote for one SE(3)
            twist of the object about its centroid; the masked mean of the votes, evaluated at every pixel's
            predicted 3D point, is the motion field (see :class:`RigidConfig`). Needs
            ``diffusion.prediction=sample`` (x0).
        rigid: settings of ``output=rigid``.
        seed: the training seed (initialisation, batch order, augmentation, validation split); -1 = ``run.seed``.
            ``dvc exp run -S policy.seed=N`` retrains and re-evaluates only the policies, on the same data, labels
            and held-out episodes: the way to tell a method's effect from its training-seed spread.
    """

    task: str = "rotate"
    labeler: str = "estimator"
    head: str = "gaussian"
    variant: str = FULL_VARIANT
    variants: dict[str, list[str]] = field(default_factory=lambda: {
        "no_masked_noise": ["diffusion.masked_noise=false"],
        "no_mask_aug": ["augment.mask=false"],
    })
    task_overrides: dict[str, list[str]] = field(default_factory=dict)
    labels_dir: str = "data/labels"
    out_dir: str = "models/policy"
    resume_dir: str = "models/policy_resume"
    height: int = 48
    width: int = 64
    view: str = "crop"
    crop_margin: float = 0.15
    crop_min_px: int = 16
    intrinsics_map: str = "full"
    horizon: int = 5
    horizon_snap_px: float = 2.0
    horizon_compose: str = "chain"
    output: str = "rigid"
    rigid: RigidConfig = field(default_factory=lambda: RigidConfig())
    seed: int = -1
    model: UNetConfig = field(default_factory=lambda: UNetConfig(base_channels=8, channel_mults=[1, 2, 4, 8, 8]))
    diffusion: DiffusionConfig = field(default_factory=DiffusionConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    norm: NormConfig = field(default_factory=NormConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def __post_init__(self) -> None:
        for k in ("task", "labeler"):
            v = getattr(self, k)
            check(bool(v) and "/" not in v, f"policy.{k}", v, "must be a non-empty name without '/'")
        for k in ("labels_dir", "out_dir", "resume_dir"):
            check(bool(getattr(self, k)), f"policy.{k}", getattr(self, k), "must be a non-empty path")
        check(self.head in HEAD_NAMES, "policy.head", self.head, f"must be one of {list(HEAD_NAMES)}")
        check(self.view in VIEW_NAMES, "policy.view", self.view, f"must be one of {list(VIEW_NAMES)}")
        check(0.0 <= self.crop_margin <= 2.0, "policy.crop_margin", self.crop_margin, "must be in [0, 2]")
        check(self.crop_min_px >= 1, "policy.crop_min_px", self.crop_min_px, "must be >= 1")
        check(self.intrinsics_map in INTRINSICS_VARIANTS, "policy.intrinsics_map", self.intrinsics_map,
              f"must be one of {list(INTRINSICS_VARIANTS)}")
        check(self.horizon >= 1, "policy.horizon", self.horizon, "must be >= 1 (label spans composed)")
        check(self.horizon_snap_px >= 0, "policy.horizon_snap_px", self.horizon_snap_px, "must be >= 0 (pixels)")
        check(self.horizon_compose in HORIZON_COMPOSE, "policy.horizon_compose", self.horizon_compose,
              f"must be one of {list(HORIZON_COMPOSE)}")
        check(self.seed >= -1, "policy.seed", self.seed, "must be >= 0, or -1 (= run.seed)")
        check(self.output in OUTPUT_NAMES, "policy.output", self.output, f"must be one of {list(OUTPUT_NAMES)}")
        check(self.output != "rigid" or self.head != "diffusion" or self.diffusion.prediction == "sample",
              "policy.output", self.output, "rigid needs policy.diffusion.prediction=sample (the head outputs x0)")
        self.model.validate("policy.model")
        m = self.model.multiple
        check(self.height >= m and self.width >= m and self.height % m == 0 and self.width % m == 0,
              "policy.height/width", (self.height, self.width),
              f"must be positive multiples of {m} (2 ** downsamples of policy.model.channel_mults)")
        check(FULL_VARIANT not in self.variants, "policy.variants", sorted(self.variants),
              f"{FULL_VARIANT!r} is the variant without overrides; do not define it")
        check(self.variant == FULL_VARIANT or self.variant in self.variants, "policy.variant", self.variant,
              f"must be {FULL_VARIANT!r} or one of policy.variants {sorted(self.variants)}")
        for name, overrides in self.variants.items():
            check(bool(name) and "/" not in name and "-" not in name, "policy.variants", name,
                  "variant names must be non-empty, without '/' or '-'")
            for ov in overrides:
                _check_override(f"policy.variants.{name}", ov, self)
        for name, overrides in self.task_overrides.items():
            check(bool(name) and "/" not in name, "policy.task_overrides", name,
                  "keys must be task names (non-empty, without '/')")
            for ov in overrides:
                _check_override(f"policy.task_overrides.{name}", ov, self)

    @property
    def model_name(self) -> str:
        """Folder name of this training below ``<out_dir>/<task>/<labeler>/``: ``<head>[-<variant>]``."""
        return model_name(self.head, self.variant)

    def model_dir(self) -> str:
        """Repo-relative output folder of this training."""
        return model_dir(self.out_dir, self.task, self.labeler, self.head, self.variant)

    def labels_path(self) -> str:
        return str(Path(self.labels_dir) / self.task / self.labeler)

    def train_augment(self) -> AugmentConfig:
        """The augmentation training uses: ``augment`` without mirroring for ``augment.mirror_skip_tasks``."""
        if self.task in self.augment.mirror_skip_tasks:
            return replace(self.augment, mirror_prob=0.0)
        return self.augment

    def effective(self) -> "PolicyConfig":
        """This config with ``task_overrides[task]`` and then the variant's overrides applied (``task`` and
        ``variant`` kept as the names); validated. A bad value fails naming the override list it came from."""
        out = self
        steps = [(f"policy.task_overrides.{self.task}", self.task_overrides.get(self.task, [])),
                 (f"policy.variants.{self.variant}", self.variants.get(self.variant, []))]
        for where, overrides in steps:
            if overrides:
                out = _merged(out, overrides, where)
        return out


def _merged(cfg: PolicyConfig, overrides: list[str], where: str) -> PolicyConfig:
    """``cfg`` with the dotted ``overrides`` applied and validated; errors name ``where`` and the key."""
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    try:
        merged = OmegaConf.merge(OmegaConf.structured(cfg), OmegaConf.from_dotlist(list(overrides)))
        return OmegaConf.to_object(merged)
    except OmegaConfBaseException as err:
        key = f"policy.{err.full_key}: " if getattr(err, "full_key", None) else ""
        raise ConfigError(f"{where}: {key}{str(err).splitlines()[0]}") from None
    except ConfigError as err:
        raise ConfigError(f"{where}: {err}") from None


def model_name(head: str, variant: str = FULL_VARIANT) -> str:
    """``<head>-<variant>`` (e.g. ``diffusion-full``): the folder name dvc.yaml's matrix builds too."""
    return f"{head}-{variant}"


def model_dir(out_dir: str, task: str, labeler: str, head: str, variant: str = FULL_VARIANT) -> str:
    """Repo-relative folder of one trained policy: ``<out_dir>/<task>/<labeler>/<head>-<variant>`` (holds
    ``policy.pt`` and ``metrics.json``). The evaluation stage finds policies with this function."""
    return str(Path(out_dir) / task / labeler / model_name(head, variant))


def _check_override(key: str, override: str, cfg: PolicyConfig) -> None:
    """``override`` is ``a.b.c=value`` naming an existing field of ``cfg`` (not a variant / task field itself)."""
    check("=" in override, key, override, "each override must be 'dotted.key=value'")
    path = override.split("=", 1)[0].strip()
    parts = path.split(".")
    check(parts[0] not in ("variant", "variants", "task_overrides", "task", "labeler", "head"), key, override,
          "an override cannot change policy.variant(s), task_overrides, task, labeler or head")
    obj: object = cfg
    for part in parts:
        check(hasattr(obj, part), key, override, f"unknown key policy.{path}")
        obj = getattr(obj, part)


register_group("policy", PolicyConfig)


@register_check
def _task_overrides_name_tasks(cfg) -> None:
    """``policy.task_overrides`` keys are simulated tasks (a misspelt one would silently apply nowhere), and
    every task's overrides apply (so a bad value fails at load, not hours later when its training starts)."""
    if not cfg.policy.task_overrides:
        return
    from dataclasses import replace

    from motionfield.sim.tasks import TASKS

    for name in cfg.policy.task_overrides:
        check(name in TASKS, "policy.task_overrides", name, f"unknown task; the tasks are {sorted(TASKS)}")
        replace(cfg.policy, task=name).effective()
