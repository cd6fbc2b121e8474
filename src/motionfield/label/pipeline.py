"""Stage ``label``: RGBD videos of a task -> the labeled dataset ``<label.out_dir>/<task>/<labeler>/``.

For each video (project format or the authors' files): segment the objects (``label.segmenter``), and for each
frame t with t + stride inside the video sample points on the eroded object mask (``label.sampling``, dense when
the labeler asks for it), track them t -> t + stride (``label.tracker``) and label the pair
(``label.labeler``). Each video becomes one ``<video>.npz`` of the dataset format
(``motionfield.label.dataset``); the manifest is written last and the folder appears atomically.

Videos are labeled in ``label.workers`` processes; a job labels the videos ``label.shard (mod label.num_shards)``
(hydra multirun over ``label.shard``) and then writes a part manifest; :func:`merge_parts` (CLI:
``python -m motionfield.label.pipeline merge OUT PART_DIR...``) joins the parts.
"""
from __future__ import annotations

import dataclasses
import json
import logging
import multiprocessing as mp
import os
import shutil
import sys
import time
import zlib
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np

from motionfield.io import atomic_path, save_json
from motionfield.label.config import LabelConfig
from motionfield.label.dataset import FORMAT_VERSION, LabeledVideo, LabelFormatError, write_manifest, \
    write_video_labels
from motionfield.label.labelers import Labeler, MotionFieldLabel, OracleLabeler, build_labeler, gt_object_motion
from motionfield.label.overlay import motion_scale, overlay_field
from motionfield.label.sampling import sample_object_points
from motionfield.label.segmenters import Segmenter, build_segmenter
from motionfield.label.trackers import Tracker, Tracks, build_tracker
from motionfield.video import find_videos, load_video
from motionfield.video.types import Video

log = logging.getLogger(__name__)
PART_GLOB = "manifest.part-*-of-*.json"
CHUNK = 16  # frame pairs labeled per batched call


def part_name(shard: int, num_shards: int) -> str:
    return f"manifest.part-{shard:05d}-of-{num_shards:05d}.json"


# --------------------------------------------------------------------------------------------- one video
@dataclass
class VideoResult:
    """What labeling one video reports back (its labels are already on disk).

    Attributes:
        name: video name (the ``<name>.npz`` written).
        frames: labeled frames; skipped: frame pairs skipped (object mask too small).
        hw: frame size; seconds: wall time per phase (load, segment, track, label, write).
        stats: summed labeler stats; epe: per labeled frame, mean motion error (m) against the simulator's
            ground truth on the label's valid pixels (empty when the video carries none).
        overlay: ``F,H,W,3`` uint8 overlay frames (only for the first ``label.overlay.videos`` videos).
    """

    name: str
    frames: int
    skipped: int
    hw: tuple[int, int]
    seconds: dict[str, float]
    stats: dict[str, float]
    epe: list[float] = field(default_factory=list)
    epe_median: list[float] = field(default_factory=list)
    overlay: np.ndarray | None = None


@dataclass
class Backends:
    """The configured segmenter, tracker and labeler (built once per process)."""

    segmenter: Segmenter
    tracker: Tracker | None
    labeler: Labeler

    @classmethod
    def build(cls, lc: LabelConfig) -> "Backends":
        labeler = build_labeler(lc.labeler)
        tracker = build_tracker(lc.tracker) if labeler.needs_tracks else None
        return cls(segmenter=build_segmenter(lc.segmenter), tracker=tracker, labeler=labeler)


def frame_pairs(masks: np.ndarray, stride: int, frame_step: int, max_frames: int, min_pixels: int
                ) -> tuple[list[int], int]:
    """Frames t to label (t + stride inside, mask of t large enough) and how many were skipped for the mask."""
    n = masks.shape[0]
    cand = list(range(0, n - stride, frame_step))
    area = masks.reshape(n, -1).sum(axis=1)
    keep = [t for t in cand if area[t] >= min_pixels]
    if max_frames:
        keep = keep[:max_frames]
    return keep, len([t for t in cand if area[t] < min_pixels])


def video_rng(seed: int, name: str) -> np.random.Generator:
    """Point-sampling stream of one video (independent of workers, shards and video order)."""
    return np.random.default_rng([seed, zlib.crc32(name.encode())])


def label_pairs(labeler: Labeler, video: Video, pairs: list[tuple[int, int, np.ndarray, Tracks | None]],
                obj: str) -> list[MotionFieldLabel]:
    """Label frame pairs, batched when the labeler can (``label_many``)."""
    many = getattr(labeler, "label_many", None)
    if many is not None:
        return many(video, pairs)
    return [labeler.label(video, t, t2, m, tr, obj=obj) for t, t2, m, tr in pairs]


def object_masks(video: Video, masks: dict[str, np.ndarray], lc: LabelConfig) -> tuple[np.ndarray, np.ndarray]:
    if lc.object not in masks:
        raise ValueError(f"video {video.name!r}: the segmenter gave no mask {lc.object!r} (has {sorted(masks)}); "
                         "set label.object")
    obj = np.asarray(masks[lc.object], bool)
    tgt = np.asarray(masks[lc.target], bool) if lc.target in masks else np.zeros_like(obj)
    return obj, tgt


def label_video(path: Path, lc: LabelConfig, be: Backends, seed: int, out_dir: Path, overlay: bool) -> VideoResult:
    """Label one video and write ``out_dir/<name>.npz``."""
    sec = dict.fromkeys(("load", "segment", "track", "label", "write"), 0.0)
    t0 = time.perf_counter()
    video = load_video(path)
    sec["load"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    obj, tgt = object_masks(video, be.segmenter.segment(video), lc)
    sec["segment"] = time.perf_counter() - t0
    frames, skipped = frame_pairs(obj, lc.stride, lc.frame_step, lc.max_frames, lc.min_mask_pixels)
    if not frames:
        raise ValueError(f"{path}: no frame pair to label (video of {video.num_frames} frames, stride {lc.stride}, "
                         f"{skipped} pairs with an object mask under {lc.min_mask_pixels} pixels)")
    rng = video_rng(seed, video.name)
    sampling = dataclasses.replace(lc.sampling, dense=lc.sampling.dense or be.labeler.dense_tracks)
    h, w = video.hw
    n = len(frames)
    field_ = np.zeros((n, 4, h, w), np.float32)
    valid = np.zeros((n, h, w), bool)
    stats: dict[str, float] = {}
    gt = OracleLabeler() if (video.depth_clean is not None and lc.object in video.poses) else None
    epe, epe_med = [], []
    for s in range(0, n, CHUNK):
        pairs = []
        t0 = time.perf_counter()
        for t in frames[s:s + CHUNK]:
            tracks = None
            if be.tracker is not None:
                tracks = be.tracker.track(video.rgb[t:t + lc.stride + 1], sample_object_points(obj[t], rng, sampling),
                                          obj[t:t + lc.stride + 1])
            pairs.append((t, t + lc.stride, obj[t], tracks))
        sec["track"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        labels = label_pairs(be.labeler, video, pairs, lc.object)
        sec["label"] += time.perf_counter() - t0
        for i, ((t, t2, m, _), lab) in enumerate(zip(pairs, labels), start=s):
            field_[i] = np.where(lab.valid[None], lab.field, 0.0)
            valid[i] = lab.valid
            for k, v in lab.stats.items():
                stats[k] = stats.get(k, 0.0) + float(v)
            if gt is not None:
                e = label_error(lab, gt.label(video, t, t2, m, None, obj=lc.object))
                if e is not None:
                    epe.append(e[0])
                    epe_med.append(e[1])
    idx = np.asarray(frames)
    T_gt = np.full((n, 4, 4), np.nan)
    if lc.object in video.poses:
        T_gt = np.stack([gt_object_motion(video, lc.object, t, t + lc.stride) for t in frames])
    lv = LabeledVideo(name=video.name, rgb=video.rgb[idx], depth=video.depth[idx].astype(np.float32),
                      mask_object=obj[idx], mask_target=tgt[idx], field=field_, valid=valid,
                      frame=idx.astype(np.int32), K=np.asarray(video.K, np.float64),
                      T_bc=np.eye(4) if video.T_bc is None else np.asarray(video.T_bc, np.float64), T_gt=T_gt)
    t0 = time.perf_counter()
    write_video_labels(out_dir / f"{video.name}.npz", lv)
    sec["write"] = time.perf_counter() - t0
    ov = overlay_frames(lv, lc) if overlay else None
    return VideoResult(name=video.name, frames=n, skipped=skipped, hw=(h, w), seconds=sec, stats=stats, epe=epe,
                       epe_median=epe_med, overlay=ov)


def label_error(lab: MotionFieldLabel, gt: MotionFieldLabel) -> tuple[float, float] | None:
    """(mean, median) motion end-point error (m) of a label against ground truth on the pixels both define."""
    both = lab.valid & gt.valid
    if not both.any():
        return None
    e = np.linalg.norm(lab.field[1:, both] - gt.field[1:, both], axis=0)
    return float(e.mean()), float(np.median(e))


def overlay_frames(lv: LabeledVideo, lc: LabelConfig) -> np.ndarray:
    """``F,H,W,3`` uint8: the first frames of a labeled video with the motion field drawn over the rgb."""
    o = lc.overlay
    k = min(len(lv), o.max_frames)
    scale = motion_scale(lv.field[:k], lv.valid[:k])
    return np.stack([overlay_field(lv.rgb[i], lv.field[i], lv.valid[i], lv.K, scale=scale, alpha=o.alpha,
                                   arrow_step_px=o.arrow_step_px, arrow_gain=o.arrow_gain) for i in range(k)])


# ------------------------------------------------------------------------------------------- many videos
_WORKER: dict[str, Any] = {}


def _init_worker(lc: LabelConfig, seed: int, out_dir: Path, threads: int) -> None:
    if threads > 0:
        import cv2
        import torch

        torch.set_num_threads(threads)
        cv2.setNumThreads(threads)
    _WORKER.update(lc=lc, seed=seed, out=out_dir, be=Backends.build(lc))


def _label_one(job: tuple[Path, bool]) -> VideoResult:
    path, overlay = job
    w = _WORKER
    return label_video(path, w["lc"], w["be"], w["seed"], w["out"], overlay)


def label_videos(paths: Sequence[Path], lc: LabelConfig, seed: int, out_dir: Path) -> Iterator[VideoResult]:
    """Label ``paths`` into ``out_dir`` in ``lc.workers`` processes (0 = one per core); results in order."""
    jobs = [(Path(p), i < lc.overlay.videos) for i, p in enumerate(paths)]
    workers = min(lc.workers or os.cpu_count() or 1, max(1, len(jobs)))
    if workers == 1:
        _init_worker(lc, seed, out_dir, 0)
        try:
            yield from map(_label_one, jobs)
        finally:
            _WORKER.clear()
        return
    with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=_init_worker,
                             initargs=(lc, seed, out_dir, 1)) as pool:
        yield from pool.map(_label_one, jobs)


def resolved(lc: LabelConfig, ctx: Any) -> LabelConfig:
    """``lc`` with its input paths (estimator checkpoint) resolved against the repo root."""
    est = dataclasses.replace(lc.labeler.estimator, checkpoint=str(ctx.inp(lc.labeler.estimator.checkpoint)))
    return dataclasses.replace(lc, labeler=dataclasses.replace(lc.labeler, estimator=est))


def job_videos(lc: LabelConfig, root: Path) -> list[Path]:
    """This job's videos: every video under ``root`` (at most ``max_videos``), then shard ``shard`` of them."""
    paths = find_videos(root)
    if not paths:
        raise FileNotFoundError(f"{root}: no videos (project-format folders or authors' *_rgb.mp4 files)")
    if lc.max_videos:
        paths = paths[:lc.max_videos]
    return paths[lc.shard::lc.num_shards]


def _header(name: str, frames: int, hw: tuple[int, int]) -> LabeledVideo:
    """A pixel-less :class:`LabeledVideo` (zero-stride arrays of the right shapes) for ``write_manifest``."""
    z = np.zeros((), np.float32)
    n, (h, w) = frames, hw
    b = np.broadcast_to
    return LabeledVideo(name=name, rgb=b(z, (n, h, w, 3)), depth=b(z, (n, h, w)), mask_object=b(z, (n, h, w)),
                        mask_target=b(z, (n, h, w)), field=b(z, (n, 4, h, w)), valid=b(z, (n, h, w)),
                        frame=b(z, (n,)), K=b(z, (3, 3)), T_bc=b(z, (4, 4)), T_gt=b(z, (n, 4, 4)))


def manifest_extra(lc: LabelConfig, results: list[VideoResult]) -> dict[str, Any]:
    return {"object": lc.object, "target": lc.target, "segmenter": lc.segmenter.name, "tracker": lc.tracker.name,
            "tracker_background": lc.tracker.background, "frame_counts": {r.name: r.frames for r in results}}


def run(cfg: Any, ctx: Any) -> dict[str, float]:
    """Stage entry (``cfg``: the typed root Config; ``ctx``: ``motionfield.stage.StageContext``)."""
    lc = resolved(cfg.label, ctx)
    src = ctx.inp(lc.videos_dir())
    paths = job_videos(lc, src)
    out = ctx.out(Path(lc.out_dir) / lc.task / lc.labeler.name)
    log.info("label: %d videos of %s -> %s (labeler %s, tracker %s, segmenter %s)", len(paths), src, out,
             lc.labeler.name, lc.tracker.name, lc.segmenter.name)
    results: list[VideoResult] = []
    t0 = time.perf_counter()
    with atomic_path(out, is_dir=True) as tmp:
        bar = ctx.progress(total=len(paths), desc=f"label {lc.task}/{lc.labeler.name}", unit="video")
        for r in label_videos(paths, lc, int(cfg.run.seed), tmp):
            results.append(r)
            bar.update(1)
            bar.set_postfix(frames=sum(x.frames for x in results))
        bar.close()
        _check_unique([r.name for r in results], src)
        headers = [_header(r.name, r.frames, r.hw) for r in results]
        extra = manifest_extra(lc, results)
        if lc.num_shards == 1:
            write_manifest(tmp, task=lc.task, labeler=lc.labeler.name, stride=lc.stride, videos=headers, extra=extra)
        else:
            save_json(tmp / part_name(lc.shard, lc.num_shards), {
                "format_version": FORMAT_VERSION, "part": {"index": lc.shard, "of": lc.num_shards},
                "task": lc.task, "labeler": lc.labeler.name, "stride": lc.stride,
                "videos": [{"name": r.name, "frames": r.frames, "hw": list(r.hw)} for r in results], "extra": extra})
    wall = time.perf_counter() - t0
    for r in results:
        if r.overlay is not None:
            ctx.log_video(r.overlay, f"label/{lc.task}_{lc.labeler.name}_{r.name}.mp4", fps=10.0)
    return summary_metrics(results, wall, lc)


def summary_metrics(results: list[VideoResult], wall: float, lc: LabelConfig) -> dict[str, float]:
    frames = sum(r.frames for r in results)
    sec = {k: sum(r.seconds[k] for r in results) for k in results[0].seconds} if results else {}
    stats: dict[str, float] = {}
    for r in results:
        for k, v in r.stats.items():
            stats[k] = stats.get(k, 0.0) + v
    workers = min(lc.workers or os.cpu_count() or 1, max(1, len(results)))
    m = {"videos": float(len(results)), "frames_labeled": float(frames),
         "frames_skipped": float(sum(r.skipped for r in results)),
         "frames_per_s": frames / max(wall, 1e-9), "s_per_frame": wall / max(frames, 1),
         "s_per_frame_per_worker": wall * workers / max(frames, 1)}
    m.update({f"s_per_frame_{k}": v / max(frames, 1) for k, v in sec.items()})
    m.update({f"mean_{k}": v / max(frames, 1) for k, v in stats.items()})
    epe = [e for r in results for e in r.epe]
    if epe:
        med = [e for r in results for e in r.epe_median]
        m.update(epe_vs_gt_mm=1000.0 * float(np.mean(epe)), epe_vs_gt_median_mm=1000.0 * float(np.median(med)))
    return m


def _check_unique(names: list[str], src: Path) -> None:
    seen: set[str] = set()
    for n in names:
        if n in seen:
            raise ValueError(f"{src}: two videos are named {n!r}; labeled videos are stored by name")
        seen.add(n)


# ----------------------------------------------------------------------------------------- sharded runs
def merge_parts(part_dirs: Sequence[str | os.PathLike], out_dir: str | os.PathLike) -> dict[str, Any]:
    """Join the outputs of a sharded ``label`` run (one folder per job, each with a part manifest) into one
    labeled dataset at ``out_dir`` (atomically). Returns the manifest written."""
    parts: dict[int, tuple[Path, dict]] = {}
    for d in map(Path, part_dirs):
        found = sorted(d.glob(PART_GLOB))
        if not found:
            raise LabelFormatError(f"{d}: no part manifest ({PART_GLOB}) of a sharded label run")
        for p in found:
            m = json.loads(p.read_text())
            if m.get("format_version") != FORMAT_VERSION:
                raise LabelFormatError(f"{p}: format_version {m.get('format_version')!r}, expected {FORMAT_VERSION}")
            idx = int(m["part"]["index"])
            if idx in parts:
                raise LabelFormatError(f"{p}: part {idx} given twice (also {parts[idx][0]})")
            parts[idx] = (d, m)
    if not parts:
        raise LabelFormatError("merge_parts: no part folders given")
    first = next(iter(parts.values()))[1]
    num = int(first["part"]["of"])
    missing = sorted(set(range(num)) - set(parts))
    if missing:
        raise LabelFormatError(f"sharded label run: parts {missing} of {num} missing among {list(part_dirs)}")
    for d, m in parts.values():
        if (m["task"], m["labeler"], m["stride"]) != (first["task"], first["labeler"], first["stride"]):
            raise LabelFormatError(f"{d}: part of another run ({m['task']}/{m['labeler']}/stride {m['stride']})")
    entries = [(d, v) for _, (d, m) in sorted(parts.items()) for v in m["videos"]]
    _check_unique([v["name"] for _, v in entries], Path(out_dir))
    entries.sort(key=lambda e: e[1]["name"])
    extra = dict(first["extra"])
    extra["frame_counts"] = {v["name"]: v["frames"] for _, v in entries}
    with atomic_path(out_dir, is_dir=True) as tmp:
        for d, v in entries:
            src = d / f"{v['name']}.npz"
            if not src.is_file():
                raise LabelFormatError(f"{src}: listed in its part manifest but missing")
            shutil.copyfile(src, tmp / src.name)
        write_manifest(tmp, task=first["task"], labeler=first["labeler"], stride=first["stride"],
                       videos=[_header(v["name"], v["frames"], tuple(v["hw"])) for _, v in entries], extra=extra)
    return json.loads((Path(out_dir) / "manifest.json").read_text())


def main(argv: list[str]) -> int:
    if len(argv) < 3 or argv[0] != "merge":
        print("usage: python -m motionfield.label.pipeline merge OUT_DIR PART_DIR [PART_DIR ...]", file=sys.stderr)
        return 2
    man = merge_parts(argv[2:], argv[1])
    print(f"merged {len(argv) - 2} parts: {len(man['videos'])} videos, {man['frames']} frames -> {argv[1]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
