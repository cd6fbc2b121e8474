"""The policy training loop (one loop for every head): AdamW + warm-up/cosine, gradient clipping, EMA (stepped
after every optimiser step, used for validation and saved), torchrun DDP, resume checkpoints, validation.

Batches and diffusion noise are stateless functions of (seed, step, rank) (``data.FrameBatcher.train_batch``,
:func:`step_generator`), so a run resumed from its checkpoint continues exactly as if never interrupted.
"""
from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable

import numpy as np
import torch

from motionfield.policy.config import OptimConfig, PolicyConfig
from motionfield.policy.data import FrameBatcher, FrameSet
from motionfield.policy.diagnostics import YAWING_DEG, frame_twists
from motionfield.policy.model import PolicyModel
from motionfield.train_utils import EMA, DistInfo, ResumeStore, all_reduce_mean, warmup_cosine, wrap_ddp

#: Validation frames whose labeled mean motion exceeds this (mm) count for ``val/direction_cos``.
MOVING_MM = 1.0


@dataclass
class TrainHooks:
    """What the loop reports to (MLflow, progress bar, tests). Only rank 0's hooks log."""

    log_metrics: Callable[[dict[str, float], int], None] = lambda metrics, step: None
    progress: Callable[[Iterable, int], Iterable] = lambda it, total: it
    message: Callable[[str], None] = lambda text: None
    on_step: Callable[[int], None] = lambda step: None  # after step `step` (1-based count) completed


@dataclass
class TrainOutcome:
    ema: EMA
    steps: int
    resumed_from: int
    wall_s: float
    val: dict[str, float] = field(default_factory=dict)
    val_pred: np.ndarray | None = None


def total_steps(optim: OptimConfig, n_train: int, world: int) -> int:
    """``optim.steps``, or ceil(epochs * frames / global batch) when steps is 0."""
    if optim.steps > 0:
        return optim.steps
    return max(1, math.ceil(optim.epochs * n_train / (optim.batch_size * world)))


def step_generator(seed: int, step: int, rank: int) -> torch.Generator:
    """CPU generator of the diffusion timesteps / noise of one training step on one rank."""
    return torch.Generator().manual_seed(int(np.random.SeedSequence([seed, 17, step, rank]).generate_state(1)[0]))


def _autocast(cfg: PolicyConfig, device: torch.device):
    if cfg.train.amp and device.type == "cuda":
        return torch.autocast("cuda", dtype=torch.bfloat16)
    return contextlib.nullcontext()


@torch.no_grad()
def validate(model: PolicyModel, batcher: FrameBatcher, indices: np.ndarray, batch_size: int,
             seed: int) -> tuple[dict[str, float], np.ndarray]:
    """Metrics of ``model`` (usually the EMA copy) on frames ``indices`` without augmentation, and the
    predicted fields (N,4,h,w) m. Errors are over labeled object pixels, in millimetres:
    motion_epe (mean / median of |F_motion - label|), depth_mae, zero_motion_epe (predicting no motion).
    direction_cos: mean over frames whose label moves the object by more than ``MOVING_MM`` on average of the
    cosine between the predicted and the labeled mean motion (what steers the closed loop); on the same frames
    rotation_err_deg / label_rotation_deg: median of :func:`rotation_errors`; yawing_frames / yaw_gain /
    yaw_err_deg: :func:`yaw_metrics` over every frame with at least 3 labeled pixels (a turn in place hardly moves
    the centroid)."""
    was = model.training
    model.eval()
    epe, dep, zero, preds, cos, rot, yaw = [], [], [], [], [], [], []
    dev = model.device
    try:
        for i, s in enumerate(range(0, len(indices), batch_size)):
            b = batcher.batch(indices[s:s + batch_size]).to(dev)
            pred = model.predict(b, torch.Generator().manual_seed(int(seed) * 1009 + i)).float()
            m = b.loss_mask
            epe.append(torch.linalg.vector_norm(pred[:, 1:] - b.field[:, 1:], dim=1)[m].cpu())
            dep.append((pred[:, 0] - b.field[:, 0]).abs()[m].cpu())
            zero.append(torch.linalg.vector_norm(b.field[:, 1:], dim=1)[m].cpu())
            mf = m[:, None].float()
            n = mf.sum(dim=(2, 3)).clamp_min(1.0)
            mean_gt, mean_pr = (b.field[:, 1:] * mf).sum(dim=(2, 3)) / n, (pred[:, 1:] * mf).sum(dim=(2, 3)) / n
            moving = torch.linalg.vector_norm(mean_gt, dim=1) > MOVING_MM / 1000.0
            cos.append(torch.nn.functional.cosine_similarity(mean_pr, mean_gt, dim=1, eps=1e-9)[moving].cpu())
            r = rotation_errors(pred, b.field, m, b.K, b.up)
            rot.append(r[:2, moving].cpu())
            yaw.append(r[2:, m.sum(dim=(1, 2)) >= 3].cpu())
            preds.append(pred.cpu().numpy())
    finally:
        model.train(was)
    e, d, z = (torch.cat(x).double() * 1000.0 for x in (epe, dep, zero))
    c = torch.cat(cos).double()
    metrics = {"val/motion_epe_mm": float(e.mean()), "val/motion_epe_median_mm": float(e.median()),
               "val/depth_mae_mm": float(d.mean()), "val/zero_motion_epe_mm": float(z.mean()),
               "val/epe_ratio_to_zero": float(e.mean() / z.mean().clamp_min(1e-9)), "val/frames": float(len(indices)),
               "val/moving_frames": float(c.numel())}
    if c.numel():
        r = torch.cat(rot, dim=1).double()
        metrics.update({"val/direction_cos": float(c.mean()), "val/rotation_err_deg": float(r[0].median()),
                        "val/label_rotation_deg": float(r[1].median())})
    y = torch.cat(yaw, dim=1).double()
    metrics.update(yaw_metrics(y[0], y[1]))
    return metrics, np.concatenate(preds)


def rotation_errors(pred: torch.Tensor, label: torch.Tensor, mask: torch.Tensor, K: torch.Tensor,
                    up: torch.Tensor) -> torch.Tensor:
    """(4,B) degrees: the angle between the rotations Kabsch fits to the predicted and the labeled motion of each
    frame's labeled pixels (both at the label's depth), the label's own rotation angle, and the labeled and the
    predicted rotation about the world's vertical ``up`` (B,3, camera frame; signed yaw). The field loss barely
    sees rotation; the closed loop executes it."""
    from motionfield.geometry.batched import rotation_angle, rotation_log, unproject_pixels, weighted_kabsch

    B = pred.shape[0]
    P0 = unproject_pixels(label[:, 0].double(), K).reshape(B, 3, -1).transpose(1, 2)
    w = mask.reshape(B, -1).double()
    R_p, _ = weighted_kabsch(P0, P0 + pred[:, 1:].double().reshape(B, 3, -1).transpose(1, 2), w)
    R_l, _ = weighted_kabsch(P0, P0 + label[:, 1:].double().reshape(B, 3, -1).transpose(1, 2), w)
    up = up.double()
    return torch.rad2deg(torch.stack([rotation_angle(R_p @ R_l.transpose(1, 2)), rotation_angle(R_l),
                                      (rotation_log(R_l) * up).sum(1), (rotation_log(R_p) * up).sum(1)]))


def label_yaw_deg(fs: FrameSet, batch_size: int = 256) -> np.ndarray:
    """N: each frame's labeled rotation about the world's vertical (deg, signed; the Kabsch fit of its labeled
    pixels, :func:`motionfield.policy.diagnostics.frame_twists`; 0 for frames with fewer than 3)."""
    return frame_twists(fs, batch_size)["yaw_deg"]


def turn_repeats(fs: FrameSet, oversample: int) -> np.ndarray | None:
    """How often each frame appears in a training epoch (``policy.train.turn_oversample``); None = once each."""
    if oversample <= 1:
        return None
    return np.where(np.abs(label_yaw_deg(fs)) > YAWING_DEG, int(oversample), 1)


def yaw_metrics(label_yaw: torch.Tensor, pred_yaw: torch.Tensor) -> dict[str, float]:
    """On the frames whose label turns about the vertical by more than ``YAWING_DEG``: how many, the least-squares
    gain of the predicted on the labeled yaw (1 = right amount, 0 = none, < 0 = the wrong way) and the mean absolute
    yaw error (deg). Empty when no frame yaws."""
    big = label_yaw.abs() > YAWING_DEG
    if not big.any():
        return {"val/yawing_frames": 0.0}
    lab, pr = label_yaw[big], pred_yaw[big]
    return {"val/yawing_frames": float(big.sum()), "val/yaw_gain": float((pr * lab).sum() / (lab * lab).sum()),
            "val/yaw_err_deg": float((pr - lab).abs().mean())}


def _resume_state(step: int, model: PolicyModel, opt, sched, ema: EMA) -> dict[str, Any]:
    return {"step": step, "model": model.state_dict(), "optimizer": opt.state_dict(),
            "scheduler": sched.state_dict(), "ema": ema.state_dict()}


def train_policy(model: PolicyModel, train: FrameBatcher, val: FrameBatcher | None, val_indices: np.ndarray,
                 cfg: PolicyConfig, seed: int, dist: DistInfo, store: ResumeStore | None,
                 hooks: TrainHooks | None = None) -> TrainOutcome:
    """Train ``model`` (already on ``dist.device``) on ``train``; validate the EMA weights on ``val``.

    Rank 0 writes the resume checkpoint every ``cfg.train.checkpoint_every_steps`` steps into ``store`` and
    resumes from it when ``cfg.train.resume``; the caller clears the store once the result is saved.
    """
    hooks = hooks or TrainHooks()
    o, t = cfg.optim, cfg.train
    total = total_steps(o, len(train.epoch), dist.world_size)
    opt = torch.optim.AdamW(model.parameters(), lr=o.lr, betas=tuple(o.betas), weight_decay=o.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: warmup_cosine(s, total, o.warmup_steps, o.min_lr_ratio, o.schedule))
    ema = EMA(model, o.ema_decay)
    start = 0
    if store is not None and t.resume:
        state = store.load(map_location=dist.device)
        if state is not None:
            model.load_state_dict(state["model"])
            opt.load_state_dict(state["optimizer"])
            sched.load_state_dict(state["scheduler"])
            ema.load_state_dict(state["ema"])
            start = int(state["step"])
            hooks.message(f"resumed from {store.path} at step {start}/{total}")
    net = wrap_ddp(model, dist)
    model.train()
    val_metrics: dict[str, float] = {}
    t0 = time.perf_counter()
    augment = cfg.train_augment()
    for step in hooks.progress(range(start, total), total - start):
        batch = train.train_batch(step, o.batch_size, dist.rank, dist.world_size, seed, augment)
        with _autocast(cfg, dist.device):
            terms = net(batch.to(dist.device), step_generator(seed, step, dist.rank))
        if not torch.isfinite(terms["total"]):
            raise FloatingPointError(f"train_policy {cfg.model_dir()}: non-finite loss at step {step} "
                                     f"({ {k: float(v) for k, v in terms.items()} })")
        opt.zero_grad(set_to_none=True)
        terms["total"].backward()
        gnorm = torch.nn.utils.clip_grad_norm_(model.parameters(), o.grad_clip if o.grad_clip > 0 else float("inf"))
        opt.step()
        sched.step()
        ema.update(model)
        done = step + 1
        if done % t.log_every_steps == 0 or done == total:
            logged = {f"train/{k}": float(all_reduce_mean(v.detach(), dist)) for k, v in terms.items()}
            logged.update({"train/grad_norm": float(gnorm), "train/lr": float(sched.get_last_lr()[0])})
            if dist.is_main:
                hooks.log_metrics(logged, done)
        if dist.is_main and store is not None and t.checkpoint_every_steps and done % t.checkpoint_every_steps == 0 \
                and done < total:
            store.save(_resume_state(done, model, opt, sched, ema))
        if dist.is_main and val is not None and t.val_every_steps and done % t.val_every_steps == 0 and done < total:
            m, _ = validate(ema.module, val, val_indices, t.val_batch_size, seed)
            hooks.log_metrics(m, done)
        hooks.on_step(done)
    wall = time.perf_counter() - t0
    val_pred = None
    if dist.is_main and val is not None and len(val_indices):
        val_metrics, val_pred = validate(ema.module, val, val_indices, t.val_batch_size, seed)
        hooks.log_metrics(val_metrics, total)
    return TrainOutcome(ema=ema, steps=total, resumed_from=start, wall_s=wall, val=val_metrics, val_pred=val_pred)
