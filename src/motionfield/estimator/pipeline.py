"""Stage ``train_estimator``: simgen shards -> ``models/estimator/{best,last}.pt`` + ``metrics.json``.

``run(cfg, ctx)`` works in one process or under ``torchrun --nproc_per_node=N`` (DDP; rank 0 writes and logs).
"""
from __future__ import annotations

import hashlib
import json
import os
from typing import Any

import torch

from motionfield.config import to_dict
from motionfield.estimator.train import Dist, Logger, Trainer, init_distributed, resolve_device
from motionfield.estimator.viz import augmentation_figure, prediction_figure
from motionfield.simgen.shards import open_split, read_manifest

#: Estimator config fields that do not change the trained weights (excluded from the resume key).
NON_CONTENT = {("data_dir",), ("out_dir",), ("resume_dir",), ("train", "num_workers"), ("train", "log_every_steps"),
               ("train", "figures"), ("train", "checkpoint_every_steps"), ("train", "resume")}


def resume_key(cfg: Any, manifest: dict, world: int) -> str:
    """Identity of a training run's content: estimator config (minus NON_CONTENT), seed, dataset, world size."""
    est = to_dict(cfg.estimator)
    for path in NON_CONTENT:
        d = est
        for k in path[:-1]:
            d = d[k]
        d.pop(path[-1], None)
    data = data_info(manifest)
    blob = json.dumps({"estimator": est, "seed": cfg.run.seed, "data": data, "world": world}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def data_info(manifest: dict) -> dict:
    """What a checkpoint records about its training data (the labeler reads the resolution from it)."""
    return {k: manifest.get(k) for k in ("height", "width", "config_hash", "counts", "seed", "format_version",
                                         "view")}


def _threads(cfg: Any, dist: Dist, device: torch.device) -> None:
    if cfg.run.num_threads > 0:
        torch.set_num_threads(cfg.run.num_threads)
    elif device.type == "cpu" and dist.active:
        torch.set_num_threads(max(1, (os.cpu_count() or 1) // int(os.environ.get("LOCAL_WORLD_SIZE", dist.world))))


def run(cfg: Any, ctx: Any) -> dict[str, float]:
    """Train the estimator on ``cfg.estimator.data_dir``; returns the headline metrics."""
    ec = cfg.estimator
    want_cuda = cfg.run.device.startswith("cuda") or (cfg.run.device == "auto" and torch.cuda.is_available())
    dist = init_distributed("cuda" if want_cuda else "cpu")
    try:
        device = resolve_device(cfg.run.device, dist)
        _threads(cfg, dist, device)
        data_root = ctx.inp(ec.data_dir)
        manifest = read_manifest(data_root)
        train = open_split(data_root, "train", cache_shards=4)
        val = open_split(data_root, "val", cache_shards=4)
        key = resume_key(cfg, manifest, dist.world)
        log = Logger(ctx, enabled=dist.main)
        if dist.main and ec.train.figures:
            log.figure(lambda: augmentation_figure(val[0], ec.augment, cfg.run.seed), "augment/transforms.png")
        trainer = Trainer(ec, to_dict(cfg), train, val, seed=cfg.run.seed, out_dir=ctx.out(ec.out_dir),
                          resume_dir=ctx.out(ec.resume_dir) / key, resume_key=key, device=device, dist=dist,
                          logger=log, figure_fn=lambda m, ds: prediction_figure(m, ds, ec.train.figures),
                          data_info=data_info(manifest))
        log.metrics({"estimator/num_parameters": float(sum(p.numel() for p in trainer.model.parameters()))})
        result = trainer.fit()
        if dist.main:
            log.artifact(result.files["best"], "estimator")
            log.artifact(result.files["metrics"], "estimator")
    finally:
        if dist.active:
            import torch.distributed as tdist

            tdist.destroy_process_group()
    return {
        "val_motion_epe_mm": result.best.get("motion_epe_mm", float("nan")),
        "val_motion_epe_median_mm": result.best.get("motion_epe_median_mm", float("nan")),
        "val_depth_mae_mm": result.best.get("depth_mae_mm", float("nan")),
        "final_val_motion_epe_mm": result.final.get("motion_epe_mm", float("nan")),
        "best_epoch": float(result.best_epoch),
        "train_steps": float(result.steps),
        "train_wall_s": result.wall_s,
    }
