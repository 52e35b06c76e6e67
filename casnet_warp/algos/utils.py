"""Run-time plumbing of the learners: devices, seeding, torch threads.

- :func:`resolve_device` checks that a device exists here; :func:`to_device` moves tensors,
  observations and containers of them.
- :func:`seed_everything` seeds Python, NumPy and torch and returns the algorithm's own
  generator.
- :func:`update_threads` sets torch's intra-op thread count for a block (rollouts and updates
  want different counts).
"""

from __future__ import annotations

import contextlib
import random
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch

from kinematics.cascade import CascadeObs

__all__ = ["resolve_device", "seed_everything", "to_device", "update_threads",
           "use_one_call_per_network"]


def resolve_device(device: str | torch.device) -> torch.device:
    """``torch.device(device)``, checked to exist here: ValueError naming the device when it
    is not a device, or is a CUDA device on a machine where CUDA is not available (or has
    fewer devices than its index)."""
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise ValueError(f"device {device!r} is not a torch device ({exc})") from None
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(
                f"device {str(device)!r} was asked for, but CUDA is not available on this "
                "machine (torch.cuda.is_available() is False); use device 'cpu'"
            )
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ValueError(
                f"device {str(device)!r} does not exist; this machine has "
                f"{torch.cuda.device_count()} CUDA device(s)"
            )
    elif dev.type != "cpu":
        raise ValueError(f"device {str(device)!r} is not supported; use 'cpu' or 'cuda[:N]'")
    return dev


def to_device(x: Any, device: torch.device) -> Any:
    """``x`` (a tensor, a CascadeObs, or a dict / tuple / list of them) on ``device``; other
    values unchanged."""
    if torch.is_tensor(x) or isinstance(x, CascadeObs):
        return x.to(device)
    if isinstance(x, dict):
        return {k: to_device(v, device) for k, v in x.items()}
    if isinstance(x, (tuple, list)):
        return type(x)(to_device(v, device) for v in x)
    return x



def seed_everything(seed: int, device: str | torch.device = "cpu") -> torch.Generator:
    """Seed Python, NumPy and torch's global RNG; return a fresh torch.Generator on ``device``
    for the algorithm's own sampling (actions, minibatches), seeded from ``seed``. (CPU and
    CUDA generators draw different streams from one seed: runs are reproducible per device.)"""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    return torch.Generator(device=torch.device(device)).manual_seed(seed + 1)



@contextlib.contextmanager
def update_threads(n: int | None) -> Iterator[None]:
    """torch's intra-op thread count set to ``n`` within the block (None: unchanged).

    Batch learners switch between two regimes: rollouts run small networks on a few hundred
    rows beside the physics (which takes the other core), where more torch threads only
    contend; updates run the same networks on thousands of rows, where they pay."""
    if n is None or int(n) == torch.get_num_threads():
        yield
        return
    old = torch.get_num_threads()
    torch.set_num_threads(int(n))
    try:
        yield
    finally:
        torch.set_num_threads(old)


def adam(params, **kwargs) -> torch.optim.Optimizer:
    """``torch.optim.Adam`` over ``params``, fused where torch has a fused kernel for them
    (floating point on the CPU or CUDA): one kernel for every tensor instead of several per
    tensor, about 3x faster per step for the learners' small networks on the CPU. The update
    is Adam's to float rounding (within 1e-6 after 200 steps, ``tests/test_algos.py``), and its
    state loads from an unfused optimizer's and back."""
    params = list(params)
    if params and all(p.is_floating_point() and p.device.type in ("cpu", "cuda") for p in params):
        try:
            return torch.optim.Adam(params, fused=True, **kwargs)
        except (RuntimeError, ValueError):  # a dtype or device torch has no fused kernel for
            pass
    return torch.optim.Adam(params, **kwargs)


def use_one_call_per_network(algo) -> None:
    """Put a learner on the update path before the stacked one (for benchmarks and the tests
    that compare the two): every network called on its own (``stack_networks = False``),
    CASNET's GRUs on the packed path (``rnn_path = "packed"``), a study's Experts in a loop
    over robots (``FlatBackbone.grouped = False``). Both paths compute the same function."""
    from casnet_warp.nn.baselines import FlatBackbone
    from casnet_warp.nn.casnet import set_rnn_path

    algo.stack_networks = False
    for net in algo._modules().values():
        set_rnn_path(net, "packed")
        for m in net.modules():
            if isinstance(m, FlatBackbone):
                m.grouped = False
