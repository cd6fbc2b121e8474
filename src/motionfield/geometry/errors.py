"""Error type and input checks shared by the geometry functions."""
from __future__ import annotations

import numpy as np


class GeometryError(ValueError):
    """Invalid or degenerate geometric input (bad shape, non-finite values, degenerate point sets)."""


def as_float_array(name: str, x, last_dim: int | None = None, min_ndim: int = 1,
                   check_finite: bool = True) -> np.ndarray:
    """`x` as a float64 array, checking its trailing dimension and (unless check_finite=False) that every value
    is finite. Raises GeometryError naming `name` and the problem.
    """
    a = np.asarray(x, dtype=np.float64)
    if a.ndim < min_ndim or (last_dim is not None and a.shape[-1] != last_dim):
        want = f"(..., {last_dim})" if last_dim is not None else f">= {min_ndim} dims"
        raise GeometryError(f"{name}: expected shape {want}, got {a.shape}")
    if check_finite and not np.isfinite(a).all():
        raise GeometryError(f"{name}: contains NaN or inf ({int((~np.isfinite(a)).sum())} values)")
    return a


def check_matrix(name: str, x, rows: int, cols: int) -> np.ndarray:
    """`x` as a float64 array of shape (..., rows, cols) (no finiteness check)."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim < 2 or a.shape[-2:] != (rows, cols):
        raise GeometryError(f"{name}: expected shape (..., {rows}, {cols}), got {a.shape}")
    return a
