"""Typed configs of the closed-loop evaluation (group ``evaluate``) and the report (group ``report``).

Lengths in metres, times in seconds. Defaults are the tiny preset; ``conf/evaluate/default.yaml`` and
``conf/report/default.yaml`` mirror them field by field.

A *method* names one trained policy: ``evaluate.methods.<name> = {labeler, head, variant}`` picks
``<policy.out_dir>/<task>/<labeler>/<head>-<variant>`` (``motionfield.policy.config.model_dir``), the folder
the ``train_policy`` DVC matrix writes. One evaluation = one (``evaluate.task``, ``evaluate.method``).
"""
from __future__ import annotations

from dataclasses import dataclass, field

from motionfield.config import check, register_check, register_group

#: Where a method's policy comes from (``motionfield.evaluation.pipeline.POLICY_SOURCES``; a test keeps them equal).
POLICY_SOURCES: tuple[str, ...] = ("checkpoint", "ground_truth")
#: What the commanded motion is applied to (``motionfield.evaluation.closed_loop.REFERENCES``).
REFERENCES: tuple[str, ...] = ("measured", "commanded")
#: Closed-loop segmenters (``motionfield.evaluation.closed_loop.SEGMENTERS``).
SEGMENTER_NAMES: tuple[str, ...] = ("sim",)


@dataclass
class MethodConfig:
    """One compared method.

    Attributes:
        label: name shown in the report.
        source: ``checkpoint`` (a trained policy) or ``ground_truth`` (the simulator's true motion field
            towards the demonstrated path: the loop's own upper bound, no checkpoint).
        labeler, head, variant: which trained policy (``policy.config.model_dir``); ignored for ground_truth.
    """

    label: str = ""
    source: str = "checkpoint"
    labeler: str = "estimator"
    head: str = "diffusion"
    variant: str = "full"

    def validate(self, key: str) -> None:
        check(self.source in POLICY_SOURCES, f"{key}.source", self.source, f"must be one of {list(POLICY_SOURCES)}")
        for k in ("labeler", "head", "variant"):
            v = getattr(self, k)
            check(bool(v) and "/" not in v, f"{key}.{k}", v, "must be a non-empty name without '/'")


def _default_methods() -> dict[str, MethodConfig]:
    return {
        "ours": MethodConfig("Ours (estimator labels)", "checkpoint", "estimator", "gaussian", "full"),
        "direct": MethodConfig("General Flow (direct labels)", "checkpoint", "direct", "gaussian", "full"),
        "oracle": MethodConfig("Oracle labels + diffusion", "checkpoint", "oracle", "diffusion", "full"),
        "gaussian": MethodConfig("w/o Diffusion (Gaussian head)", "checkpoint", "estimator", "gaussian", "full"),
        "no_masked_noise": MethodConfig("w/o Diff. Masking", "checkpoint", "estimator", "diffusion",
                                        "no_masked_noise"),
        "no_mask_aug": MethodConfig("w/o Masking Data Aug.", "checkpoint", "estimator", "diffusion", "no_mask_aug"),
        "ground_truth": MethodConfig("Ground-truth field (loop upper bound)", "ground_truth", "none", "none",
                                     "none"),
    }


@dataclass
class ControlConfig:
    """Motion field -> gripper target (paper sec. 4 "Deployment").

    Attributes:
        gain: speed relative to the demonstrations: the policy predicts the motion ``h`` frames ahead
            (``horizon_frames`` of the policy: ``policy.horizon`` x the labels' stride; 1 for the ground-truth
            field), the commanded object motion per control step is ``T_o ** min(1, gain / h)`` (SE(3) power via
            the twist), so 1 replays the human's speed and moves a fraction of the predicted motion each step;
            never more than the whole prediction (so with gain >= 1 the ground-truth field, h = 1, is executed as is). The
            tiny default 2 offsets the learned policies' under-predicted magnitudes (closed-loop action gain
            ~0.4 at 1).
        smoothing: exponential smoothing of the commanded motion over steps (0 = off): the commanded twist is
            ``(1 - smoothing) * new + smoothing * previous`` (camera frame), which averages out step-to-step
            noise of sampled fields (a random rotation error per step otherwise accumulates as tilt).
        reference: the motion is applied to the ``measured`` gripper pose (read back each step) or to the last
            ``commanded`` target (an integrating reference: keeps pushing where contact holds the gripper back).
        max_points: at most this many object pixels (seeded subsample) go into the fit.
        min_points: fewer valid field pixels than this -> no command this step (the gripper holds).
        ransac_iters: RANSAC minimal samples.
        ransac_threshold_m: inlier residual of the rigid fit (the floor of the threshold).
        ransac_rel_threshold: the inlier residual may also be this fraction of the field's median motion
            (a fit over several frames of motion, or of a sampled field, has residuals that grow with it).
        min_inlier_frac: a fit whose inliers are fewer than this fraction of the points is rejected (hold).
    """

    gain: float = 2.0
    smoothing: float = 0.0
    reference: str = "measured"
    max_points: int = 1500
    min_points: int = 12
    ransac_iters: int = 64
    ransac_threshold_m: float = 0.003
    ransac_rel_threshold: float = 0.3
    min_inlier_frac: float = 0.2

    def __post_init__(self) -> None:
        p = "evaluate.control"
        check(0.0 < self.gain <= 5.0, f"{p}.gain", self.gain, "must be in (0, 5]")
        check(0.0 <= self.smoothing < 1.0, f"{p}.smoothing", self.smoothing, "must be in [0, 1)")
        check(self.reference in REFERENCES, f"{p}.reference", self.reference, f"must be one of {list(REFERENCES)}")
        check(self.min_points >= 3, f"{p}.min_points", self.min_points, "must be >= 3 (a rigid fit needs 3 points)")
        check(self.max_points >= self.min_points, f"{p}.max_points", self.max_points,
              f"must be >= min_points={self.min_points}")
        check(self.ransac_iters >= 1, f"{p}.ransac_iters", self.ransac_iters, "must be >= 1")
        check(self.ransac_threshold_m > 0, f"{p}.ransac_threshold_m", self.ransac_threshold_m, "must be > 0")
        check(0.0 <= self.ransac_rel_threshold <= 1.0, f"{p}.ransac_rel_threshold", self.ransac_rel_threshold,
              "must be in [0, 1]")
        check(0.0 <= self.min_inlier_frac <= 1.0, f"{p}.min_inlier_frac", self.min_inlier_frac, "must be in [0, 1]")


@dataclass
class RolloutVideoConfig:
    """Rollout mp4s logged to MLflow: camera view with the predicted motion field overlaid | sensor depth.

    Attributes:
        episodes: log the first this-many episodes (0 = none).
        arrow_step_px: one arrow per this-many pixels of the object mask.
        arrow_gain: arrows show the predicted 3D motion magnified this many times.
        alpha: opacity of the motion colour over the rgb.
        upscale: frames are enlarged this many times (nearest) so the arrows are visible.
    """

    episodes: int = 1
    arrow_step_px: int = 8
    arrow_gain: float = 5.0
    alpha: float = 0.5
    upscale: int = 3

    def __post_init__(self) -> None:
        p = "evaluate.video"
        check(self.episodes >= 0, f"{p}.episodes", self.episodes, "must be >= 0")
        check(self.arrow_step_px >= 2, f"{p}.arrow_step_px", self.arrow_step_px, "must be >= 2")
        check(self.arrow_gain > 0, f"{p}.arrow_gain", self.arrow_gain, "must be > 0")
        check(0.0 <= self.alpha <= 1.0, f"{p}.alpha", self.alpha, "must be in [0, 1]")
        check(1 <= self.upscale <= 8, f"{p}.upscale", self.upscale, "must be in [1, 8]")


@dataclass
class EvaluateConfig:
    """Stage ``evaluate``: closed-loop rollouts of one method's policy on one task.

    Attributes:
        task: registered task (``motionfield.sim.tasks.TASKS``).
        method: key of ``methods``.
        methods: method name -> :class:`MethodConfig`.
        out_dir: metrics go to ``<out_dir>/<task>/<method>.json``.
        episodes: rollouts; episode i (counted from ``first_episode``) uses the held-out seed
            ``sim.record.episode_seed(run.seed, "eval", task, i)``: a start / goal layout no demonstration used
            (checked), the same for every method (methods are compared on the same episodes).
        first_episode: index of the first episode (another range = another set of held-out layouts).
        max_steps_factor: step limit = this x the frames of the episode's demonstration (at least
            ``min_steps``).
        min_steps: lower bound of the step limit.
        sim_overrides: dotted overrides of the ``sim`` group for the evaluation world only, e.g.
            ``[distractors=3]`` or ``[appearance_seed=7]`` (the generalisation conditions).
        policy_seed: seed of the diffusion sampler (step k of episode i uses a seed derived from it).
        torch_threads: torch CPU threads while evaluating (0 = keep ``run.num_threads``). One thread is the
            fastest for the batch-1 policy on a small shared CPU (2 threads on 2 busy cores: ~5x slower).
        control: field -> action settings.
        video: rollout mp4 settings.
    """

    task: str = "rotate"
    method: str = "ours"
    methods: dict[str, MethodConfig] = field(default_factory=_default_methods)
    out_dir: str = "metrics/eval"
    episodes: int = 5
    first_episode: int = 0
    max_steps_factor: float = 1.5
    min_steps: int = 10
    segmenter: str = "sim"
    sim_overrides: list[str] = field(default_factory=list)
    policy_seed: int = 0
    torch_threads: int = 1
    control: ControlConfig = field(default_factory=ControlConfig)
    video: RolloutVideoConfig = field(default_factory=RolloutVideoConfig)

    def __post_init__(self) -> None:
        from motionfield.sim.tasks import TASKS

        p = "evaluate"
        check(self.task in TASKS, f"{p}.task", self.task, f"must be one of {sorted(TASKS)}")
        check(self.method in self.methods, f"{p}.method", self.method, f"must be one of {sorted(self.methods)}")
        for name, m in self.methods.items():
            check(bool(name) and "/" not in name and "." not in name, f"{p}.methods", name,
                  "method names must be non-empty, without '/' or '.'")
            m.validate(f"{p}.methods.{name}")
        check(bool(self.out_dir), f"{p}.out_dir", self.out_dir, "must be a non-empty path")
        check(self.episodes >= 1, f"{p}.episodes", self.episodes, "must be >= 1")
        check(self.first_episode >= 0, f"{p}.first_episode", self.first_episode, "must be >= 0")
        check(self.max_steps_factor > 0, f"{p}.max_steps_factor", self.max_steps_factor, "must be > 0")
        check(self.min_steps >= 1, f"{p}.min_steps", self.min_steps, "must be >= 1")
        check(self.segmenter in SEGMENTER_NAMES, f"{p}.segmenter", self.segmenter,
              f"must be one of {list(SEGMENTER_NAMES)}")
        for ov in self.sim_overrides:
            check("=" in ov and not ov.startswith("sim."), f"{p}.sim_overrides", ov,
                  "each override must be 'key=value' relative to the sim group (no 'sim.' prefix)")
        check(self.policy_seed >= 0, f"{p}.policy_seed", self.policy_seed, "must be >= 0")
        check(self.torch_threads >= 0, f"{p}.torch_threads", self.torch_threads,
              "must be >= 0 (0 = run.num_threads)")


@dataclass
class ReportConfig:
    """Stage ``report``: every evaluation's metrics -> ``reports/summary.md`` + ``metrics/summary.json``.

    Attributes:
        eval_dir: where the evaluations are (``<eval_dir>/<task>/<method>.json``).
        estimator_metrics: the estimator evaluation's metrics file (its figures are added when it exists).
        estimator_plots: the estimator evaluation's plot folder; its PNGs are copied into the report.
        out_md: the markdown report; plots go next to it in ``<dir>/plots/``.
        out_json: DVC metrics file, keys ``<task>.<method>.success_rate`` and ``mean.<method>.success_rate``.
        tasks: task order of the tables (absent tasks are skipped; tasks found but not listed come last).
        main_methods: columns of the main table (paper Figure 6 right), in order.
        ablation_methods: rows of the ablation table (paper Table 2), the full method last.
        ablation_tasks: the fine-grained tasks the ablation table averages over.
    """

    eval_dir: str = "metrics/eval"
    estimator_metrics: str = "metrics/estimator.json"
    estimator_plots: str = "metrics/estimator_plots"
    out_md: str = "reports/summary.md"
    out_json: str = "metrics/summary.json"
    tasks: list[str] = field(default_factory=lambda: ["rotate", "track", "push", "wrench", "insert"])
    main_methods: list[str] = field(default_factory=lambda: ["ours", "direct", "oracle"])
    ablation_methods: list[str] = field(default_factory=lambda: ["gaussian", "no_masked_noise", "no_mask_aug",
                                                                 "ours"])
    ablation_tasks: list[str] = field(default_factory=lambda: ["wrench", "insert"])

    def __post_init__(self) -> None:
        for k in ("eval_dir", "estimator_metrics", "estimator_plots", "out_md", "out_json"):
            check(bool(getattr(self, k)), f"report.{k}", getattr(self, k), "must be a non-empty path")
        check(len(self.main_methods) >= 1, "report.main_methods", self.main_methods, "must name >= 1 method")


register_group("evaluate", EvaluateConfig)
register_group("report", ReportConfig)


@register_check
def _pipeline_methods_have_policies(cfg) -> None:
    """Every evaluated method (``pipeline.methods``) is a known method whose policy the DAG trains."""
    trained = {(p.labeler, p.head, p.variant) for p in cfg.pipeline.policies}
    for name in cfg.pipeline.methods:
        check(name in cfg.evaluate.methods, "pipeline.methods", name,
              f"unknown method; evaluate.methods has {sorted(cfg.evaluate.methods)}")
        m = cfg.evaluate.methods[name]
        if m.source == "checkpoint":
            check((m.labeler, m.head, m.variant) in trained, "pipeline.methods", name,
                  f"needs policy {{labeler: {m.labeler}, head: {m.head}, variant: {m.variant}}} "
                  "in pipeline.policies")
