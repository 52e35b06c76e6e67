"""The run-directory contract (config.json, progress.csv, eval.json,
representations.safetensors) is :mod:`casnet_warp.rundir`; this module re-exports it for code
that imports it from the analysis package."""

from __future__ import annotations

from casnet_warp import rundir as _rundir
from casnet_warp.rundir import *  # noqa: F403 - the same names, from their one home

__all__ = list(_rundir.__all__)
