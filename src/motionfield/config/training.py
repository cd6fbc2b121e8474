"""Config blocks shared by the trainers (estimator, policy): the masked-Huber loss and AdamW with warm-up, decay,
gradient clipping and EMA. Each group subclasses them with its own defaults and calls the shared check with its
key prefix, so an error still names the full key (``policy.loss.alpha=-1: must be >= 0``)."""
from __future__ import annotations

from dataclasses import dataclass, field

from motionfield.config import check


@dataclass
class HuberLossConfig:
    """Masked Huber on the normalised field: depth + alpha * motion (paper: alpha = 3)."""

    alpha: float = 3.0
    huber_delta: float = 1.0


def check_loss(prefix: str, c: HuberLossConfig) -> None:
    check(c.alpha >= 0, f"{prefix}.alpha", c.alpha, "must be >= 0")
    check(c.huber_delta > 0, f"{prefix}.huber_delta", c.huber_delta, "must be > 0")


@dataclass
class AdamWConfig:
    """AdamW with linear warm-up then decay to ``min_lr_ratio * lr``; gradient-norm clipping; EMA of the weights
    (decay warmed up as min(decay, (1+s)/(10+s)))."""

    lr: float = 3e-3
    weight_decay: float = 0.01
    betas: list[float] = field(default_factory=lambda: [0.9, 0.999])
    warmup_steps: int = 50
    min_lr_ratio: float = 0.02
    grad_clip: float = 1.0
    ema_decay: float = 0.995


def check_adamw(prefix: str, c: AdamWConfig) -> None:
    check(c.lr > 0, f"{prefix}.lr", c.lr, "must be > 0")
    check(c.weight_decay >= 0, f"{prefix}.weight_decay", c.weight_decay, "must be >= 0")
    check(len(c.betas) == 2 and all(0 <= b < 1 for b in c.betas), f"{prefix}.betas", c.betas,
          "must be two values in [0, 1)")
    check(c.warmup_steps >= 0, f"{prefix}.warmup_steps", c.warmup_steps, "must be >= 0")
    check(0 <= c.min_lr_ratio <= 1, f"{prefix}.min_lr_ratio", c.min_lr_ratio, "must be in [0, 1]")
    check(c.grad_clip >= 0, f"{prefix}.grad_clip", c.grad_clip, "must be >= 0 (0 = off)")
    check(0 <= c.ema_decay < 1, f"{prefix}.ema_decay", c.ema_decay, "must be in [0, 1)")
