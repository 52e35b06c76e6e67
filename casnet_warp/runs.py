"""A trained run as code uses it: its TrainConfig, its algorithm, the env of its settings,
and the progress events that long work reports.

The files of a run directory and their formats are :mod:`casnet_warp.rundir`; this module
reads a run's ``config.json`` back as a :class:`TrainConfig` and its checkpoint as the trained
algorithm, checking that the two describe each other. Training is :mod:`casnet_warp.training`,
evaluation :mod:`casnet_warp.evaluation`.
"""

from __future__ import annotations

import contextlib
import inspect
import json
import os
import random
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from casnet_warp.algos.checkpoint import MANIFEST, CheckpointError, load_checkpoint
from casnet_warp.config import (
    RUN_EXTRA_KEYS,
    ConfigError,
    TrainConfig,
    algorithm_class,
    check_device,
)
from casnet_warp.envs import FamilyVecEnv
from casnet_warp.rundir import CHECKPOINT_DIR, CONFIG
from casnet_warp.safeio import MAX_JSON_BYTES, read_regular
from casnet_warp.warpinit import init_warp

__all__ = [
    "Progress",
    "ProgressFn",
    "make_env",
    "load_run_config",
    "load_algorithm",
    "check_config_matches_checkpoint",
    "device_kwargs",
    "global_rng_preserved",
]


# ----------------------------------------------------------------------------------------------
# Progress reporting

@dataclass(frozen=True)
class Progress:
    """One progress event.

    Attributes:
        phase: ``"train"`` (``done``/``total`` in env steps), ``"eval"`` or ``"baseline"``
            (env steps of the evaluation episodes).
        done: work done so far.
        total: work planned.
        metrics: the last logged metrics (train) or {} (eval).
        sim_errors: robot name -> episodes whose simulation blew up so far (a blown-up episode
            ends with the task's failure value, see ``FamilyVecEnv.failure_reward``).
    """

    phase: str
    done: int
    total: int
    metrics: dict = field(default_factory=dict)
    sim_errors: dict = field(default_factory=dict)


ProgressFn = Callable[[Progress], None]



# ----------------------------------------------------------------------------------------------
# Environments

#: The device ``make_env`` gives the simulator, whatever ``--device`` is (see ``make_env``).
PHYSICS_DEVICE = "cpu"


def make_env(
    config: TrainConfig,
    robots: Sequence,
    worlds_per_robot: int,
    *,
    device: str | None = None,
):
    """The family vector env of a run's settings (backend, features, task) over ``robots``
    (names or Robot objects) with ``worlds_per_robot`` worlds each, its observations on
    ``device`` (default ``config.device``). The physics is given ``PHYSICS_DEVICE`` (the CPU:
    the Warp simulators take a CUDA device, ``make_simulator(device=)``, but the env's step
    has not been run with one yet; ``benchmarks/gpu_check.py`` is that check)."""
    init_warp()  # before the simulators' own wp.init(): no CUDA warning without a driver
    return FamilyVecEnv(
        list(robots),
        worlds_per_robot,
        backend=config.backend,
        features=config.features,
        task=dict(config.task) or None,
        family=config.family,
        device=device or config.device,
        sim_device=PHYSICS_DEVICE,
    )


# ----------------------------------------------------------------------------------------------
# Algorithms and checkpoints

def device_kwargs(fn: Callable, device: str, what: str) -> dict:
    """``{"device": device}`` where ``fn`` (an algorithm's constructor or ``load``) takes a
    device; a clear error where it does not and the device is not the CPU."""
    check_device(device)
    if "device" in inspect.signature(fn).parameters:
        return {"device": device}
    if device != "cpu":
        raise ConfigError(
            f"device: {device!r} exists here, but {what} (casnet_warp.algos) keeps its networks, "
            "buffers and random generators on the CPU (it takes no device argument yet); use "
            "--device cpu"
        )
    return {}


@contextlib.contextmanager
def global_rng_preserved() -> Iterator[None]:
    """Loading a checkpoint restores the RNG states saved in it (python, numpy, torch); put
    the caller's back afterwards, so evaluating does not reseed the user's process."""
    py, npst, th = random.getstate(), np.random.get_state(), torch.get_rng_state()
    try:
        yield
    finally:
        random.setstate(py)
        np.random.set_state(npst)
        torch.set_rng_state(th)


def load_run_config(run_dir: str | os.PathLike) -> TrainConfig:
    """The resolved TrainConfig saved in ``<run>/config.json``."""
    run = Path(run_dir)
    if not run.is_dir():
        raise FileNotFoundError(f"run directory {run} does not exist")
    path = run / CONFIG
    if not os.path.lexists(path):
        raise FileNotFoundError(f"{run} is not a run directory: config.json is missing")
    raw = read_regular(path, "run config", error=ConfigError, max_bytes=MAX_JSON_BYTES)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path} is not UTF-8 text: {exc}") from None
    try:
        return TrainConfig.from_json(text, ignore=RUN_EXTRA_KEYS)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def load_algorithm(run_dir: str | os.PathLike, env=None, device: str = "cpu"):
    """The trained algorithm of a run (from ``<run>/checkpoint``) on ``device``, for
    ``predict`` (no env) or to continue training on ``env``. Raises CheckpointError (a
    ValueError) with the reason if the checkpoint is missing, corrupted or does not fit."""
    run = Path(run_dir)
    cfg = load_run_config(run)
    ckpt = run / CHECKPOINT_DIR
    if not os.path.lexists(ckpt / MANIFEST):
        raise CheckpointError(
            f"{run} has no checkpoint ({CHECKPOINT_DIR}/{MANIFEST} is missing): the run did not "
            "reach its first checkpoint"
        )

    manifest, _ = load_checkpoint(ckpt, parts=())
    check_config_matches_checkpoint(run, cfg, manifest)
    with global_rng_preserved():
        cls = algorithm_class(cfg.algo)
        return cls.load(ckpt, env=env, **device_kwargs(cls.load, device, f"{cls.__name__}.load"))


def check_config_matches_checkpoint(run: Path, cfg: TrainConfig, manifest: dict) -> None:
    """config.json describes the checkpoint beside it: the same algorithm, architecture, seed,
    training robots and worlds, algorithm hyperparameters. An edited (or swapped) config.json
    would otherwise relabel the weights (CASNET shown as "Expert") or change the training
    robots that DOV distances are measured from."""
    problems = []  # (a key the manifest lacks is reported by the loader)
    if "algo" in manifest and manifest["algo"] != cfg.algo:
        problems.append(f"algo: config.json says {cfg.algo!r}, the checkpoint was written by "
                        f"{manifest.get('algo')!r}")
    if "arch" in manifest and manifest["arch"] != cfg.policy:
        problems.append(f"policy: config.json says {cfg.policy!r}, the checkpoint holds "
                        f"{manifest.get('arch')!r} networks")
    if "seed" in manifest and manifest["seed"] != cfg.seed:
        problems.append(f"seed: config.json says {cfg.seed!r}, the checkpoint "
                        f"{manifest.get('seed')!r}")
    names = manifest.get("env_robot_names")
    if isinstance(names, list) and names and cfg.robots is not None:
        counts = Counter(str(n) for n in names)
        want = {r: cfg.worlds_per_robot for r in cfg.robots}
        if dict(counts) != want:
            problems.append(
                f"robots: config.json says {list(cfg.robots)} x {cfg.worlds_per_robot} worlds, "
                f"the checkpoint was trained on {dict(counts)} (robot: worlds)")
    saved = manifest.get("config")
    if isinstance(saved, dict) and cfg.hparams:
        diff = sorted(k for k in saved if k in cfg.hparams and
                      _json_same(saved[k]) != _json_same(cfg.hparams[k]))
        if diff:
            problems.append("hparams: config.json and the checkpoint differ in " + ", ".join(
                f"{k} ({cfg.hparams[k]!r} vs {saved[k]!r})" for k in diff))
    if problems:
        raise CheckpointError(
            f"{run}/config.json does not describe the checkpoint beside it (edited, or from "
            "another run): " + "; ".join(problems)
        )


def _json_same(v: Any) -> Any:
    return json.loads(json.dumps(v, default=str))

