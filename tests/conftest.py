"""Test-session settings and fixtures shared by every test module."""

import os

import pytest
import torch

# Two pytest workers share the machine's cores: every run whose config leaves ``threads``
# unset updates on one torch thread, whatever the environment of the test session says.
os.environ["CASNET_WARP_THREADS"] = "1"


@pytest.fixture
def one_torch_thread():
    """Torch on one thread during the test, the count restored after: small networks and
    batched tensors run far faster on one thread of a busy shared CPU. Modules take it with
    ``pytestmark = pytest.mark.usefixtures("one_torch_thread")``."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
