"""Benchmark: closed-loop control rate on a 2-core CPU (target >= 10 Hz for the tiny diffusion policy).

The controller's work per step = segmentation + ``Policy.predict`` + RANSAC/Kabsch + gripper target
(``ClosedLoop.act``), timed on real observations of the simulated task (recorded along a ground-truth-field
rollout, so the object masks have realistic sizes). The policy is the trained tiny checkpoint
``models/policy/<task>/estimator/<head>`` when present, else the tiny preset's network with fresh weights (the
same compute). Also measured in the same run: the field -> T_o fit alone (paper: 300-1000 Hz) and the whole loop
including simulation and rendering (the camera's stand-in).

    .venv/bin/python benchmarks/control_rate.py [--task rotate] [--steps 40] [--threads 1]

On a 2-core machine the policy runs on one torch thread (``evaluate.torch_threads``; the default here), the
simulator and the OS on the other; ``--threads 2`` is slower when the cores are shared.
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np


def _policy(head: str, task: str, cfg, root, f_ref: float):
    """The trained tiny policy of ``head`` or, without a checkpoint, a freshly initialised one (CPU)."""
    from motionfield.policy.config import model_dir
    from motionfield.policy.data import Normalizer
    from motionfield.policy.model import PolicyModel
    from motionfield.policy.policy import CHECKPOINT_NAME, Policy

    path = root / model_dir(cfg.policy.out_dir, task, "estimator", head)
    if (path / CHECKPOINT_NAME).exists():
        return Policy.load(path, device="cpu"), "trained checkpoint"
    pc = cfg.policy
    pc.head = head
    norm = Normalizer(depth_offset_m=0.45, abs_depth_scale_m=0.05, depth_scale_m=0.01, motion_scale_m=0.003,
                      f_ref=f_ref)
    return Policy(PolicyModel(pc, norm)), "fresh weights (no checkpoint)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="rotate")
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (evaluate.torch_threads)")
    args = ap.parse_args()

    import torch

    import motionfield  # noqa: F401  (MUJOCO_GL before mujoco)
    from motionfield.config import REPO_ROOT, load
    from motionfield.evaluation.closed_loop import ClosedLoop, SimMaskSegmenter, fit_object_motion
    from motionfield.evaluation.reference import GroundTruthFieldPolicy
    from motionfield.sim.env import make_task

    torch.set_num_threads(args.threads)
    cfg = load(preset="tiny")
    env = make_task(args.task, cfg.sim)
    seg = SimMaskSegmenter(cfg.label.object, cfg.label.target)
    ctl = cfg.evaluate.control

    # Observations along a ground-truth rollout (and the loop rate including the simulator).
    gt = ClosedLoop(env, GroundTruthFieldPolicy(env), seg, ctl)
    from motionfield.evaluation.pipeline import episode_seeds

    obs = env.reset(episode_seeds(cfg)[0], agent="robot")
    frames, sim_s = [obs], []
    for k in range(args.steps):
        target, _, _ = gt.act(obs, obs.T_bg, np.random.default_rng(k), k)
        t0 = time.perf_counter()
        obs = env.step_to(target)
        sim_s.append(time.perf_counter() - t0)
        frames.append(obs)

    # The fit alone, on the ground-truth fields of those frames.
    fields = [GroundTruthFieldPolicy(env).predict(_pobs(o, seg)) for o in frames[-5:]]
    t0 = time.perf_counter()
    n_fit = 0
    for rep in range(20):
        for o, f in zip(frames[-5:], fields):
            fit_object_motion(f.field, f.mask, o.K, ctl, np.random.default_rng(rep))
            n_fit += 1
    fit_hz = n_fit / (time.perf_counter() - t0)

    results = {}
    for head in ("diffusion", "gaussian"):
        policy, what = _policy(head, args.task, cfg, REPO_ROOT, float(frames[0].K[0, 0]))
        loop = ClosedLoop(env, policy, seg, ctl)
        loop.act(frames[0], frames[0].T_bg, np.random.default_rng(0), 0)  # warm-up
        times = []
        for k, o in enumerate(frames):
            t0 = time.perf_counter()
            loop.act(o, o.T_bg, np.random.default_rng(k), k)
            times.append(time.perf_counter() - t0)
        results[head] = (np.asarray(times), what)
    env.close()

    print(f"task {args.task}, camera {cfg.sim.camera.width}x{cfg.sim.camera.height}, policy "
          f"{cfg.policy.width}x{cfg.policy.height}, torch threads {args.threads}, {len(frames)} observations")
    for head, (t, what) in results.items():
        print(f"{head}: {what}; median {1e3 * np.median(t):.1f} ms, p90 {1e3 * np.percentile(t, 90):.1f} ms")
    print(f"sim step + render (median): {1e3 * np.median(sim_s):.1f} ms")
    d = results["diffusion"][0]
    print(f"control_rate_diffusion: {1.0 / np.median(d):.1f} Hz")
    print(f"control_rate_gaussian: {1.0 / np.median(results['gaussian'][0]):.1f} Hz")
    print(f"field_to_action_fit_rate: {fit_hz:.0f} Hz")
    print(f"loop_rate_diffusion_with_sim: {1.0 / (np.median(d) + np.median(sim_s)):.1f} Hz")


def _pobs(o, seg):
    from motionfield.policy.policy import Observation

    mo, mt = seg(o)
    return Observation(rgb=o.rgb, depth=o.depth, mask_object=mo, mask_target=mt, K=o.K)


if __name__ == "__main__":
    os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
    main()
