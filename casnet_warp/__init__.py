"""casnet-warp: one control policy for a whole family of robots (CASNET), on Warp physics.

    >>> import casnet_warp
    >>> run = casnet_warp.train(casnet_warp.TrainConfig(family="reacher", out="runs/demo"))
    >>> casnet_warp.evaluate(run, "test")

``train``, ``evaluate``, ``evaluate_random``, ``export_onnx``, ``render_rollout`` and
``TrainConfig`` are loaded on first use, so ``import casnet_warp`` stays light (no torch, Warp
or MuJoCo until they are needed). Importing it registers the gymnasium ids
``"casnet_warp/<robot name>"`` (names only; ``gymnasium.make("casnet_warp/Reacher-v21")``
builds the env).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from casnet_warp._gym_ids import register as _register_gym_ids

__version__ = "0.1.0"

_LAZY = {
    "train": "casnet_warp.api",
    "evaluate": "casnet_warp.api",
    "evaluate_random": "casnet_warp.api",
    "TrainConfig": "casnet_warp.config",
    "export_onnx": "casnet_warp.export",
    "render_rollout": "casnet_warp.render",
}

__all__ = ["__version__", *_LAZY]

if TYPE_CHECKING:  # pragma: no cover
    from casnet_warp.api import evaluate as evaluate
    from casnet_warp.api import evaluate_random as evaluate_random
    from casnet_warp.api import train as train
    from casnet_warp.config import TrainConfig as TrainConfig
    from casnet_warp.export import export_onnx as export_onnx
    from casnet_warp.render import render_rollout as render_rollout

_register_gym_ids()


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'casnet_warp' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
