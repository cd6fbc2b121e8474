"""The ``train_policy`` stage: labeled videos of one (task, labeler) -> a trained policy.

Reads ``<policy.labels_dir>/<task>/<labeler>/`` (``label.dataset.open_labels``), splits it by episode, trains the
configured head (variant overrides applied) and writes ``<policy.out_dir>/<task>/<labeler>/<head>[-<variant>]/``
atomically: ``policy.pt`` (EMA weights + effective config + whole resolved config + normalisation + provenance;
``Policy.load`` needs nothing else) and ``metrics.json``. Under torchrun only rank 0 writes and logs.
"""
from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np
import torch

from motionfield.config import to_dict
from motionfield.estimator.unet import num_parameters
from motionfield.io import atomic_path, save_json
from motionfield.label.dataset import LabeledVideos, open_labels
from motionfield.policy.config import PolicyConfig
from motionfield.policy.data import (FrameBatcher, FrameSet, Normalizer, PolicyDataError, build_frameset,
                                     evenly_spaced, split_by_episode)
from motionfield.policy.figures import prediction_grid
from motionfield.policy.model import PolicyModel
from motionfield.policy.policy import CHECKPOINT_NAME, checkpoint_dict
from motionfield.policy.train import TrainHooks, TrainOutcome, train_policy, turn_repeats
from motionfield.stage import StageContext
from motionfield.tracking import flatten
from motionfield.train_utils import ResumeStore, barrier, config_key, init_distributed, save_checkpoint

log = logging.getLogger("motionfield.policy")


def load_framesets(pcfg: PolicyConfig, root: Path, seed: int) -> tuple[FrameSet, FrameSet, dict[str, Any]]:
    """(train frames, val frames, manifest) of a labeled dataset folder at the policy resolution."""
    manifest, videos = open_labels(root)
    train_names, val_names = split_by_episode(videos.names, pcfg.train.val_fraction, seed)
    stride = int(manifest.get("stride", 1))
    train = build_frameset(LabeledVideos(root, train_names), pcfg, stride)
    val = build_frameset(LabeledVideos(root, val_names), pcfg, stride)
    if len(train) == 0:
        raise PolicyDataError(f"{root}: no training frame has >= {pcfg.train.min_valid_pixels} labeled object "
                              f"pixels in the policy's view ({pcfg.view}, {pcfg.height}x{pcfg.width}; "
                              f"{len(train_names)} training videos)")
    return train, val, manifest


def manifest_digest(manifest: dict[str, Any]) -> str:
    """Short hash of a labels manifest (videos, stride, labeler): the checkpoint's ``meta.labels_manifest``."""
    return hashlib.sha256(json.dumps(manifest, sort_keys=True).encode()).hexdigest()[:16]


def _fingerprint(root: Path, manifest: dict[str, Any]) -> str:
    """Hash of the labeled data (manifest + every video file's size and mtime) for the resume key."""
    h = hashlib.sha256(json.dumps(manifest, sort_keys=True).encode())
    for name in manifest["videos"]:
        st = (root / f"{name}.npz").stat()
        h.update(f"{name}:{st.st_size}:{st.st_mtime_ns}".encode())
    return h.hexdigest()[:16]


#: Settings that do not change the trained weights (a run resumes across changes of these).
_NON_CONTENT = ("out_dir", "resume_dir", "train.resume", "train.log_every_steps", "train.checkpoint_every_steps",
                "train.figures", "train.val_every_steps")


def _content_config(pcfg: PolicyConfig) -> dict[str, Any]:
    return {k: v for k, v in flatten(to_dict(pcfg)).items() if k not in _NON_CONTENT}


def run(cfg: Any, ctx: StageContext, hooks: TrainHooks | None = None) -> dict[str, float]:
    """Train one policy (see module docstring); returns the metrics logged for the run."""
    pcfg = cfg.policy.effective()
    seed = pcfg.seed if pcfg.seed >= 0 else int(cfg.run.seed)
    dist = init_distributed(cfg.run.device)
    torch.manual_seed(seed)
    root = ctx.inp(pcfg.labels_path())
    train_fs, val_fs, manifest = load_framesets(pcfg, root, seed)
    norm = Normalizer.fit(train_fs, pcfg.norm)
    model = PolicyModel(pcfg, norm).to(dist.device)
    train_b = FrameBatcher(train_fs, pcfg.intrinsics_map, norm.f_ref,
                           turn_repeats(train_fs, pcfg.train.turn_oversample))
    val_b = FrameBatcher(val_fs, pcfg.intrinsics_map, norm.f_ref) if len(val_fs) else None
    val_idx = evenly_spaced(len(val_fs), pcfg.train.val_max_frames)
    key = config_key(_content_config(pcfg), seed, _fingerprint(root, manifest), dist.world_size)
    store = ResumeStore(ctx.out(Path(pcfg.resume_dir) / pcfg.task / pcfg.labeler / pcfg.model_name), key)
    if dist.is_main:
        ctx.log_params({"policy.effective." + k: v for k, v in flatten(to_dict(pcfg)).items()
                        if k.startswith(("diffusion.", "augment.", "rigid."))})
        log.info("train_policy %s: %d train frames (%d videos), %d val frames (%d videos), %d parameters",
                 pcfg.model_dir(), len(train_fs), len(set(train_fs.video.tolist())), len(val_fs),
                 len(set(val_fs.video.tolist())), num_parameters(model))
    hooks = hooks or _stage_hooks(ctx, dist.is_main)
    out = train_policy(model, train_b, val_b, val_idx, pcfg, seed, dist, store, hooks)
    metrics = {"train/steps": float(out.steps), "train/wall_s": out.wall_s, "train/frames": float(len(train_fs)),
               "val/videos": float(len(val_fs.names)), **out.val}
    if dist.is_main:
        _write_outputs(ctx, cfg, pcfg, out, metrics, manifest, train_fs, val_fs, val_idx, seed)
        store.clear()
    barrier(dist)
    return metrics if dist.is_main else {}


def _write_outputs(ctx: StageContext, cfg: Any, pcfg: PolicyConfig, out: TrainOutcome, metrics: dict[str, float],
                   manifest: dict[str, Any], train_fs: FrameSet, val_fs: FrameSet, val_idx: np.ndarray,
                   seed: int) -> None:
    """``policy.pt`` + ``metrics.json`` into the model folder (atomically, as one folder); prediction picture."""
    model = out.ema.module
    stride = int(manifest.get("stride", 1))
    meta = {"task": pcfg.task, "labeler": pcfg.labeler, "head": pcfg.head, "variant": pcfg.variant,
            "train_videos": list(train_fs.names), "val_videos": list(val_fs.names), "steps": out.steps,
            "labels_manifest": manifest_digest(manifest),
            "parameters": num_parameters(model), "label_stride": stride, "horizon_frames": stride * pcfg.horizon,
            "seed": seed}
    ckpt = checkpoint_dict(model, model.state_dict(), to_dict(cfg), meta)
    with atomic_path(ctx.out(pcfg.model_dir()), is_dir=True) as tmp:
        tmp.mkdir(parents=True, exist_ok=True)
        save_checkpoint(tmp / CHECKPOINT_NAME, ckpt)
        save_json(tmp / "metrics.json", metrics)
    if out.val_pred is not None and pcfg.train.figures:
        k = evenly_spaced(len(val_idx), pcfg.train.figures)
        ctx.log_image(prediction_grid(val_fs, val_idx[k], out.val_pred[k]), "val_predictions.png")


def _stage_hooks(ctx: StageContext, is_main: bool) -> TrainHooks:
    if not is_main:
        return TrainHooks()
    return TrainHooks(log_metrics=lambda m, step: ctx.log_metrics(m, step=step),
                      progress=lambda it, total: ctx.progress(it, desc="train_policy", total=total),
                      message=log.info)

