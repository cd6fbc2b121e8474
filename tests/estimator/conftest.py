import numpy as np
import pytest

from motionfield.config import load
from tests.estimator.fake import fake_sample, fake_samples


@pytest.fixture(scope="session")
def smoke_cfg():
    return load(preset="smoke")


@pytest.fixture(scope="session")
def est_cfg(smoke_cfg):
    return smoke_cfg.estimator


@pytest.fixture()
def sample():
    return fake_sample(np.random.default_rng(3), 32, 32, big_motion=True)


@pytest.fixture(scope="session")
def samples():
    return fake_samples(24, seed=1)


@pytest.fixture(autouse=True)
def _one_thread():
    """Small models on a shared CPU: one torch thread is faster than oversubscribed ones."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
