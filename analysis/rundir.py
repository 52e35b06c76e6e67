"""The run-directory contract (config.json, progress.csv, eval.json,
representations.safetensors) is :mod:`casnet_warp.rundir`; this module re-exports it for code
that imports it from the analysis package."""

from __future__ import annotations

from casnet_warp.rundir import (
    CONFIG,
    EVAL,
    EVAL_FORMAT,
    EVAL_VERSION,
    PROGRESS,
    REPRESENTATIONS,
    EvalData,
    RepresentationData,
    RobotResult,
    RunData,
    RunDirError,
    load_run,
    read_eval_json,
    read_progress_csv,
    read_representations,
    write_eval_json,
    write_representations,
)

__all__ = [
    "CONFIG",
    "EVAL",
    "EVAL_FORMAT",
    "EVAL_VERSION",
    "PROGRESS",
    "REPRESENTATIONS",
    "EvalData",
    "RepresentationData",
    "RobotResult",
    "RunData",
    "RunDirError",
    "load_run",
    "read_eval_json",
    "read_progress_csv",
    "read_representations",
    "write_eval_json",
    "write_representations",
]
