"""Stage ``train_estimator``: simgen shards -> ``models/estimator/{best,last}.pt`` + ``metrics.json``.

``run(cfg, ctx)`` works in one process or under ``torchrun --nproc_per_node=N`` (DDP; rank 0 writes and logs).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from typing import Any

import torch

from motionfield.config import to_dict
from motionfield.estimator.train import Logger, Trainer
from motionfield.train_utils import DistInfo, init_distributed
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


def _threads(cfg: Any, dist: DistInfo, device: torch.device) -> None:
    if cfg.run.num_threads > 0:
        torch.set_num_threads(cfg.run.num_threads)
    elif device.type == "cpu" and dist.distributed:
        torch.set_num_threads(max(1, (os.cpu_count() or 1) // int(os.environ.get("LOCAL_WORLD_SIZE", dist.world_size))))


def run(cfg: Any, ctx: Any) -> dict[str, float]:
    """Train the estimator on ``cfg.estimator.data_dir``; returns the headline metrics."""
    ec = cfg.estimator
    dist = init_distributed(cfg.run.device)
    try:
        device = dist.device
        _threads(cfg, dist, device)
        data_root = ctx.inp(ec.data_dir)
        manifest = read_manifest(data_root)
        train = open_split(data_root, "train", cache_shards=4)
        val = open_split(data_root, "val", cache_shards=4)
        key = resume_key(cfg, manifest, dist.world_size)
        log = Logger(ctx, enabled=dist.is_main)
        if dist.is_main and ec.train.figures:
            log.figure(lambda: augmentation_figure(val[0], ec.augment, cfg.run.seed), "augment/transforms.png")
        trainer = Trainer(ec, to_dict(cfg), train, val, seed=cfg.run.seed, out_dir=ctx.out(ec.out_dir),
                          resume_dir=ctx.out(ec.resume_dir) / key, resume_key=key, device=device, dist=dist,
                          logger=log, figure_fn=lambda m, ds: prediction_figure(m, ds, ec.train.figures),
                          data_info=data_info(manifest))
        log.metrics({"estimator/num_parameters": float(sum(p.numel() for p in trainer.model.parameters()))})
        result = trainer.fit()
        if dist.is_main:
            log.artifact(result.files["best"], "estimator")
            log.artifact(result.files["metrics"], "estimator")
    finally:
        if dist.distributed:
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


# ------------------------------------------------------------------------------------ intrinsics-map ablation
#: The ablation models train in the paper's parameterisation (pixel flow, no motion base), so that K reaches the
#: network only through the intrinsics map (paper Fig. 6 middle).
ABLATION_NORM = {"flow_scaling": "pixels", "motion_base": "none"}


def ablation_config(cfg: Any, variant: str) -> Any:
    """The full config of the ablation model for one ``estimator.intrinsics_map`` variant: the main estimator's
    settings, ``eval_estimator.ablation.epochs`` epochs, :data:`ABLATION_NORM`, and its own output folders
    (``<models_dir>/<variant>``, resume state under ``<models_dir>_resume/<variant>``)."""
    ec, ab = cfg.estimator, cfg.eval_estimator.ablation
    est = dataclasses.replace(ec, intrinsics_map=variant, out_dir=f"{ab.models_dir}/{variant}",
                              resume_dir=f"{ab.models_dir}_resume/{variant}",
                              train=dataclasses.replace(ec.train, epochs=ab.epochs),
                              norm=dataclasses.replace(ec.norm, **ABLATION_NORM))
    return dataclasses.replace(cfg, estimator=est)


def run_ablation(cfg: Any, ctx: Any) -> dict[str, float]:
    """Stage ``train_estimator_ablation``: one estimator per ``eval_estimator.ablation.variants`` entry (each an
    MLflow child run), written to ``<models_dir>/<variant>/``; with no variant (the tiny preset) it only writes
    the folder's ``variants.json``, so the DAG keeps its shape."""
    import mlflow

    from motionfield.io import save_json

    ab = cfg.eval_estimator.ablation
    out: dict[str, float] = {}
    for variant in ab.variants:
        vcfg = ablation_config(cfg, variant)
        if ctx.tracked:
            with mlflow.start_run(run_name=f"train_estimator[imap={variant}]", nested=True,
                                  tags={"stage": "train_estimator_ablation", "intrinsics_map": variant}):
                metrics = run(vcfg, ctx)
        else:
            metrics = run(vcfg, ctx)
        out.update({f"{variant}/{k}": v for k, v in metrics.items()})
    root = ctx.out(ab.models_dir)
    root.mkdir(parents=True, exist_ok=True)
    save_json(root / "variants.json", {"variants": list(ab.variants), "epochs": ab.epochs, "norm": ABLATION_NORM})
    return out
