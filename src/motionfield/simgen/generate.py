"""Sample generation (no I/O): objects -> view -> frame 0 -> motions -> tracked frame 1 -> stacked arrays.

One object gives ``motion.steps`` samples (frame 0 is ray cast once). Everything is drawn from the generator
passed in, so a shard is a pure function of (config, seed, split, shard index).
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Callable

import numpy as np

from motionfield.geometry import transform_points
from motionfield.simgen.camera import VIEWS
from motionfield.simgen.config import SPLITS, ObjectsConfig, SimgenConfig
from motionfield.simgen.motion import sample_motions
from motionfield.simgen.objects import (BUILTIN_FAMILIES, Family, MeshLoadReport, Shape, builtin_family,
                                        load_mesh_folder)
from motionfield.simgen.render import Raycaster, render_frame0, track

# Mixed into every shard's seed so simgen's streams differ from other components using run.seed.
_STREAM = 0x5135_6E47


@dataclass
class FamilyTable:
    """Every family (built-ins in registry order, then mesh folders in config order); id = position."""

    names: list[str]
    families: dict[str, Family]
    mesh_reports: dict[str, MeshLoadReport] = field(default_factory=dict)

    def id(self, name: str) -> int:
        return self.names.index(name)


def build_families(cfg: ObjectsConfig, resolve: Callable[[str], Path] = Path) -> FamilyTable:
    """Built-in families plus one family per mesh folder (read now, so a bad folder fails before any shard).

    resolve: maps a configured (repo-relative) folder to a path (the stage passes ``ctx.inp``).
    """
    families: dict[str, Family] = {name: builtin_family(name) for name in BUILTIN_FAMILIES}
    reports: dict[str, MeshLoadReport] = {}
    for folder, name in zip(cfg.mesh_dirs, cfg.mesh_family_names()):
        families[name], reports[name] = load_mesh_folder(resolve(folder), name)
    return FamilyTable(names=list(families), families=families, mesh_reports=reports)


def shard_rng(seed: int, split: str, shard: int) -> np.random.Generator:
    """The generator of shard ``shard`` of ``split``: independent of every other shard and of the worker."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_STREAM, SPLITS.index(split), shard)))


@dataclass
class GenStats:
    """Counts accumulated while generating (summed over shards)."""

    samples: int = 0
    objects: int = 0
    rejected_small_mask: int = 0
    rejected_motion: int = 0
    mask_pixels: int = 0
    visible_pixels: int = 0

    def __add__(self, other: "GenStats") -> "GenStats":
        return GenStats(**{f.name: getattr(self, f.name) + getattr(other, f.name) for f in fields(self)})


SAMPLE_KEYS: tuple[str, ...] = ("depth0", "mask", "K", "motion", "flow", "depth1", "visible", "family", "twist", "T")


def empty_arrays(n: int, height: int, width: int) -> dict[str, np.ndarray]:
    """Zeroed arrays for n samples in the shard layout (see ``motionfield.simgen.shards``)."""
    H, W = height, width
    return {
        "depth0": np.zeros((n, H, W), np.float32),
        "mask": np.zeros((n, H, W), bool),
        "K": np.zeros((n, 3, 3), np.float64),
        "motion": np.zeros((n, 3, H, W), np.float32),
        "flow": np.zeros((n, 2, H, W), np.float32),
        "depth1": np.zeros((n, H, W), np.float32),
        "visible": np.zeros((n, H, W), bool),
        "family": np.zeros((n,), np.int16),
        "twist": np.zeros((n, 6), np.float64),
        "T": np.zeros((n, 4, 4), np.float64),
    }


class Workspace:
    """Per-process reusables: ray-casting structures of cached shapes (mesh-folder meshes, at most
    ``cache_size``) and the shard arrays (reused across shards: first-touching fresh memory costs as much as
    ray casting at 256x256)."""

    def __init__(self, cache_size: int = 64):
        self.cache_size = cache_size
        self._casters: dict[tuple, Raycaster] = {}
        self._arrays: dict[str, np.ndarray] | None = None

    def caster(self, shape: Shape) -> Raycaster:
        if shape.key is None:
            return Raycaster(shape.vertices, shape.faces)
        caster = self._casters.pop(shape.key, None) or Raycaster(shape.vertices, shape.faces)
        self._casters[shape.key] = caster
        if len(self._casters) > self.cache_size:
            self._casters.pop(next(iter(self._casters)))
        return caster

    def arrays(self, n: int, height: int, width: int) -> dict[str, np.ndarray]:
        """Zeroed shard arrays for n samples (views of a buffer reused by the next call: copy to keep)."""
        a = self._arrays
        if a is None or len(a["family"]) < n or a["mask"].shape[1:] != (height, width):
            a = self._arrays = empty_arrays(n, height, width)
        out = {k: v[:n] for k, v in a.items()}
        for v in out.values():
            v.fill(0)
        return out


def generate(rng: np.random.Generator, cfg: SimgenConfig, split: str, n: int, table: FamilyTable,
             work: Workspace | None = None) -> tuple[dict[str, np.ndarray], GenStats]:
    """``n`` samples of ``split`` as stacked arrays (keys ``SAMPLE_KEYS``) and the generation counts.

    With a ``work`` space the arrays are views of its reused buffer (valid until its next use)."""
    work = work or Workspace()
    H, W = cfg.height, cfg.width
    names = cfg.objects.split_families(split)
    size = tuple(cfg.objects.size_m)
    view_fn = VIEWS[cfg.camera.view]
    out = work.arrays(n, H, W)
    stats = GenStats()
    i = 0
    while i < n:
        name = names[int(rng.integers(len(names)))]
        shape = table.families[name].sample(rng, size)
        caster = work.caster(shape)
        view = view_fn(rng, cfg, shape)
        f0 = render_frame0(caster, view.pose, view.K, H, W)
        if f0.mask.sum() < cfg.objects.min_mask_pixels:
            stats.rejected_small_mask += 1
            continue
        verts = transform_points(view.pose.T, shape.vertices_m)
        twists, Ts, rejected = sample_motions(rng, cfg.motion, verts, view.pose.T[:3, 3], shape.radius_m)
        stats.rejected_motion += rejected
        tr = track(caster, view.pose, Ts, f0, view.K, H, W, cfg.motion.visibility_tol_m)
        idx = np.flatnonzero(f0.mask)
        fam = table.id(name)
        stats.objects += 1
        for s in range(min(len(Ts), n - i)):
            _store(out, i, f0, idx, view.K, fam, twists[s], Ts[s], tr.moved[s] - f0.points, tr.flow[s],
                   tr.depth1[s], tr.visible[s])
            stats.mask_pixels += len(idx)
            stats.visible_pixels += int(tr.visible[s].sum())
            i += 1
    stats.samples = n
    return out, stats


def _store(out: dict[str, np.ndarray], i: int, f0, idx: np.ndarray, K: np.ndarray, family: int, twist: np.ndarray,
           T: np.ndarray, motion: np.ndarray, flow: np.ndarray, depth1: np.ndarray, visible: np.ndarray) -> None:
    out["depth0"][i] = f0.depth
    out["mask"][i] = f0.mask
    out["K"][i] = K
    out["motion"][i].reshape(3, -1)[:, idx] = motion.T
    out["flow"][i].reshape(2, -1)[:, idx] = flow.T
    out["depth1"][i].reshape(-1)[idx] = depth1
    out["visible"][i].reshape(-1)[idx] = visible
    out["family"][i] = family
    out["twist"][i] = twist
    out["T"][i] = T
