"""Training loop of the estimator: AdamW + warm-up/cosine LR, gradient clipping, EMA, per-epoch validation,
resumable checkpoints, DDP (``torchrun``; rank 0 writes and logs).

Determinism: the model is initialised from ``seed``; the data order and every sample's noise are functions of
(seed, epoch, index) (``data.py``); the resume checkpoint holds model, EMA, optimizer, scheduler, RNG, step and
the position in the epoch, so an interrupted run continued from it ends with the same weights as an
uninterrupted one (up to float non-associativity on GPUs).
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F
from torch.utils.data import DataLoader, Subset

from motionfield.estimator.config import EstimatorConfig
from motionfield.estimator.data import EpochSampler, EstimatorDataset, shard_sizes_of, to_device
from motionfield.config import to_dict
from motionfield.estimator.model import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_VERSION,
    CheckpointError,
    Encoded,
    MotionFieldEstimator,
    read_checkpoint,
)
from motionfield.io import atomic_path, save_json
from motionfield.train_utils import (EMA, DistInfo, all_reduce_sum, barrier, save_checkpoint, warmup_cosine,
                                    wrap_ddp)


class NonFiniteLossError(FloatingPointError):
    """Training produced a NaN / inf loss or gradient; the message names the step."""


# ------------------------------------------------------------------------------------------------- loss
def masked_huber(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor, delta: float) -> torch.Tensor:
    """Mean Huber loss over the masked pixels and all channels: pred, target ``B,C,H,W``, mask ``B,1,H,W``."""
    per = F.huber_loss(pred.float(), target.float(), reduction="none", delta=delta)
    m = mask.float()
    return (per * m).sum() / (m.sum() * pred.shape[1]).clamp_min(1.0)


def loss_terms(model: MotionFieldEstimator, raw: dict[str, torch.Tensor], enc: Encoded, batch: dict,
               cfg: EstimatorConfig) -> dict[str, torch.Tensor]:
    """{"depth", "motion", "total"}: masked Huber on the normalised heads, total = depth + alpha * motion; with a
    learned motion base the motion term is on base + residual, and "motion_base" (its rigid base alone) adds
    ``base_alpha`` times itself."""
    tgt = model.targets(batch["gt_depth"], batch["gt_motion"], enc)
    hp, wp = enc.x.shape[-2:]
    mask = F.pad(batch["mask"][:, None].float(), (0, wp - enc.hw[1], 0, hp - enc.hw[0]))
    d = masked_huber(raw["depth"], tgt["depth"], mask, cfg.loss.huber_delta)
    learned = model.learned_motion_base(raw, enc)
    pred = raw["motion"] if learned is None else raw["motion"].float() + learned.float()
    m = masked_huber(pred, tgt["motion"], mask, cfg.loss.huber_delta)
    out = {"depth": d, "motion": m, "total": d + cfg.loss.alpha * m}
    if learned is not None:
        out["motion_base"] = masked_huber(learned, tgt["motion"], mask, cfg.loss.huber_delta)
        out["total"] = out["total"] + cfg.loss.base_alpha * out["motion_base"]
    return out


# ------------------------------------------------------------------------------------------------ logging
class Logger:
    """What training reports to: MLflow through the stage context on rank 0, nothing elsewhere."""

    def __init__(self, ctx: Any = None, enabled: bool = True):
        self.ctx = ctx if enabled else None

    def metrics(self, m: dict[str, float], step: int | None = None) -> None:
        if self.ctx is not None:
            self.ctx.log_metrics(m, step=step)

    def figure(self, make: Callable[[], Any], name: str) -> None:
        if self.ctx is not None:
            self.ctx.log_figure(make(), name)

    def artifact(self, path: Path, artifact_path: str | None = None) -> None:
        if self.ctx is not None:
            self.ctx.log_artifact(path, artifact_path)

    def progress(self, iterable, desc: str, total: int):
        if self.ctx is not None:
            return self.ctx.progress(iterable, desc=desc, total=total)
        return iterable


# --------------------------------------------------------------------------------------------- validation
@torch.no_grad()
def evaluate(model: MotionFieldEstimator, loader: DataLoader, cfg: EstimatorConfig, device: torch.device,
             dist: DistInfo, amp: bool = False) -> dict[str, float]:
    """Validation metrics over the loader (all ranks' shares combined): motion EPE (mm, mean over masked
    pixels; median of per-sample means), depth MAE (mm), losses."""
    model.eval()
    sums = torch.zeros(6, dtype=torch.float64, device=device)  # epe, absd, pixels, loss_d, loss_m, batches
    per_sample: list[float] = []
    for batch in loader:
        b = to_device(batch, device)
        enc = model.encode(b["depth"], b["flow"], b["mask"], b["valid"], b["K"], b["imap"])
        with _autocast(device, amp):
            raw = model(enc.x)
        terms = loss_terms(model, raw, enc, b, cfg)
        pd, pm = model.decode(raw, enc)
        m = b["mask"].float()
        epe = torch.linalg.vector_norm(pm - b["gt_motion"], dim=1) * m
        absd = (pd - b["gt_depth"]).abs() * m
        npx = m.sum(dim=(1, 2))
        per_sample += ((epe.sum(dim=(1, 2)) / npx.clamp_min(1)) * 1000.0)[npx > 0].tolist()
        sums += torch.stack([epe.sum().double() * 1000, absd.sum().double() * 1000, npx.sum().double(),
                             terms["depth"].double(), terms["motion"].double(),
                             torch.ones((), dtype=torch.float64, device=device)])
    all_reduce_sum(sums, dist)
    per_sample = _gather_floats(per_sample, dist)
    px, nb = sums[2].clamp_min(1).item(), sums[5].clamp_min(1).item()
    return {
        "motion_epe_mm": sums[0].item() / px,
        "motion_epe_median_mm": float(np.median(per_sample)) if per_sample else float("nan"),
        "depth_mae_mm": sums[1].item() / px,
        "loss_depth": sums[3].item() / nb,
        "loss_motion": sums[4].item() / nb,
    }


def _gather_floats(values: list[float], dist: DistInfo) -> list[float]:
    if not dist.distributed:
        return values
    import torch.distributed as tdist

    out: list[Any] = [None] * dist.world_size
    tdist.all_gather_object(out, values)
    return [v for part in out for v in part]


def _autocast(device: torch.device, amp: bool):
    return torch.autocast(device_type=device.type, dtype=torch.bfloat16, enabled=amp and device.type == "cuda")


# ------------------------------------------------------------------------------------------------ trainer
@dataclass
class TrainState:
    """Where training is: counters, best validation, history (everything but tensors' state dicts)."""

    step: int = 0
    epoch: int = 0
    batch_in_epoch: int = 0
    best_epe: float = float("inf")
    best_epoch: int = -1
    history: list[dict[str, float]] = field(default_factory=list)
    wall_s: float = 0.0


@dataclass
class TrainResult:
    """Final figures and the files written."""

    best: dict[str, float]
    final: dict[str, float]
    best_epoch: int
    steps: int
    wall_s: float
    num_parameters: int
    files: dict[str, Path]


class Trainer:
    """One training run.

    Args:
        cfg: estimator config. full_config: the whole resolved config dict (stored in checkpoints).
        train_source, val_source: random-access sample sequences (simgen split readers).
        seed: run seed. out_dir: final outputs (written atomically at the end). resume_dir: this run's resume
            folder; resume_key: identity of (config, data, seed, world size) a resume checkpoint must match.
            device, dist: where to run. logger: MLflow reporting. data_info: what checkpoints record about the
            training data (simgen manifest: height, width, config_hash, counts, ...).
        figure_fn: ``(model, val_dataset) -> matplotlib figure`` drawn after each validation (optional).
    """

    def __init__(self, cfg: EstimatorConfig, full_config: dict, train_source: Sequence[dict],
                 val_source: Sequence[dict], *, seed: int, out_dir: Path, resume_dir: Path, resume_key: str = "",
                 device: torch.device, dist: DistInfo = DistInfo(), logger: Logger | None = None,
                 data_info: dict | None = None,
                 figure_fn: Callable[[MotionFieldEstimator, EstimatorDataset], Any] | None = None):
        self.cfg, self.full_config, self.seed = cfg, full_config, int(seed)
        self.out_dir, self.resume_dir, self.resume_key = Path(out_dir), Path(resume_dir), str(resume_key)
        self.device, self.dist = device, dist
        self.log = logger or Logger()
        self.data_info = dict(data_info or {})
        self.figure_fn = figure_fn
        tc = cfg.train
        self.amp = bool(tc.amp) and device.type == "cuda"

        torch.manual_seed(self.seed)
        self.model = MotionFieldEstimator(cfg).to(device)
        self.ema = EMA(self.model, cfg.optim.ema_decay)
        self.ddp = self._wrap(self.model)
        oc = cfg.optim
        self.opt = torch.optim.AdamW(self.model.parameters(), lr=oc.lr, betas=tuple(oc.betas),
                                     weight_decay=oc.weight_decay)
        self.train_ds = EstimatorDataset(train_source, cfg, self.seed, "train")
        window = max(1, getattr(train_source, "cache_shards", 4))
        self.sampler = EpochSampler(shard_sizes_of(train_source), tc.batch_size, self.seed, dist.rank,
                                    dist.world_size, window)
        self.total_steps = tc.epochs * self.sampler.batches_per_epoch
        self.sched = torch.optim.lr_scheduler.LambdaLR(
            self.opt, lambda s: warmup_cosine(s, self.total_steps, oc.warmup_steps, oc.min_lr_ratio))
        n_val = len(val_source) if tc.val_max_samples == 0 else min(tc.val_max_samples, len(val_source))
        self.val_ds = EstimatorDataset(val_source, cfg, self.seed, "val", fixed_epoch=0)
        val_idx = list(range(n_val))[dist.rank::dist.world_size]
        self.val_loader = self._loader(Subset(self.val_ds, val_idx), tc.val_batch_size, sampler=None)
        self.state = TrainState()

    # ---------------------------------------------------------------------------------------- plumbing
    def _wrap(self, model: nn.Module) -> nn.Module:
        return wrap_ddp(model, self.dist)

    def _loader(self, ds, batch_size: int, sampler) -> DataLoader:
        nw = self.cfg.train.num_workers
        return DataLoader(ds, batch_size=batch_size, sampler=sampler, shuffle=False, drop_last=sampler is not None,
                          num_workers=nw, worker_init_fn=_worker_init if nw else None,
                          pin_memory=self.device.type == "cuda")

    # ------------------------------------------------------------------------------------------- steps
    def train_step(self, batch: dict) -> dict[str, float]:
        """One optimisation step; raises NonFiniteLossError (naming the step) on a NaN / inf loss or gradient."""
        self.model.train()
        b = to_device(batch, self.device)
        enc = self.model.encode(b["depth"], b["flow"], b["mask"], b["valid"], b["K"], b["imap"])
        with _autocast(self.device, self.amp):
            raw = self.ddp(enc.x)
        terms = loss_terms(self.model, raw, enc, b, self.cfg)
        self._check_finite(terms, "loss")
        self.opt.zero_grad(set_to_none=True)
        terms["total"].backward()
        clip = self.cfg.optim.grad_clip
        gnorm = torch.nn.utils.clip_grad_norm_(self.model.parameters(), clip if clip > 0 else float("inf"))
        self._check_finite({"grad_norm": gnorm}, "gradient")
        self.opt.step()
        self.sched.step()
        self.ema.update(self.model)
        out = {k: float(v.detach()) for k, v in terms.items()}
        out["grad_norm"] = float(gnorm)
        return out

    def _check_finite(self, values: dict[str, torch.Tensor], what: str) -> None:
        bad = torch.tensor([0.0 if torch.isfinite(v).all() else 1.0 for v in values.values()],
                           device=self.device).sum()
        if all_reduce_sum(bad, self.dist).item() > 0:
            shown = ", ".join(f"{k}={float(v.detach()):.4g}" for k, v in values.items())
            raise NonFiniteLossError(
                f"non-finite {what} at step {self.state.step} (epoch {self.state.epoch}): {shown}; training "
                f"stopped, the best checkpoint so far (if any) is kept in {self.resume_dir}")

    # -------------------------------------------------------------------------------------------- loop
    def fit(self) -> TrainResult:
        """Train (continuing from the resume checkpoint when there is one); write the outputs; return figures."""
        tc = self.cfg.train
        if tc.resume:
            self._try_resume()
        t0 = time.perf_counter() - self.state.wall_s
        bpe = self.sampler.batches_per_epoch
        while self.state.epoch < tc.epochs:
            ep = self.state.epoch
            self.sampler.set_epoch(ep, self.state.batch_in_epoch)
            self.train_ds.set_epoch(ep)
            loader = self._loader(self.train_ds, tc.batch_size, self.sampler)
            for batch in self.log.progress(loader, desc=f"epoch {ep + 1}/{tc.epochs}", total=len(loader)):
                terms = self.train_step(batch)
                self.state.step += 1
                self.state.batch_in_epoch += 1
                if self.state.step % tc.log_every_steps == 0 or self.state.step == 1:
                    self._log_train(terms)
                if tc.checkpoint_every_steps and self.state.step % tc.checkpoint_every_steps == 0 \
                        and self.state.batch_in_epoch < bpe:
                    self.state.wall_s = time.perf_counter() - t0
                    self._save_resume()
            self.state.epoch, self.state.batch_in_epoch = ep + 1, 0
            self._validate_epoch(ep)
            self.state.wall_s = time.perf_counter() - t0
            self._save_resume()
        return self._finish()

    def _log_train(self, terms: dict[str, float]) -> None:
        m = {f"train/loss_{k}" if k in ("depth", "motion") else ("train/loss" if k == "total" else f"train/{k}"): v
             for k, v in terms.items()}
        m["train/lr"] = self.opt.param_groups[0]["lr"]
        self.log.metrics(m, step=self.state.step)

    def _validate_epoch(self, epoch: int) -> None:
        metrics = evaluate(self.ema.module, self.val_loader, self.cfg, self.device, self.dist, self.amp)
        if not all(math.isfinite(v) for k, v in metrics.items() if k != "motion_epe_median_mm"):
            raise NonFiniteLossError(f"non-finite validation metrics after epoch {epoch + 1} "
                                     f"(step {self.state.step}): {metrics}; the NaN weights are not saved")
        row = {"epoch": epoch + 1, "step": self.state.step, **metrics}
        self.state.history.append(row)
        self.log.metrics({f"val/{k}": v for k, v in metrics.items()}, step=self.state.step)
        if metrics["motion_epe_mm"] < self.state.best_epe:
            self.state.best_epe, self.state.best_epoch = metrics["motion_epe_mm"], epoch + 1
            if self.dist.is_main:
                save_checkpoint(self.resume_dir / "best.pt", self._weights_payload(metrics))
        if self.figure_fn is not None and self.cfg.train.figures:
            self.log.figure(lambda: self.figure_fn(self.ema.module, self.val_ds), f"val/epoch_{epoch + 1:03d}.png")

    # ------------------------------------------------------------------------------------- checkpoints
    def _weights_payload(self, metrics: dict[str, float]) -> dict[str, Any]:
        """What ``MotionFieldEstimator.load`` needs (EMA weights) plus provenance."""
        return {
            "format": CHECKPOINT_FORMAT, "format_version": CHECKPOINT_VERSION,
            "estimator_config": to_dict(self.cfg), "config": self.full_config,
            "normalisation": to_dict(self.cfg.norm), "intrinsics_map": self.cfg.intrinsics_map,
            "model": self.ema.module.state_dict(), "metrics": dict(metrics), "data": self.data_info,
            "step": self.state.step, "epoch": self.state.epoch,
        }

    def _resume_payload(self) -> dict[str, Any]:
        p = self._weights_payload(self.state.history[-1] if self.state.history else {})
        s = self.state
        p.update({
            "raw_model": self.model.state_dict(), "ema": self.ema.state_dict(),
            "optimizer": self.opt.state_dict(), "scheduler": self.sched.state_dict(),
            "rng_torch": torch.get_rng_state(), "resume_key": self.resume_key,
            "train_state": {"step": s.step, "epoch": s.epoch, "batch_in_epoch": s.batch_in_epoch,
                            "best_epe": s.best_epe, "best_epoch": s.best_epoch, "history": s.history,
                            "wall_s": s.wall_s, "world": self.dist.world_size},
        })
        return p

    def _save_resume(self) -> None:
        if self.dist.is_main:
            save_checkpoint(self.resume_dir / "last.pt", self._resume_payload())
        barrier(self.dist)

    def _try_resume(self) -> None:
        path = self.resume_dir / "last.pt"
        if not path.is_file():
            return
        ck = read_checkpoint(path, map_location=self.device)
        if ck.get("resume_key") != self.resume_key or "train_state" not in ck:
            raise CheckpointError(f"{path}: resume checkpoint of another config or dataset (key "
                                  f"{ck.get('resume_key')!r}, this run {self.resume_key!r}); delete {path.parent} "
                                  f"or set estimator.train.resume=false")
        ts = ck["train_state"]
        if ts.get("world") != self.dist.world_size:
            raise CheckpointError(f"{path}: written by a run with {ts.get('world')} processes, this run has "
                                  f"{self.dist.world_size}; resume with the same process count or delete {path.parent}")
        self.model.load_state_dict(ck["raw_model"])
        self.ema.load_state_dict(ck["ema"])
        self.opt.load_state_dict(ck["optimizer"])
        self.sched.load_state_dict(ck["scheduler"])
        torch.set_rng_state(ck["rng_torch"].cpu())
        self.state = TrainState(step=int(ts["step"]), epoch=int(ts["epoch"]), batch_in_epoch=int(ts["batch_in_epoch"]),
                                best_epe=float(ts["best_epe"]), best_epoch=int(ts["best_epoch"]),
                                history=list(ts["history"]), wall_s=float(ts["wall_s"]))

    def _finish(self) -> TrainResult:
        s = self.state
        final = s.history[-1] if s.history else {}
        best = next((h for h in s.history if h["epoch"] == s.best_epoch), final)
        files = {"best": self.out_dir / "best.pt", "last": self.out_dir / "last.pt",
                 "metrics": self.out_dir / "metrics.json"}
        n_params = sum(p.numel() for p in self.model.parameters())
        result = TrainResult(best=best, final=final, best_epoch=s.best_epoch, steps=s.step, wall_s=s.wall_s,
                             num_parameters=n_params, files=files)
        if self.dist.is_main:
            self._write_outputs(result)
        barrier(self.dist)
        return result

    def _write_outputs(self, result: TrainResult) -> None:
        best_src = self.resume_dir / "best.pt"
        with atomic_path(self.out_dir, is_dir=True) as tmp:
            save_checkpoint(tmp / "last.pt", self._weights_payload(result.final))
            if best_src.is_file():
                (tmp / "best.pt").write_bytes(best_src.read_bytes())
            save_json(tmp / "metrics.json", {
                "best_epoch": result.best_epoch, "best": result.best, "final": result.final,
                "history": self.state.history, "steps": result.steps, "wall_s": result.wall_s,
                "num_parameters": result.num_parameters, "world_size": self.dist.world_size,
            })
        for name in ("last.pt", "best.pt"):
            (self.resume_dir / name).unlink(missing_ok=True)
        for d in (self.resume_dir, self.resume_dir.parent):  # the run's folder, then the root if now empty
            if d.is_dir() and not any(d.iterdir()):
                d.rmdir()


def _worker_init(_: int) -> None:
    torch.set_num_threads(1)
