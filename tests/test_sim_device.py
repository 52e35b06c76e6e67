"""The physics device reaches every Warp array, launch and captured graph of the Warp
simulators (``make_simulator(..., device=)``), checked on any machine: the source passes a
device to every Warp call that would otherwise use Warp's default device (a GPU where there is
one), and a device that does not exist is refused by name."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from casnet_warp.sim import make_simulator
from robots import registry

SIM = Path(__file__).resolve().parents[1] / "casnet_warp" / "sim"
#: Warp calls that allocate or run on a device (``from_torch`` takes the tensor's device,
#: ``capture_launch`` the graph's).
DEVICE_CALLS = {"array", "zeros", "empty", "full", "zeros_like", "empty_like", "clone",
                "launch", "ScopedCapture", "load_module", "from_numpy", "copy"}


@pytest.mark.parametrize("module", ["warp_backend.py", "warp_legged.py", "warp_batch.py",
                                    "autograd.py"])
def test_every_warp_call_names_the_device(module):
    tree = ast.parse((SIM / module).read_text())
    missing = []
    for node in ast.walk(tree):
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                and isinstance(node.func.value, ast.Name) and node.func.value.id == "wp"
                and node.func.attr in DEVICE_CALLS
                and not any(k.arg == "device" for k in node.keywords)):
            missing.append(f"{module}:{node.lineno} wp.{node.func.attr}")
    assert not missing, f"Warp calls on the default device: {missing}"


def test_unknown_device_refused_by_name():
    robots = [registry.get("Reacher-v20")]
    with pytest.raises(ValueError, match="'cuda:7'"):
        make_simulator(robots, 1, backend="warp", device="cuda:7")
    with pytest.raises(ValueError, match="CPU only"):
        make_simulator(robots, 1, backend="mujoco", device="cuda")
    sim = make_simulator(robots, 2, backend="warp", device="cpu")
    assert sim.wp_device == "cpu" and sim.qpos.device.type == "cpu"
