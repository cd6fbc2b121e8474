"""Success-rate statistics, and the format version of the evaluation metrics files (``evaluate`` writes them,
``report`` reads them)."""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

EVAL_FORMAT_VERSION = 1


def wilson_interval(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval (low, high) of a binomial success rate ``successes / trials``.

    ``confidence`` is two-sided (0.95 -> z = 1.95996). Unlike the normal approximation it stays inside [0, 1]
    and is not degenerate at 0 / n or n / n successes. ``trials == 0`` gives (0, 1) (nothing is known).
    """
    if trials < 0 or not 0 <= successes <= max(trials, 0):
        raise ValueError(f"wilson_interval: need 0 <= successes <= trials, got {successes} of {trials}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"wilson_interval: confidence must be in (0, 1), got {confidence}")
    if trials == 0:
        return 0.0, 1.0
    z = _z(confidence)
    n, p = float(trials), successes / float(trials)
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def _z(confidence: float) -> float:
    """Two-sided standard-normal quantile: z with P(|N(0,1)| < z) = confidence."""
    from statistics import NormalDist

    return float(NormalDist().inv_cdf(0.5 + confidence / 2.0))


def reduction_interval(est: Sequence[float], direct: Sequence[float], groups: Sequence[str], resamples: int,
                       seed: int, confidence: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap interval (low, high) of ``1 - mean(est) / mean(direct)`` over paired errors.

    ``est[i]`` and ``direct[i]`` are the two methods' errors on the same item, ``groups[i]`` the cluster it
    belongs to (a video): whole clusters are resampled with replacement (``scipy.stats.bootstrap``, paired), since
    the items of one cluster are not independent. NaNs with fewer than two clusters.
    """
    from scipy.stats import bootstrap

    e, d, g = np.asarray(est, np.float64), np.asarray(direct, np.float64), np.asarray(groups)
    if not (e.shape == d.shape == g.shape) or e.ndim != 1:
        raise ValueError(f"reduction_interval: est, direct and groups must be 1-D of one length, got "
                         f"{e.shape}, {d.shape}, {g.shape}")
    names, idx = np.unique(g, return_inverse=True)
    if len(names) < 2 or resamples < 1:
        return float("nan"), float("nan")
    e_sum = np.bincount(idx, weights=e, minlength=len(names))  # the same items per cluster for both methods,
    d_sum = np.bincount(idx, weights=d, minlength=len(names))  # so a ratio of sums is the ratio of means

    def stat(a: np.ndarray, b: np.ndarray, axis: int = -1) -> np.ndarray:
        return 1.0 - a.sum(axis=axis) / b.sum(axis=axis)

    res = bootstrap((e_sum, d_sum), stat, paired=True, vectorized=True, n_resamples=int(resamples),
                    confidence_level=confidence, method="percentile", random_state=np.random.default_rng(seed))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)
