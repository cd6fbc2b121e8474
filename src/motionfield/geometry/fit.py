"""Rigid fits between corresponding 3D point sets: weighted Kabsch and vectorised RANSAC + Kabsch.

All fits return ``T`` (4, 4) float64 with ``Q ~= R P + t`` (T maps the frame of P to the frame of Q), metres.
Degenerate input (fewer than 3 points, collinear or coincident points, NaN / inf, mismatched shapes) raises
``GeometryError`` (a ValueError) instead of returning a meaningless transform.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motionfield.geometry.errors import GeometryError, as_float_array
from motionfield.geometry.se3 import make_T

# A fit is degenerate when the second singular value of the weighted cross-covariance is below this fraction
# of the first (the points are collinear to ~1e-5 of their extent, or coincident): rotation is undetermined.
DEGENERACY_TOL = 1e-10
# Scoring on all points: up to this many hypotheses get one residual pass each, more are scored through
# moment features in chunks of _MOMENT_CHUNK points. Temporaries stay small on purpose: large short-lived
# arrays make glibc return memory to the OS and fault it back in on every call (measured: ~40% of the time).
_DIRECT_SCORE_MAX = 4
_MOMENT_CHUNK = 256
_NEG_EYE = -np.eye(3)
# A minimal sample is degenerate when its triangle's height is below this fraction of its first edge.
_MINIMAL_TOL = 1e-6


@dataclass(frozen=True)
class FitResult:
    """Result of ``ransac_kabsch``.

    T: (4, 4) float64, maps P to Q. inliers: (N,) bool, residual ``||T P - Q|| < threshold``.
    n_inliers: inliers.sum(). rmse: root mean squared residual over the inliers, metres.
    """

    T: np.ndarray
    inliers: np.ndarray
    n_inliers: int
    rmse: float


def _kabsch_batch(P: np.ndarray, Q: np.ndarray, w: np.ndarray | None):
    """Batched weighted Kabsch on (..., N, 3) point sets, weights (..., N) or None (no checks).

    Returns R (..., 3, 3), t (..., 3), ok (...) bool (False where the configuration is degenerate).
    """
    if w is None:
        cp, cq = P.mean(axis=-2), Q.mean(axis=-2)
        Pc = P - cp[..., None, :]
        Qc = Q - cq[..., None, :]
    else:
        wn = w / w.sum(axis=-1, keepdims=True)
        cp = np.einsum("...n,...ni->...i", wn, P)
        cq = np.einsum("...n,...ni->...i", wn, Q)
        Pc = (P - cp[..., None, :]) * wn[..., None]
        Qc = Q - cq[..., None, :]
    H = np.swapaxes(Pc, -1, -2) @ Qc  # sum_n w_n p_n q_n^T, (..., 3, 3)
    return _rotation_from_cov(H, cp, cq)


def _rotation_from_cov(H: np.ndarray, cp: np.ndarray, cq: np.ndarray):
    """Proper rotation maximising tr(R H) (H = sum p q^T of centred points) and the matching translation."""
    U, S, Vt = np.linalg.svd(H)
    d = np.linalg.det(U @ Vt)  # = det(V U^T) = +-1; -1: the best orthogonal map is a reflection
    Vt[..., 2, :] *= np.sign(d)[..., None]
    R = (U @ Vt).swapaxes(-1, -2)  # V diag(1, 1, sign d) U^T
    t = cq - (R @ cp[..., None])[..., 0]
    ok = S[..., 1] > DEGENERACY_TOL * S[..., 0]
    return R, t, ok


def _check_pair(P, Q, weights=None, check_finite: bool = True):
    """P, Q as float64 (..., N, 3) arrays of the same shape with N >= 3, and checked weights (..., N) or None."""
    P = as_float_array("P", P, last_dim=3, min_ndim=2, check_finite=check_finite)
    Q = as_float_array("Q", Q, last_dim=3, min_ndim=2, check_finite=check_finite)
    if P.shape != Q.shape:
        raise GeometryError(f"P {P.shape} and Q {Q.shape} must have the same shape (..., N, 3)")
    if P.shape[-2] < 3:
        raise GeometryError(f"need at least 3 corresponding points, got {P.shape[-2]}")
    if weights is not None:
        weights = as_float_array("weights", weights)
        if weights.shape != P.shape[:-1]:
            raise GeometryError(f"weights {weights.shape} must have shape {P.shape[:-1]} (one per point)")
        if np.any(weights < 0):
            raise GeometryError("weights must be >= 0")
        if np.any(np.count_nonzero(weights, axis=-1) < 3):
            raise GeometryError("need at least 3 points with positive weight")
    return P, Q, weights


def kabsch(P, Q, weights=None) -> np.ndarray:
    """Least-squares rigid transform T (..., 4, 4) with ``Q ~= R P + t`` (Kabsch / Umeyama without scale).

    P, Q: (..., N, 3) corresponding points (metres), N >= 3. weights: optional (..., N) >= 0 per point,
    minimising sum_n w_n ||R p_n + t - q_n||^2. Always a proper rotation (det R = +1; reflections handled).
    Raises GeometryError on NaN / inf, mismatched shapes, N < 3, or collinear / coincident points.
    """
    P, Q, weights = _check_pair(P, Q, weights)
    R, t, ok = _kabsch_batch(P, Q, weights)
    if not np.all(ok):
        raise GeometryError(
            f"kabsch: degenerate point configuration in {int(np.size(ok) - np.count_nonzero(ok))} of "
            f"{np.size(ok)} sets (collinear or coincident points): the rotation is undetermined"
        )
    return make_T(R, t)


# ---------------------------------------------------------------------------------------------- RANSAC


def _sample_triplets(rng: np.random.Generator, n: int, iters: int) -> np.ndarray:
    """(iters, 3) indices of 3 distinct points each, uniform over all unordered triplets."""
    r = (rng.random((iters, 3)) * np.array([n, n - 1, n - 2], dtype=np.float64)).astype(np.intp)
    r[:, 1] += r[:, 1] >= r[:, 0]  # skip the first index
    lo, hi = np.minimum(r[:, 0], r[:, 1]), np.maximum(r[:, 0], r[:, 1])
    r[:, 2] += r[:, 2] >= lo  # skip both, in increasing order
    r[:, 2] += r[:, 2] >= hi
    return r


_ROLL1, _ROLL2 = np.array([1, 2, 0]), np.array([2, 0, 1])


def _plane_frames(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal frames of triangles X (h, 3, 3) (triangle, vertex, xyz).

    Returns F (h, 3, 3) with columns [a, b, n]: a along edge 0->1, b in the plane (Gram-Schmidt of edge 0->2),
    n = a x b; and ok (h,): False for (near-)collinear or coincident vertices.
    """
    F = np.empty(X.shape)
    a, b = F[:, :, 0], F[:, :, 1]
    e = X[:, 1] - X[:, 0]
    f = X[:, 2] - X[:, 0]
    le = np.sqrt(np.add.reduce(e * e, axis=1))
    np.divide(e, le[:, None], out=a)
    np.subtract(f, np.add.reduce(f * a, axis=1)[:, None] * a, out=b)
    lb = np.sqrt(np.add.reduce(b * b, axis=1))
    b /= lb[:, None]
    np.subtract(a[:, _ROLL1] * b[:, _ROLL2], a[:, _ROLL2] * b[:, _ROLL1], out=F[:, :, 2])
    return F, lb > _MINIMAL_TOL * le


def _kabsch_triplets(P3: np.ndarray, Q3: np.ndarray, mp: np.ndarray, mq: np.ndarray):
    """Kabsch on minimal samples P3, Q3 (h, 3, 3) (sample, point, xyz), in the frames centred at mp / mq (3,).

    Closed form, exact for 3 points: both triangles are planar, so the optimal rotation maps plane frame Fp to
    plane frame Fq composed with the 2D orthogonal Procrustes solution O of the in-plane coordinates (a rotation,
    or a reflection combined with flipping the normal when det(G) < 0 -- the same case analysis as Kabsch's
    sign(det(V U^T))): R = Fq O3 Fp^T. Equal to the SVD solution of ``_kabsch_batch`` to ~1e-12 (tested) and
    about twice as fast as np.linalg.svd on (h, 3, 3). Returns R (h, 3, 3), t (h, 3), ok (h,).
    """
    h = P3.shape[0]
    with np.errstate(divide="ignore", invalid="ignore"):  # degenerate samples give nan, flagged in ok
        X = np.concatenate((P3, Q3))  # both sides at once: (2h, 3, 3)
        c = np.add.reduce(X, axis=1) * (1.0 / 3.0)
        F, ok = _plane_frames(X)
        xy = (X - c[:, None]) @ F[:, :, :2]  # in-plane coordinates (2h, 3, 2)
        G = xy[:h].swapaxes(1, 2) @ xy[h:]  # sum_k x_k y_k^T, (h, 2, 2); maximise tr(O G) over orthogonal O
        g00, g01, g10, g11 = G[:, 0, 0], G[:, 0, 1], G[:, 1, 0], G[:, 1, 1]
        sg = np.where(g00 * g11 - g01 * g10 < 0, -1.0, 1.0)  # -1: the best in-plane map is a reflection
        co, si = g00 + sg * g11, g01 - sg * g10
        r = np.hypot(co, si)
        co, si = co / r, si / r
        O = np.zeros((h, 3, 3))
        O[:, 0, 0], O[:, 0, 1], O[:, 1, 0], O[:, 1, 1], O[:, 2, 2] = co, -sg * si, si, sg * co, sg
        R = F[h:] @ O @ F[:h].swapaxes(1, 2)
        t = (c[h:] - mq) - (R @ (c[:h] - mp)[:, :, None])[:, :, 0]
    return R, t, ok[:h] & ok[h:] & (r > 0)


class _CentredPairs:
    """Corresponding points, centred and stored coordinate-major as Z (7, N) = [p (3); 1; q (3)] per column.

    Centring (by the means of all points) keeps the fit exact and the sums of products well conditioned; the
    layout turns every per-point operation into one contiguous pass or one small matrix product.
    """

    def __init__(self, P: np.ndarray, Q: np.ndarray):
        n = P.shape[0]
        w = np.full(n, 1.0 / n)
        self.mp, self.mq = w @ P, w @ Q  # means (NaN / inf anywhere propagate here)
        self.Z = np.empty((7, n))
        np.subtract(P.T, self.mp[:, None], out=self.Z[:3])
        self.Z[3] = 1.0
        np.subtract(Q.T, self.mq[:, None], out=self.Z[4:])

    def sq_residuals(self, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        """||R_h p + t_h - q||^2 for hypotheses R (h, 3, 3), t (h, 3) (centred frame) at every point -> (h, N).

        One (3h, 7) @ (7, N) product ``[R | t | -I] @ Z`` gives the residual vectors.
        """
        h = R.shape[0]
        A = np.empty((h, 3, 7))
        A[:, :, :3] = R
        A[:, :, 3] = t
        A[:, :, 4:] = _NEG_EYE
        Y = (A.reshape(3 * h, 7) @ self.Z).reshape(h, 3, -1)
        Y *= Y
        return np.add.reduce(Y, axis=1)

    def refit(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """Weighted Kabsch (centred frame), weights w (N,) >= 0 (float or bool) -> R (3, 3), t (3,), ok."""
        M = (self.Z[:4] * w) @ self.Z.T  # rows: sum w p_i [p, 1, q], sum w [p, 1, q]
        cp, cq = M[3, :3] / M[3, 3], M[3, 4:] / M[3, 3]
        H = M[:3, 4:] - M[3, :3, None] * cq  # sum_n w_n (p_n - cp)(q_n - cq)^T
        R, t, ok = _rotation_from_cov(H, cp, cq)
        return R, t, bool(ok)

    def to_input_frame(self, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        """T (4, 4) in the input frames of a fit (R, t) between the centred sets."""
        T = np.zeros((4, 4))
        T[:3, :3] = R
        T[:3, 3] = self.mq + t - R @ self.mp
        T[3, 3] = 1.0
        return T


def _residual_coeffs(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """c (h, 16) with ``||R p + t - q||^2 = |p|^2 + |q|^2 + c @ phi`` for the moment features
    phi = [p_i q_j (9, i-major), p (3), 1, q (3)] of a point pair; R (h, 3, 3), t (h, 3)."""
    h = R.shape[0]
    c = np.empty((h, 16))
    c[:, :9] = -2.0 * R.swapaxes(1, 2).reshape(h, 9)  # -2 q^T R p
    c[:, 9:12] = 2.0 * (t[:, None, :] @ R)[:, 0]  # 2 (R^T t) . p
    c[:, 12] = np.add.reduce(t * t, axis=1)  # |t|^2
    c[:, 13:] = -2.0 * t  # -2 t . q
    return c


def _moment_sq_residuals(c: np.ndarray, Zs: np.ndarray) -> np.ndarray:
    """Squared residuals (h, m) of the hypotheses with coefficients c (h, 16) at the columns Zs (7, m) of Z.

    One (h, 16) @ (16, m) product: cheaper than residual vectors when there are many hypotheses.
    """
    m = Zs.shape[1]
    phi = np.empty((16, m))
    np.multiply(Zs[:3, None, :], Zs[None, 4:, :], out=phi[:9].reshape(3, 3, m))
    phi[9:] = Zs  # p, 1, q
    r2 = c @ phi
    r2 += np.add.reduce(Zs * Zs, axis=0) - 1.0  # |p|^2 + |q|^2 (minus the 1 row of Zs)
    return r2


def _msac_cost(r2: np.ndarray, thr2: float) -> np.ndarray:
    """Truncated-quadratic (MSAC) cost per hypothesis, r2 (h, m) -> (h,): lower is better.

    Clips r2 IN PLACE at thr2 (no temporary); ``r2 < thr2`` and the values below thr2 are unchanged.
    """
    return np.add.reduce(np.minimum(r2, thr2, out=r2), axis=-1)


def _msac_costs(pairs: _CentredPairs, R, t, thr2: float, cols=None) -> np.ndarray:
    """MSAC cost (h,) of hypotheses R (h, 3, 3), t (h, 3) over the points `cols` (index array) or all points."""
    c = _residual_coeffs(R, t)
    if cols is not None:
        return _msac_cost(_moment_sq_residuals(c, pairs.Z[:, cols]), thr2)
    n = pairs.Z.shape[1]
    return sum(_msac_cost(_moment_sq_residuals(c, pairs.Z[:, s:s + _MOMENT_CHUNK]), thr2)
               for s in range(0, n, _MOMENT_CHUNK))


def _best_hypothesis(pairs: _CentredPairs, R, t, rng, thr2: float, score_points: int, rescore_top: int):
    """Preemptive MSAC selection: rank hypotheses on a random point subset, rescore the best on all points.

    Returns R (3, 3), t (3,) of the winner and its squared residuals r2 (N,) (clipped at thr2).
    """
    n = pairs.Z.shape[1]
    if 0 < score_points < n and R.shape[0] > rescore_top:
        keep = np.argsort(_msac_costs(pairs, R, t, thr2, rng.integers(0, n, size=score_points)), kind="stable")
        R, t = R[keep[:rescore_top]], t[keep[:rescore_top]]
    if R.shape[0] > _DIRECT_SCORE_MAX:  # many hypotheses on all points: moment features, chunked over points
        best = int(np.argmin(_msac_costs(pairs, R, t, thr2)))
        return R[best], t[best], pairs.sq_residuals(R[best:best + 1], t[best:best + 1])[0]
    best_cost, best, best_r2 = np.inf, 0, None
    for i in range(R.shape[0]):  # few: one residual pass each, keeping the winner's residuals
        r2 = pairs.sq_residuals(R[i:i + 1], t[i:i + 1])
        cost = _msac_cost(r2, thr2)[0]
        if best_r2 is None or cost < best_cost:
            best_cost, best, best_r2 = cost, i, r2[0]
    return R[best], t[best], best_r2


def _refine(pairs: _CentredPairs, R, t, r2, thr2: float, weights, rounds: int):
    """Refit (weighted) Kabsch on the inliers until the inlier set is stable (at most `rounds` refits).

    Returns R, t, r2 (N,) and inliers (N,) bool, mutually consistent.
    """
    inliers = r2 < thr2
    for _ in range(rounds):
        w = inliers if weights is None else inliers * weights
        if np.count_nonzero(w) < 3:
            break
        R, t, ok = pairs.refit(w)
        if not ok:
            raise GeometryError("ransac_kabsch: the inliers are degenerate (collinear or coincident points)")
        r2 = pairs.sq_residuals(R[None], t[None])[0]
        new_inliers = r2 < thr2
        if not np.any(new_inliers != inliers):
            break
        inliers = new_inliers
    return R, t, r2, inliers


def ransac_kabsch(P, Q, *, iters: int = 64, threshold: float = 0.005, rng=None, min_inliers: int = 3,
                  refit: bool = True, weights=None, score_points: int = 256, rescore_top: int = 2,
                  refit_rounds: int = 3) -> FitResult:
    """Robust rigid fit ``Q ~= R P + t`` by RANSAC over 3-point Kabsch hypotheses, then an inlier refit.

    P, Q: (N, 3) corresponding points (metres), N >= 3. threshold: inlier residual (metres).
    rng: None (seed 0), int seed or np.random.Generator; the result is deterministic given the seed.
    Algorithm (vectorised over hypotheses): `iters` minimal 3-point samples drawn at once and solved together by
    batched Kabsch (a closed form, exact for 3 points and equal to the batched-SVD solution, ~2x faster); all
    hypotheses are scored (MSAC, truncated quadratic) with one batched product on a random subset of
    `score_points` points (preemptive scoring; all points when N <= score_points, 0 means all), the best
    `rescore_top` are rescored on all points, and the winner's inliers are refit by Kabsch (SVD), weighted by
    `weights` (N,) >= 0 if given, up to `refit_rounds` times until the inlier set is stable. refit=False
    returns the best minimal hypothesis. Raises GeometryError on bad input, when every sample is degenerate
    (e.g. collinear points), or when fewer than max(3, min_inliers) inliers remain (the message suggests more
    iters: 64 samples find an all-inlier triplet with probability 1 - (1 - w^3)^64, w the inlier ratio).
    """
    P, Q, weights = _check_pair(P, Q, weights, check_finite=False)  # finiteness: checked on the means below
    if P.ndim != 2:
        raise GeometryError(f"ransac_kabsch: expected (N, 3) points, got {P.shape}")
    if iters < 1 or not threshold > 0 or score_points < 0 or rescore_top < 1 or refit_rounds < 1:
        raise GeometryError(
            f"ransac_kabsch: need iters >= 1, threshold > 0, score_points >= 0, rescore_top >= 1, "
            f"refit_rounds >= 1; got {iters}, {threshold}, {score_points}, {rescore_top}, {refit_rounds}"
        )
    rng = np.random.default_rng(0 if rng is None else rng)
    n, thr2 = P.shape[0], float(threshold) ** 2
    pairs = _CentredPairs(P, Q)
    if not (np.isfinite(pairs.mp).all() and np.isfinite(pairs.mq).all()):  # a NaN / inf anywhere reaches the mean
        as_float_array("P", P)
        as_float_array("Q", Q)  # raises naming the array with NaN / inf
        raise GeometryError("ransac_kabsch: coordinates too large (their sum overflows)")

    idx = _sample_triplets(rng, n, iters)
    R, t, ok = _kabsch_triplets(P[idx], Q[idx], pairs.mp, pairs.mq)
    if not ok.any():
        raise GeometryError(f"ransac_kabsch: all {iters} minimal samples are degenerate (collinear points?)")
    R, t, r2 = _best_hypothesis(pairs, R[ok], t[ok], rng, thr2, score_points, rescore_top)
    R, t, r2, inliers = _refine(pairs, R, t, r2, thr2, weights, refit_rounds if refit else 0)

    n_in = int(np.count_nonzero(inliers))
    if n_in < max(3, min_inliers):
        raise GeometryError(
            f"ransac_kabsch: only {n_in} of {n} points within threshold={threshold} m "
            f"(min_inliers={max(3, min_inliers)}; with many outliers, raise iters={iters})"
        )
    rmse = float(np.sqrt((r2 @ inliers) / n_in))
    return FitResult(T=pairs.to_input_frame(R, t), inliers=inliers, n_inliers=n_in, rmse=rmse)


def ransac_kabsch_or_none(P, Q, *, min_points: int, iters: int, threshold: float, rng=None) -> np.ndarray | None:
    """The (4, 4) motion of :func:`ransac_kabsch`, or None with fewer than ``min_points`` correspondences or
    when the fit fails (degenerate points): for callers where "no rigid motion" is an answer, not an error."""
    if len(P) < min_points:
        return None
    try:
        return ransac_kabsch(P, Q, iters=iters, threshold=threshold, rng=rng).T
    except GeometryError:
        return None
