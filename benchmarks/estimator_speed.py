"""Estimator speed on CPU: on-the-fly augmentation per sample (64x64 tiny, 256x256 paper), one training step of
the tiny model (batch 16, 64x64) and predict() latency. A prototype's reference (idle 2-core machine): a tiny
train step ~190 ms; conv-based augmentation ~60 ms per batch of 16 was the bottleneck. Runs in ~30-60 s.

    .venv/bin/python benchmarks/estimator_speed.py [--threads N]
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from motionfield.config import load
from motionfield.estimator.data import EstimatorDataset
from motionfield.estimator.model import MotionFieldEstimator
from motionfield.estimator.train import Trainer
from motionfield.simgen.generate import Workspace, build_families, generate, shard_rng


def _samples(res: int, n: int) -> list[dict]:
    cfg = load([f"simgen.height={res}", f"simgen.width={res}"]).simgen
    arrays, _ = generate(shard_rng(0, "train", 0), cfg, "train", n, build_families(cfg.objects), Workspace())
    return [{k: np.array(v[i]) for k, v in arrays.items()} for i in range(n)]


def _aug_ms(samples: list[dict], cfg, reps: int) -> float:
    ds = EstimatorDataset(samples, cfg, seed=0)
    ds[0]
    t = time.perf_counter()
    for r in range(reps):
        ds.set_epoch(r)
        for i in range(len(ds)):
            ds[i]
    return (time.perf_counter() - t) * 1000 / (reps * len(ds))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=torch.get_num_threads())
    ap.add_argument("--steps", type=int, default=10)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    cfg = load().estimator
    s64, s256 = _samples(64, 32), _samples(256, 8)
    aug64 = _aug_ms(s64, cfg, 4)
    aug256 = _aug_ms(s256, load(preset="paper").estimator, 2)

    tr = Trainer(cfg, {}, s64, s64[:16], seed=0, out_dir=Path("/nonexistent"), resume_dir=Path("/nonexistent"),
                 device=torch.device("cpu"))
    batch = next(iter(tr._loader(tr.train_ds, 16, tr.sampler)))
    for _ in range(2):
        tr.train_step(batch)
    t = time.perf_counter()
    for _ in range(a.steps):
        tr.train_step(batch)
    step_ms = (time.perf_counter() - t) * 1000 / a.steps

    model = MotionFieldEstimator(cfg).eval()
    it = tr.val_ds[0]
    args = (it["depth"], it["flow"], it["mask"], it["K"], it["valid"])
    model.predict(*args)
    t = time.perf_counter()
    for _ in range(20):
        model.predict(*args)
    pred_ms = (time.perf_counter() - t) * 1000 / 20
    print(f"torch threads: {a.threads}; tiny model {sum(p.numel() for p in model.parameters()) / 1e6:.2f} M params")
    print(f"augment_64x64: {aug64:.2f} ms/sample")
    print(f"augment_256x256: {aug256:.2f} ms/sample")
    print(f"augment_batch16_64x64: {aug64 * 16:.1f} ms")
    print(f"train_step_tiny_batch16: {step_ms:.0f} ms")
    print(f"predict_tiny_64x64: {pred_ms:.1f} ms")


if __name__ == "__main__":
    main()
