"""Speed and accuracy of the labeling backends at camera resolution (640x480) on CPU.

    .venv/bin/python benchmarks/label_backends.py [--repeats 5]

A textured frame moved by a known sub-pixel affine motion (translation + small rotation): tracker error against
the true correspondences, time per frame pair (400 object points, forward-backward + photometric checks on);
GrabCut segmentation time per frame (propagation) and IoU on a moving textured disc; direct-labeler time per
pair. Headline figures last, one per line.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from motionfield.geometry import make_K  # noqa: E402
from motionfield.label.labelers import LabelerConfig, build_labeler  # noqa: E402
from motionfield.label.sampling import sample_object_points  # noqa: E402
from motionfield.label.segmenters import GrabCutConfig, GrabCutSegmenter, mask_box  # noqa: E402
from motionfield.label.trackers import DISConfig, TrackerConfig, build_tracker  # noqa: E402
from motionfield.video.types import Video  # noqa: E402
from tests.label.synth import disc_video, texture, to_u8  # noqa: E402

H, W = 480, 640


def timed(fn, repeats: int) -> tuple[float, object]:
    out = fn()  # warm-up
    t = time.perf_counter()
    for _ in range(repeats):
        out = fn()
    return (time.perf_counter() - t) / repeats, out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    rng = np.random.default_rng(0)
    img = texture(H, W, rng, sigma=1.5)
    A = cv2.getRotationMatrix2D((W / 2, H / 2), 1.5, 1.0)
    A[:, 2] += [3.3, -1.7]
    frames = np.stack([to_u8(img), to_u8(cv2.warpAffine(img, A, (W, H), flags=cv2.INTER_CUBIC,
                                                        borderMode=cv2.BORDER_REFLECT))])
    mask = np.zeros((H, W), bool)
    mask[140:340, 220:420] = True
    pts = sample_object_points(mask, rng)
    truth = pts @ A[:, :2].T + A[:, 2]
    figures = {}
    for name, cfg in [("lk", TrackerConfig(name="lk")), ("dis_medium", TrackerConfig(name="dis")),
                      ("dis_fast", TrackerConfig(name="dis", dis=DISConfig(preset="fast")))]:
        tracker = build_tracker(cfg)
        dt, tr = timed(lambda: tracker.track(frames, pts), args.repeats)
        err = np.linalg.norm(tr.points1 - truth, axis=1)[tr.valid]
        print(f"{name}: {len(pts)} pts, valid {tr.valid.mean():.3f}, median err {np.median(err):.3f} px, "
              f"p95 {np.percentile(err, 95):.3f} px, {dt * 1e3:.1f} ms/pair")
        figures[f"{name}_ms_per_pair"] = dt * 1e3
        figures[f"{name}_median_err_px"] = float(np.median(err))

    rgb, masks = disc_video(8, H, W, radius=60.0, step=(6.0, 3.0), bg_tint=(0.6, 0.6, 0.6), obj_tint=(0.8, 0.6, 0.5))
    video = Video(rgb=rgb, depth=np.full(rgb.shape[:3], 0.5, np.float32), K=np.eye(3), fps=30.0,
                  boxes=mask_box(masks[0])[None])
    seg = GrabCutSegmenter(GrabCutConfig())
    dt, out = timed(lambda: seg.segment(video)["object"], 1)
    ious = [float((out[k] & masks[k]).sum() / (out[k] | masks[k]).sum()) for k in range(len(masks))]
    print(f"grabcut: {len(masks)} frames, min IoU {min(ious):.3f}, {dt / len(masks) * 1e3:.1f} ms/frame")
    figures["grabcut_ms_per_frame"] = dt / len(masks) * 1e3
    figures["grabcut_min_iou"] = min(ious)

    K = make_K(600.0, 600.0, (W - 1) / 2, (H - 1) / 2)
    depth = np.full((2, H, W), 0.5, np.float32)
    v2 = Video(rgb=frames, depth=depth, K=K, fps=30.0)
    tr = build_tracker(TrackerConfig(name="lk")).track(frames, pts)
    direct = build_labeler(LabelerConfig(name="direct"))
    dt, _ = timed(lambda: direct.label(v2, 0, 1, mask, tr), args.repeats)
    figures["direct_ms_per_pair"] = dt * 1e3

    for k in ("lk_ms_per_pair", "lk_median_err_px", "dis_medium_ms_per_pair", "dis_medium_median_err_px",
              "dis_fast_ms_per_pair", "grabcut_ms_per_frame", "grabcut_min_iou", "direct_ms_per_pair"):
        unit = "px" if k.endswith("_px") else ("" if k.endswith("iou") else "ms")
        print(f"{k}: {figures[k]:.3f} {unit}".rstrip())


if __name__ == "__main__":
    main()
