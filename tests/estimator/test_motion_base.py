"""Residual bases of the motion head: exact on rigid motions, robust to outlier tracks, registry == config names."""
import numpy as np
import pytest
import torch

from motionfield import geometry as G
from motionfield.estimator.config import MOTION_BASE_NAMES
from motionfield.estimator.motion_base import MOTION_BASES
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
    assert set(MOTION_BASES) == set(MOTION_BASE_NAMES)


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
