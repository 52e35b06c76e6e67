"""Training budgets of the studies (env steps summed over worlds, so runs are reproducible) and
the measured throughput they were sized with.

Throughput: steps per second of one training job while a second job runs beside it (the
``--jobs 2`` setting) on the shared 2-core development machine, measured on 2026-12-13 with
``TrainConfig(..., time_limit_s=60-90)`` runs of each method (steps/s after the warm-up; the
``profile`` jobs of each study re-measure it and write it to meta.json):

============  ==========================  ======  =======  ===========================
family        robots x worlds             CASNET  HCP-I    Expert (batched test robots)
============  ==========================  ======  =======  ===========================
reacher       5 x 8 (Expert 10 x 8)       2,190   9,670    14,900
crawler       19 x 2 (Expert 37 x 2)      154     810      237 (280 at batch 256)
manipulator   240 x 1 (Expert 30 x 1)     480     1,000    60 (see below)
============  ==========================  ======  =======  ===========================

Projected wall time of each full study with 2 workers (3 seeds; :func:`experiments.projected_s`
simulates the scheduler on these rates plus the evaluation, ``casnet-warp experiment --list``
prints it): reachers 30 min (CASNET/HCP-I 1.5 M steps = half the paper's 3 M, Expert 300 k
steps per robot; the three 16-min CASNET jobs set the pace), crawlers 2 h 14 min (300 k steps =
1.5x the paper's 200 k), manipulators 1 h 29 min: the paper's 625 k steps (2.6 k steps per
training arm) with 2.5 gradient steps per episode collected (``MANIPULATOR_HPARAMS`` in
``experiments.studies``; rates of this row measured on 2026-12-14 beside another study: CASNET
250-280, HCP-I ~1,700, Expert 51 with 20 gradient steps per episode, two jobs at once; the
table lists the values used for scheduling), new-dof 31 min and dov-sweep 35 min when they
train their own runs (a few minutes when the reachers study beside them is done). These rates
were measured with the two jobs alone on the machine; beside other work they drop (the first
full reachers run, launched while other studies and tests shared the two cores, trained CASNET
at 1,210 steps/s instead of 2,190), and a study takes up to that much longer.

Expert = one MLP per test robot (``casnet_warp.nn.baselines``: no parameter shared), all test
robots of a seed trained in one batched run with the same steps per robot as CASNET gets per
training robot. With PPO (reachers) that is the same as training each alone: a minibatch holds
the same samples per robot either way. With SAC and DDPG+HER one replay batch feeds all
experts, so the paper's batch (256, 64) would give each of the 37 crawler / 30 manipulator
experts 7 / 2 samples per gradient step; the Expert runs use ``expert_batch_per_robot`` = 64
samples per robot instead (batch 2,368 and 1,920): the paper's batch for the manipulator
experts, a quarter of it for the crawler experts, whose full 256 per robot (batch 9,472) ran
3.3x slower in ``experiments.timing`` (131 vs 427 steps/s, 2,368: 362) and would not fit the 4 h
budget. The Expert throughputs in the table are scaled by those measured ratios.
"""

from __future__ import annotations

__all__ = ["RATES", "EVAL_RATES", "BUDGETS", "estimate_s", "eval_estimate_s"]

#: (family, policy) -> measured steps/s with two jobs side by side (module docstring).
RATES: dict[tuple[str, str], float] = {
    ("reacher", "casnet"): 2190.0,
    ("reacher", "hcp_i"): 9670.0,
    ("reacher", "expert"): 14900.0,
    ("crawler", "casnet"): 154.0,
    ("crawler", "hcp_i"): 810.0,
    ("crawler", "expert"): 237.0,
    ("manipulator", "casnet"): 480.0,
    ("manipulator", "hcp_i"): 1000.0,
    ("manipulator", "expert"): 60.0,
}

#: (family, policy) -> env steps/s of deterministic evaluation episodes (one world per
#: episode, all robots in one vector env; measured alone on the same machine: CASNET on the 18
#: reachers x 20 episodes 4,770/s, on 19 test crawlers x 4 episodes 1,110/s, HCP-I 2,540/s;
#: the random policy on the reachers 48,800/s). "random" = the random policy.
EVAL_RATES: dict[tuple[str, str], float] = {
    ("reacher", "casnet"): 4700.0, ("reacher", "hcp_i"): 12000.0,
    ("reacher", "expert"): 12000.0, ("reacher", "random"): 45000.0,
    ("crawler", "casnet"): 1100.0, ("crawler", "hcp_i"): 2500.0,
    ("crawler", "expert"): 2500.0, ("crawler", "random"): 5000.0,
    ("manipulator", "casnet"): 4000.0, ("manipulator", "hcp_i"): 10000.0,
    ("manipulator", "expert"): 10000.0, ("manipulator", "random"): 30000.0,
}

#: Full-study settings per family: total steps of CASNET/HCP-I, worlds per robot, eval
#: episodes per robot.
#: ``expert_convergence``: the Experts train past the shared policy's per-robot share until
#: their training return improves < 1 % over the last 10 % of training, at most 4x that share
#: (``experiments.studies.Setup.expert_convergence``).
EXPERT_CONVERGENCE = {"max_factor": 4.0, "window": 0.1, "tol": 0.01, "growth": 1.5}
BUDGETS: dict[str, dict] = {
    "reacher": {"steps": 1_500_000, "worlds": 8, "episodes": 20,
                "expert_convergence": EXPERT_CONVERGENCE},
    "crawler": {"steps": 300_000, "worlds": 2, "episodes": 10, "expert_batch_per_robot": 64,
                "expert_convergence": EXPERT_CONVERGENCE},
    "manipulator": {"steps": 625_000, "worlds": 1, "episodes": 10,
                    "expert_batch_per_robot": 64, "expert_same_updates": True,
                    "expert_convergence": EXPERT_CONVERGENCE},
}

#: Smoke settings: a few robots, a tiny budget.
SMOKE: dict[str, dict] = {
    "reacher": {"steps": 1200, "worlds": 2, "episodes": 2},
    "crawler": {"steps": 300, "worlds": 1, "episodes": 1, "expert_batch_per_robot": 8,
                "expert_convergence": {"max_factor": 2.0, "window": 0.1, "tol": 0.01,
                                       "growth": 1.5}},
    "manipulator": {"steps": 400, "worlds": 1, "episodes": 2, "expert_batch_per_robot": 8,
                    "expert_same_updates": True},
}


def estimate_s(family: str, policy: str, steps: int) -> float:
    """Seconds a training of ``steps`` env steps should take (for scheduling and the ETA)."""
    return float(steps) / RATES.get((family, policy), 1000.0) + 20.0


def eval_estimate_s(family: str, policy: str, episode_steps: int) -> float:
    """Seconds the evaluation of ``episode_steps`` env steps (robots x episodes x episode
    length) should take."""
    return float(episode_steps) / EVAL_RATES.get((family, policy), 2000.0) + 5.0
