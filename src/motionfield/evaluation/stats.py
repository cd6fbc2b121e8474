"""Success-rate statistics, and the format version of the evaluation metrics files (``evaluate`` writes them,
``report`` reads them)."""
from __future__ import annotations

import math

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
