"""Typed config of the ``eval_estimator`` stage (group ``eval_estimator``): the estimator against the direct
method (paper sec. 5.1: main results, adversarial robustness, intrinsics-map ablation).

The defaults are the tiny preset; ``conf/eval_estimator/default.yaml`` mirrors them field by field.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from motionfield.config import check, register_group
from motionfield.label.estimator_labeler import EstimatorLabelerConfig
from motionfield.label.labelers import DirectConfig
from motionfield.label.sampling import SamplingConfig
from motionfield.label.trackers import TrackerConfig


@dataclass
class FitConfig:
    """RANSAC + Kabsch on a motion field (``geometry.ransac_kabsch``), the same for every method.

    Attributes:
        iters: RANSAC hypotheses.
        threshold_m: inlier residual (metres).
        min_points: fewer valid motion-field pixels than this -> the fit fails and the pair counts as "no motion
            estimated" (identity), so a method that drops everything is penalised, not skipped.
    """

    iters: int = 256
    threshold_m: float = 0.005
    min_points: int = 10

    def __post_init__(self) -> None:
        check(self.iters >= 1, "eval_estimator.fit.iters", self.iters, "must be >= 1")
        check(self.threshold_m > 0, "eval_estimator.fit.threshold_m", self.threshold_m, "must be > 0 (metres)")
        check(self.min_points >= 3, "eval_estimator.fit.min_points", self.min_points, "must be >= 3")


@dataclass
class SyntheticEvalConfig:
    """Synthetic test split (unseen object families) with fresh noise of the estimator's own noise model.

    Attributes:
        enabled: run this part.
        split: simgen split evaluated.
        max_samples: evaluate at most this many samples (0 = all).
        batch_size: samples per forward pass.
    """

    enabled: bool = True
    split: str = "test"
    max_samples: int = 0
    batch_size: int = 64

    def __post_init__(self) -> None:
        check(self.split in ("train", "val", "test"), "eval_estimator.synthetic.split", self.split,
              "must be train, val or test")
        check(self.max_samples >= 0, "eval_estimator.synthetic.max_samples", self.max_samples, "must be >= 0")
        check(self.batch_size >= 1, "eval_estimator.synthetic.batch_size", self.batch_size, "must be >= 1")


@dataclass
class WavingEvalConfig:
    """The waving set (robot gripper waving objects; realistic sensor; a real tracker on the rendered RGB).

    Attributes:
        enabled: run this part.
        stride: frame pairs t -> t + stride.
        frame_step: evaluate every this-many frames t.
        max_videos: at most this many videos (0 = all).
        max_frames: at most this many pairs per video (0 = all).
        object: mask / pose name of the waved object.
        frame: pose name of the frame errors are expressed in (the paper: the gripper); the object's own pose
            is used when the videos carry no pose of that name.
        min_mask_pixels: pairs whose object mask is smaller are skipped.
        tracker, sampling: the point tracker and where it tracks (the same tracks feed every method).
        decomposition: also score both methods with the simulator's exact 2D tracks (same start points: the
            tracker's share of the error) and in the object's own frame (no rotation error x lever arm to the
            gripper), each alone and together (``waving.decomposition``; needs videos with clean depth).
        fast_deg_per_s: pairs whose true rotation is faster than this are the "fast" ones of
            ``waving.<method>.by_speed`` (and of the decomposition), the others "slow".
        trim_fraction: ``translation_mse_trimmed`` leaves out this fraction of each method's worst pairs (the
            mean is carried by a few pairs where the tracker failed).
        bootstrap: resamples of the videos (with replacement, seeded) behind the 95% interval of the
            translation-MSE reduction, ``waving.translation_mse_reduction_ci95.{lo,hi}`` (0 = off). Videos, not
            pairs, are resampled: the pairs of one video share its object and motion.
    """

    enabled: bool = True
    stride: int = 1
    frame_step: int = 1
    max_videos: int = 0
    max_frames: int = 0
    object: str = "object"
    frame: str = "gripper"
    min_mask_pixels: int = 20
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    sampling: SamplingConfig = field(default_factory=lambda: SamplingConfig(dense=True))
    decomposition: bool = True
    fast_deg_per_s: float = 60.0
    trim_fraction: float = 0.01
    bootstrap: int = 2000

    def __post_init__(self) -> None:
        p = "eval_estimator.waving"
        check(0 <= self.trim_fraction < 0.5, f"{p}.trim_fraction", self.trim_fraction, "must be in [0, 0.5)")
        check(self.bootstrap >= 0, f"{p}.bootstrap", self.bootstrap, "must be >= 0 (0 = no interval)")
        check(self.fast_deg_per_s > 0, f"{p}.fast_deg_per_s", self.fast_deg_per_s, "must be > 0 (deg/s)")
        check(self.stride >= 1, f"{p}.stride", self.stride, "must be >= 1")
        check(self.frame_step >= 1, f"{p}.frame_step", self.frame_step, "must be >= 1")
        check(self.max_videos >= 0, f"{p}.max_videos", self.max_videos, "must be >= 0")
        check(self.max_frames >= 0, f"{p}.max_frames", self.max_frames, "must be >= 0")
        check(self.min_mask_pixels >= 3, f"{p}.min_mask_pixels", self.min_mask_pixels, "must be >= 3")


@dataclass
class RobustnessConfig:
    """Adversarial robustness: Gaussian noise of each std added to the waving depth (every frame, independently;
    it then propagates into the flow-z input), both methods.

    Attributes:
        std_mm: noise standard deviations (millimetres); 0 is the clean curve's start.
        max_frames: pairs per video used for the curve (0 = as the main waving evaluation).
    """

    std_mm: list[float] = field(default_factory=lambda: [0.0, 2.0, 5.0, 10.0, 20.0])
    max_frames: int = 0

    def __post_init__(self) -> None:
        check(all(s >= 0 for s in self.std_mm), "eval_estimator.robustness.std_mm", self.std_mm, "must be >= 0")
        check(self.max_frames >= 0, "eval_estimator.robustness.max_frames", self.max_frames, "must be >= 0")


@dataclass
class AblationConfig:
    """Intrinsics-map ablation: estimators trained with each ``estimator.intrinsics_map`` variant (DVC matrix
    stage ``train_estimator_ablation``), evaluated like the main one.

    Attributes:
        variants: variants to evaluate (empty = no ablation); checkpoint ``<models_dir>/<variant>/<checkpoint>``.
        models_dir: repo-relative folder of the ablation models.
        checkpoint: file name of the checkpoint in each variant's folder.
        epochs: training epochs of every ablation model (read by the DVC matrix stage; every variant, ``full``
            included, gets the same budget, so the table compares like with like).
    """

    variants: list[str] = field(default_factory=lambda: ["full", "coords", "inv_focal", "none"])
    models_dir: str = "models/estimator_ablation"
    checkpoint: str = "best.pt"
    epochs: int = 3

    def __post_init__(self) -> None:
        from motionfield.estimator.config import INTRINSICS_VARIANTS

        bad = [v for v in self.variants if v not in INTRINSICS_VARIANTS]
        check(not bad, "eval_estimator.ablation.variants", self.variants,
              f"unknown variants {bad}; known: {list(INTRINSICS_VARIANTS)}")
        check(self.epochs >= 1, "eval_estimator.ablation.epochs", self.epochs, "must be >= 1")


@dataclass
class FiguresConfig:
    """The side-by-side picture and mp4 of direct vs estimator motion fields on one waving video.

    Attributes:
        video: index of the waving video shown.
        max_frames: frames in the mp4.
        arrow_step_px, arrow_gain: arrows of the overlay (see ``label.overlay``), step in video pixels.
        upscale: frames are drawn at this many times the video resolution.
    """

    video: int = 0
    max_frames: int = 45
    arrow_step_px: int = 6
    arrow_gain: float = 4.0
    upscale: int = 2

    def __post_init__(self) -> None:
        check(self.video >= 0, "eval_estimator.figures.video", self.video, "must be >= 0")
        check(self.max_frames >= 1, "eval_estimator.figures.max_frames", self.max_frames, "must be >= 1")
        check(self.arrow_step_px >= 2, "eval_estimator.figures.arrow_step_px", self.arrow_step_px, "must be >= 2")
        check(self.upscale >= 1, "eval_estimator.figures.upscale", self.upscale, "must be >= 1")


@dataclass
class EvalEstimatorConfig:
    """The estimator evaluation stage.

    Attributes:
        checkpoint: repo-relative estimator checkpoint evaluated.
        simgen_dir: repo-relative simgen dataset (its test split).
        waving_dir: repo-relative waving videos (``record_waving``).
        metrics_file: DVC metrics JSON written.
        plots_dir: DVC plots folder (CSV tables and PNG figures).
        estimator: how the estimator labels a frame pair (crop, track filter); its checkpoint field is ignored
            (``checkpoint`` above, or an ablation model).
        direct: General Flow's filters of the direct method.
    """

    checkpoint: str = "models/estimator/best.pt"
    simgen_dir: str = "data/simgen"
    waving_dir: str = "data/waving"
    metrics_file: str = "metrics/estimator.json"
    plots_dir: str = "metrics/estimator_plots"
    fit: FitConfig = field(default_factory=FitConfig)
    synthetic: SyntheticEvalConfig = field(default_factory=SyntheticEvalConfig)
    waving: WavingEvalConfig = field(default_factory=WavingEvalConfig)
    robustness: RobustnessConfig = field(default_factory=RobustnessConfig)
    ablation: AblationConfig = field(default_factory=AblationConfig)
    figures: FiguresConfig = field(default_factory=FiguresConfig)
    estimator: EstimatorLabelerConfig = field(default_factory=EstimatorLabelerConfig)
    direct: DirectConfig = field(default_factory=DirectConfig)

    def __post_init__(self) -> None:
        for k in ("checkpoint", "simgen_dir", "waving_dir", "metrics_file", "plots_dir"):
            check(bool(getattr(self, k)), f"eval_estimator.{k}", getattr(self, k), "must be a non-empty path")


register_group("eval_estimator", EvalEstimatorConfig)
