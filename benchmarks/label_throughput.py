"""Benchmark: labeled frames per second on CPU, estimator labeler at the tiny and the paper model size, with the
direct labeler (no network) measured in the same run as the baseline.

A textured plate waved in front of the camera (an analytic stand-in for a demo video, 320x240 by default) is
labeled pair by pair exactly as the ``label`` stage does: dense LK tracks on the eroded mask, then the labeler
(``estimator``: crop -> rasterise -> U-Net -> back onto the mask, batched like the stage). Networks have fresh
weights (compute is what is measured): tiny = the tiny preset's estimator at its resolution, paper = the paper
preset's (48 base channels at 256x256).

    .venv/bin/python benchmarks/label_throughput.py [--frames 12] [--width 320] [--threads 2]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _estimator(preset: str):
    from motionfield.config import load
    from motionfield.estimator.model import MotionFieldEstimator
    from motionfield.label.estimator_labeler import EstimatorLabeler, EstimatorLabelerConfig

    cfg = load(preset=preset)
    model = MotionFieldEstimator(cfg.estimator)
    n_params = sum(p.numel() for p in model.parameters())
    lab = EstimatorLabeler(EstimatorLabelerConfig(resolution=cfg.simgen.height, device="cpu"), model=model)
    return lab, cfg.simgen.height, n_params


def _time_labeler(labeler, video, pairs, repeats: int = 1) -> float:
    from motionfield.label.pipeline import label_pairs

    label_pairs(labeler, video, pairs[:2], "object")  # warm-up
    t0 = time.perf_counter()
    for _ in range(repeats):
        label_pairs(labeler, video, pairs, "object")
    return (time.perf_counter() - t0) / (repeats * len(pairs))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    import torch

    torch.set_num_threads(args.threads)
    from motionfield.label.labelers import DirectLabeler
    from motionfield.label.sampling import SamplingConfig, sample_object_points
    from motionfield.label.trackers import LucasKanadeTracker
    from tests.evaluation.synth import plate_video

    w = args.width
    h = w * 3 // 4
    video = plate_video(num_frames=args.frames + 1, h=h, w=w, f=0.86 * w, side_m=0.1)
    m = video.masks["object"]
    tracker, rng = LucasKanadeTracker(), np.random.default_rng(0)
    t0 = time.perf_counter()
    pairs = [(t, t + 1, m[t], tracker.track(video.rgb[t:t + 2], sample_object_points(m[t], rng, SamplingConfig(dense=True))))
             for t in range(args.frames)]
    track_s = (time.perf_counter() - t0) / args.frames
    print(f"video {w}x{h}, object mask ~{int(m.sum(axis=(1, 2)).mean())} px, {len(pairs[0][3])} dense tracks/pair")
    direct_s = _time_labeler(DirectLabeler(), video, pairs, repeats=3)
    res = {}
    for preset in ("tiny", "paper"):
        lab, size, n = _estimator(preset)
        res[preset] = _time_labeler(lab, video, pairs)
        print(f"estimator {preset}: {size}x{size} crops, {n / 1e6:.2f} M parameters, {res[preset] * 1e3:.1f} ms/pair")
    print(f"tracking (LK dense, fb check): {track_s * 1e3:.1f} ms/pair; direct labeler {direct_s * 1e3:.2f} ms/pair")
    print(f"label_fps_direct: {1.0 / (track_s + direct_s):.1f} frames/s")
    print(f"label_fps_estimator_tiny: {1.0 / (track_s + res['tiny']):.1f} frames/s")
    print(f"label_fps_estimator_paper: {1.0 / (track_s + res['paper']):.2f} frames/s")
    print(f"estimator_tiny_labeler_only: {1.0 / res['tiny']:.1f} frames/s")
    print(f"estimator_paper_labeler_only: {1.0 / res['paper']:.2f} frames/s")


if __name__ == "__main__":
    main()
