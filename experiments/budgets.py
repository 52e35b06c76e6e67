"""Training budgets of the studies and the throughput the scheduler projects their wall time
with.

Budgets are in env steps summed over worlds, so runs are reproducible: :data:`BUDGETS` for the
full studies, :data:`SMOKE` for smoke runs. :data:`RATES` are steps/s of one training job while
a second runs beside it (``--jobs 2``), :data:`EVAL_RATES` env steps/s of evaluation episodes;
:func:`estimate_s` and :func:`eval_estimate_s` turn them into the seconds the scheduler orders
jobs by and :func:`experiments.projected_s` adds up. The ``profile`` job of each study
re-measures the training throughput and writes it to meta.json. Where the rates come from, the
projected times and why the Experts get ``expert_batch_per_robot`` samples per robot:
docs/experiments.md, "Budgets and measured time".
"""

from __future__ import annotations

__all__ = ["RATES", "EVAL_RATES", "BUDGETS", "estimate_s", "eval_estimate_s"]

#: (family, policy) -> training steps/s of one job with a second beside it (module docstring).
RATES: dict[tuple[str, str], float] = {
    ("reacher", "casnet"): 2190.0,
    ("reacher", "hcp_i"): 9670.0,
    ("reacher", "expert"): 14900.0,
    # Re-measured 2026-12-18 from the seconds per gradient step with the per-world update
    # ratios (two other jobs on the two cores, so pessimistic by up to ~2x): crawler CASNET
    # 0.18 s per SAC step at one step per world step (HCP-I 0.034 s); crawler Expert 0.51 s
    # per step of all 37 Experts at one step per Expert's world step (1/37 per world step);
    # manipulator Expert 0.31 s per step at 0.4 per world step. docs/experiments.md, "Budgets
    # and measured time".
    ("crawler", "casnet"): 5.5,
    ("crawler", "hcp_i"): 30.0,
    ("crawler", "expert"): 60.0,
    # 250: measured 230-280 beside other jobs (2026-12-14 and -18); 480 was a first run alone
    ("manipulator", "casnet"): 250.0,
    ("manipulator", "hcp_i"): 1000.0,
    ("manipulator", "expert"): 8.0,
}

#: (family, policy) -> env steps/s of deterministic evaluation episodes (one world per
#: episode, all robots in one vector env). "random" = the random policy.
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
    "reacher": {"steps": 3_000_000, "worlds": 8, "episodes": 20,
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
