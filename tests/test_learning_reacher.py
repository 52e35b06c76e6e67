"""PPO-CASNET learns the paper's 1-DOF and 2-DOF reachers (the real environments, Warp physics).

Budget: 120k environment steps on Reacher-v10 + Reacher-v20 (8 worlds each), the quickstart's
PPO settings, seed 1: about 50 s on 2 cores. Measured (deterministic policy, 8 evaluation
episodes): seed 1 gives -25 (v10) and -51 (v20); seed 2 gives -32 and -58.

The thresholds are set against what doing nothing earns, which is the honest baseline here:
a zero-torque policy pays no torque penalty, so it beats random actions (-145, -170) by far.
Zero torque over 48 episodes: v10 -41 +- 22, v20 -86 +- 36 (computed again below, on the
same evaluation episodes, so the comparison does not rest on those numbers).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from casnet_warp import TrainConfig, evaluate, train
from casnet_warp.api import make_env, resolve_robots

ROBOTS = ("Reacher-v10", "Reacher-v20")
THRESHOLDS = {"Reacher-v10": -35.0, "Reacher-v20": -70.0}
EPISODES = 16


def _zero_action_returns(run_dir, cfg: TrainConfig) -> dict[str, float]:
    """Mean return of the zero-torque policy on the evaluation episodes (same seed)."""
    from casnet_warp.api import load_run_config

    rc = load_run_config(run_dir)
    targets = resolve_robots(list(ROBOTS), rc)
    env = make_env(rc, [r for r, _ in targets], EPISODES, device="cpu")
    env.reset(seed=12345)
    total = torch.zeros(env.num_envs, dtype=torch.float64)
    done = torch.zeros(env.num_envs, dtype=torch.bool)
    while not bool(done.all()):
        _, r, term, trunc, _ = env.step(torch.zeros(env.num_envs, env.max_actuators))
        total += torch.where(done, 0.0, r.double())
        done |= term | trunc
    names = np.asarray(env.robot_names)
    return {n: float(total[torch.as_tensor(names == n)].mean()) for n in ROBOTS}


@pytest.mark.slow  # a learning check: the slow tier (pyproject addopts)
def test_ppo_casnet_learns_1dof_and_2dof_reachers(tmp_path):
    cfg = TrainConfig(
        family="reacher",
        robots=ROBOTS,
        algo="ppo",
        policy="casnet",
        seed=1,
        total_steps=120_000,
        worlds_per_robot=8,
        out=str(tmp_path / "run"),
        hparams={"n_epochs": 4, "n_minibatches": 16, "lr": 1e-3},
        eval_splits=(),
        log_formats=("csv",),
    )
    run = train(cfg)
    res = evaluate(run, list(ROBOTS), episodes=EPISODES, seed=12345)
    got = {r.robot: float(np.mean(r.returns)) for r in res.robots}
    zero = _zero_action_returns(run, cfg)
    for name in ROBOTS:
        assert got[name] > THRESHOLDS[name], (name, got[name], THRESHOLDS[name])
        assert got[name] > zero[name] + 5.0, (name, got[name], "zero torque", zero[name])
