"""Config groups shared by every stage: ``run`` (seed, preset name, tracking) ."""
from __future__ import annotations

from dataclasses import dataclass, field

from motionfield.config import check, register_group


@dataclass
class RunConfig:
    """Settings of every stage execution.

    Attributes:
        preset: name of the experiment preset that produced this config (smoke / tiny / paper / ...).
        seed: global seed; components derive their own streams from it.
        experiment: MLflow experiment that every stage run is logged to.
        device: torch device for models: "auto" (cuda when available), "cpu" or "cuda[:N]".
        num_threads: torch / OpenCV CPU threads per process (0 = library default, all cores). Stages run one at a
            time under `dvc repro`, so all cores is fastest on an idle machine (tiny estimator step 239 vs 441 ms
            with 2 vs 1 threads); on a machine shared with other jobs set 1: oversubscribed torch threads run
            5-10x slower (2.2 s per step beside one other 1-thread job). The smoke preset (parallel tests) uses 1.
    """

    preset: str = "tiny"
    seed: int = 0
    experiment: str = "motionfield"
    device: str = "auto"
    num_threads: int = 0

    def __post_init__(self) -> None:
        check(self.seed >= 0, "run.seed", self.seed, "must be >= 0")
        check(bool(self.experiment), "run.experiment", self.experiment, "must be a non-empty name")
        check(self.device == "auto" or self.device == "cpu" or self.device.startswith("cuda"),
              "run.device", self.device, "must be auto, cpu or cuda[:N]")
        check(self.num_threads >= 0, "run.num_threads", self.num_threads, "must be >= 0")


register_group("run", RunConfig)


@dataclass
class PolicySpec:
    """One policy training of the DAG: which labels, which head, which named variant (``policy.variants``)."""

    labeler: str = "estimator"
    head: str = "diffusion"
    variant: str = "full"


def _default_policies() -> list[PolicySpec]:
    return [PolicySpec("estimator", "gaussian", "full"), PolicySpec("direct", "gaussian", "full")]


@dataclass
class PipelineConfig:
    """The shape of the DAG: the lists the DVC matrices of ``dvc.yaml`` iterate over (``${pipeline.*}``).

    Attributes:
        tasks: simulated tasks to record, label, train and evaluate.
        labelers: labelers run on every task's demos.
        policies: policy trainings per task (labeler x head x variant).
        methods: evaluated methods per task (names of ``evaluate.methods``; each needs its policy in ``policies``).
        imaps: intrinsics-map variants of the estimator ablation (paper Fig. 6 middle); may be empty (the tiny
            preset: ``train_estimator_ablation`` then trains nothing).
    """

    tasks: list[str] = field(default_factory=lambda: ["rotate", "track", "push", "wrench", "insert"])
    labelers: list[str] = field(default_factory=lambda: ["estimator", "direct"])
    policies: list[PolicySpec] = field(default_factory=_default_policies)
    methods: list[str] = field(default_factory=lambda: ["ours", "direct"])
    imaps: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        for key in ("tasks", "labelers", "policies", "methods"):
            vals = getattr(self, key)
            check(len(vals) >= 1, f"pipeline.{key}", vals, "must list at least one entry (every stage runs)")
        for i, p in enumerate(self.policies):
            check(p.labeler in self.labelers, f"pipeline.policies[{i}].labeler", p.labeler,
                  f"must be one of pipeline.labelers {self.labelers}")
        check(len(set(self.tasks)) == len(self.tasks), "pipeline.tasks", self.tasks, "has duplicates")


register_group("pipeline", PipelineConfig)
