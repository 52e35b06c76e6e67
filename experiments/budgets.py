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

__all__ = ["RATES", "ROLLOUT_RATES", "UPDATE_S", "EVAL_RATES", "BUDGETS", "estimate_s",
           "eval_estimate_s"]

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

#: The authors' protocol (crawlers, manipulators): the training time is env steps at
#: ``ROLLOUT_RATES`` (env steps/s of acting with exploration and stepping, replay writes
#: included, no updates) plus gradient steps at ``UPDATE_S`` (seconds per gradient step at the
#: protocol's batch: 256 crawler, 64 arm, Experts that per robot), both measured by
#: ``python benchmarks/protocol_rates.py`` on the study jobs' own configurations, one process
#: on the 2-core development machine beside other work (docs/experiments.md, "The authors'
#: protocol").
#: Measured 2026-12-22 as CPU time of the benchmark's process (``time.process_time``: the
#: cost on a core of its own; the machine's load average was 25 on its 2 cores, the wall-clock
#: rates 7-10x lower): ``python benchmarks/protocol_rates.py --jobs crawler-casnet
#: crawler-hcp_i crawler-expert`` and ``--quick --jobs manipulator-casnet manipulator-hcp_i
#: manipulator-expert``.
ROLLOUT_RATES: dict[tuple[str, str], float] = {
    ("crawler", "casnet"): 606.0, ("crawler", "hcp_i"): 760.0, ("crawler", "expert"): 631.0,
    ("manipulator", "casnet"): 5590.0, ("manipulator", "hcp_i"): 11300.0,
    ("manipulator", "expert"): 1390.0,
}
UPDATE_S: dict[tuple[str, str], float] = {
    ("crawler", "casnet"): 0.301, ("crawler", "hcp_i"): 0.066, ("crawler", "expert"): 2.41,
    ("manipulator", "casnet"): 0.071, ("manipulator", "hcp_i"): 0.024,
    ("manipulator", "expert"): 0.493,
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

#: Full-study settings per family: the CASNET/HCP-I budget (``steps``: env steps summed over
#: worlds, or ``steps_per_robot``: steps of every training robot, the authors' unit, times the
#: training robots), worlds per robot, eval episodes per robot.
#: Crawlers and manipulators follow the authors' protocol (``casnet_warp.config.
#: AUTHORS_PROTOCOL``; docs/experiments.md, "The authors' protocol"): 200,000 steps of all 19
#: training crawlers (3.8 M robot-steps, 200,000 SAC updates) and 625,000 steps of all 240
#: training arms (250 epochs x 50 cycles of one 50-step episode each: 150 M arm-steps,
#: 500,000 DDPG+HER updates), one world per robot as the authors ran them; each Expert the
#: same steps of its own robot (their Expert trainers).
#: ``expert_convergence`` (reachers): the Experts train past the shared policy's per-robot
#: share until their training return improves < 1 % over the last 10 % of training, at most
#: 4x that share (``experiments.studies.Setup.expert_convergence``).
EXPERT_CONVERGENCE = {"max_factor": 4.0, "window": 0.1, "tol": 0.01, "growth": 1.5}
BUDGETS: dict[str, dict] = {
    "reacher": {"steps": 3_000_000, "worlds": 8, "episodes": 20,
                "expert_convergence": EXPERT_CONVERGENCE},
    "crawler": {"steps_per_robot": 200_000, "worlds": 1, "episodes": 10,
                "expert_batch_per_robot": 256},
    "manipulator": {"steps_per_robot": 625_000, "worlds": 1, "episodes": 10,
                    "expert_batch_per_robot": 64},
}

#: Smoke settings: a few robots, a tiny budget.
SMOKE: dict[str, dict] = {
    "reacher": {"steps": 1200, "worlds": 2, "episodes": 2},
    "crawler": {"steps_per_robot": 150, "worlds": 1, "episodes": 1,
                "expert_batch_per_robot": 8},
    "manipulator": {"steps_per_robot": 200, "worlds": 1, "episodes": 2,
                    "expert_batch_per_robot": 8},
}


def estimate_s(family: str, policy: str, steps: int, updates: int = 0) -> float:
    """Seconds a training of ``steps`` env steps and ``updates`` gradient steps should take
    (for scheduling and the ETA): where :data:`UPDATE_S` has the method, ``steps`` at its
    :data:`ROLLOUT_RATES` plus ``updates`` at its seconds each; else ``steps`` at the
    end-to-end :data:`RATES`."""
    key = (family, policy)
    if key in UPDATE_S and key in ROLLOUT_RATES:
        return float(steps) / ROLLOUT_RATES[key] + float(updates) * UPDATE_S[key] + 20.0
    return float(steps) / RATES.get(key, 1000.0) + 20.0


def eval_estimate_s(family: str, policy: str, episode_steps: int) -> float:
    """Seconds the evaluation of ``episode_steps`` env steps (robots x episodes x episode
    length) should take."""
    return float(episode_steps) / EVAL_RATES.get((family, policy), 2000.0) + 5.0
