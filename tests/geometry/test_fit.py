import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from motionfield.geometry import (
    FitResult,
    GeometryError,
    kabsch,
    random_se3,
    ransac_kabsch,
    ransac_kabsch_or_none,
    rotation_angle,
    transform_points,
)

seeds = st.integers(0, 2**32 - 1)


def _object_cloud(rng, n, extent=0.1, depth=0.5):
    """n points in an object-sized box (extent metres) at `depth` metres in front of the camera."""
    return rng.uniform(-extent / 2, extent / 2, (n, 3)) + [0.0, 0.0, depth]


@settings(max_examples=80, deadline=None)
@given(seeds, st.integers(3, 60), st.booleans())
def test_kabsch_recovers_noiseless_transform(seed, n, weighted):
    rng = np.random.default_rng(seed)
    T = random_se3(rng, np.pi, 1.0)
    P = rng.normal(size=(n, 3))
    w = rng.uniform(0.1, 2.0, n) if weighted else None
    T_est = kabsch(P, transform_points(T, P), weights=w)
    np.testing.assert_allclose(T_est, T, atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(T_est[:3, :3]), 1.0, atol=1e-12)


def test_kabsch_zero_weights_ignore_outliers_and_planar_sets_work():
    rng = np.random.default_rng(0)
    T = random_se3(rng, 2.0, 0.3)
    P = rng.normal(size=(20, 3))
    Q = transform_points(T, P)
    Q[:5] += 1.0  # corrupted points with zero weight
    w = np.ones(20)
    w[:5] = 0.0
    np.testing.assert_allclose(kabsch(P, Q, w), T, atol=1e-10)
    planar = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    np.testing.assert_allclose(kabsch(planar, transform_points(T, planar)), T, atol=1e-12)


def test_kabsch_reflection_gives_proper_rotation():
    rng = np.random.default_rng(1)
    P = rng.normal(size=(30, 3))
    Q = P * [-1.0, 1.0, 1.0]  # a mirror image: the best orthogonal map is a reflection
    T = kabsch(P, Q)
    np.testing.assert_allclose(np.linalg.det(T[:3, :3]), 1.0, atol=1e-12)
    np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-12)


def test_kabsch_batched():
    rng = np.random.default_rng(2)
    Ts = random_se3(rng, np.pi, 1.0, size=(2, 3))
    P = rng.normal(size=(2, 3, 10, 3))
    np.testing.assert_allclose(kabsch(P, transform_points(Ts, P)), Ts, atol=1e-9)


def test_kabsch_errors():
    rng = np.random.default_rng(3)
    P = rng.normal(size=(10, 3))
    line = np.outer(np.linspace(0, 1, 10), [1.0, 2.0, 3.0]) + 0.5
    cases = {
        "at least 3": (P[:2], P[:2], None),
        "same shape": (P, P[:9], None),
        "shape": (P[:, :2], P[:, :2], None),
        "NaN or inf": (np.where(np.arange(30).reshape(10, 3) == 4, np.nan, P), P, None),
        "NaN or inf ": (P, np.where(np.arange(30).reshape(10, 3) == 7, np.inf, P), None),
        "degenerate": (line, line + 1.0, None),
        "degenerate ": (np.ones((5, 3)), np.ones((5, 3)), None),
        ">= 0": (P, P, -np.ones(10)),
        "positive weight": (P, P, np.r_[1.0, 1.0, np.zeros(8)]),
        "one per point": (P, P, np.ones(9)),
    }
    for match, (a, b, w) in cases.items():
        with pytest.raises(GeometryError, match=match.strip()):
            kabsch(a, b, w)
    # Points spread in 3D whose images are all one point: no rotation fits.
    with pytest.raises(GeometryError, match="degenerate"):
        kabsch(P, np.zeros((10, 3)))


def _outlier_problem(rng, n, outlier_frac, noise):
    """Object cloud P, its motion Q = T P + noise, with a fraction of Q replaced by gross outliers."""
    T = random_se3(rng, np.radians(45.0), 0.05)
    P = _object_cloud(rng, n)
    Q = transform_points(T, P) + rng.normal(0.0, noise, (n, 3))
    out = np.zeros(n, bool)
    out[rng.permutation(n)[: int(round(outlier_frac * n))]] = True
    # Gross outliers: anywhere in a 30 cm box around the object, at least 2 cm away from where they belong.
    Q_true = transform_points(T, P[out])
    bad = rng.uniform(-0.15, 0.15, (int(out.sum()), 3)) + [0.0, 0.0, 0.5]
    near = np.linalg.norm(bad - Q_true, axis=1) < 0.02
    bad[near] = Q_true[near] + 0.05
    Q[out] = bad
    return P, Q, T, out


# RANSAC is randomised: derandomize keeps these property tests reproducible (failure odds per example < 1e-6).
@settings(max_examples=40, deadline=None, derandomize=True)
@given(seeds, st.integers(200, 1500))
def test_ransac_recovers_motion_with_40pct_outliers_and_1mm_noise(seed, n):
    rng = np.random.default_rng(seed)
    P, Q, T, out = _outlier_problem(rng, n, 0.4, 0.001)
    res = ransac_kabsch(P, Q, rng=seed)
    assert isinstance(res, FitResult)
    rot_err_deg = np.degrees(rotation_angle(res.T[:3, :3].T @ T[:3, :3]))
    # Translation error where it matters: the displacement error of the object's own points (the camera-frame
    # translation mixes in the rotation error times the 0.5 m lever arm to the camera).
    point_err = np.linalg.norm(transform_points(res.T, P) - transform_points(T, P), axis=1).max()
    assert rot_err_deg < 0.5
    assert point_err < 0.001
    assert not (res.inliers & out).any()  # no gross outlier accepted
    assert res.n_inliers == res.inliers.sum() >= 0.9 * (~out).sum()
    r = np.linalg.norm(transform_points(res.T, P) - Q, axis=1)
    np.testing.assert_array_equal(res.inliers, r < 0.005)
    np.testing.assert_allclose(res.rmse, np.sqrt(np.mean(r[res.inliers] ** 2)), rtol=1e-9)


@settings(max_examples=30, deadline=None, derandomize=True)
@given(seeds, st.integers(50, 3000), st.floats(0.0, 0.5))
def test_ransac_noiseless_with_outliers_is_exact(seed, n, outlier_frac):
    rng = np.random.default_rng(seed)
    P, Q, T, out = _outlier_problem(rng, n, outlier_frac, 0.0)
    res = ransac_kabsch(P, Q, rng=seed, iters=128)
    np.testing.assert_allclose(res.T, T, atol=1e-9)
    np.testing.assert_array_equal(res.inliers, ~out)
    assert res.rmse < 1e-9


def test_ransac_deterministic_and_options_agree():
    rng = np.random.default_rng(5)
    P, Q, _, _ = _outlier_problem(rng, 3000, 0.3, 0.001)
    a, b = ransac_kabsch(P, Q, rng=11), ransac_kabsch(P, Q, rng=11)
    np.testing.assert_array_equal(a.T, b.T)
    np.testing.assert_array_equal(a.inliers, b.inliers)
    c = ransac_kabsch(P, Q, rng=np.random.default_rng(11))
    np.testing.assert_array_equal(a.T, c.T)
    np.testing.assert_array_equal(ransac_kabsch(P, Q).T, ransac_kabsch(P, Q, rng=0).T)  # None = seed 0
    full = ransac_kabsch(P, Q, rng=11, score_points=0)  # score every hypothesis on every point
    np.testing.assert_allclose(full.T, a.T, atol=1e-9)
    raw = ransac_kabsch(P, Q, rng=11, refit=False)  # best minimal hypothesis only: close, not least squares
    assert raw.rmse >= a.rmse - 1e-12
    weighted = ransac_kabsch(P, Q, rng=11, weights=np.ones(len(P)))
    np.testing.assert_allclose(weighted.T, a.T, atol=1e-12)


def test_ransac_errors():
    rng = np.random.default_rng(6)
    P = _object_cloud(rng, 100)
    line = np.outer(np.linspace(0, 0.1, 50), [1.0, 0.5, 0.2])
    with pytest.raises(GeometryError, match="at least 3"):
        ransac_kabsch(P[:2], P[:2])
    with pytest.raises(GeometryError, match="NaN"):
        ransac_kabsch(np.where(np.arange(300).reshape(100, 3) == 5, np.nan, P), P)
    with pytest.raises(GeometryError, match="same shape"):
        ransac_kabsch(P, P[:50])
    with pytest.raises(GeometryError, match="degenerate"):
        ransac_kabsch(line, line + 0.01)
    with pytest.raises(GeometryError, match="threshold"):
        ransac_kabsch(P, P, threshold=0.0)
    with pytest.raises(GeometryError, match="within threshold"):  # unrelated point sets: nothing fits
        ransac_kabsch(P, rng.uniform(-1, 1, (100, 3)), min_inliers=50)
    with pytest.raises(GeometryError, match=r"\(N, 3\)"):
        ransac_kabsch(P[None], P[None])


@settings(max_examples=30, deadline=None)
@given(seeds, st.sampled_from([0.0, 1e-3, 0.3, None]))
def test_closed_form_minimal_solver_equals_svd_kabsch(seed, noise):
    """RANSAC's closed-form 3-point solver is exactly Kabsch (incl. the reflection case), only faster."""
    from motionfield.geometry.fit import _kabsch_batch, _kabsch_triplets

    rng = np.random.default_rng(seed)
    P3 = rng.normal(size=(64, 3, 3))
    if noise is None:  # unrelated triangles: half of them need the reflection branch
        Q3 = rng.normal(size=(64, 3, 3))
    else:
        Q3 = transform_points(random_se3(rng, np.pi, 1.0, size=64), P3) + rng.normal(0, noise, P3.shape)
    mp, mq = rng.normal(size=3), rng.normal(size=3)  # the solver works in frames centred at mp / mq
    R, t, ok = _kabsch_triplets(P3, Q3, mp, mq)
    R_svd, t_svd, ok_svd = _kabsch_batch(P3 - mp, Q3 - mq, None)
    assert ok.all() and ok_svd.all()
    np.testing.assert_allclose(R, R_svd, atol=1e-9)
    np.testing.assert_allclose(t, t_svd, atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    line = np.stack([np.zeros(3), np.ones(3), 2 * np.ones(3)])[None]
    assert not _kabsch_triplets(line, line, mp, mq)[2].any()
    assert not _kabsch_triplets(np.zeros((1, 3, 3)), line, mp, mq)[2].any()


def test_sample_triplets_distinct_and_uniform():
    from motionfield.geometry.fit import _sample_triplets

    rng = np.random.default_rng(0)
    for n in (3, 4, 7, 5000):
        idx = _sample_triplets(rng, n, 2000)
        assert idx.min() >= 0 and idx.max() < n
        s = np.sort(idx, axis=1)
        assert np.all(s[:, 0] < s[:, 1]) and np.all(s[:, 1] < s[:, 2])
    _, counts = np.unique(np.sort(_sample_triplets(rng, 4, 40000), axis=1), axis=0, return_counts=True)
    assert len(counts) == 4 and np.all(np.abs(counts / 10000 - 1) < 0.05)


def test_ransac_kabsch_or_none_answers_none_for_too_few_or_degenerate_points():
    rng = np.random.default_rng(0)
    P = _object_cloud(rng, 12)
    T = random_se3(rng, 0.3, 0.05)
    Q = transform_points(T, P)
    np.testing.assert_allclose(ransac_kabsch_or_none(P, Q, min_points=10, iters=32, threshold=0.005, rng=0), T,
                               atol=1e-9)
    assert ransac_kabsch_or_none(P[:9], Q[:9], min_points=10, iters=32, threshold=0.005) is None
    assert ransac_kabsch_or_none(np.ones((12, 3)), np.ones((12, 3)), min_points=3, iters=32, threshold=0.005) is None
