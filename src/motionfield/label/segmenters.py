"""Video segmenters (registered, chosen by ``segmenter.name``): a video -> per-object ``T,H,W`` bool masks.

Backends: ``sim`` (the masks the video carries, e.g. from the simulator), ``grabcut`` (OpenCV GrabCut from the
first-frame boxes, propagated frame to frame with a point tracker), ``sam2`` (SAM2 video predictor from a local
checkpoint; needs the ``sam2`` package).

First-frame boxes (:func:`initial_boxes`) come from ``video.boxes`` (authors' ``bbox.npz``), named by
``video.meta["object_names"]`` when given, else ``object``, ``target``, ``obj2``, ...; a video without boxes
but with masks (a simulator video) uses the bounding boxes of its first-frame masks, under the masks' names.
"""
from __future__ import annotations

import tempfile
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from motionfield.config import check
from motionfield.label.optional import require_checkpoint, require_package
from motionfield.label.registry import Registry
from motionfield.label.sampling import SamplingConfig, sample_object_points
from motionfield.label.trackers import Tracker, TrackerConfig, build_tracker
from motionfield.video.types import Video

DEFAULT_BOX_NAMES = ("object", "target")


class Segmenter(ABC):
    """Segments the task-relevant objects through a whole video."""

    @abstractmethod
    def segment(self, video: Video) -> dict[str, np.ndarray]:
        """-> object name -> ``T,H,W`` bool mask."""


SEGMENTERS: Registry[Segmenter] = Registry("segmenter")


# ------------------------------------------------------------------------------------------------ configs
@dataclass
class GrabCutConfig:
    """GrabCut segmentation propagated by a tracker.

    Attributes:
        iterations: GrabCut iterations on the first frame (from the box).
        iterations_propagate: GrabCut iterations on later frames (from the warped previous mask).
        box_margin: the warped box grows by this fraction of its size before GrabCut runs on it.
        crop_margin: GrabCut sees a crop this fraction larger than the box (background colour model).
        sure_fg_erode: pixels of the warped mask eroded this many 3x3 steps are marked sure foreground
            (0 = only "probable" labels).
        min_tracks: fewer valid tracks than this -> the previous mask is carried over unwarped.
        keep_fraction: connected components smaller than this fraction of the largest are dropped.
        tracker: the tracker that warps the previous mask (LK by default).
        sampling: points tracked on the previous mask.
    """

    iterations: int = 5
    iterations_propagate: int = 3
    box_margin: float = 0.1
    crop_margin: float = 0.5
    sure_fg_erode: int = 2
    min_tracks: int = 8
    keep_fraction: float = 0.1
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    sampling: SamplingConfig = field(default_factory=lambda: SamplingConfig(min_points=200, erode=1))

    def __post_init__(self) -> None:
        check(self.iterations >= 1, "segmenter.grabcut.iterations", self.iterations, "must be >= 1")
        check(self.iterations_propagate >= 1, "segmenter.grabcut.iterations_propagate",
              self.iterations_propagate, "must be >= 1")
        check(self.box_margin >= 0, "segmenter.grabcut.box_margin", self.box_margin, "must be >= 0")
        check(self.crop_margin > 0, "segmenter.grabcut.crop_margin", self.crop_margin, "must be > 0")
        check(self.min_tracks >= 3, "segmenter.grabcut.min_tracks", self.min_tracks, "must be >= 3")
        check(self.tracker.background == "keep", "segmenter.grabcut.tracker.background", self.tracker.background,
              "must be keep (the tracker warps the mask to a frame whose mask it does not have yet)")
        check(0 <= self.keep_fraction <= 1, "segmenter.grabcut.keep_fraction", self.keep_fraction, "must be in [0,1]")


@dataclass
class SAM2Config:
    """SAM2 video predictor from local files (nothing is downloaded).

    Attributes:
        checkpoint: path to e.g. ``sam2.1_hiera_small.pt``.
        model_cfg: the sam2 package's model config name matching the checkpoint.
        device: ``auto`` (cuda when available), ``cpu`` or ``cuda[:N]``.
    """

    checkpoint: str = ""
    model_cfg: str = "configs/sam2.1/sam2.1_hiera_s.yaml"
    device: str = "auto"


@dataclass
class SegmenterConfig:
    """Which segmenter (``sim``, ``grabcut``, ``sam2``) and the settings of each."""

    name: str = "sim"
    grabcut: GrabCutConfig = field(default_factory=GrabCutConfig)
    sam2: SAM2Config = field(default_factory=SAM2Config)

    def __post_init__(self) -> None:
        check(self.name in SEGMENTERS, "segmenter.name", self.name, f"must be one of {SEGMENTERS.names()}")


def build_segmenter(cfg: SegmenterConfig) -> Segmenter:
    """The configured segmenter, given its own sub-config ``cfg.<name>`` when it has one."""
    sub = getattr(cfg, cfg.name, None)
    cls = SEGMENTERS.get(cfg.name)
    return cls(sub) if sub is not None else cls()


# ------------------------------------------------------------------------------------------------ helpers
def mask_box(mask: np.ndarray) -> np.ndarray | None:
    """Tight box ``x0, y0, x1, y1`` (pixel-edge coordinates, x1/y1 exclusive) of an ``H,W`` mask; None if empty."""
    vs, us = np.nonzero(mask)
    if us.size == 0:
        return None
    return np.array([us.min(), vs.min(), us.max() + 1, vs.max() + 1], np.float64)


def initial_boxes(video: Video) -> dict[str, np.ndarray]:
    """First-frame box per object name (see the module docstring)."""
    if video.boxes is not None and len(video.boxes):
        names = list(video.meta.get("object_names") or [])
        if len(names) != len(video.boxes):
            names = [DEFAULT_BOX_NAMES[i] if i < len(DEFAULT_BOX_NAMES) else f"obj{i}" for i in range(len(video.boxes))]
        return {n: np.asarray(b, np.float64) for n, b in zip(names, video.boxes)}
    boxes = {n: mask_box(m[0]) for n, m in sorted(video.masks.items())}
    boxes = {n: b for n, b in boxes.items() if b is not None}
    if not boxes:
        raise ValueError(f"video {video.name!r}: no first-frame boxes (bbox.npz) and no first-frame masks to "
                         "start the segmentation from")
    return boxes


def keep_large_components(mask: np.ndarray, keep_fraction: float) -> np.ndarray:
    """Drop 8-connected components smaller than ``keep_fraction`` x the largest one."""
    import cv2

    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if n <= 2:
        return mask.astype(bool)
    areas = stats[1:, cv2.CC_STAT_AREA]
    keep = np.flatnonzero(areas >= keep_fraction * areas.max()) + 1
    return np.isin(lab, keep)


def _grow_box(box: np.ndarray, frac: float, h: int, w: int, min_pad: float = 2.0) -> tuple[int, int, int, int]:
    """Grow ``x0,y0,x1,y1`` by ``frac`` of its size on each side (at least ``min_pad`` px), clip, round out."""
    x0, y0, x1, y1 = np.asarray(box, np.float64)
    px, py = max(frac * (x1 - x0), min_pad), max(frac * (y1 - y0), min_pad)
    return (int(max(0, np.floor(x0 - px))), int(max(0, np.floor(y0 - py))),
            int(min(w, np.ceil(x1 + px))), int(min(h, np.ceil(y1 + py))))


# ------------------------------------------------------------------------------------------------ backends
@SEGMENTERS.register("sim")
class SimSegmenter(Segmenter):
    """The masks the video carries (simulator segmentation)."""

    def segment(self, video: Video) -> dict[str, np.ndarray]:
        if not video.masks:
            raise ValueError(f"video {video.name!r} carries no masks; use segmenter.name=grabcut or sam2")
        return {k: np.asarray(m, bool) for k, m in video.masks.items()}


@SEGMENTERS.register("grabcut")
class GrabCutSegmenter(Segmenter):
    """GrabCut from the first-frame box; each later frame: track points of the previous mask, fit a similarity
    transform (RANSAC), warp the previous mask, and re-run GrabCut on the warped box initialised from the warped
    mask (probable foreground, its eroded core sure foreground, outside the box background)."""

    def __init__(self, cfg: GrabCutConfig | None = None):
        self.cfg = cfg or GrabCutConfig()
        self.tracker: Tracker = build_tracker(self.cfg.tracker)

    def segment(self, video: Video) -> dict[str, np.ndarray]:
        return {name: self.segment_object(video.rgb, box) for name, box in initial_boxes(video).items()}

    def segment_object(self, rgb: np.ndarray, box: np.ndarray) -> np.ndarray:
        """``T,H,W,3`` uint8 frames and a first-frame box -> ``T,H,W`` bool masks."""
        t_len, h, w = rgb.shape[:3]
        masks = np.zeros((t_len, h, w), bool)
        masks[0] = self._grabcut_box(rgb[0], box)
        rng = np.random.default_rng(0)
        for k in range(1, t_len):
            warped = self._warp_mask(rgb[k - 1:k + 1], masks[k - 1], rng)
            masks[k] = self._grabcut_mask(rgb[k], warped) if warped.any() else warped
        return masks

    def _grabcut_box(self, img: np.ndarray, box: np.ndarray) -> np.ndarray:
        import cv2

        h, w = img.shape[:2]
        x0, y0, x1, y1 = _grow_box(box, 0.0, h, w, min_pad=0.0)
        cx0, cy0, cx1, cy1 = _grow_box(box, self.cfg.crop_margin, h, w)
        crop = np.ascontiguousarray(img[cy0:cy1, cx0:cx1, ::-1])
        gc = np.zeros(crop.shape[:2], np.uint8)
        rect = (x0 - cx0, y0 - cy0, max(1, x1 - x0), max(1, y1 - y0))
        bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
        cv2.grabCut(crop, gc, rect, bgd, fgd, self.cfg.iterations, cv2.GC_INIT_WITH_RECT)
        return self._paste(gc, (cx0, cy0, cx1, cy1), h, w)

    def _grabcut_mask(self, img: np.ndarray, prior: np.ndarray) -> np.ndarray:
        import cv2

        h, w = img.shape[:2]
        bx0, by0, bx1, by1 = _grow_box(mask_box(prior), self.cfg.box_margin, h, w)
        cx0, cy0, cx1, cy1 = _grow_box(mask_box(prior), self.cfg.crop_margin, h, w)
        gc = np.full((cy1 - cy0, cx1 - cx0), cv2.GC_BGD, np.uint8)
        gc[by0 - cy0:by1 - cy0, bx0 - cx0:bx1 - cx0] = cv2.GC_PR_BGD
        p = prior[cy0:cy1, cx0:cx1]
        gc[p] = cv2.GC_PR_FGD
        if self.cfg.sure_fg_erode > 0:
            core = cv2.erode(p.astype(np.uint8), np.ones((3, 3), np.uint8), iterations=self.cfg.sure_fg_erode)
            gc[core.astype(bool)] = cv2.GC_FGD
        if not np.isin(gc, (cv2.GC_BGD, cv2.GC_PR_BGD)).any():
            return prior  # the object fills the frame: no background to model
        crop = np.ascontiguousarray(img[cy0:cy1, cx0:cx1, ::-1])
        bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
        cv2.grabCut(crop, gc, None, bgd, fgd, self.cfg.iterations_propagate, cv2.GC_INIT_WITH_MASK)
        out = self._paste(gc, (cx0, cy0, cx1, cy1), h, w)
        return out if out.any() else prior

    def _paste(self, gc: np.ndarray, crop: tuple[int, int, int, int], h: int, w: int) -> np.ndarray:
        import cv2

        cx0, cy0, cx1, cy1 = crop
        out = np.zeros((h, w), bool)
        out[cy0:cy1, cx0:cx1] = (gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)
        return keep_large_components(out, self.cfg.keep_fraction)

    def _warp_mask(self, pair: np.ndarray, mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Move ``mask`` of ``pair[0]`` to ``pair[1]`` with a RANSAC similarity fit to tracked points."""
        import cv2

        if not mask.any():
            return mask
        tr = self.tracker.track(pair, sample_object_points(mask, rng, self.cfg.sampling))
        if np.count_nonzero(tr.valid) < self.cfg.min_tracks:
            return mask
        A, inl = cv2.estimateAffinePartial2D(tr.points0[tr.valid], tr.points1[tr.valid], method=cv2.RANSAC,
                                             ransacReprojThreshold=2.0)
        if A is None or inl is None or int(inl.sum()) < self.cfg.min_tracks:
            return mask
        h, w = mask.shape
        warped = cv2.warpAffine(mask.astype(np.uint8), A, (w, h), flags=cv2.INTER_NEAREST,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        return warped.astype(bool)


@SEGMENTERS.register("sam2")
class SAM2Segmenter(Segmenter):
    """SAM2 video predictor prompted with the first-frame boxes (the authors' pipeline)."""

    INSTALL_HINT = "pip install git+https://github.com/facebookresearch/sam2"

    def __init__(self, cfg: SAM2Config | None = None):
        self.cfg = cfg or SAM2Config()
        build = require_package("sam2.build_sam", "segmenter 'sam2'", self.INSTALL_HINT)
        ckpt = require_checkpoint(self.cfg.checkpoint, "segmenter 'sam2'", "segmenter.sam2.checkpoint")
        import torch

        device = ("cuda" if torch.cuda.is_available() else "cpu") if self.cfg.device == "auto" else self.cfg.device
        self.predictor = build.build_sam2_video_predictor(self.cfg.model_cfg, str(ckpt), device=device)

    def segment(self, video: Video) -> dict[str, np.ndarray]:
        import cv2
        import torch

        boxes = initial_boxes(video)
        names = list(boxes)
        t_len, h, w = video.rgb.shape[:3]
        masks = {n: np.zeros((t_len, h, w), bool) for n in names}
        with tempfile.TemporaryDirectory(prefix="sam2_frames_") as tmp:
            for i, frame in enumerate(video.rgb):  # SAM2 reads a folder of <index>.jpg frames
                cv2.imwrite(str(Path(tmp) / f"{i:05d}.jpg"), frame[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
            with torch.inference_mode():
                state = self.predictor.init_state(video_path=tmp)
                for obj_id, n in enumerate(names):
                    self.predictor.add_new_points_or_box(inference_state=state, frame_idx=0, obj_id=obj_id,
                                                         box=np.asarray(boxes[n], np.float32))
                for frame_idx, obj_ids, logits in self.predictor.propagate_in_video(state):
                    for j, obj_id in enumerate(obj_ids):
                        masks[names[int(obj_id)]][frame_idx] = (logits[j] > 0.0).reshape(h, w).cpu().numpy()
        return masks
