"""Test-session settings and fixtures shared by every test module."""

import importlib.util
import os
import sys
from pathlib import Path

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


@pytest.fixture(scope="session")
def load_benchmark():
    """``load_benchmark("shac_vs_ppo")``: a script of ``benchmarks/`` imported as a module,
    with its folder on ``sys.path`` for the session (the scripts import their siblings)."""
    folder = str(Path(__file__).resolve().parents[1] / "benchmarks")
    sys.path.insert(0, folder)
    loaded: dict = {}

    def load(name: str):
        if name not in loaded:
            spec = importlib.util.spec_from_file_location(name, Path(folder) / f"{name}.py")
            mod = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(mod)
            loaded[name] = mod
        return loaded[name]

    yield load
    sys.path.remove(folder)
