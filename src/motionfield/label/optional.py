"""Optional heavy dependencies (CoTracker3, SAM2) behind one place with a clear install hint."""
from __future__ import annotations

import importlib
import os
from pathlib import Path
from types import ModuleType


class MissingBackendError(ValueError):
    """An optional backend's package or local checkpoint is not available (nothing is downloaded at run time)."""


def require_package(module: str, backend: str, hint: str) -> ModuleType:
    """Import ``module`` or raise :class:`MissingBackendError` naming the backend and how to install it."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as err:
        raise MissingBackendError(f"{backend}: cannot import {module!r} ({err}); install it ({hint}) "
                                  "or pick another backend") from err


def require_checkpoint(path: str | os.PathLike, backend: str, key: str) -> Path:
    """Check that a local checkpoint file exists; the error names the config key to set."""
    if not str(path):
        raise MissingBackendError(f"{backend}: no checkpoint given; set {key}=/path/to/checkpoint "
                                  "(nothing is downloaded at run time)")
    p = Path(path).expanduser()
    if not p.is_file():
        raise MissingBackendError(f"{backend}: checkpoint {p} not found (set {key}); nothing is downloaded at run time")
    return p
