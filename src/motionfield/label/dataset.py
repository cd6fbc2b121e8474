"""The labeled dataset: what the `label` stage writes and the policy stage reads.

Layout of ``data/labels/<task>/<labeler>/``::

    manifest.json      {format_version, task, labeler, stride, height, width, videos: [...], frames: N, ...}
    <video>.npz        one file per video (atomic, byte-deterministic), arrays over the T labeled frames t:
        rgb          T,H,W,3 uint8   camera image at t
        depth        T,H,W   float32 sensor depth at t (metres, 0 = no measurement)
        mask_object  T,H,W   bool    manipulated object at t
        mask_target  T,H,W   bool    task target at t (all False when the task has none)
        field        T,4,H,W float32 label F = [Z, dX, dY, dZ] (metres, camera frame of t), 0 where not valid
        valid        T,H,W   bool    pixels where the label is defined (object mask and labeler validity)
        frame        T       int32   frame index t in the source video (label spans t -> t + stride)
        K            3,3     float64
        T_bc         4,4     float64 camera pose in the robot base frame (identity when unknown)
        T_gt         T,4,4   float64 ground-truth object motion over the stride (camera frame), NaN if unknown
"""
from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from motionfield.io import save_json, save_npz

FORMAT_VERSION = 1
ARRAYS = ("rgb", "depth", "mask_object", "mask_target", "field", "valid", "frame", "K", "T_bc", "T_gt")


class LabelFormatError(ValueError):
    """A labeled dataset is missing, of another format version, or inconsistent (message names the file)."""


@dataclass
class LabeledVideo:
    """One video's labeled frames (see module docstring for shapes and units)."""

    name: str
    rgb: np.ndarray
    depth: np.ndarray
    mask_object: np.ndarray
    mask_target: np.ndarray
    field: np.ndarray
    valid: np.ndarray
    frame: np.ndarray
    K: np.ndarray
    T_bc: np.ndarray
    T_gt: np.ndarray

    def __len__(self) -> int:
        return int(self.rgb.shape[0])

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in ARRAYS}

    def validate(self, where: str = "") -> None:
        n, h, w = self.depth.shape
        expect = {"rgb": (n, h, w, 3), "mask_object": (n, h, w), "mask_target": (n, h, w),
                  "field": (n, 4, h, w), "valid": (n, h, w), "frame": (n,), "K": (3, 3), "T_bc": (4, 4),
                  "T_gt": (n, 4, 4)}
        for k, shape in expect.items():
            got = tuple(getattr(self, k).shape)
            if got != shape:
                raise LabelFormatError(f"{where or self.name}: array {k!r} has shape {got}, expected {shape}")
        if not np.isfinite(self.field).all():
            raise LabelFormatError(f"{where or self.name}: label field holds NaN/inf")


def write_video_labels(path: Path, lv: LabeledVideo) -> Path:
    lv.validate(str(path))
    return save_npz(path, **lv.arrays())


def read_video_labels(path: Path) -> LabeledVideo:
    path = Path(path)
    if not path.exists():
        raise LabelFormatError(f"{path}: labeled video file does not exist")
    try:
        with np.load(path) as z:
            missing = [k for k in ARRAYS if k not in z.files]
            if missing:
                raise LabelFormatError(f"{path}: missing arrays {missing}")
            lv = LabeledVideo(name=path.stem, **{k: z[k] for k in ARRAYS})
    except (OSError, ValueError) as err:
        if isinstance(err, LabelFormatError):
            raise
        raise LabelFormatError(f"{path}: not a readable labeled-video npz ({err})") from None
    lv.validate(str(path))
    return lv


def write_manifest(root: Path, *, task: str, labeler: str, stride: int, videos: list[LabeledVideo],
                   extra: dict[str, Any] | None = None) -> Path:
    h, w = videos[0].depth.shape[1:] if videos else (0, 0)
    man = {"format_version": FORMAT_VERSION, "task": task, "labeler": labeler, "stride": int(stride),
           "height": int(h), "width": int(w), "videos": [v.name for v in videos],
           "frames": int(sum(len(v) for v in videos)), **(extra or {})}
    return save_json(Path(root) / "manifest.json", man)


def read_manifest(root: Path) -> dict[str, Any]:
    p = Path(root) / "manifest.json"
    if not p.exists():
        raise LabelFormatError(f"{p}: no manifest; is {root} a labeled dataset (run `dvc repro label`)?")
    try:
        man = json.loads(p.read_text())
    except json.JSONDecodeError as err:
        raise LabelFormatError(f"{p}: corrupt manifest ({err})") from None
    if man.get("format_version") != FORMAT_VERSION:
        raise LabelFormatError(f"{p}: format_version {man.get('format_version')!r}, expected {FORMAT_VERSION}")
    if not man.get("videos"):
        raise LabelFormatError(f"{p}: the labeled dataset holds no videos")
    return man


class LabeledVideos(Sequence):
    """The videos of a labeled dataset folder in manifest order, each read from its file when it is accessed
    (not kept): a policy frames one video at a time, so a dataset larger than memory at camera resolution (200
    demos at 320x240 are ~20 GB of arrays) still loads. ``names`` needs no file."""

    def __init__(self, root: Path, names: Sequence[str]):
        self.root, self.names = Path(root), [str(n) for n in names]

    def __len__(self) -> int:
        return len(self.names)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return LabeledVideos(self.root, self.names[index])
        return read_video_labels(self.root / f"{self.names[index]}.npz")


def open_labels(root: Path) -> tuple[dict[str, Any], LabeledVideos]:
    """Open a labeled dataset folder: (manifest, its videos in manifest order, read on access; a missing video
    file fails here, before any is read)."""
    man = read_manifest(root)
    videos = LabeledVideos(root, man["videos"])
    for name in videos.names:
        if not (videos.root / f"{name}.npz").exists():
            raise LabelFormatError(f"{videos.root / f'{name}.npz'}: labeled video file does not exist "
                                   f"(listed in {Path(root) / 'manifest.json'})")
    return man, videos
