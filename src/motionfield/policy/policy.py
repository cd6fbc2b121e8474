"""The trained policy as the evaluation uses it: ``Policy.load(checkpoint).predict(observation)``.

``predict`` takes one segmented RGBD observation at any resolution and returns the motion field at that
resolution on the object's mask, whatever the head (the checkpoint says which). Inside: frame and resize to the
policy's view (K updated), run the head (the diffusion head samples with a seeded generator, so the output is a
deterministic function of the observation and ``seed``), map the field back to the observation's pixels.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException
from scipy import ndimage

from motionfield.config import ConfigError
from motionfield.policy.config import PolicyConfig
from motionfield.policy.data import (Normalizer, camera_up, crop_observation, intrinsics_channels, make_batch,
                                    view_box)
from motionfield.policy.model import PolicyModel
from motionfield.train_utils import CheckpointFileError, load_checkpoint, resolve_device

CHECKPOINT_FORMAT = "motionfield.policy"
CHECKPOINT_VERSION = 1
CHECKPOINT_NAME = "policy.pt"


class PolicyInputError(ValueError):
    """An observation the policy cannot act on (wrong shapes, empty object mask)."""


@dataclass
class Observation:
    """One camera frame, segmented.

    rgb: H,W,3 uint8. depth: H,W float32 metres (0 = no measurement). mask_object: H,W bool, the manipulated
    object. mask_target: H,W bool, the task's target (all False when the task has none). K: 3,3 intrinsics.
    T_bc: 4,4 camera pose in the robot base (world, z up) frame; None = unknown. Only a rigid policy with
    ``policy.rigid.vertical_unit_deg`` or ``policy.rigid.tilt: false`` uses it (to know which way is up), and needs
    it.
    """

    rgb: np.ndarray
    depth: np.ndarray
    mask_object: np.ndarray
    mask_target: np.ndarray
    K: np.ndarray
    T_bc: np.ndarray | None = None

    def validate(self) -> None:
        if np.ndim(self.depth) != 2:
            raise PolicyInputError(f"observation depth must be (H, W), got {np.shape(self.depth)}")
        H, W = np.shape(self.depth)
        shapes = {"rgb": (H, W, 3), "mask_object": (H, W), "mask_target": (H, W), "K": (3, 3)}
        if self.T_bc is not None:
            shapes["T_bc"] = (4, 4)
        for name, shape in shapes.items():
            if np.shape(getattr(self, name)) != shape:
                raise PolicyInputError(f"observation {name} has shape {np.shape(getattr(self, name))}, "
                                       f"expected {shape}")
        if self.T_bc is not None and not (np.isfinite(self.T_bc).all() and np.allclose(self.T_bc[3], [0, 0, 0, 1])):
            raise PolicyInputError(f"observation T_bc must be a finite rigid transform, got {np.asarray(self.T_bc)}")
        if not np.any(self.mask_object):
            raise PolicyInputError("observation mask_object is empty: the object is not visible")


@dataclass
class PolicyOutput:
    """field: 4,H,W float32 [Z, dX, dY, dZ] metres (camera frame of the observation), 0 off ``mask``.
    mask: H,W bool, the observation's object mask (where the field is defined)."""

    field: np.ndarray
    mask: np.ndarray


def field_to_image(field: np.ndarray, mask_small: np.ndarray, box: tuple[int, int, int, int],
                   mask_full: np.ndarray) -> np.ndarray:
    """A field (4,h,w) defined on ``mask_small`` (h,w) of the view ``box`` -> (4,H,W) on ``mask_full`` (H,W).

    Off-mask view pixels first take the nearest on-mask value (so edges do not blend with zeros); each image
    pixel then samples the view bilinearly at its position in the view (the mapping of ``crop_resize``)."""
    H, W = mask_full.shape
    h, w = mask_small.shape
    x0, y0, x1, y1 = box
    if not mask_small.all():
        idx = ndimage.distance_transform_edt(~mask_small, return_distances=False, return_indices=True)
        field = field[:, idx[0], idx[1]]
    mu = ((np.arange(W, dtype=np.float32) - x0 + 0.5) * (w / (x1 - x0)) - 0.5)[None, :].repeat(H, axis=0)
    mv = ((np.arange(H, dtype=np.float32) - y0 + 0.5) * (h / (y1 - y0)) - 0.5)[:, None].repeat(W, axis=1)
    out = cv2.remap(np.ascontiguousarray(field.transpose(1, 2, 0), dtype=np.float32), mu, mv, cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE)
    return (out.transpose(2, 0, 1) * mask_full[None]).astype(np.float32)


class Policy:
    """A trained motion-field policy (EMA weights) on a device."""

    def __init__(self, model: PolicyModel, meta: dict[str, Any] | None = None):
        self.model = model.eval()
        self.cfg: PolicyConfig = model.cfg
        self.norm: Normalizer = model.norm
        self.meta = dict(meta or {})
        self._imaps: dict[bytes, np.ndarray] = {}

    @property
    def hw(self) -> tuple[int, int]:
        return self.cfg.height, self.cfg.width

    @property
    def horizon_frames(self) -> int:
        """Frames ahead the predicted motion reaches (``policy.horizon`` x the labels' stride; 1 for checkpoints
        that do not say)."""
        return int(self.meta.get("horizon_frames", 1))

    @classmethod
    def load(cls, path: str | os.PathLike, device: str = "cpu") -> "Policy":
        """The policy of a checkpoint written by ``train_policy`` (a ``policy.pt`` or its folder)."""
        path = Path(path)
        if path.is_dir():
            path = path / CHECKPOINT_NAME
        ckpt = load_checkpoint(path, CHECKPOINT_FORMAT, CHECKPOINT_VERSION, "cpu", what="policy checkpoint")
        cfg = policy_config_from_dict(ckpt["policy_config"], path)
        model = PolicyModel(cfg, Normalizer.from_dict(ckpt["normalizer"]))
        try:
            model.load_state_dict(ckpt["model"])
        except (RuntimeError, KeyError) as err:
            raise CheckpointFileError(f"{path}: weights do not fit the model of its own config "
                                      f"({str(err).splitlines()[0]})") from None
        return cls(model.to(resolve_device(device)), ckpt.get("meta"))

    def _imap(self, K: np.ndarray) -> np.ndarray:
        """Intrinsics map (1,C,h,w) of a view's K (cached: a full-frame view's K never changes)."""
        key = np.asarray(K, np.float64).tobytes()
        if key not in self._imaps:
            if len(self._imaps) > 64:
                self._imaps.clear()
            self._imaps[key] = intrinsics_channels(K, self.hw, self.cfg.intrinsics_map, self.norm.f_ref)
        return self._imaps[key]

    @torch.inference_mode()
    def predict(self, obs: Observation, seed: int = 0) -> PolicyOutput:
        """Motion field of one observation at its own resolution (see :class:`PolicyOutput`)."""
        obs.validate()
        r = self.cfg.rigid
        if obs.T_bc is None and self.cfg.output == "rigid" and (r.vertical_unit_deg > 0 or not r.tilt):
            raise PolicyInputError("this policy turns about the world's vertical (policy.rigid.vertical_unit_deg="
                                   f"{r.vertical_unit_deg}, tilt={r.tilt}): the observation needs the camera pose T_bc")
        mask = np.asarray(obs.mask_object, bool)
        box = view_box(self.cfg, mask, obs.mask_target)
        small = crop_observation(obs.rgb, obs.depth, mask, obs.mask_target, obs.K, box, self.hw)
        if not small["mask_object"].any():
            raise PolicyInputError(f"object mask ({int(mask.sum())} px) vanishes in the policy's view "
                                   f"{self.hw} of box {box}")
        batch = make_batch(small["rgb"][None], small["depth"][None], small["mask_object"][None],
                           small["mask_target"][None], self._imap(small["K"]), small["K"][None],
                           camera_up(obs.T_bc)).to(self.model.device)
        g = torch.Generator().manual_seed(int(seed))
        f = self.model.predict(batch, g)[0].float().cpu().numpy()
        return PolicyOutput(field=field_to_image(f, small["mask_object"], box, mask), mask=mask.copy())


def policy_config_from_dict(d: dict, path: str | os.PathLike = "<dict>") -> PolicyConfig:
    """Typed ``PolicyConfig`` of a plain dict (e.g. from a checkpoint); CheckpointFileError if incompatible.
    A config written before ``policy.output`` existed is the whole-field output (what those checkpoints hold)."""
    d = {**d, "output": d.get("output", "field")}
    try:
        return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(PolicyConfig), d))
    except (ConfigError, OmegaConfBaseException) as err:
        raise CheckpointFileError(f"{path}: written with a policy config this code cannot use "
                                  f"({str(err).splitlines()[0]})") from None


def checkpoint_dict(model: PolicyModel, ema_state: dict[str, Any], config: dict[str, Any],
                    meta: dict[str, Any]) -> dict[str, Any]:
    """What ``policy.pt`` holds: format tags, the effective policy config, the whole resolved config, the
    normalisation, the EMA weights and provenance (task, labeler, videos, steps)."""
    from motionfield.config import to_dict

    return {"format": CHECKPOINT_FORMAT, "format_version": CHECKPOINT_VERSION,
            "policy_config": to_dict(model.cfg), "config": config, "normalizer": model.norm.to_dict(),
            "model": ema_state, "meta": meta}
