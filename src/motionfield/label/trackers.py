"""Point trackers (registered, chosen by ``tracker.name``): frame t -> frame t2 correspondences of object points.

Every backend implements one pass ``_track_once(frames, points) -> (points_last, ok)``; :meth:`Tracker.track`
adds, for all of them: the forward-backward check (track back from the last frame to the first and reject points
that do not return within ``fb_threshold_px``), a photometric check (reject points whose 7x7 grey patch at the
end differs from the one at the start by more than ``max_patch_error`` grey levels on average: dense flows such
as DIS interpolate smoothly over occluded regions, so forward and backward agree there and only appearance
tells), and rejects points that leave the image. Given the clip's object masks, it can first fill every frame's
background (``tracker.background``): a window tracker at the outline otherwise averages the object's motion with
the static background's and under-states it (README, "Tracking at the outline").

Backends: ``lk`` (OpenCV pyramidal Lucas-Kanade), ``dis`` (OpenCV DIS dense optical flow sampled at the points),
``cotracker`` (CoTracker3 offline from a local checkpoint; needs the ``cotracker`` package).
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from motionfield.config import check
from motionfield.label.optional import require_checkpoint, require_package
from motionfield.label.registry import Registry
from motionfield.video.ops import map_points


@dataclass
class Tracks:
    """Correspondences of ``N`` points between frame t and frame t2.

    Attributes:
        points0: ``N,2`` float32 ``(u, v)`` pixels in frame t.
        points1: ``N,2`` float32 ``(u, v)`` pixels in frame t2.
        valid: ``N`` bool, tracked, inside the image and passed the forward-backward check.
        fb_error: ``N`` float32 forward-backward distance in pixels (0 when the check is off, inf if lost).
        patch_error: ``N`` float32 mean absolute grey-level difference of the 7x7 patches at both ends.
    """

    points0: np.ndarray
    points1: np.ndarray
    valid: np.ndarray
    fb_error: np.ndarray
    patch_error: np.ndarray

    def __len__(self) -> int:
        return int(self.points0.shape[0])

    def remap(self, K_from: np.ndarray, K_to: np.ndarray) -> "Tracks":
        """The same tracks in the pixels of another crop / resize of the camera (e.g. tracked at native
        resolution, labeled on the object crop: ``K_to = crop_resize_K(K_from, box, out_hw)``). Validity and the
        error columns (native pixels / grey levels) are kept as they are."""
        return Tracks(points0=map_points(self.points0, K_from, K_to).astype(np.float32),
                      points1=map_points(self.points1, K_from, K_to).astype(np.float32), valid=self.valid.copy(),
                      fb_error=self.fb_error.copy(), patch_error=self.patch_error.copy())


# ------------------------------------------------------------------------------------------------- configs
@dataclass
class LKConfig:
    """OpenCV ``calcOpticalFlowPyrLK`` settings (window in pixels at the tracking resolution)."""

    win_size: int = 15
    max_level: int = 2
    iterations: int = 30
    eps: float = 0.01
    min_eig_threshold: float = 1e-4

    def __post_init__(self) -> None:
        check(self.win_size >= 3 and self.win_size % 2 == 1, "tracker.lk.win_size", self.win_size, "must be odd >= 3")
        check(self.max_level >= 0, "tracker.lk.max_level", self.max_level, "must be >= 0")
        check(self.iterations >= 1, "tracker.lk.iterations", self.iterations, "must be >= 1")


DIS_PRESETS = ("ultrafast", "fast", "medium")


@dataclass
class DISConfig:
    """OpenCV DIS optical flow: a preset plus optional overrides (-1 keeps the preset's value)."""

    preset: str = "medium"
    finest_scale: int = -1
    variational_refinement_iterations: int = -1

    def __post_init__(self) -> None:
        check(self.preset in DIS_PRESETS, "tracker.dis.preset", self.preset, f"must be one of {list(DIS_PRESETS)}")


@dataclass
class CoTrackerConfig:
    """CoTracker3 (offline model) from a local checkpoint, e.g. ``scaled_offline.pth``."""

    checkpoint: str = ""
    window_len: int = 60
    device: str = "auto"

    def __post_init__(self) -> None:
        check(self.window_len >= 2, "tracker.cotracker.window_len", self.window_len, "must be >= 2")


@dataclass
class TrackerConfig:
    """Which tracker and its settings.

    Attributes:
        name: registered backend (``lk``, ``dis``, ``cotracker``).
        background: what the tracker sees outside each frame's object mask when the caller passes the masks
            (``BACKGROUNDS``): ``keep`` (the image as it is), ``mean`` (the frame's mean object colour) or
            ``inpaint`` (OpenCV Telea inpainting of the background from the object's border colours; ~0.25 s
            per 640x480 frame).
        fb_threshold_px: forward-backward tolerance in pixels; <= 0 disables the check.
        max_patch_error: photometric tolerance, mean absolute grey-level (0-255) difference of the 7x7 patches
            around the start and end points; <= 0 disables the check.
    """

    name: str = "lk"
    background: str = "keep"
    fb_threshold_px: float = 1.0
    max_patch_error: float = 20.0
    lk: LKConfig = field(default_factory=LKConfig)
    dis: DISConfig = field(default_factory=DISConfig)
    cotracker: CoTrackerConfig = field(default_factory=CoTrackerConfig)

    def __post_init__(self) -> None:
        check(self.name in TRACKERS, "tracker.name", self.name, f"must be one of {TRACKERS.names()}")
        check(self.background in BACKGROUNDS, "tracker.background", self.background,
              f"must be one of {list(BACKGROUNDS)}")


#: What a tracker sees outside the object mask (``TrackerConfig.background``).
BACKGROUNDS: tuple[str, ...] = ("keep", "mean", "inpaint")


def fill_background(frames: np.ndarray, masks: np.ndarray, mode: str) -> np.ndarray:
    """``frames`` (S,H,W,3 uint8) with the pixels outside ``masks`` (S,H,W bool) replaced (``mode`` in
    ``BACKGROUNDS``); a frame whose mask is empty is kept as it is."""
    if mode == "keep":
        return frames
    import cv2

    out = frames.copy()
    for i, (f, m) in enumerate(zip(frames, masks)):
        if not m.any():
            continue
        if mode == "mean":
            out[i][~m] = f[m].mean(axis=0).round().astype(np.uint8)
        else:
            out[i] = cv2.inpaint(np.ascontiguousarray(f), (~m).astype(np.uint8), 3, cv2.INPAINT_TELEA)
    return out


# ------------------------------------------------------------------------------------------------ backends
class Tracker(ABC):
    """Tracks points from the first to the last frame of a short clip."""

    def __init__(self, fb_threshold_px: float = 1.0, max_patch_error: float = 20.0, background: str = "keep"):
        self.fb_threshold_px = float(fb_threshold_px)
        self.max_patch_error = float(max_patch_error)
        check(background in BACKGROUNDS, "tracker.background", background, f"must be one of {list(BACKGROUNDS)}")
        self.background = background

    @abstractmethod
    def _track_once(self, frames: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One pass: ``frames`` ``S,H,W,3`` uint8, ``points`` ``N,2`` in ``frames[0]``
        -> (``N,2`` in ``frames[-1]``, ok ``N`` bool)."""

    def track(self, frames: np.ndarray, points0: np.ndarray, masks: np.ndarray | None = None) -> Tracks:
        """Track ``points0`` (``N,2`` (u, v) in ``frames[0]``) to ``frames[-1]``; ``frames`` ``S,H,W,3`` uint8, S>=2.
        ``masks`` (S,H,W bool, optional): the object in each frame; with them the background is filled as
        ``self.background`` says before tracking (without them, or with ``keep``, the frames are used as given)."""
        frames = np.asarray(frames)
        if frames.ndim != 4 or frames.shape[0] < 2 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
            raise ValueError(f"{type(self).__name__}: frames must be S,H,W,3 uint8 with S >= 2, got "
                             f"{frames.shape} {frames.dtype}")
        if masks is not None and self.background != "keep":
            masks = np.asarray(masks, bool)
            if masks.shape != frames.shape[:3]:
                raise ValueError(f"{type(self).__name__}: masks must be {frames.shape[:3]} (S,H,W), got {masks.shape}")
            frames = fill_background(frames, masks, self.background)
        p0 = np.asarray(points0, dtype=np.float32).reshape(-1, 2)
        n = p0.shape[0]
        if n == 0:
            e = np.zeros((0, 2), np.float32)
            return Tracks(e, e.copy(), np.zeros(0, bool), np.zeros(0, np.float32), np.zeros(0, np.float32))
        p1, ok = self._track_once(frames, p0)
        p1 = np.asarray(p1, np.float32).reshape(n, 2)
        ok = np.asarray(ok, bool).reshape(n) & np.isfinite(p1).all(axis=1)
        h, w = frames.shape[1:3]
        ok &= (p1[:, 0] >= 0) & (p1[:, 0] <= w - 1) & (p1[:, 1] >= 0) & (p1[:, 1] <= h - 1)
        fb = np.zeros(n, np.float32)
        if self.fb_threshold_px > 0:
            p0b, okb = self._track_once(frames[::-1], np.where(ok[:, None], p1, p0))
            fb = np.linalg.norm(np.asarray(p0b, np.float32).reshape(n, 2) - p0, axis=1).astype(np.float32)
            fb[~(ok & np.asarray(okb, bool).reshape(n))] = np.inf
            ok &= fb <= self.fb_threshold_px
        pe = patch_error(frames[0], frames[-1], p0, np.where(ok[:, None], p1, p0))
        pe[~ok] = np.inf
        if self.max_patch_error > 0:
            ok &= pe <= self.max_patch_error
        return Tracks(points0=p0, points1=p1, valid=ok, fb_error=fb, patch_error=pe)


TRACKERS: Registry[Tracker] = Registry("tracker")


def _gray(rgb: np.ndarray) -> np.ndarray:
    import cv2

    return cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)


_REMAP_ROWS = 16384  # points per cv2.remap call (its maps must have < SHRT_MAX rows)


def patch_error(rgb0: np.ndarray, rgb1: np.ndarray, points0: np.ndarray, points1: np.ndarray,
                radius: int = 3) -> np.ndarray:
    """Mean absolute grey-level difference between the ``(2r+1)^2`` patches (bilinear, edge-clamped) around
    ``points0`` in ``rgb0`` and ``points1`` in ``rgb1`` -> ``N`` float32."""
    import cv2

    off = np.arange(-radius, radius + 1, dtype=np.float32)
    ou, ov = (a.reshape(1, -1) for a in np.meshgrid(off, off))

    def patches(rgb: np.ndarray, pts: np.ndarray) -> np.ndarray:
        g = _gray(rgb).astype(np.float32)
        if len(pts) == 0:
            return np.zeros((0, ou.size), np.float32)
        # cv2.remap takes maps of fewer than SHRT_MAX rows: dense tracks at 640x480 need several calls
        chunks = np.array_split(pts, -(-len(pts) // _REMAP_ROWS))
        return np.concatenate([cv2.remap(g, (c[:, :1] + ou).astype(np.float32), (c[:, 1:] + ov).astype(np.float32),
                                         cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE) for c in chunks])

    p0 = np.asarray(points0, np.float32).reshape(-1, 2)
    p1 = np.asarray(points1, np.float32).reshape(-1, 2)
    return np.abs(patches(rgb0, p0) - patches(rgb1, p1)).mean(axis=1).astype(np.float32)


@TRACKERS.register("lk")
class LucasKanadeTracker(Tracker):
    """OpenCV pyramidal Lucas-Kanade from ``frames[0]`` directly to ``frames[-1]`` (sub-pixel)."""

    def __init__(self, cfg: LKConfig | None = None, fb_threshold_px: float = 1.0, max_patch_error: float = 20.0,
                 background: str = "keep"):
        super().__init__(fb_threshold_px, max_patch_error, background)
        self.cfg = cfg or LKConfig()

    def _track_once(self, frames: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        import cv2

        c = self.cfg
        p1, status, _err = cv2.calcOpticalFlowPyrLK(
            _gray(frames[0]), _gray(frames[-1]), points.reshape(-1, 1, 2).astype(np.float32), None,
            winSize=(c.win_size, c.win_size), maxLevel=c.max_level,
            criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, c.iterations, c.eps),
            minEigThreshold=c.min_eig_threshold)
        return p1.reshape(-1, 2), status.reshape(-1).astype(bool)


def sample_flow(flow: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Bilinearly sample a dense ``H,W,2`` flow at ``N,2`` (u, v) points (edge-clamped) -> ``N,2``."""
    import cv2

    pts = np.asarray(points, np.float32).reshape(-1, 1, 2)
    out = cv2.remap(np.ascontiguousarray(flow, dtype=np.float32), pts[..., 0], pts[..., 1], cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(-1, 2)


@TRACKERS.register("dis")
class DISTracker(Tracker):
    """OpenCV DIS dense optical flow ``frames[0] -> frames[-1]``, bilinearly sampled at the points."""

    def __init__(self, cfg: DISConfig | None = None, fb_threshold_px: float = 1.0, max_patch_error: float = 20.0,
                 background: str = "keep"):
        super().__init__(fb_threshold_px, max_patch_error, background)
        self.cfg = cfg or DISConfig()

    def dense_flow(self, rgb0: np.ndarray, rgb1: np.ndarray) -> np.ndarray:
        """Dense flow ``H,W,2`` (du, dv) pixels from ``rgb0`` to ``rgb1`` (``H,W,3`` uint8)."""
        import cv2

        preset = {"ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST, "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
                  "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM}[self.cfg.preset]
        dis = cv2.DISOpticalFlow_create(preset)
        if self.cfg.finest_scale >= 0:
            dis.setFinestScale(self.cfg.finest_scale)
        if self.cfg.variational_refinement_iterations >= 0:
            dis.setVariationalRefinementIterations(self.cfg.variational_refinement_iterations)
        return dis.calc(_gray(rgb0), _gray(rgb1), None)

    def _track_once(self, frames: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        flow = self.dense_flow(frames[0], frames[-1])
        return points + sample_flow(flow, points), np.ones(points.shape[0], bool)


@TRACKERS.register("cotracker")
class CoTrackerTracker(Tracker):
    """CoTracker3 offline over the whole clip ``frames[0..S-1]``; visibility at the last frame is part of ``ok``.

    Needs the ``cotracker`` package and a local checkpoint (``tracker.cotracker.checkpoint``).
    """

    INSTALL_HINT = "pip install git+https://github.com/facebookresearch/co-tracker"

    def __init__(self, cfg: CoTrackerConfig | None = None, fb_threshold_px: float = 1.0, max_patch_error: float = 20.0,
                 background: str = "keep"):
        super().__init__(fb_threshold_px, max_patch_error, background)
        self.cfg = cfg or CoTrackerConfig()
        predictor = require_package("cotracker.predictor", "tracker 'cotracker'", self.INSTALL_HINT)
        ckpt = require_checkpoint(self.cfg.checkpoint, "tracker 'cotracker'", "tracker.cotracker.checkpoint")
        import torch

        self.device = torch.device(("cuda" if torch.cuda.is_available() else "cpu")
                                   if self.cfg.device == "auto" else self.cfg.device)
        self.model = predictor.CoTrackerPredictor(checkpoint=str(ckpt), offline=True,
                                                  window_len=self.cfg.window_len).to(self.device).eval()

    def _track_once(self, frames: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        import torch

        video = torch.from_numpy(np.ascontiguousarray(frames)).permute(0, 3, 1, 2)[None].float().to(self.device)
        q = np.concatenate([np.zeros((points.shape[0], 1), np.float32), points], axis=1)  # (t=0, u, v)
        with torch.no_grad():
            tracks, vis = self.model(video, queries=torch.from_numpy(q)[None].to(self.device))
        p1 = tracks[0, -1].detach().cpu().numpy().astype(np.float32)
        ok = vis[0, -1].detach().cpu().numpy().reshape(-1)
        return p1, (ok > 0.5) if ok.dtype != bool else ok


def build_tracker(cfg: TrackerConfig) -> Tracker:
    """The configured tracker (its own sub-config is ``cfg.<name>``)."""
    return TRACKERS.get(cfg.name)(getattr(cfg, cfg.name), fb_threshold_px=cfg.fb_threshold_px,
                                  max_patch_error=cfg.max_patch_error, background=cfg.background)
