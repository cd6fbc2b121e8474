"""Shard files, the manifest, and the random-access reader the estimator trains from.

Layout under the output root (``data/simgen``)::

    manifest.json                      written last; its presence marks a complete dataset
    <split>/shard_<5-digit index>.npz  stacked arrays of N samples at the dataset resolution H x W

Per shard (N samples): depth0 (N,H,W) float32 m (0 off-object); mask (N,H,W) bool; K (N,3,3) float64;
motion (N,3,H,W) float32 m, GT 3D displacement in the frame-0 camera frame (0 off-mask); flow (N,2,H,W) float32
px (du, dv) (0 off-mask); depth1 (N,H,W) float32 m, frame-1 depth at the nearest tracked pixel (0 = nothing);
visible (N,H,W) bool; family (N,) int16; twist (N,6) float64 [v, w]; T (N,4,4) float64 T_c0 motion.

manifest.json: {format_version, counts: {split: n}, height, width, seed, config_hash, families: {id: name},
splits: {split: [family names]}, shards: {split: [file names]}, shard_sizes: {split: [n per shard]}, view,
config}. A sharded job (``simgen.num_shards > 1``) writes ``manifest.part-KKKKK-of-NNNNN.json`` instead;
:func:`merge_parts` joins the parts into the same bytes a single job writes.
"""
from __future__ import annotations

import json
import os
import shutil
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np

from motionfield.io import atomic_path, save_json, save_npz
from motionfield.simgen.config import SPLITS
from motionfield.simgen.generate import SAMPLE_KEYS

FORMAT_VERSION = 1
MANIFEST = "manifest.json"
PART_GLOB = "manifest.part-*-of-*.json"


class SimgenDataError(ValueError):
    """A simgen dataset file is malformed, of another format version, or inconsistent with its manifest."""


class SimgenNotFoundError(FileNotFoundError):
    """A simgen manifest or shard file is missing."""


def shard_name(index: int) -> str:
    return f"shard_{index:05d}.npz"


def part_name(shard: int, num_shards: int) -> str:
    return f"manifest.part-{shard:05d}-of-{num_shards:05d}.json"


@dataclass(frozen=True)
class ShardSpec:
    """One shard to write: ``split``, its index within the split, and its sample count."""

    split: str
    index: int
    count: int

    @property
    def rel_path(self) -> str:
        return f"{self.split}/{shard_name(self.index)}"


def shard_plan(counts: dict[str, int], samples_per_shard: int) -> list[ShardSpec]:
    """Every shard of every split (train, val, test order); all full except each split's last."""
    plan = []
    for split in SPLITS:
        n = counts[split]
        for index, start in enumerate(range(0, n, samples_per_shard)):
            plan.append(ShardSpec(split, index, min(samples_per_shard, n - start)))
    return plan


def job_shards(plan: Sequence[ShardSpec], shard: int, num_shards: int) -> list[ShardSpec]:
    """The shards job ``shard`` of ``num_shards`` writes (position in the global plan mod num_shards)."""
    return [s for k, s in enumerate(plan) if k % num_shards == shard]


def write_shard(path: Path, arrays: dict[str, np.ndarray], compress: bool = True) -> Path:
    """Atomically write one shard (arrays keyed by ``SAMPLE_KEYS``, same leading length)."""
    missing = [k for k in SAMPLE_KEYS if k not in arrays]
    if missing:
        raise SimgenDataError(f"{path}: shard arrays lack {missing}")
    return save_npz(path, compress=compress, **{k: arrays[k] for k in SAMPLE_KEYS})


def build_manifest(*, counts: dict[str, int], height: int, width: int, seed: int, config_hash: str,
                   family_names: Sequence[str], splits: dict[str, list[str]], plan: Sequence[ShardSpec], view: str,
                   config: dict) -> dict[str, Any]:
    """The manifest of a complete dataset (see the module docstring)."""
    return {
        "format_version": FORMAT_VERSION,
        "counts": {s: int(counts[s]) for s in SPLITS},
        "height": int(height),
        "width": int(width),
        "seed": int(seed),
        "config_hash": config_hash,
        "families": {str(i): n for i, n in enumerate(family_names)},
        "splits": {s: list(splits[s]) for s in SPLITS},
        "shards": {s: [shard_name(p.index) for p in plan if p.split == s] for s in SPLITS},
        "shard_sizes": {s: [p.count for p in plan if p.split == s] for s in SPLITS},
        "view": view,
        "config": config,
    }


def read_manifest(root: str | os.PathLike) -> dict[str, Any]:
    """The manifest of the dataset at ``root``, format version checked.

    Raises:
        SimgenNotFoundError: no manifest (the message says if only parts of a sharded run are there).
        SimgenDataError: unreadable JSON or another format version.
    """
    root = Path(root)
    path = root / MANIFEST
    if not path.is_file():
        parts = sorted(root.glob(PART_GLOB)) if root.is_dir() else []
        hint = (f"; it holds {len(parts)} part manifest(s) of a sharded run: join them with "
                f"`python -m motionfield.simgen merge --out <dir> <part dirs...>`" if parts
                else "; generate it with `dvc repro simgen`")
        raise SimgenNotFoundError(f"{path}: no simgen manifest{hint}")
    return _read_json(path, expect_version=True)


def _read_json(path: Path, expect_version: bool) -> dict[str, Any]:
    try:
        manifest = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise SimgenDataError(f"{path}: not valid JSON ({err})") from None
    version = manifest.get("format_version") if isinstance(manifest, dict) else None
    if expect_version and version != FORMAT_VERSION:
        raise SimgenDataError(f"{path}: simgen format_version {version!r}, this code reads {FORMAT_VERSION}; "
                              f"regenerate the dataset (`dvc repro simgen`)")
    return manifest


class SimgenSplit:
    """Random access to the samples of one split: ``len(ds)``, ``ds[i] -> dict`` of per-sample arrays
    (depth0 (H,W), mask (H,W), K (3,3), motion (3,H,W), flow (2,H,W), depth1 (H,W), visible (H,W), family (),
    twist (6,), T (4,4)).

    Shards are decompressed whole and the ``cache_shards`` most recent kept, so read roughly in shard order
    (e.g. shuffle shards, then samples within a shard) for speed. Picklable (for DataLoader workers): the cache
    is not pickled.
    """

    def __init__(self, root: str | os.PathLike, split: str, manifest: dict[str, Any], cache_shards: int = 2):
        self.root, self.split, self.manifest = Path(root), split, manifest
        self.cache_shards = cache_shards
        names = manifest["shards"][split]
        sizes = manifest.get("shard_sizes", {}).get(split)
        self.files = [self.root / split / n for n in names]
        self.sizes = list(sizes) if sizes is not None else [self._count_in(f) for f in self.files]
        self.offsets = np.concatenate([[0], np.cumsum(self.sizes)]).astype(np.int64)
        self._cache: OrderedDict[int, dict[str, np.ndarray]] = OrderedDict()

    @property
    def height(self) -> int:
        return int(self.manifest["height"])

    @property
    def width(self) -> int:
        return int(self.manifest["width"])

    @property
    def families(self) -> dict[int, str]:
        return {int(k): v for k, v in self.manifest["families"].items()}

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def __getitem__(self, i: int) -> dict[str, np.ndarray]:
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"simgen {self.split}: index {i} out of range for {n} samples")
        i = int(i) % n
        j = int(np.searchsorted(self.offsets, i, side="right")) - 1
        arrays = self.shard(j)
        k = i - int(self.offsets[j])
        return {key: arrays[key][k].copy() for key in SAMPLE_KEYS}  # copies: callers may augment in place

    def shard(self, j: int) -> dict[str, np.ndarray]:
        """All arrays of shard ``j`` (cached)."""
        if j in self._cache:
            self._cache.move_to_end(j)
            return self._cache[j]
        arrays = self._load(j)
        self._cache[j] = arrays
        while len(self._cache) > max(1, self.cache_shards):
            self._cache.popitem(last=False)
        return arrays

    def iter_shards(self) -> Iterator[dict[str, np.ndarray]]:
        for j in range(len(self.files)):
            yield self.shard(j)

    def _load(self, j: int) -> dict[str, np.ndarray]:
        path = self.files[j]
        if not path.is_file():
            raise SimgenNotFoundError(f"{path}: shard listed in {self.root / MANIFEST} is missing")
        with np.load(path) as z:
            missing = [k for k in SAMPLE_KEYS if k not in z.files]
            if missing:
                raise SimgenDataError(f"{path}: shard lacks arrays {missing}")
            arrays = {k: z[k] for k in SAMPLE_KEYS}
        n, H, W = self.sizes[j], self.height, self.width
        if arrays["depth0"].shape != (n, H, W) or any(len(a) != n for a in arrays.values()):
            raise SimgenDataError(f"{path}: expected {n} samples of {H}x{W}, got depth0 {arrays['depth0'].shape}")
        return arrays

    @staticmethod
    def _count_in(path: Path) -> int:
        with np.load(path) as z:
            return int(z["family"].shape[0])

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_cache"] = OrderedDict()
        return state


def open_split(root: str | os.PathLike, split: str, cache_shards: int = 2) -> SimgenSplit:
    """Reader over split ``split`` of the dataset at ``root`` (e.g. ``data/simgen``).

    Raises:
        SimgenNotFoundError: missing manifest.
        SimgenDataError: another format version, an unknown split, or an empty split.
    """
    manifest = read_manifest(root)
    path = Path(root) / MANIFEST
    if split not in manifest.get("shards", {}):
        raise SimgenDataError(f"{path}: no split {split!r} (has {sorted(manifest.get('shards', {}))})")
    ds = SimgenSplit(root, split, manifest, cache_shards)
    if len(ds) == 0:
        raise SimgenDataError(f"{path}: split {split!r} is empty (simgen.num_{split}=0 when it was generated)")
    return ds


# ----------------------------------------------------------------------------------------------- sharded runs

def part_manifest(full: dict[str, Any], shard: int, num_shards: int, files: Sequence[str]) -> dict[str, Any]:
    """What job ``shard`` of ``num_shards`` writes: the full manifest it belongs to plus its own files."""
    return {"format_version": FORMAT_VERSION, "part": {"index": shard, "of": num_shards, "files": list(files)},
            "manifest": full}


def merge_parts(part_dirs: Sequence[str | os.PathLike], out_dir: str | os.PathLike) -> dict[str, Any]:
    """Join the outputs of a sharded run (one folder per job) into one dataset at ``out_dir`` (atomically).

    Checks that every part belongs to the same dataset (same full manifest) and that parts 0..N-1 are all there.
    Returns the manifest written.
    """
    parts: dict[int, tuple[Path, dict]] = {}
    full: dict[str, Any] | None = None
    for d in map(Path, part_dirs):
        found = sorted(d.glob(PART_GLOB))
        if not found:
            raise SimgenNotFoundError(f"{d}: no part manifest ({PART_GLOB}) of a sharded simgen run")
        for p in found:
            m = _read_json(p, expect_version=True)
            idx = int(m["part"]["index"])
            if full is None:
                full = m["manifest"]
            elif m["manifest"] != full:
                raise SimgenDataError(f"{p}: belongs to another dataset than {parts[min(parts)][0]} "
                                      f"(config_hash {m['manifest'].get('config_hash')} vs {full.get('config_hash')})")
            if idx in parts:
                raise SimgenDataError(f"{p}: part {idx} given twice (also {parts[idx][0]})")
            parts[idx] = (d, m)
    assert full is not None
    num = int(next(iter(parts.values()))[1]["part"]["of"])
    missing = sorted(set(range(num)) - set(parts))
    if missing:
        raise SimgenNotFoundError(f"sharded simgen run: parts {missing} of {num} missing among {list(part_dirs)}")
    with atomic_path(out_dir, is_dir=True) as tmp:
        for d, m in parts.values():
            for rel in m["part"]["files"]:
                src = d / rel
                if not src.is_file():
                    raise SimgenNotFoundError(f"{src}: listed in its part manifest but missing")
                (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(src, tmp / rel)
        listed = {f"{s}/{n}" for s, names in full["shards"].items() for n in names}
        written = {str(p.relative_to(tmp)) for p in tmp.rglob("*.npz")}
        if listed != written:
            raise SimgenDataError(f"sharded simgen run: parts hold {sorted(written ^ listed)[:5]} unlike the manifest")
        save_json(tmp / MANIFEST, full)
    return full
