"""Phase II: the motion-field policy (Gaussian or DDIM diffusion head over the estimator's dual-head U-Net).

Use: ``Policy.load("models/policy/<task>/<labeler>/<head>").predict(Observation(...)) -> PolicyOutput``.
Submodules: ``config`` (group ``policy``), ``data`` (frames, split, normalisation, augmentation), ``model``
(heads), ``train`` (the loop), ``pipeline`` (the ``train_policy`` stage), ``policy`` (inference).
Attributes are imported lazily so that loading the config does not import torch.
"""
from __future__ import annotations

from typing import Any

_LAZY = {"Policy", "Observation", "PolicyOutput", "PolicyInputError"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        from motionfield.policy import policy

        return getattr(policy, name)
    raise AttributeError(f"module 'motionfield.policy' has no attribute {name!r}")


__all__ = sorted(_LAZY)
