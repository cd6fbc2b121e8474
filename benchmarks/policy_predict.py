"""``Policy.predict`` latency on CPU for both heads (the closed loop calls it once per control step).

Builds each head's policy (both outputs, ``policy.output``) with the preset's architecture (weights random:
latency does not depend on them) and a synthetic 160x120 segmented RGBD observation, then times ``predict``
(resize, network(s), map back).
Baseline in the same run: one bare U-Net forward of the Gaussian head at the policy resolution.

    python benchmarks/policy_predict.py [--preset tiny] [--calls 30] [--threads 2]
Target: >= 10 predictions/s for the tiny diffusion policy (12 DDIM steps) on 2 cores.
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from motionfield.config import load
from motionfield.geometry import K_from_fov
from motionfield.policy.data import Normalizer
from motionfield.policy.model import PolicyModel
from motionfield.policy.policy import Observation, Policy


def observation(H: int = 120, W: int = 160, seed: int = 0) -> Observation:
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:H, 0:W]
    mo = (np.abs(u - W * 0.4) < W * 0.08) & (np.abs(v - H * 0.5) < H * 0.12)
    mt = np.hypot(u - W * 0.7, v - H * 0.6) < H * 0.06
    depth = np.where(mo, 0.45, np.where(mt, 0.5, 0.6)).astype(np.float32)
    rgb = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
    return Observation(rgb=rgb, depth=depth, mask_object=mo, mask_target=mt, K=K_from_fov(45.0, W, H))


def time_calls(fn, calls: int) -> float:
    """Median seconds per call after 3 warm-up calls."""
    for _ in range(3):
        fn()
    ts = []
    for _ in range(calls):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="tiny")
    ap.add_argument("--calls", type=int, default=30)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    obs = observation()
    norm = Normalizer(depth_offset_m=0.5, abs_depth_scale_m=0.1, depth_scale_m=0.01, motion_scale_m=0.005,
                      f_ref=60.0)
    results = {}
    for head in ("gaussian", "diffusion"):
        for output in ("field", "rigid"):
            pcfg = load([f"policy.head={head}", f"policy.output={output}"], preset=args.preset).policy
            torch.manual_seed(0)
            policy = Policy(PolicyModel(pcfg, norm))
            results[head, output] = time_calls(lambda: policy.predict(obs, seed=0), args.calls)
        if head == "gaussian":
            unet = policy.model.head.unet
            x = torch.zeros(1, unet.down[0].conv1.in_channels, pcfg.height, pcfg.width)
            with torch.inference_mode():
                results["unet"] = time_calls(lambda: unet(x), args.calls)
    steps = load(preset=args.preset).policy.diffusion.inference_steps
    res = f"{pcfg.height}x{pcfg.width}"
    print(f"preset {args.preset}, policy input {res}, observation 160x120, {args.threads} threads, "
          f"diffusion {steps} DDIM steps; outputs field (the paper) and rigid (twist votes)")
    print(f"unet_forward_baseline: {results['unet'] * 1e3:.2f} ms")
    for (head, output), sec in ((k, v) for k, v in results.items() if k != "unet"):
        print(f"predict_{head}_{output}_latency: {sec * 1e3:.2f} ms")
    for (head, output), sec in ((k, v) for k, v in results.items() if k != "unet"):
        print(f"predict_{head}_{output}_rate: {1.0 / sec:.1f} Hz")


if __name__ == "__main__":
    main()
