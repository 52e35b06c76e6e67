"""Evaluation results of one policy on a set of robots: the in-memory form
(:class:`EvalResults` of :class:`~casnet_warp.rundir.RobotResult`), writing and reading them in
a run directory (``eval.json``, ``representations.safetensors``, baseline runs), and the
comparison with the random policy that the quickstart and ``casnet-warp eval`` print.

The per-robot type and the file formats are :mod:`casnet_warp.rundir`'s (one type for what
:func:`casnet_warp.evaluate` returns and what eval.json holds); producing results is
:mod:`casnet_warp.evaluation`.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from casnet_warp.config import TrainConfig
from casnet_warp.envs.tasks import make_task
from casnet_warp.rundir import (
    EVAL,
    REPRESENTATIONS,
    RobotResult,
    read_eval_json,
    write_config,
    write_eval_json,
    write_representations,
)
from casnet_warp.runs import load_run_config
from robots import registry

__all__ = [
    "EvalResults",
    "ComparisonRow",
    "compare_with_random",
    "reward_upper_bound",
    "write_eval",
    "read_eval",
    "write_eval_representations",
    "write_baseline_run",
]


@dataclass
class EvalResults:
    """Results of one policy on a set of robots.

    Attributes:
        method: e.g. ``"CASNET"`` or ``"Random"``.
        robots: one :class:`RobotResult` per robot, in evaluation order.
        episodes: episodes per robot.
        seed: evaluation seed.
        representations: (N, D) robot-level representations over evaluation states, or None.
        rep_robots: (N,) robot name of each representation row.
        rep_labels: (N,) DOV group of each row.
    """

    method: str
    robots: list[RobotResult]
    episodes: int
    seed: int
    representations: np.ndarray | None = None
    rep_robots: list[str] | None = None
    rep_labels: list[str] | None = None

    def __getitem__(self, name: str) -> RobotResult:
        for r in self.robots:
            if r.robot == name:
                return r
        raise KeyError(f"no result for robot {name!r}; evaluated: {self.names()}")

    def names(self) -> list[str]:
        return [r.robot for r in self.robots]

    def split(self, split: str) -> list[RobotResult]:
        return [r for r in self.robots if r.split == split]

    def to_dict(self) -> dict:
        return {
            "method": self.method,
            "episodes": self.episodes,
            "seed": self.seed,
            "robots": [r.to_dict() for r in self.robots],
        }



# ----------------------------------------------------------------------------------------------
# Writing and reading results (the run-directory contract of casnet_warp.rundir)


def write_eval(run_dir: str | os.PathLike, results: EvalResults, *, merge: bool = True) -> Path:
    """Write ``<run>/eval.json`` (atomically). With ``merge``, entries already there for other
    robots are kept and those for the same robots replaced."""
    return write_eval_json(Path(run_dir) / EVAL, results.robots, method=results.method,
                           merge=merge)


def read_eval(run_dir: str | os.PathLike) -> EvalResults:
    """``<run>/eval.json`` back as EvalResults. Entries without a label (files written by other
    code: the contract makes it optional) are labelled from the run's config (its training
    robots, the registered robots of its family; other names are ``"custom"``), and their
    ``dof`` taken from the registry."""
    run = Path(run_dir)
    cfg = load_run_config(run)
    path = run / EVAL
    if not os.path.lexists(path):
        raise FileNotFoundError(f"{run} has no eval.json: evaluate the run first")
    doc = read_eval_json(path)
    fam = registry.family(cfg.family)
    train = set(cfg.robots or ())
    out = []
    for e in doc.results:
        name = e.robot
        split = e.split
        if split is None:
            if name in train:
                split = "train"
            elif name in fam:
                split = "ood" if fam.get(name).tags.get("ood") else "test"
            else:
                split = "custom"
        dof = e.dof or (int(fam.get(name).dof) if name in fam else 0)
        out.append(dataclasses.replace(e, split=split, dof=dof))
    episodes = max(len(e.returns) for e in out)
    return EvalResults(doc.method or cfg.method, out, episodes, cfg.eval_seed)


def write_eval_representations(run_dir: str | os.PathLike, results: EvalResults) -> Path:
    """Write ``<run>/representations.safetensors`` from ``results.representations``."""
    if results.representations is None:
        raise ValueError(f"{results.method} results hold no representations to write")
    return write_representations(Path(run_dir) / REPRESENTATIONS, results.representations,
                                 results.rep_labels, results.rep_robots)


def write_baseline_run(
    out_dir: str | os.PathLike, results: EvalResults, config: TrainConfig
) -> Path:
    """A run directory holding only a baseline's evaluation (config.json + eval.json), so the
    report compares it like any other run (e.g. ``<run>/baselines/random``).

    The entries carry no ``dov_distance``: a policy that learned nothing does not transfer,
    so the report's transfer-vs-distance analysis (which would only show that robots with more
    links earn less) leaves it out."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    name = results.method.lower()
    doc = {
        "name": name,
        "method": results.method,
        "family": config.family,
        "policy": name,
        "train_robots": list(config.robots or ()),
        "eval_episodes": results.episodes,
        "eval_seed": results.seed,
    }
    write_config(out, doc)
    plain = [dataclasses.replace(r, dov_distance=None) for r in results.robots]
    write_eval(out, dataclasses.replace(results, robots=plain), merge=False)
    return out


# ----------------------------------------------------------------------------------------------
# Comparison with the random policy


def reward_upper_bound(config: TrainConfig) -> float | None:
    """The largest episode return the family's reward allows, if it has one: 0 for reachers
    (reward = -distance - control cost <= 0), ``max_steps`` for manipulators (+1 per step at
    most), None for crawlers (unbounded speed reward)."""
    if config.family == "reacher":
        return 0.0
    if config.family == "manipulator":
        return float(make_task("manipulator", **config.task).max_steps)
    return None


@dataclass(frozen=True)
class ComparisonRow:
    """One robot: the policy's return against the random policy's.

    ``score`` = 100 (R - R_random) / (R_best - R_random): 0 % is random actions, 100 % the
    reference ``R_best`` (by default the reward's upper bound, see
    :func:`reward_upper_bound`; the paper uses expert policies there). None without one."""

    robot: str
    split: str
    mean: float
    std: float
    random_mean: float
    random_std: float
    score: float | None
    dov_distance: float | None


def compare_with_random(
    results: EvalResults,
    random_results: EvalResults,
    best: float | dict[str, float] | None = None,
) -> list[ComparisonRow]:
    """Per-robot rows comparing ``results`` with ``random_results`` (same robots)."""
    rows = []
    for r in results.robots:
        rnd = random_results[r.robot]
        ref = best.get(r.robot) if isinstance(best, dict) else best
        score = None
        if ref is not None and ref != rnd.mean:
            score = 100.0 * (r.mean - rnd.mean) / (ref - rnd.mean)
        rows.append(ComparisonRow(r.robot, r.split, r.mean, r.std, rnd.mean, rnd.std, score,
                                  r.dov_distance))
    return rows
