"""Train a policy for a robot family and evaluate it zero-shot: the library's public names in
one place (the CLI, the studies and users import them from here).

    >>> import casnet_warp
    >>> cfg = casnet_warp.TrainConfig(family="reacher", algo="ppo", policy="casnet", seed=1,
    ...                               out="runs/casnet-s1")
    >>> run = casnet_warp.train(cfg)                           # -> Path("runs/casnet-s1")
    >>> res = casnet_warp.evaluate(run, "test", episodes=10)   # the 10 test reachers
    >>> res["Reacher-v21"].mean, res["Reacher-v21"].dov_distance

Where each part lives:

- :mod:`casnet_warp.training`: :func:`train` (run directory, resume, the evaluation at the end);
- :mod:`casnet_warp.evaluation`: :func:`evaluate`, the baselines :func:`evaluate_random` and
  :func:`evaluate_zero`, :func:`resolve_robots` (which robots, with which label), the episode
  loop;
- :mod:`casnet_warp.results`: :class:`EvalResults`, reading and writing them in a run
  directory, the comparison with the random policy;
- :mod:`casnet_warp.runs`: a run's config, algorithm and env (:func:`load_run_config`,
  :func:`load_algorithm`, :func:`make_env`), :class:`Progress` events;
- :mod:`casnet_warp.rundir`: the files of a run directory and the per-robot result type
  :class:`RobotResult`.

Library code never prints: long work reports through ``progress_fn(Progress)``, which the CLI
turns into tqdm bars.
"""

from __future__ import annotations

from casnet_warp.config import RANDOM_METHOD, ZERO_METHOD
from casnet_warp.evaluation import evaluate, evaluate_random, evaluate_zero, resolve_robots
from casnet_warp.results import (
    ComparisonRow,
    EvalResults,
    compare_with_random,
    read_eval,
    reward_upper_bound,
    write_baseline_run,
    write_eval,
)
from casnet_warp.rundir import BASELINE_DIR, CHECKPOINT_DIR, RobotResult
from casnet_warp.runs import Progress, load_algorithm, load_run_config, make_env
from casnet_warp.training import train

__all__ = [
    "CHECKPOINT_DIR",
    "BASELINE_DIR",
    "Progress",
    "RobotResult",
    "EvalResults",
    "ComparisonRow",
    "train",
    "evaluate",
    "evaluate_random",
    "evaluate_zero",
    "RANDOM_METHOD",
    "ZERO_METHOD",
    "compare_with_random",
    "load_algorithm",
    "load_run_config",
    "make_env",
    "resolve_robots",
    "write_eval",
    "read_eval",
    "write_baseline_run",
    "reward_upper_bound",
]
