"""Simulated world speed: rendered RGBD + segmentation frames/s (through the stereo sensor model) and physics
steps/s, at 128x128, the tiny (160x120) and the paper (640x480) resolutions, on one CPU core.

    python benchmarks/sim_step.py [--seconds 4] [--threads 1]

One core: the process is pinned to one CPU and Mesa's llvmpipe rasteriser to one thread (``--threads``).
Frames/s are reported on wall time and on this process's CPU time (the latter is what the machine's other
load cannot inflate). Target: >= 30 rendered frames/s at 128x128.
"""
from __future__ import annotations

import argparse
import os
import sys
import time


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=4.0, help="time budget per measurement")
    ap.add_argument("--threads", type=int, default=1, help="llvmpipe threads (and CPU cores to pin to)")
    ap.add_argument("--task", default="push")
    args = ap.parse_args(argv)
    os.environ.setdefault("LP_NUM_THREADS", str(args.threads))
    if hasattr(os, "sched_setaffinity"):
        cores = sorted(os.sched_getaffinity(0))[: args.threads]
        os.sched_setaffinity(0, set(cores))

    import motionfield  # noqa: F401  (sets MUJOCO_GL=egl before mujoco loads)
    import mujoco
    import numpy as np

    from motionfield.sim.config import SimConfig
    from motionfield.sim.env import make_task

    def timed(fn, budget: float) -> tuple[float, float]:
        """(calls per wall second, calls per CPU second) of ``fn`` within ``budget`` seconds."""
        fn()
        n, t0, c0 = 0, time.perf_counter(), time.process_time()
        while time.perf_counter() - t0 < budget or n < 3:
            fn()
            n += 1
        return n / (time.perf_counter() - t0), n / max(time.process_time() - c0, 1e-9)

    results: list[tuple[str, float, str]] = []
    for label, (w, h) in (("128x128", (128, 128)), ("tiny_160x120", (160, 120)), ("paper_640x480", (640, 480))):
        cfg = SimConfig()
        cfg.camera.width, cfg.camera.height = w, h
        env = make_task(args.task, cfg)
        env.reset(seed=0, agent="robot")
        world = env.world
        fps_wall, fps_cpu = timed(world.render, args.seconds)
        results += [(f"render_rgbd_seg_fps_{label}", fps_wall, "frames/s"),
                    (f"render_rgbd_seg_fps_cpu_{label}", fps_cpu, "frames/s (CPU time)")]
        cfg.sensor.enabled = False
        env_clean = make_task(args.task, cfg)
        env_clean.reset(seed=0, agent="robot")
        fps_wall, _ = timed(env_clean.world.render, args.seconds / 2)
        results.append((f"render_clean_fps_{label}", fps_wall, "frames/s (oracle: no sensor model)"))
        env_clean.close()
        if label == "tiny_160x120":
            target = env.holder_target()
            ctl_wall, ctl_cpu = timed(lambda: env.step_to(target), args.seconds)
            results += [("control_step_hz_tiny", ctl_wall, f"steps/s (1/{cfg.fps:g} s physics + render)"),
                        ("control_step_hz_cpu_tiny", ctl_cpu, "steps/s (CPU time)")]
            m, d = world.model, world.data

            def physics(k: int = 100) -> None:
                for _ in range(k):
                    mujoco.mj_step(m, d)

            phys_wall, _ = timed(physics, args.seconds / 2)
            results.append(("physics_steps_per_s", 100 * phys_wall, f"mj_step/s (dt {m.opt.timestep} s)"))
            plan_t = np.linspace(0, env.plan.duration, 2000)
            t0 = time.perf_counter()
            for t in plan_t:
                env.demo_target(float(t))
            results.append(("plan_target_us", 1e6 * (time.perf_counter() - t0) / len(plan_t), "us per target"))
        env.close()
    print(f"# task={args.task} threads={args.threads} load={os.getloadavg()[0]:.1f}", file=sys.stderr)
    for name, value, unit in results:
        print(f"{name}: {value:.1f} {unit}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
