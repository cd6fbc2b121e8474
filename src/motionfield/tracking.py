"""MLflow tracking: one run per stage execution in a local sqlite store at the repo root.

Store: ``sqlite:///<repo>/mlflow.db`` with artifacts in ``<repo>/mlruns/``, unless ``MLFLOW_TRACKING_URI`` is set.
``python -m motionfield.tracking init`` creates the store and the experiment up front (``make`` does it), so
concurrent stage runs (queued DVC experiments, multirun jobs) never race to create the schema.
"""
from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Iterator

from motionfield.config import REPO_ROOT

os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
import mlflow  # noqa: E402
from mlflow.tracking import MlflowClient  # noqa: E402

DEFAULT_EXPERIMENT = "motionfield"


def tracking_uri(root: Path | None = None) -> str:
    env = os.environ.get("MLFLOW_TRACKING_URI")
    if env:
        return env
    return f"sqlite:///{(root or REPO_ROOT) / 'mlflow.db'}"


def artifact_root(root: Path | None = None) -> str:
    return ((root or REPO_ROOT) / "mlruns").as_uri()


def setup(experiment: str = DEFAULT_EXPERIMENT, root: Path | None = None, retries: int = 8) -> str:
    """Point MLflow at the store, create it and ``experiment`` if missing; return the experiment id.

    Retries briefly on sqlite "database is locked" when several processes start at once.
    """
    mlflow.set_tracking_uri(tracking_uri(root))
    delay = 0.2
    for attempt in range(retries):
        try:
            exp = mlflow.get_experiment_by_name(experiment)
            if exp is not None:
                mlflow.set_experiment(experiment_id=exp.experiment_id)
                return exp.experiment_id
            exp_id = MlflowClient().create_experiment(experiment, artifact_location=artifact_root(root))
            mlflow.set_experiment(experiment_id=exp_id)
            return exp_id
        except Exception as err:  # sqlite contention or a concurrent create: retry, then re-raise
            if attempt == retries - 1 or not _transient(err):
                raise
            time.sleep(delay)
            delay *= 2
    raise RuntimeError("unreachable")


def _transient(err: Exception) -> bool:
    text = str(err).lower()
    return any(s in text for s in ("database is locked", "already exists", "unique constraint", "resource_already"))


def git_commit(root: Path | None = None) -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root or REPO_ROOT, capture_output=True, text=True,
                             timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"
    return out.stdout.strip() if out.returncode == 0 else "unknown"


def run_tags(stage: str, root: Path | None = None) -> dict[str, str]:
    tags = {"stage": stage, "git_commit": git_commit(root), "mlflow.source.name": f"stages/{stage}.py"}
    exp_name = os.environ.get("DVC_EXP_NAME")
    if exp_name:
        tags["dvc_experiment"] = exp_name
    if os.environ.get("DVC_EXP_BASELINE_REV"):
        tags["dvc_baseline_rev"] = os.environ["DVC_EXP_BASELINE_REV"]
    return tags


def flatten(d: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


@contextlib.contextmanager
def stage_run(stage: str, config: dict, *, experiment: str = DEFAULT_EXPERIMENT, root: Path | None = None,
              parent_run_id: str | None = None, run_name: str | None = None) -> Iterator[mlflow.ActiveRun]:
    """Open the MLflow run of one stage execution: tags, params (flattened config), config YAML artifact.

    The run ends FAILED when the body raises (and the exception propagates).
    """
    import yaml

    setup(experiment, root)
    tags = run_tags(stage, root)
    if parent_run_id:
        tags["mlflow.parentRunId"] = parent_run_id
    with mlflow.start_run(run_name=run_name or stage, tags=tags, nested=parent_run_id is not None) as run:
        params = {k: _param_value(v) for k, v in flatten(config).items()}
        items = list(params.items())
        for i in range(0, len(items), 90):
            mlflow.log_params(dict(items[i:i + 90]))
        mlflow.log_text(yaml.safe_dump(config, sort_keys=True), "config.yaml")
        yield run


def _param_value(v: Any) -> str:
    s = str(v)
    return s if len(s) <= 500 else s[:497] + "..."


def main(argv: list[str]) -> int:
    if argv[:1] != ["init"]:
        print("usage: python -m motionfield.tracking init [experiment]", file=sys.stderr)
        return 2
    exp = argv[1] if len(argv) > 1 else DEFAULT_EXPERIMENT
    exp_id = setup(exp)
    print(f"mlflow store {tracking_uri()} ready (experiment {exp!r} id {exp_id})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
