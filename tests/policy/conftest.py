import pytest


@pytest.fixture(autouse=True)
def _one_torch_thread():
    """Small convolutions run fastest single-threaded, and the test workers share the cores."""
    import torch

    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)
