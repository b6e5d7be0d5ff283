"""Shared fixtures. Rendering is off-screen through EGL (Mesa on these machines), chosen by
vsrl.sim on import."""

import numpy as np
import pytest


@pytest.fixture(autouse=True)
def one_torch_thread():
    """Tiny full-batch passes lose ~50x to thread contention on 2 busy cores (measured: 197 ms
    vs 2.9 ms per training pass), and torch's threads fight llvmpipe's; run.py does the same."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
