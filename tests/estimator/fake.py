"""Tiny analytic stand-in for simgen samples (tests only): a sphere cap seen by a pinhole camera, moved rigidly.

Produces per-sample dicts with simgen's keys and conventions (depth0 object-only, flow (2,H,W) px, depth1 the
moved point's depth, visible, motion (3,H,W) m) and can write them as a simgen-format dataset on disk.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from motionfield import geometry as G
from motionfield.io import save_json
from motionfield.simgen import shards as S


def fake_sample(rng: np.random.Generator, H: int = 32, W: int = 32, big_motion: bool = False) -> dict:
    f = rng.uniform(0.9, 1.3) * W * 2.0
    K = G.make_K(f, f, (W - 1) / 2 + rng.uniform(-2, 2), (H - 1) / 2 + rng.uniform(-2, 2))
    z_c = rng.uniform(0.35, 0.7)
    radius = rng.uniform(0.25, 0.4) * W / f * z_c
    centre = np.array([rng.uniform(-0.1, 0.1) * W / f * z_c, rng.uniform(-0.1, 0.1) * H / f * z_c, z_c])
    uv = G.pixel_grid(H, W)
    rays = G.unproject(uv, np.ones((H, W)), K)
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    # ray / sphere intersection (front surface)
    b = rays @ centre
    disc = b ** 2 - (centre @ centre - radius ** 2)
    mask = disc > 0
    t = np.where(mask, b - np.sqrt(np.maximum(disc, 0)), 0.0)
    P = rays * t[..., None]
    depth0 = np.where(mask, P[..., 2], 0.0)
    ang = 0.15 if big_motion else 0.03
    T = G.random_se3(rng, ang, 0.02 if big_motion else 0.005)
    P1 = G.transform_points(T, P)
    motion = np.where(mask[..., None], P1 - P, 0.0)
    uv1 = G.project(np.where(mask[..., None], P1, [0, 0, 1.0]), K)
    flow = np.where(mask[..., None], uv1 - uv, 0.0)
    visible = mask & (rng.random((H, W)) > 0.05)
    depth1 = np.where(mask, P1[..., 2], 0.0)
    depth1 = np.where(visible | (rng.random((H, W)) < 0.5), depth1, depth1 - 0.01)
    return {
        "depth0": depth0.astype(np.float32), "mask": mask, "K": K,
        "motion": motion.transpose(2, 0, 1).astype(np.float32), "flow": flow.transpose(2, 0, 1).astype(np.float32),
        "depth1": depth1.astype(np.float32), "visible": visible, "family": np.int16(0),
        "twist": G.twist_log(T), "T": T,
    }


def fake_samples(n: int, seed: int = 0, H: int = 32, W: int = 32) -> list[dict]:
    rng = np.random.default_rng(seed)
    return [fake_sample(rng, H, W) for _ in range(n)]


def write_fake_dataset(root: Path, counts: dict[str, int], H: int = 32, W: int = 32, seed: int = 0,
                       per_shard: int = 8, format_version: int = S.FORMAT_VERSION) -> Path:
    """A simgen-format dataset at ``root`` (shards + manifest) of fake samples."""
    root = Path(root)
    plan = S.shard_plan(counts, per_shard)
    rng = np.random.default_rng(seed)
    for spec in plan:
        samples = [fake_sample(rng, H, W) for _ in range(spec.count)]
        arrays = {k: np.stack([s[k] for s in samples]) for k in samples[0]}
        S.write_shard(root / spec.rel_path, arrays)
    manifest = S.build_manifest(counts=counts, height=H, width=W, seed=seed, config_hash="fake",
                                family_names=["sphere"], splits={s: ["sphere"] for s in counts}, plan=plan,
                                view="object_crop", config={})
    manifest["format_version"] = format_version
    save_json(root / S.MANIFEST, manifest)
    return root
