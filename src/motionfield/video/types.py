"""The one typed video object every reader yields and every consumer takes."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class Video:
    """An RGBD video from a fixed camera.

    Attributes:
        rgb: ``T,H,W,3`` uint8.
        depth: ``T,H,W`` float32 metres, 0 = no measurement (what the sensor saw).
        K: ``3,3`` float64 pinhole intrinsics (OpenCV convention, pixel centres at integers).
        fps: frames per second.
        name: identifier (folder or file stem).
        masks: object name -> ``T,H,W`` bool masks of the task-relevant objects (optional).
        boxes: ``N,4`` float first-frame boxes ``x0, y0, x1, y1`` in pixels (optional, authors' format).
        poses: object name -> ``T,4,4`` float64 ground-truth pose ``T_co`` (object in camera frame), optional.
        depth_clean: ``T,H,W`` float32 noiseless depth from the simulator (optional, oracle / evaluation).
        T_bc: ``4,4`` camera pose in the robot base frame (optional).
        meta: free-form JSON-serialisable metadata (task, seed, episode, ...).
    """

    rgb: np.ndarray
    depth: np.ndarray
    K: np.ndarray
    fps: float
    name: str = "video"
    masks: dict[str, np.ndarray] = field(default_factory=dict)
    boxes: np.ndarray | None = None
    poses: dict[str, np.ndarray] = field(default_factory=dict)
    depth_clean: np.ndarray | None = None
    T_bc: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return int(self.rgb.shape[0])

    @property
    def hw(self) -> tuple[int, int]:
        return int(self.rgb.shape[1]), int(self.rgb.shape[2])

    def __post_init__(self) -> None:
        if self.rgb.ndim != 4 or self.rgb.shape[-1] != 3:
            raise ValueError(f"video {self.name!r}: rgb must be T,H,W,3, got {self.rgb.shape}")
        if self.depth.shape != self.rgb.shape[:3]:
            raise ValueError(
                f"video {self.name!r}: depth shape {self.depth.shape} does not match rgb {self.rgb.shape[:3]}"
            )
        if np.asarray(self.K).shape != (3, 3):
            raise ValueError(f"video {self.name!r}: K must be 3x3, got {np.asarray(self.K).shape}")
        for k, m in self.masks.items():
            if m.shape != self.rgb.shape[:3]:
                raise ValueError(f"video {self.name!r}: mask {k!r} shape {m.shape} != {self.rgb.shape[:3]}")
