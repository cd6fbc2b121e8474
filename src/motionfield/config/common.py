"""Config groups shared by every stage: ``run`` (seed, preset name, tracking) ."""
from __future__ import annotations

from dataclasses import dataclass

from motionfield.config import check, register_group


@dataclass
class RunConfig:
    """Settings of every stage execution.

    Attributes:
        preset: name of the experiment preset that produced this config (smoke / tiny / paper / ...).
        seed: global seed; components derive their own streams from it.
        experiment: MLflow experiment that every stage run is logged to.
        device: torch device for models: "auto" (cuda when available), "cpu" or "cuda[:N]".
        num_threads: torch / OpenCV CPU threads per process (0 = library default).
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
