"""Synthetic data throughput per core (one process), at 256x256 (paper) and 64x64 (tiny preset).

For each resolution: generation alone (objects, ray casting, motions, tracking, arrays), the time inside embree
ray casting alone (the reference: what the generator would reach if everything but ray casting were free), and
generation + shard writing, uncompressed and compressed (``simgen.compress``; what ``dvc repro simgen``
sees per worker).
Target (issue 3): >= 20 samples/s/core at 256x256. Runs in ~15-30 s.

    .venv/bin/python benchmarks/simgen_throughput.py [--samples 128]
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from motionfield.simgen import render
from motionfield.simgen.config import SimgenConfig
from motionfield.simgen.generate import Workspace, build_families, generate, shard_rng
from motionfield.simgen.shards import write_shard


class _RaycastTimer:
    """Accumulates the wall time spent inside ``Raycaster.first_hit``."""

    def __init__(self) -> None:
        self.seconds = 0.0
        self._orig = render.Raycaster.first_hit

    def __enter__(self) -> "_RaycastTimer":
        timer, orig = self, self._orig

        def timed(self_, origins, directions):
            t = time.perf_counter()
            try:
                return orig(self_, origins, directions)
            finally:
                timer.seconds += time.perf_counter() - t

        render.Raycaster.first_hit = timed
        return self

    def __exit__(self, *exc) -> None:
        render.Raycaster.first_hit = self._orig


def measure(hw: int, n: int) -> dict[str, float]:
    cfg = SimgenConfig(height=hw, width=hw, samples_per_shard=n)
    table = build_families(cfg.objects)
    work = Workspace()
    generate(shard_rng(0, "train", 99), cfg, "train", min(n, 16), table, work)  # warm-up (buffers, imports)
    with _RaycastTimer() as rt:
        t0 = time.perf_counter()
        arrays, stats = generate(shard_rng(0, "train", 0), cfg, "train", n, table, work)
        gen = time.perf_counter() - t0
    write = {}
    with tempfile.TemporaryDirectory() as d:
        for compress in (True, False):
            t0 = time.perf_counter()
            write_shard(Path(d) / f"shard_{compress}.npz", arrays, compress=compress)
            write[compress] = time.perf_counter() - t0
    return {"gen": n / gen, "raycast": n / rt.seconds, "raycast_share": rt.seconds / gen,
            "with_write": n / (gen + write[True]), "with_raw_write": n / (gen + write[False]),
            "mask_px": stats.mask_pixels / n}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=128, help="samples at 256x256 (4x as many at 64x64)")
    args = ap.parse_args()
    results = {256: measure(256, args.samples), 64: measure(64, 4 * args.samples)}
    for hw, r in results.items():
        print(f"# {hw}x{hw}: {r['mask_px']:.0f} object pixels per sample, ray casting "
              f"{100 * r['raycast_share']:.0f}% of generation time")
    for hw, r in results.items():
        print(f"simgen_{hw}_samples_per_s_per_core: {r['gen']:.1f} samples/s")
        print(f"simgen_{hw}_raycast_only_samples_per_s_per_core: {r['raycast']:.1f} samples/s")
        print(f"simgen_{hw}_with_uncompressed_write_samples_per_s_per_core: {r['with_raw_write']:.1f} samples/s")
        print(f"simgen_{hw}_with_compressed_write_samples_per_s_per_core: {r['with_write']:.1f} samples/s")


if __name__ == "__main__":
    main()
