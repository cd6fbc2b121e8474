"""Benchmark: RANSAC + Kabsch rigid fits per second on one core (N corresponding points, 30% outliers).

Compares ``motionfield.geometry.ransac_kabsch`` (vectorised hypotheses, preemptive subset scoring) with the
same library function scoring every point (``score_points=0``) and with a naive reference measured in the
same run (a Python loop over hypotheses: one np.linalg.svd and one full scoring pass each). Each figure is the
best of several timing rounds of this thread's CPU time (numpy limited to one thread): the compute cost on one
core, robust to a shared machine; wall-clock figures are printed too.

    .venv/bin/python benchmarks/se3_fit.py [--n 4096] [--iters 64] [--outliers 0.3] [--rounds 25]
                                           [--score-points 256] [--refit-rounds 3]
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # one core; must be set before numpy is imported

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

from motionfield.geometry import (  # noqa: E402
    FitResult,
    GeometryError,
    kabsch,
    random_se3,
    ransac_kabsch,
    rotation_angle,
    transform_points,
)


def naive_ransac_kabsch(P, Q, *, iters=64, threshold=0.005, rng=None) -> FitResult:
    """Textbook RANSAC + Kabsch: loop over hypotheses, one SVD and one scoring pass over all points each,
    best inlier count wins, then one least-squares refit on its inliers."""
    rng = np.random.default_rng(0 if rng is None else rng)
    n = P.shape[0]
    best_count, best = -1, None
    for _ in range(iters):
        i = rng.choice(n, size=3, replace=False)
        p, q = P[i], Q[i]
        cp, cq = p.mean(axis=0), q.mean(axis=0)
        U, S, Vt = np.linalg.svd((p - cp).T @ (q - cq))
        if S[1] <= 1e-10 * S[0]:
            continue
        D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
        R = Vt.T @ D @ U.T
        t = cq - R @ cp
        count = int(np.count_nonzero(np.linalg.norm(P @ R.T + t - Q, axis=1) < threshold))
        if count > best_count:
            best_count, best = count, (R, t)
    if best is None:
        raise GeometryError("naive_ransac_kabsch: every minimal sample is degenerate")
    R, t = best
    inliers = np.linalg.norm(P @ R.T + t - Q, axis=1) < threshold
    T = kabsch(P[inliers], Q[inliers])
    res = np.linalg.norm(transform_points(T, P) - Q, axis=1)
    inliers = res < threshold
    rmse = float(np.sqrt(np.mean(res[inliers] ** 2)))
    return FitResult(T=T, inliers=inliers, n_inliers=int(inliers.sum()), rmse=rmse)


def make_problems(n: int, outlier_frac: float, count: int, seed: int = 0):
    """`count` problems: an object-sized cloud (10 cm box at 0.5 m), a random motion (<= 30 deg, <= 5 cm),
    1 mm Gaussian noise on Q and `outlier_frac` of Q replaced by points uniform in a 30 cm box."""
    rng = np.random.default_rng(seed)
    problems = []
    for _ in range(count):
        T = random_se3(rng, np.radians(30.0), 0.05)
        P = rng.uniform(-0.05, 0.05, (n, 3)) + [0.0, 0.0, 0.5]
        Q = transform_points(T, P) + rng.normal(0.0, 0.001, (n, 3))
        out = rng.random(n) < outlier_frac
        Q[out] = rng.uniform(-0.15, 0.15, (int(out.sum()), 3)) + [0.0, 0.0, 0.5]
        problems.append((P, Q, T))
    return problems


def time_fits(fit, problems, fits_per_round: int, rounds: int) -> tuple[float, float]:
    """Best-of-`rounds` (CPU seconds, wall seconds) per fit; each round runs `fits_per_round` fits cycling
    through `problems`. CPU time of this (single) thread is the compute time on one core, whatever else the
    machine runs; wall time adds the time the thread waited for a core."""
    cpu, wall = float("inf"), float("inf")
    for r in range(rounds):
        c0, w0 = time.thread_time(), time.perf_counter()
        for i in range(fits_per_round):
            P, Q, _ = problems[i % len(problems)]
            fit(P, Q, r * fits_per_round + i)
        cpu = min(cpu, (time.thread_time() - c0) / fits_per_round)
        wall = min(wall, (time.perf_counter() - w0) / fits_per_round)
    return cpu, wall


def accuracy(fit, problems) -> tuple[float, float]:
    """Worst rotation error (deg) and worst centroid displacement error (mm) over the problems."""
    rot, trans = 0.0, 0.0
    for i, (P, Q, T) in enumerate(problems):
        T_est = fit(P, Q, i).T
        rot = max(rot, float(np.degrees(rotation_angle(T_est[:3, :3].T @ T[:3, :3]))))
        c = P.mean(axis=0)
        trans = max(trans, 1e3 * float(np.linalg.norm(transform_points(T_est, c) - transform_points(T, c))))
    return rot, trans


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=4096, help="corresponding points per fit")
    ap.add_argument("--iters", type=int, default=64, help="RANSAC hypotheses per fit")
    ap.add_argument("--outliers", type=float, default=0.3, help="fraction of gross outliers")
    ap.add_argument("--rounds", type=int, default=25, help="short timing rounds (the best one is reported)")
    ap.add_argument("--score-points", type=int, default=256, help="ransac_kabsch preemptive subset size")
    ap.add_argument("--refit-rounds", type=int, default=3, help="ransac_kabsch inlier refit rounds (max)")
    args = ap.parse_args()
    opts = dict(iters=args.iters, score_points=args.score_points, refit_rounds=args.refit_rounds)

    problems = make_problems(args.n, args.outliers, count=16)
    methods = {
        "ransac_kabsch": lambda P, Q, s: ransac_kabsch(P, Q, rng=s, **opts),
        "ransac_kabsch_full_scoring": lambda P, Q, s: ransac_kabsch(P, Q, rng=s, **{**opts, "score_points": 0}),
        "naive": lambda P, Q, s: naive_ransac_kabsch(P, Q, iters=args.iters, rng=s),
    }
    fits_per_round = {"ransac_kabsch": 50, "ransac_kabsch_full_scoring": 20, "naive": 5}
    cpu, wall = {}, {}
    with threadpool_limits(limits=1):
        for name, fit in methods.items():
            fit(*problems[0][:2], 0)  # warm-up
            cpu[name], wall[name] = time_fits(fit, problems, fits_per_round[name], args.rounds)
            rot, trans = accuracy(fit, problems)
            print(f"{name}: {cpu[name] * 1e6:.0f} us CPU / {wall[name] * 1e6:.0f} us wall per fit, worst rotation "
                  f"error {rot:.3f} deg, worst centroid error {trans:.3f} mm over {len(problems)} problems")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"setup: N={args.n} points, {args.outliers:.0%} outliers, {args.iters} hypotheses, 1 thread, best of "
          f"{args.rounds} rounds; fits/s = 1 / CPU seconds per fit (wall-clock figures include waiting for a "
          f"core: load average {load:.1f} on {os.cpu_count()} CPUs)")
    for name in methods:
        print(f"{name}_wall_fits_per_s: {1.0 / wall[name]:.0f} fits/s")
    print(f"ransac_kabsch_full_scoring_fits_per_s: {1.0 / cpu['ransac_kabsch_full_scoring']:.0f} fits/s")
    print(f"ransac_kabsch_fits_per_s: {1.0 / cpu['ransac_kabsch']:.0f} fits/s")
    print(f"naive_fits_per_s: {1.0 / cpu['naive']:.0f} fits/s")
    print(f"speedup: {cpu['naive'] / cpu['ransac_kabsch']:.1f} x")


if __name__ == "__main__":
    main()
