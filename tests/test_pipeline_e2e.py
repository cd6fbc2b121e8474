"""The whole DAG under `dvc repro` on the smoke preset, in a throwaway copy of the repository."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from motionfield.config import REPO_ROOT, dump_params

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("e2e")]


def _copy_tracked(dst: Path) -> None:
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=REPO_ROOT, check=True,
                           capture_output=True, text=True).stdout.splitlines()
    for f in files:
        # the committed tiny run's lock and metrics: the copy starts without them, so that every output the
        # test finds is one this run wrote
        if f == "dvc.lock" or f.startswith("metrics/"):
            continue
        src = REPO_ROOT / f
        if src.is_file():
            (dst / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst / f)


def _sh(cmd: list[str], cwd: Path, env: dict, timeout: int = 900) -> subprocess.CompletedProcess:
    r = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, f"{' '.join(cmd)} failed:\n{r.stdout[-3000:]}\n{r.stderr[-5000:]}"
    return r


def test_dvc_repro_smoke_runs_every_stage(tmp_path):
    repo = tmp_path / "repo"
    repo.mkdir()
    _copy_tracked(repo)
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}",
           "MLFLOW_TRACKING_URI": f"sqlite:///{repo / 'mlflow.db'}", "PYTHONPATH": str(repo)}
    # params.yaml of the smoke preset, composed exactly as `dvc exp run -S experiment=smoke` would.
    conf_params = repo / "params.yaml"
    dump_params(conf_params, ["experiment=smoke"])
    # dump_params composes from this checkout's conf/; the copy must hold the same conf/.
    assert yaml.safe_load(conf_params.read_text())["run"]["preset"] == "smoke"
    _sh(["git", "init", "-q"], repo, env)
    _sh(["git", "-c", "user.email=t@t", "-c", "user.name=t", "add", "-A"], repo, env)
    _sh(["git", "-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qm", "e2e"], repo, env)
    _sh([sys.executable, "-m", "motionfield.tracking", "init"], repo, env)
    _sh(["dvc", "repro"], repo, env)
    stages = yaml.safe_load((repo / "dvc.yaml").read_text())["stages"]
    lock = yaml.safe_load((repo / "dvc.lock").read_text())["stages"]
    for name, st in stages.items():
        names = [k for k in lock if k == name or k.startswith(name + "@")]
        assert names, f"stage {name} did not run"
        for n in names:
            for out in lock[n].get("outs", []):
                assert (repo / out["path"]).exists(), f"{n}: output {out['path']} missing"
    # Re-running is a no-op: every stage is cached.
    r = _sh(["dvc", "status"], repo, env)
    assert "changed" not in r.stdout, r.stdout
    summary = repo / "metrics" / "summary.json"
    if "report" in stages:
        data = json.loads(summary.read_text())
        assert data, "metrics/summary.json is empty"
