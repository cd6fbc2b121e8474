"""Stage ``evaluate``: closed-loop rollouts of one method's policy on one task -> ``<out_dir>/<task>/<method>.json``.

The method (``evaluate.methods.<method>``) names a policy source (:data:`POLICY_SOURCES`): a trained checkpoint
``<policy.out_dir>/<task>/<labeler>/<head>-<variant>`` or the simulator's ground-truth field. Episodes use
held-out seeds (``sim.record.episode_seed`` of purpose ``eval``: randomised start / goal layouts no
demonstration used, checked; the same seeds for every method, so methods are compared on the same episodes).
The first ``evaluate.video.episodes`` rollouts go to MLflow as mp4 (camera view with the predicted motion
overlaid).

Metrics file (JSON): ``success_rate`` with its 95% Wilson interval ``success_ci95``, ``successes``,
``episodes``, ``seeds``, ``path_deviation_mm`` (mean distance of the object to the demonstrated path, all episodes),
``steps_to_success`` (mean over successful episodes, null if none), ``control_rate_hz`` (1 / mean controller
compute per step: segmentation + policy + fit + target), ``loop_rate_hz`` (including simulation and rendering),
``hold_fraction``, the action diagnostics ``action_cosine`` / ``action_gain`` / ``action_rot_err_deg`` (the
commanded object motion against the demonstrator's motion from the nearest pose of the demonstrated path:
direction cosine of the object centre's displacement, median magnitude ratio, rotation error; a step commands
``evaluate.control.gain`` frames of the predicted motion against one frame of the demonstrator's, so a policy that
predicts the human's motion reads a gain equal to the control gain),
``path_progress`` (fraction of the demonstrated path reached) and the per-episode records.
"""
from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Callable

import numpy as np
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from motionfield.config import ConfigError
from motionfield.evaluation.closed_loop import (ClosedLoop, EpisodeResult, FieldPolicy, build_segmenter,
                                                summarise_agreement)
from motionfield.evaluation.config import EvaluateConfig, MethodConfig
from motionfield.evaluation.reference import GroundTruthFieldPolicy
from motionfield.evaluation.stats import EVAL_FORMAT_VERSION, wilson_interval
from motionfield.io import save_json

log = logging.getLogger(__name__)


class MissingPolicyError(FileNotFoundError):
    """The method's trained policy is not there (the message names the folder and the stage that writes it)."""


# ------------------------------------------------------------------------------------------- policy sources
def _checkpoint_policy(cfg: Any, method: MethodConfig, env: Any, root: Path) -> FieldPolicy:
    from motionfield.policy.config import FULL_VARIANT, model_dir
    from motionfield.policy.policy import CHECKPOINT_NAME, Policy

    ev = cfg.evaluate
    if method.variant != FULL_VARIANT and method.variant not in cfg.policy.variants:
        raise ConfigError(f"evaluate.methods.{ev.method}.variant={method.variant!r}: not 'full' and not one of "
                          f"policy.variants {sorted(cfg.policy.variants)}")
    path = root / model_dir(cfg.policy.out_dir, ev.task, method.labeler, method.head, method.variant)
    if not (path / CHECKPOINT_NAME).exists():
        raise MissingPolicyError(f"{path / CHECKPOINT_NAME}: no trained policy for method {ev.method!r} on task "
                                 f"{ev.task!r} (run train_policy with policy.task={ev.task} "
                                 f"policy.labeler={method.labeler} policy.head={method.head} "
                                 f"policy.variant={method.variant})")
    policy = Policy.load(path, device=cfg.run.device)
    task = policy.meta.get("task")
    if task is not None and task != ev.task:
        raise MissingPolicyError(f"{path}: the policy was trained on task {task!r}, not {ev.task!r}")
    return policy


def _ground_truth_policy(cfg: Any, method: MethodConfig, env: Any, root: Path) -> FieldPolicy:
    return GroundTruthFieldPolicy(env)


#: method source -> builder(cfg, method, env, repo root) of the policy the loop drives.
POLICY_SOURCES: dict[str, Callable[[Any, MethodConfig, Any, Path], FieldPolicy]] = {
    "checkpoint": _checkpoint_policy,
    "ground_truth": _ground_truth_policy,
}


# ----------------------------------------------------------------------------------------------- the stage
def evaluation_sim_config(sim_cfg: Any, overrides: list[str]) -> Any:
    """The ``sim`` config of the evaluation world: ``sim_cfg`` with ``evaluate.sim_overrides`` applied."""
    if not overrides:
        return sim_cfg
    try:
        merged = OmegaConf.merge(OmegaConf.structured(sim_cfg), OmegaConf.from_dotlist(list(overrides)))
        return OmegaConf.to_object(merged)
    except OmegaConfBaseException as err:
        raise ConfigError(f"evaluate.sim_overrides={list(overrides)}: {str(err).splitlines()[0]}") from None


def episode_seeds(cfg: Any) -> list[int]:
    """Held-out episode seeds of ``cfg.evaluate.task``: the recorder's seed stream for purpose ``eval``."""
    from motionfield.sim.record import episode_seed

    ev = cfg.evaluate
    return [episode_seed(cfg.run.seed, "eval", ev.task, ev.first_episode + i) for i in range(ev.episodes)]


def check_held_out(cfg: Any, seeds: list[int]) -> None:
    """No episode seed may be one a demonstration of the task could have used (every attempt of every demo)."""
    from motionfield.sim.record import episode_seed

    demos, task = cfg.demos, cfg.evaluate.task
    used = {episode_seed(cfg.run.seed, "demos", task, i, a) for i in range(int(demos.num_demos.get(task, 0)))
            for a in range(int(demos.max_retries) + 1)}
    clash = sorted(used.intersection(seeds))
    if clash:
        raise ConfigError(f"evaluate.first_episode={cfg.evaluate.first_episode}: episode seeds {clash} are "
                          f"demonstration seeds of task {task!r}")


def summarise(results: list[EpisodeResult], task: str, method: str, method_cfg: MethodConfig,
              fps: float) -> dict[str, Any]:
    """The metrics file's content (see the module docstring)."""
    n = len(results)
    k = sum(r.success for r in results)
    lo, hi = wilson_interval(k, n)
    compute = np.concatenate([r.compute_s for r in results]) if n else np.zeros(0)
    loop = np.concatenate([np.add(r.compute_s, r.sim_s) for r in results]) if n else np.zeros(0)
    steps_ok = [r.steps_to_success for r in results if r.steps_to_success is not None]
    steps_total = sum(r.steps for r in results)

    def mean(xs) -> float | None:
        xs = [float(x) for x in xs]
        return float(np.mean(xs)) if xs else None

    return {
        "format_version": EVAL_FORMAT_VERSION, "task": task, "method": method, "method_label": method_cfg.label,
        "policy": {"source": method_cfg.source, "labeler": method_cfg.labeler, "head": method_cfg.head,
                   "variant": method_cfg.variant},
        "episodes": n, "successes": int(k), "success_rate": k / n if n else 0.0,
        "success_ci95": [lo, hi],
        "path_deviation_mm": mean(1e3 * r.path_dev_mean_m for r in results),
        "path_deviation_max_mm": mean(1e3 * r.path_dev_max_m for r in results),
        "final_goal_error_mm": mean(1e3 * r.final_goal_error_m for r in results),
        "path_progress": mean(r.progress for r in results),
        "steps_to_success": mean(steps_ok),
        "time_to_success_s": mean(s / fps for s in steps_ok),
        "control_rate_hz": float(1.0 / compute.mean()) if compute.size else None,
        "loop_rate_hz": float(1.0 / loop.mean()) if loop.size else None,
        "hold_fraction": (sum(r.holds for r in results) / steps_total) if steps_total else 0.0,
        **summarise_agreement([a for r in results for a in r.agreement]),
        "per_episode": [r.summary() for r in results],
    }


def _mlflow_metrics(s: dict[str, Any]) -> dict[str, float]:
    keys = ("success_rate", "path_deviation_mm", "final_goal_error_mm", "path_progress", "steps_to_success",
            "control_rate_hz", "loop_rate_hz", "hold_fraction", "action_cosine", "action_gain", "action_rot_err_deg")
    out = {k: float(s[k]) for k in keys if s.get(k) is not None}
    out["success_ci95_low"], out["success_ci95_high"] = map(float, s["success_ci95"])
    return out


def run(cfg: Any, ctx: Any) -> dict[str, float]:
    from motionfield.sim.env import make_task

    ev: EvaluateConfig = cfg.evaluate
    if ev.torch_threads > 0:
        import torch

        torch.set_num_threads(ev.torch_threads)
    method = ev.methods[ev.method]
    seeds = episode_seeds(cfg)
    check_held_out(cfg, seeds)
    sim_cfg = evaluation_sim_config(cfg.sim, ev.sim_overrides)
    env = make_task(ev.task, sim_cfg)
    try:
        policy = POLICY_SOURCES[method.source](cfg, method, env, ctx.repo_root)
        segmenter = build_segmenter(ev.segmenter, cfg.label.object, cfg.label.target)
        loop = ClosedLoop(env, policy, segmenter, ev.control, ev.video, policy_seed=ev.policy_seed)
        results = []
        for i, seed in enumerate(ctx.progress(seeds, desc=f"evaluate {ev.task}/{ev.method}", total=len(seeds))):
            record = i < ev.video.episodes
            r = loop.run_episode(seed, factor=ev.max_steps_factor, min_steps=ev.min_steps, record=record)
            log.info("%s/%s episode %d (seed %d): %s in %d steps, path deviation %.1f mm", ev.task, ev.method, i,
                     seed, "success" if r.success else "failure", r.steps, 1e3 * r.path_dev_mean_m)
            if record and r.frames is not None:
                ctx.log_video(r.frames, f"rollouts/{ev.task}_{ev.method}_seed{seed}.mp4", fps=sim_cfg.fps)
                r.frames = None
            ctx.log_metrics({"episode_success": float(r.success), "episode_steps": float(r.steps)}, step=i)
            results.append(r)
    finally:
        env.close()
    summary = summarise(results, ev.task, ev.method, method, sim_cfg.fps)
    summary["sim_overrides"] = list(ev.sim_overrides)
    summary["seeds"] = seeds
    save_json(ctx.out(Path(ev.out_dir) / ev.task / f"{ev.method}.json"), summary)
    return _mlflow_metrics(summary)
