import copy

import pytest

from motionfield.config import load


@pytest.fixture(scope="session")
def _smoke_sim():
    return load(preset="smoke").sim


@pytest.fixture()
def smoke_sim(_smoke_sim):
    """The smoke preset's sim config (64x48, 10 fps, fast demonstrator); a fresh copy per test."""
    return copy.deepcopy(_smoke_sim)
