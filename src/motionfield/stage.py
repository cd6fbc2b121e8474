"""Stage runner: every ``stages/<name>.py`` is a thin Hydra app over one ``run(cfg, ctx)`` in the library.

``stage_main(name, run)`` composes the config (``conf/`` standalone, ``params.yaml`` under DVC via
``--config-dir . --config-name params``), validates it, opens one MLflow run, calls ``run(cfg, ctx)`` and logs
the returned metrics. Under Hydra multirun (``-m key=a,b``) each job writes its outputs below its own job folder
(``ctx.out``), never over the DVC outputs, and is a child run of one sweep parent run.
``run_stage`` does the same without Hydra, for tests and notebooks.
"""
from __future__ import annotations

import functools
import logging
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Sequence

import numpy as np

from motionfield.config import REPO_ROOT, ConfigError, to_dict, validate

log = logging.getLogger("motionfield")

RunFn = Callable[[Any, "StageContext"], "dict[str, float] | None"]
PARENT_RUN_FILE = "mlflow_parent_run_id"


def _if_tracked(method: Callable) -> Callable:
    """A ``StageContext.log_*`` method that does nothing where the context is not tracked (torchrun rank > 0)."""
    @functools.wraps(method)
    def wrapper(self: "StageContext", *args: Any, **kwargs: Any) -> None:
        if self.tracked:
            method(self, *args, **kwargs)
    return wrapper


@dataclass
class StageContext:
    """What a stage's ``run`` gets besides its config: path resolution, logging, progress.

    Attributes:
        stage: stage name.
        repo_root: where inputs (DVC outputs of earlier stages) are read from.
        out_root: where outputs are written (repo root, or the job folder under multirun).
        job: multirun job number or None.
        tracked: False on the non-zero ranks of a ``torchrun`` launch: only rank 0 opens an MLflow run, and the
            ``log_*`` methods do nothing elsewhere.
    """

    stage: str
    repo_root: Path
    out_root: Path
    job: int | None = None
    quiet: bool = False
    tracked: bool = True
    _step: dict = field(default_factory=dict)

    def inp(self, rel: str | os.PathLike) -> Path:
        p = Path(rel)
        return p if p.is_absolute() else self.repo_root / p

    def out(self, rel: str | os.PathLike) -> Path:
        p = Path(rel)
        return p if p.is_absolute() else self.out_root / p

    # -- logging -------------------------------------------------------------------------------------------
    @_if_tracked
    def log_metrics(self, metrics: dict[str, float], step: int | None = None) -> None:
        import mlflow

        clean = {k: float(v) for k, v in metrics.items() if v is not None and np.isfinite(float(v))}
        if clean:
            mlflow.log_metrics(clean, step=step)

    @_if_tracked
    def log_params(self, params: dict[str, Any]) -> None:
        import mlflow

        mlflow.log_params({k: str(v) for k, v in params.items()})

    @_if_tracked
    def log_artifact(self, path: str | os.PathLike, artifact_path: str | None = None) -> None:
        import mlflow

        p = Path(path)
        (mlflow.log_artifacts if p.is_dir() else mlflow.log_artifact)(str(p), artifact_path)

    def log_figure(self, fig: Any, name: str) -> None:
        import matplotlib.pyplot as plt

        if self.tracked:
            import mlflow

            mlflow.log_figure(fig, name)
        plt.close(fig)

    @_if_tracked
    def log_image(self, image: np.ndarray, name: str) -> None:
        import mlflow

        mlflow.log_image(np.ascontiguousarray(image), artifact_file=name)

    @_if_tracked
    def log_video(self, frames: np.ndarray | Sequence[np.ndarray], name: str, fps: float = 15.0) -> None:
        import tempfile

        import mlflow

        from motionfield.media import write_mp4

        with tempfile.TemporaryDirectory() as d:
            p = Path(d) / Path(name).name
            write_mp4(p, frames, fps)
            mlflow.log_artifact(str(p), str(Path(name).parent) if Path(name).parent != Path(".") else None)

    def progress(self, iterable: Iterable | None = None, desc: str | None = None, total: int | None = None,
                 **kw: Any) -> Iterator:
        from tqdm.auto import tqdm

        return tqdm(iterable, desc=desc or self.stage, total=total, disable=self.quiet or None,
                    dynamic_ncols=True, **kw)


def _execute(stage: str, run: RunFn, cfg: Any, ctx: StageContext, parent_run_id: str | None,
             root: Path | None = None) -> dict[str, float]:
    from motionfield import tracking

    _apply_threads(cfg)
    if launch_rank() != 0:
        ctx.tracked = False
        return run(cfg, ctx) or {}
    name = stage if ctx.job is None else f"{stage}#{ctx.job}"
    with tracking.stage_run(stage, to_dict(cfg), experiment=cfg.run.experiment, root=root,
                            parent_run_id=parent_run_id, run_name=name):
        metrics = run(cfg, ctx) or {}
        ctx.log_metrics(metrics)
    return metrics


def launch_rank() -> int:
    """This process's rank under ``torchrun`` (the ``RANK`` environment variable), 0 otherwise."""
    return int(os.environ.get("RANK", "0"))


def _apply_threads(cfg: Any) -> None:
    n = cfg.run.num_threads
    if n > 0:
        import cv2
        import torch

        torch.set_num_threads(n)
        cv2.setNumThreads(n)


def run_stage(stage: str, run: RunFn, overrides: Iterable[str] = (), preset: str | None = "smoke",
              root: Path | None = None, cfg: Any = None) -> dict[str, float]:
    """Run a stage without Hydra: inputs and outputs under ``root`` (default repo root), MLflow in
    ``root/mlflow.db`` unless ``MLFLOW_TRACKING_URI`` is set. Used by the tests."""
    from motionfield.config import load

    cfg = cfg if cfg is not None else load(overrides, preset)
    root = Path(root) if root is not None else REPO_ROOT
    ctx = StageContext(stage=stage, repo_root=root, out_root=root, quiet=True)
    return _execute(stage, run, cfg, ctx, None, root=root)


# Defaults for Hydra's own behaviour; prepended so the command line can still override them.
_HYDRA_DEFAULTS = (
    "hydra.output_subdir=null",  # single runs: no .hydra/ folder (MLflow keeps the config)
    "hydra.run.dir=.",           # single runs write where DVC expects (the repo root)
    "hydra.job.chdir=false",
    "hydra/job_logging=stdout",
    "hydra/hydra_logging=disabled",
)
_MULTIRUN_DEFAULTS = (
    "hydra.sweep.dir=multirun/${now:%Y-%m-%d_%H-%M-%S}",
    "hydra.sweep.subdir=${hydra.job.num}",
    "hydra.job.chdir=false",
    "+hydra.callbacks.mlflow_sweep._target_=motionfield.stage.MlflowSweepCallback",
    "hydra/job_logging=stdout",
)


_VALUE_OPTIONS = {"--config-path", "-cp", "--config-name", "-cn", "--config-dir", "-cd", "--cfg", "-c",
                  "--package", "-p", "--experimental-rerun", "--shell-completion", "-sc"}


def _with_hydra_defaults(args: list[str]) -> list[str]:
    """Hydra's options first, then our defaults (unless the user set the same key), then the user's overrides."""
    options, overrides, i = [], [], 0
    while i < len(args):
        a = args[i]
        if a.startswith("-") and "=" not in a:
            options.append(a)
            if a in _VALUE_OPTIONS and i + 1 < len(args):
                options.append(args[i + 1])
                i += 1
        else:
            overrides.append(a)
        i += 1
    multirun = "-m" in options or "--multirun" in options
    user_keys = {o.split("=", 1)[0].lstrip("+~") for o in overrides}
    defaults = [d for d in (_MULTIRUN_DEFAULTS if multirun else _HYDRA_DEFAULTS)
                if d.split("=", 1)[0].lstrip("+~") not in user_keys]
    return [*options, *defaults, *overrides]


def stage_main(stage: str, run: RunFn, argv: list[str] | None = None) -> None:
    """Entry point of ``stages/<stage>.py``: a Hydra app over ``run``. Exits non-zero on any failure."""
    import hydra
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    args = list(sys.argv[1:] if argv is None else argv)
    sys.argv = [sys.argv[0], *_with_hydra_defaults(args)]

    @hydra.main(config_path=str(REPO_ROOT / "conf"), config_name="config", version_base="1.3")
    def _main(dcfg: Any) -> None:
        try:
            cfg = validate(dcfg)
        except ConfigError as err:
            print(f"config error: {err}", file=sys.stderr)
            raise SystemExit(2) from None
        hc = HydraConfig.get()
        root = Path(hc.runtime.cwd)
        job, parent, out_root = None, None, root
        if hc.mode == RunMode.MULTIRUN:
            job = int(hc.job.num)
            out_root = Path(hc.runtime.output_dir)
            if not out_root.is_absolute():
                out_root = root / out_root
            pf = Path(hc.sweep.dir) / PARENT_RUN_FILE
            pf = pf if pf.is_absolute() else root / pf
            parent = pf.read_text().strip() if pf.exists() else None
        ctx = StageContext(stage=stage, repo_root=root, out_root=out_root, job=job)
        metrics = _execute(stage, run, cfg, ctx, parent)
        if metrics:
            print("\n".join(f"{k}: {v:.6g}" for k, v in sorted(metrics.items())))

    _main()


try:
    from hydra.experimental.callback import Callback as _HydraCallback
except ImportError:  # pragma: no cover - hydra always ships it in 1.3
    _HydraCallback = object


class MlflowSweepCallback(_HydraCallback):
    """Hydra callback: one MLflow parent run per multirun sweep, created before any job starts
    (which also creates the sqlite store before the jobs fan out)."""

    def __init__(self) -> None:
        self._run_id: str | None = None

    def on_multirun_start(self, config: Any, **kwargs: Any) -> None:
        import mlflow

        from motionfield import tracking

        task = Path(sys.argv[0]).stem
        exp = str(config.get("run", {}).get("experiment", tracking.DEFAULT_EXPERIMENT))
        tracking.setup(exp)
        tags = tracking.run_tags(task)
        tags["sweep"] = "true"
        tags["sweep.overrides"] = " ".join(config.hydra.overrides.task)[:4000]
        run = mlflow.MlflowClient().create_run(mlflow.get_experiment_by_name(exp).experiment_id,
                                               run_name=f"{task}-sweep", tags=tags)
        self._run_id = run.info.run_id
        sweep_dir = Path(config.hydra.sweep.dir)
        sweep_dir.mkdir(parents=True, exist_ok=True)
        (sweep_dir / PARENT_RUN_FILE).write_text(self._run_id)

    def on_multirun_end(self, config: Any, **kwargs: Any) -> None:
        import mlflow

        if self._run_id:
            mlflow.MlflowClient().set_terminated(self._run_id)
