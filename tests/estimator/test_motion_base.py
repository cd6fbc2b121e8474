"""Residual bases of the motion head: exact on rigid motions, robust to outlier tracks, registry == config names."""
import numpy as np
import pytest
import torch

from motionfield import geometry as G
from motionfield.estimator.config import MOTION_BASE_NAMES
from motionfield.estimator.motion_base import LEARNED_BASES, MOTION_BASES
from tests.estimator.fake import fake_sample


def _inputs(seed: int, outliers: float = 0.0):
    s = fake_sample(np.random.default_rng(seed), 32, 32, big_motion=True)
    m = s["mask"] & s["visible"]
    dz = np.where(m, s["depth1"] - s["depth0"], 0.0)
    flow = np.concatenate([s["flow"], dz[None]]).astype(np.float32)
    rng = np.random.default_rng(seed + 100)
    bad = m & (rng.random(m.shape) < outliers)
    flow[2][bad] += rng.uniform(0.05, 0.3, bad.sum()).astype(np.float32)
    t = lambda a, dt=torch.float32: torch.from_numpy(np.asarray(a)[None]).to(dt)
    z_ref = torch.tensor([float(np.median(s["depth0"][s["mask"]]))])
    return s, m, (t(s["depth0"]), t(flow), t(m, torch.bool), t(s["K"], torch.float64), z_ref)


def test_registry_matches_the_config_names():
    assert set(MOTION_BASES) | set(LEARNED_BASES) == set(MOTION_BASE_NAMES)
    assert not set(MOTION_BASES) & set(LEARNED_BASES)


@pytest.mark.parametrize("name", ["affine", "rigid"])
def test_fitted_bases_reproduce_a_rigid_motion_and_ignore_outlier_tracks(name):
    unit = 0.002
    for outliers in (0.0, 0.2):
        s, m, args = _inputs(3, outliers)
        base = MOTION_BASES[name](*args, unit)[0].numpy() * float(args[-1][0]) * unit
        err = np.linalg.norm(base - s["motion"], axis=0)[s["mask"]]
        assert np.median(err) < 2e-4 and err.max() < 1.5e-3, (outliers, np.median(err), err.max())


def test_median_base_is_the_translation_and_none_is_zero():
    unit = 0.002
    s, m, args = _inputs(4, 0.1)
    base = MOTION_BASES["median"](*args, unit)[0].numpy() * float(args[-1][0]) * unit
    assert np.allclose(base[:, 0, 0], base[:, 5, 7])
    assert np.linalg.norm(base[:, 0, 0] - np.median(s["motion"][:, m], axis=1)) < 1e-3
    assert not MOTION_BASES["none"](*args, unit).any()
    empty = (args[0], args[1], torch.zeros_like(args[2]), args[3], args[4])
    for name in ("affine", "median", "rigid"):
        assert not MOTION_BASES[name](*empty, unit).any(), name


def test_learned_rigid_base_equals_the_fixed_fit_with_unit_weights_and_learns_through_the_weights():
    unit = 0.002
    s, m, args = _inputs(3, 0.2)
    fixed = MOTION_BASES["rigid"](*args, unit)
    ones = LEARNED_BASES["learned_rigid"](*args, unit, weight=torch.ones(args[0].shape, dtype=torch.float64))
    torch.testing.assert_close(ones.double(), fixed.double(), atol=2e-3, rtol=0)   # motion units (4 um)
    # weights that drop the outliers fit the rigid motion exactly; their gradient is finite and non-zero
    z = float(args[-1][0])
    clean = _inputs(3, 0.0)[2][1]
    outlier = (args[1] != clean).any(1)[0]
    logits = torch.where(outlier, -8.0, 8.0).double()[None].requires_grad_(True)
    base = LEARNED_BASES["learned_rigid"](*args, unit, weight=torch.sigmoid(logits))
    err = np.linalg.norm(base[0].detach().numpy() * z * unit - s["motion"], axis=0)[s["mask"]]
    assert np.median(err) < 1e-4
    base.square().sum().backward()
    assert torch.isfinite(logits.grad).all() and logits.grad.abs().sum() > 0


def test_gauss_newton_rigid_fit_converges_to_kabsch_with_finite_gradients_for_symmetric_points():
    from scipy.spatial.transform import Rotation

    from motionfield.geometry.batched import rigid_gauss_newton, so3_exp, weighted_kabsch

    g = torch.Generator().manual_seed(0)
    P = torch.randn(3, 100, 3, generator=g, dtype=torch.float64) * 0.05 + torch.tensor([0.0, 0.0, 1.0],
                                                                                         dtype=torch.float64)
    R_true = so3_exp(torch.tensor(Rotation.random(3, random_state=1).as_rotvec() * 0.3))   # ~17 deg
    Q = P @ R_true.transpose(1, 2) + 0.01 + 1e-3 * torch.randn(3, 100, 3, generator=g, dtype=torch.float64)
    w = torch.rand(3, 100, generator=g, dtype=torch.float64)
    Rk, tk = weighted_kabsch(P, Q, w)
    R = None
    for _ in range(3):
        R, t = rigid_gauss_newton(P, Q, w, R)
    torch.testing.assert_close(R, Rk, atol=1e-5, rtol=0)              # the ridge's bias: ~1e-6
    torch.testing.assert_close(t, tk, atol=1e-5, rtol=0)
    square = torch.tensor([[[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]]], dtype=torch.float64) * 0.05
    ws = torch.ones(1, 4, dtype=torch.float64, requires_grad=True)
    R, t = rigid_gauss_newton(square, square + 1e-3, ws)
    (R.sum() + t.sum()).backward()
    assert torch.isfinite(ws.grad).all()
    torch.testing.assert_close(so3_exp(torch.zeros(1, 3, dtype=torch.float64)), torch.eye(3, dtype=torch.float64)[None])
    wg = w[:1, :20].clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda ww: rigid_gauss_newton(P[:1, :20], Q[:1, :20], ww)[0], (wg,))
