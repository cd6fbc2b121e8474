"""Typed config of the ``label`` stage (group ``label``): human RGBD videos -> labeled motion-field dataset.

The defaults are the tiny preset; ``conf/label/default.yaml`` mirrors them field by field.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from motionfield.config import check, register_group
from motionfield.label.estimator_labeler import EstimatorLabelerConfig
from motionfield.label.labelers import LabelerConfig
from motionfield.label.sampling import SamplingConfig
from motionfield.label.segmenters import SegmenterConfig
from motionfield.label.trackers import TrackerConfig


@dataclass
class LabelersConfig(LabelerConfig):
    """Which labeler (``direct``, ``oracle``, ``estimator``) and the settings of each."""

    estimator: EstimatorLabelerConfig = field(default_factory=EstimatorLabelerConfig)


@dataclass
class OverlayConfig:
    """The overlay mp4 logged to MLflow (motion field as colour and arrows over the rgb).

    Attributes:
        videos: overlay the first this-many videos of the job (0 = none).
        max_frames: at most this many labeled frames per overlay.
        arrow_step_px: one arrow per this-many pixels of the mask (full-frame pixels).
        arrow_gain: arrows show the projected 3D motion magnified this many times.
        alpha: opacity of the motion colour over the rgb.
    """

    videos: int = 1
    max_frames: int = 60
    arrow_step_px: int = 10
    arrow_gain: float = 4.0
    alpha: float = 0.6

    def __post_init__(self) -> None:
        check(self.videos >= 0, "label.overlay.videos", self.videos, "must be >= 0")
        check(self.max_frames >= 1, "label.overlay.max_frames", self.max_frames, "must be >= 1")
        check(self.arrow_step_px >= 2, "label.overlay.arrow_step_px", self.arrow_step_px, "must be >= 2")
        check(self.arrow_gain > 0, "label.overlay.arrow_gain", self.arrow_gain, "must be > 0")
        check(0.0 <= self.alpha <= 1.0, "label.overlay.alpha", self.alpha, "must be in [0, 1]")


@dataclass
class LabelConfig:
    """The labeling stage.

    Attributes:
        task: task name; the output goes to ``<out_dir>/<task>/<labeler.name>/``.
        videos: folder of input videos (project format folders, or authors'-format files); empty = the demos of
            the task, ``data/demos/<task>``.
        out_dir: repo-relative root of the labeled datasets.
        stride: label the motion from frame t to t + stride.
        frame_step: label every this-many frames t (1 = all).
        max_videos: label at most this many videos (0 = all).
        max_frames: at most this many labeled frames per video (0 = all).
        object: mask name of the manipulated object (the labeled one).
        target: mask name of the task target (stored as policy input; absent = all False).
        min_mask_pixels: frame pairs whose object mask has fewer pixels are skipped (fully occluded).
        workers: local processes labeling videos in parallel (0 = one per CPU core).
        shard, num_shards: this job labels the videos whose index is ``shard (mod num_shards)`` (hydra multirun
            over ``label.shard``); ``num_shards > 1`` writes a part manifest, joined by ``merge_parts``.
    """

    task: str = "rotate"
    videos: str = ""
    out_dir: str = "data/labels"
    stride: int = 1
    frame_step: int = 1
    max_videos: int = 0
    max_frames: int = 0
    object: str = "object"
    target: str = "target"
    min_mask_pixels: int = 20
    workers: int = 1
    shard: int = 0
    num_shards: int = 1
    segmenter: SegmenterConfig = field(default_factory=SegmenterConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    sampling: SamplingConfig = field(default_factory=SamplingConfig)
    labeler: LabelersConfig = field(default_factory=LabelersConfig)
    overlay: OverlayConfig = field(default_factory=OverlayConfig)

    def videos_dir(self) -> str:
        """The input folder (repo-relative unless absolute)."""
        return self.videos or f"data/demos/{self.task}"

    def __post_init__(self) -> None:
        check(bool(self.task), "label.task", self.task, "must be a non-empty task name")
        check(bool(self.out_dir), "label.out_dir", self.out_dir, "must be a non-empty path")
        check(self.stride >= 1, "label.stride", self.stride, "must be >= 1")
        check(self.frame_step >= 1, "label.frame_step", self.frame_step, "must be >= 1")
        for k in ("max_videos", "max_frames", "workers"):
            check(getattr(self, k) >= 0, f"label.{k}", getattr(self, k), "must be >= 0")
        check(bool(self.object), "label.object", self.object, "must name the manipulated object's mask")
        check(self.min_mask_pixels >= 3, "label.min_mask_pixels", self.min_mask_pixels, "must be >= 3")
        check(self.num_shards >= 1, "label.num_shards", self.num_shards, "must be >= 1")
        check(0 <= self.shard < self.num_shards, "label.shard", self.shard,
              f"must be in [0, label.num_shards={self.num_shards})")


register_group("label", LabelConfig)
