"""Training data: simgen samples -> noisy observations (augmented on the fly) + ground truth, and the sampler.

Every sample's noise is drawn from ``np.random.default_rng([seed, stream, epoch, index])``, so an epoch's data
is the same whatever the worker count, the process (DDP rank) or an interruption; every epoch sees new noise.
Validation uses one fixed epoch, so its numbers are comparable across epochs and runs.
"""
from __future__ import annotations

from typing import Any, Iterator, Sequence

import numpy as np
import torch
from torch.utils.data import Dataset, Sampler

from motionfield.estimator.augment import Augmenter
from motionfield.estimator.config import EstimatorConfig
from motionfield.estimator.model import intrinsics_channels

STREAMS = {"train": 0, "val": 1, "test": 2, "figure": 3}
SAMPLE_KEYS_NEEDED = ("depth0", "mask", "K", "motion", "flow", "depth1", "visible")


class EstimatorDataset(Dataset):
    """Augmented estimator samples of a split.

    Args:
        source: random-access samples (``motionfield.simgen.shards.open_split`` or a list of sample dicts).
        cfg: estimator config (augmentation, intrinsics map, padding multiple).
        seed: base seed; stream: ``train`` / ``val`` / ... (separate noise streams).
        fixed_epoch: draw every epoch's noise as this epoch (validation).

    ``ds[i]`` is a dict of numpy arrays: depth (H,W) m, flow (3,H,W) (du px, dv px, dz m), mask (H,W) bool
    (the input mask, also the loss mask), valid (H,W) bool, imap (C,Hp,Wp) float32, K (3,3) float64,
    gt_depth (H,W) m, gt_motion (3,H,W) m, index ().
    """

    def __init__(self, source: Sequence[dict], cfg: EstimatorConfig, seed: int, stream: str = "train",
                 fixed_epoch: int | None = None):
        if stream not in STREAMS:
            raise ValueError(f"stream {stream!r} must be one of {sorted(STREAMS)}")
        self.source, self.cfg, self.seed, self.stream = source, cfg, int(seed), stream
        self.fixed_epoch = fixed_epoch
        self.epoch = 0 if fixed_epoch is None else fixed_epoch
        self.augmenter = Augmenter(cfg.augment)

    def set_epoch(self, epoch: int) -> None:
        if self.fixed_epoch is None:
            self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.source)

    def rng(self, index: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, STREAMS[self.stream], self.epoch, int(index)])

    def __getitem__(self, index: int) -> dict[str, Any]:
        sample = self.source[index]
        missing = [k for k in SAMPLE_KEYS_NEEDED if k not in sample]
        if missing:
            raise KeyError(f"sample {index} lacks {missing}")
        obs = self.augmenter(sample, self.rng(index)).observation()
        return build_item(obs, sample, self.cfg, index)


def build_item(obs: dict[str, np.ndarray], sample: dict, cfg: EstimatorConfig, index: int = 0) -> dict[str, Any]:
    """Model inputs (an ``AugState.observation``) + ground truth of a sample, as one training item."""
    H, W = obs["depth"].shape
    m = cfg.model.multiple
    hp, wp = -(-H // m) * m, -(-W // m) * m
    K = np.asarray(sample["K"], dtype=np.float64)
    return {
        **obs,
        "imap": intrinsics_channels(K[None], hp, wp, cfg.intrinsics_map, cfg.f_ref)[0],
        "K": K,
        "gt_depth": np.asarray(sample["depth0"], dtype=np.float32),
        "gt_motion": np.asarray(sample["motion"], dtype=np.float32),
        "index": np.int64(index),
    }


def shard_sizes_of(source: Sequence[dict]) -> list[int]:
    """Shard sizes of a simgen split reader (one block for a plain sequence)."""
    sizes = getattr(source, "sizes", None)
    return list(sizes) if sizes else [len(source)]


def epoch_order(shard_sizes: Sequence[int], seed: int, epoch: int, window: int) -> np.ndarray:
    """A shuffled order of all samples that reads shards in groups: shards are permuted, then the samples of
    each group of ``window`` consecutive shards are shuffled together (the reader caches ``window`` shards)."""
    rng = np.random.default_rng([int(seed), 7, int(epoch)])
    offsets = np.concatenate([[0], np.cumsum(shard_sizes)]).astype(np.int64)
    perm = rng.permutation(len(shard_sizes))
    out = []
    for g in range(0, len(perm), max(1, window)):
        idx = np.concatenate([np.arange(offsets[j], offsets[j + 1]) for j in perm[g:g + window]])
        out.append(rng.permutation(idx))
    return np.concatenate(out) if out else np.zeros(0, dtype=np.int64)


class EpochSampler(Sampler[int]):
    """Deterministic per-epoch training order, split across DDP ranks, whole batches only, resumable.

    Each rank gets ``batches_per_epoch * batch_size`` indices: the epoch order, cut to a multiple of
    ``world * batch_size``, rank ``r`` taking every ``world``-th index from ``r``. ``set_epoch(e, skip)`` skips
    the first ``skip`` batches (resuming mid-epoch).
    """

    def __init__(self, shard_sizes: Sequence[int], batch_size: int, seed: int, rank: int = 0, world: int = 1,
                 window: int = 4):
        self.shard_sizes, self.batch_size, self.seed = list(shard_sizes), int(batch_size), int(seed)
        self.rank, self.world, self.window = int(rank), int(world), int(window)
        self.epoch, self.skip = 0, 0
        n = sum(self.shard_sizes)
        self.batches_per_epoch = n // (self.world * self.batch_size)
        if self.batches_per_epoch == 0:
            raise ValueError(f"train split has {n} samples, fewer than one batch "
                             f"(batch_size {batch_size} x {world} processes)")

    def set_epoch(self, epoch: int, skip_batches: int = 0) -> None:
        self.epoch, self.skip = int(epoch), int(skip_batches)

    def indices(self) -> np.ndarray:
        order = epoch_order(self.shard_sizes, self.seed, self.epoch, self.window)
        usable = self.batches_per_epoch * self.world * self.batch_size
        return order[:usable][self.rank::self.world][self.skip * self.batch_size:]

    def __iter__(self) -> Iterator[int]:
        return iter(self.indices().tolist())

    def __len__(self) -> int:
        return (self.batches_per_epoch - self.skip) * self.batch_size


def to_device(batch: dict[str, Any], device: torch.device) -> dict[str, torch.Tensor]:
    return {k: (v.to(device, non_blocking=True) if torch.is_tensor(v) else v) for k, v in batch.items()}
