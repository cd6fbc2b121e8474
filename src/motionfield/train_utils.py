"""Generic training helpers shared by the trainers (estimator, policy): device and torchrun DDP set-up, EMA of
the weights, warm-up + cosine learning rate, atomic checkpoints and resume state keyed by config + data.

Nothing here knows about a particular model or dataset.
"""
from __future__ import annotations

import copy
import hashlib
import json
import math
import os
import pickle
import shutil
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from motionfield.io import atomic_path


class CheckpointFileError(ValueError):
    """A checkpoint file is missing, unreadable, or of another format (the message names the file)."""


# --------------------------------------------------------------------------------------------------- devices
def resolve_device(name: str, local_rank: int = 0) -> torch.device:
    """``auto`` -> ``cuda:<local_rank>`` when CUDA is available, else ``cpu``; ``cpu`` / ``cuda[:N]`` as given."""
    if name == "auto":
        return torch.device(f"cuda:{local_rank}") if torch.cuda.is_available() else torch.device("cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise RuntimeError(f"run.device={name!r} but CUDA is not available (use run.device=cpu or auto)")
    if name == "cuda":
        return torch.device(f"cuda:{local_rank}")
    return torch.device(name)


@dataclass
class DistInfo:
    """This process's place in a (possibly single-process) torchrun job."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: torch.device = torch.device("cpu")

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1


def init_distributed(device: str = "auto") -> DistInfo:
    """Read torchrun's ``RANK`` / ``WORLD_SIZE`` / ``LOCAL_RANK``; with more than one process initialise the
    default process group (NCCL on CUDA, Gloo on CPU). Single process: no process group."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    dev = resolve_device(device, local)
    if world > 1 and not torch.distributed.is_initialized():
        if dev.type == "cuda":
            torch.cuda.set_device(dev)
        torch.distributed.init_process_group("nccl" if dev.type == "cuda" else "gloo", rank=rank, world_size=world)
    return DistInfo(rank=rank, world_size=world, local_rank=local, device=dev)


def barrier(dist: DistInfo) -> None:
    if dist.distributed:
        torch.distributed.barrier()


def all_reduce_sum(value: torch.Tensor, dist: DistInfo) -> torch.Tensor:
    """Sum of a tensor over the processes, in place (itself when single-process)."""
    if dist.distributed:
        torch.distributed.all_reduce(value)
    return value


def all_reduce_mean(value: torch.Tensor, dist: DistInfo) -> torch.Tensor:
    """Mean of a tensor over the processes (itself when single-process)."""
    if not dist.distributed:
        return value
    return all_reduce_sum(value.detach().clone(), dist) / dist.world_size


def wrap_ddp(model: nn.Module, dist: DistInfo) -> nn.Module:
    """``DistributedDataParallel`` around ``model`` when distributed, else ``model``."""
    if not dist.distributed:
        return model
    ids = [dist.device.index] if dist.device.type == "cuda" else None
    return nn.parallel.DistributedDataParallel(model, device_ids=ids)


def unwrap(model: nn.Module) -> nn.Module:
    return model.module if isinstance(model, nn.parallel.DistributedDataParallel) else model


# ----------------------------------------------------------------------------------------------------- EMA
class EMA:
    """Exponential moving average of a module's parameters and buffers (float tensors), stepped each update.

    The effective decay warms up as ``min(decay, (1 + n) / (10 + n))`` after ``n`` updates, so early averages
    are not dominated by the random initialisation. ``module`` is the averaged copy (eval mode), used for
    validation and saved for inference.
    """

    def __init__(self, model: nn.Module, decay: float):
        if not 0.0 <= decay < 1.0:
            raise ValueError(f"EMA decay {decay} must be in [0, 1)")
        self.decay = float(decay)
        self.updates = 0
        self.module = copy.deepcopy(unwrap(model)).eval()
        for p in self.module.parameters():
            p.requires_grad_(False)

    def current_decay(self) -> float:
        return min(self.decay, (1.0 + self.updates) / (10.0 + self.updates))

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        d = self.current_decay()
        src = unwrap(model).state_dict()
        for name, ema_v in self.module.state_dict().items():
            v = src[name].detach()
            if ema_v.dtype.is_floating_point:
                ema_v.mul_(d).add_(v.to(ema_v.dtype), alpha=1.0 - d)
            else:
                ema_v.copy_(v)
        self.updates += 1

    def state_dict(self) -> dict[str, Any]:
        return {"decay": self.decay, "updates": self.updates, "module": self.module.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.decay = float(state["decay"])
        self.updates = int(state["updates"])
        self.module.load_state_dict(state["module"])


# ----------------------------------------------------------------------------------------------------- LR
def warmup_cosine(step: int, total: int, warmup: int, min_ratio: float, schedule: str = "cosine") -> float:
    """Learning-rate factor at ``step`` (0-based) of ``total``: linear warm-up over ``warmup`` steps, then
    ``cosine`` decay to ``min_ratio`` at the last step, or ``constant`` 1."""
    if warmup > 0 and step < warmup:
        return (step + 1) / warmup
    if schedule == "constant":
        return 1.0
    if schedule != "cosine":
        raise ValueError(f"unknown learning-rate schedule {schedule!r} (cosine, constant)")
    span = max(1, total - warmup - 1)
    frac = min(1.0, max(0.0, (step - warmup) / span))
    return min_ratio + (1.0 - min_ratio) * 0.5 * (1.0 + math.cos(math.pi * frac))


# --------------------------------------------------------------------------------------------- checkpoints
def save_checkpoint(path: str | os.PathLike, obj: dict[str, Any]) -> Path:
    """Atomically ``torch.save`` a checkpoint dict (no partial file on failure)."""
    path = Path(path)
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)
    return path


def load_checkpoint(path: str | os.PathLike, fmt: str, version: int, map_location: Any = "cpu",
                    what: str = "checkpoint", error: type[CheckpointFileError] = CheckpointFileError
                    ) -> dict[str, Any]:
    """A checkpoint dict written by :func:`save_checkpoint`, checked to carry ``format == fmt`` and
    ``format_version == version``; raises FileNotFoundError / ``error`` (a CheckpointFileError) naming the file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such {what}")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except (RuntimeError, pickle.UnpicklingError, EOFError, zipfile.BadZipFile, ValueError, OSError) as err:
        first = str(err).splitlines()[0] if str(err) else ""
        raise error(f"{path}: not a readable {what} ({type(err).__name__}: {first})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != fmt:
        kind = ckpt.get("format") if isinstance(ckpt, dict) else type(ckpt).__name__
        article = "an" if what[:1] in "aeiou" else "a"
        raise error(f"{path}: not {article} {what} (format {kind!r}, expected {fmt!r})")
    if ckpt.get("format_version") != version:
        raise error(f"{path}: {what} format_version {ckpt.get('format_version')!r}, this code reads {version}")
    return ckpt


def config_key(*parts: Any) -> str:
    """Short stable hash of JSON-serialisable parts (resolved config, data fingerprint, world size)."""
    blob = json.dumps(parts, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


class ResumeStore:
    """Resume checkpoints of one training in ``<root>/<key>/resume.pt``; ``key`` hashes everything that must
    match to continue (config, data, world size), so a changed run never resumes a stale state."""

    FORMAT = "motionfield.resume"
    VERSION = 1

    def __init__(self, root: str | os.PathLike, key: str):
        self.dir = Path(root) / key
        self.path = self.dir / "resume.pt"

    def load(self, map_location: Any = "cpu") -> dict[str, Any] | None:
        """The saved state, or None when there is none."""
        if not self.path.exists():
            return None
        return load_checkpoint(self.path, self.FORMAT, self.VERSION, map_location, what="resume checkpoint")

    def save(self, state: dict[str, Any]) -> None:
        self.dir.mkdir(parents=True, exist_ok=True)
        save_checkpoint(self.path, {"format": self.FORMAT, "format_version": self.VERSION, **state})

    def clear(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)
