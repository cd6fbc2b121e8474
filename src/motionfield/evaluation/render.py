"""Pictures of rollouts: the camera view with the predicted motion field overlaid, next to the sensor depth."""
from __future__ import annotations

import numpy as np

from motionfield.evaluation.config import RolloutVideoConfig
from motionfield.label.overlay import overlay_field
from motionfield.media import colorize, image_grid
from motionfield.policy.policy import PolicyOutput
from motionfield.sim.world import Observation as SimObservation

_STATUS_COLOUR = {"move": (255, 255, 255), "success": (80, 255, 80)}


def rollout_frame(obs: SimObservation, out: PolicyOutput | None, step: int, status: str,
                  cfg: RolloutVideoConfig) -> np.ndarray:
    """(H',W',3) uint8: [rgb + predicted field (colour, arrows x ``arrow_gain``) | sensor depth], upscaled by
    ``cfg.upscale``, with the step number and the controller's status written on it."""
    import cv2

    s = cfg.upscale
    rgb = _up(obs.rgb, s)
    K = obs.K.copy()
    K[:2] *= s
    K[:2, 2] += (s - 1) / 2.0  # pixel centres at integer coordinates: c' = s c + (s - 1) / 2
    if out is not None and out.mask.any():
        field = np.stack([_up(c, s) for c in out.field])
        left = overlay_field(rgb, field, _up(out.mask, s), K, alpha=cfg.alpha, arrow_step_px=cfg.arrow_step_px * s,
                             arrow_gain=cfg.arrow_gain)
    else:
        left = rgb.copy()
    valid = obs.depth > 0
    lo, hi = (np.percentile(obs.depth[valid], [2, 98]) if valid.any() else (0.0, 1.0))
    right = _up(colorize(obs.depth, lo, hi, cmap="turbo", mask=valid), s)
    frame = image_grid([[left, right]], pad=2)
    cv2.putText(frame, f"step {step} {status}", (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                _STATUS_COLOUR.get(status, (255, 180, 80)), 1, cv2.LINE_AA)
    return frame


def _up(x: np.ndarray, s: int) -> np.ndarray:
    if s == 1:
        return np.asarray(x)
    return np.repeat(np.repeat(np.asarray(x), s, axis=0), s, axis=1)
