"""Rollout rate and seconds per gradient step of the crawler and manipulator study jobs under
the authors' protocol, and the projected wall time of each study from them.

    python benchmarks/protocol_rates.py            # all six jobs (~10 min on 2 shared cores)
    python benchmarks/protocol_rates.py --quick    # fewer steps (a few minutes)
    python benchmarks/protocol_rates.py --jobs crawler-casnet manipulator-expert

Each job is built exactly as ``casnet-warp experiment crawlers|manipulators`` configures it at
``--budget-scale 1`` (``experiments.studies.setup(...).config``: all training robots, or all
test robots for the Expert job, one world per robot, the protocol's batch). Timed, one after
the other in this process, torch on one thread:

- rollout: env steps/s of acting with exploration and stepping, replay writes included, no
  gradient steps (SAC: ``steps_per_iteration`` vector steps with the update clock held at 0;
  DDPG+HER: one vector episode);
- update: seconds per gradient step (``algo._update()``) on the filled replay.

The SAC jobs' replay is capped at ``BUFFER_CAP`` transitions for the timing (their full 1.5 M
and 3.7 M would take 2.4 and 6 GB here; a step's cost does not depend on the capacity).

Both as wall-clock and as CPU time of this process (``time.process_time``: what the work
costs on a core of its own, the better estimate on a shared machine; torch runs on one
thread). It prints both, the job's training time the CPU-time rates project (env steps /
rollout rate + updates x seconds per update) and, with ``experiments.budgets.ROLLOUT_RATES``
and ``UPDATE_S`` replaced by the measured values, each study's projected wall time (3 seeds,
2 workers: the scheduler's simulation, ``experiments.projected_s``) for the values to put
into ``experiments/budgets.py``. The machine is shared: rates vary 2-3x between days.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

#: replay capacity of the timed SAC jobs (see ``build``)
BUFFER_CAP = 200_000
JOBS = ("crawler-casnet", "crawler-hcp_i", "crawler-expert", "manipulator-casnet",
        "manipulator-hcp_i", "manipulator-expert")


def build(job: str):
    """(algo, the study's Setup, the job's robots, env steps) of ``job``."""
    import torch

    from casnet_warp.api import make_env
    from casnet_warp.config import TrainConfig, algorithm_class
    from experiments.core import Context
    from experiments.studies import setup

    family, policy = job.split("-")
    ctx = Context(name="bench", out=Path("/tmp/protocol_rates"), seeds=(1,), smoke=False,
                  jobs=1, budget_scale=1.0, progress=None, argv=[])
    su = setup(family, ctx)
    robots = su.test if policy == "expert" else su.train
    steps = su.steps if policy != "expert" else su.steps // len(su.train) * len(robots)
    job = su.config(policy, 1, robots, steps)
    if "buffer_size" in job["hparams"] or family == "crawler":
        # the replay's capacity does not change a step's cost, only the memory it takes
        # (1.5 M crawler transitions: ~2.4 GB; the 37 Experts' 3.7 M: ~6 GB)
        job["hparams"]["buffer_size"] = BUFFER_CAP
    cfg = TrainConfig.from_dict({**job, "out": "unused"}).resolved()
    torch.set_num_threads(1)
    env = make_env(cfg, cfg.robots, cfg.worlds_per_robot)
    algo = algorithm_class(cfg.algo)(env, cfg.policy, cfg.net, cfg.algo_config(), cfg.seed, None)
    return algo, su, robots, steps


def _clocks() -> tuple[float, float]:
    return time.perf_counter(), time.process_time()


def time_rollout(algo, quick: bool) -> tuple[float, float]:
    """Env steps/s without gradient steps (module docstring): (wall, CPU)."""
    algo.updates_due = lambda: 0
    if hasattr(algo, "_collect_episode"):
        algo._collect_episode()  # warm-up (first-call costs)
        run = algo._collect_episode
    else:
        # SAC: fill until the policy acts (random actions before learning_starts are cheaper)
        while len(algo.buffer) < algo.config.learning_starts:
            algo._iteration()
        algo._iteration()
        run = algo._iteration
    w0, c0 = _clocks()
    s0 = algo.num_steps
    for _ in range(1 if quick else 2):
        run()
    w1, c1 = _clocks()
    n = algo.num_steps - s0
    return n / (w1 - w0), n / max(c1 - c0, 1e-9)


def time_update(algo, n: int) -> tuple[float, float]:
    """Seconds per gradient step: (wall, CPU)."""
    del algo.updates_due
    algo._update()  # warm-up
    w0, c0 = _clocks()
    for _ in range(n):
        algo._update()
    w1, c1 = _clocks()
    return (w1 - w0) / n, (c1 - c0) / n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--jobs", nargs="+", default=list(JOBS), choices=JOBS)
    ap.add_argument("--updates", type=int, default=20, help="gradient steps timed per job")
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()

    import experiments
    from experiments import budgets
    from experiments.studies import _updates

    n_up = 5 if args.quick else args.updates
    rates, per_update = {}, {}
    print(f"{'job':22s} {'robots':>6s} {'env steps':>12s} {'updates':>9s} "
          f"{'rollout/s wall':>14s} {'CPU':>7s} {'s/update wall':>13s} {'CPU':>7s} "
          f"{'projected (CPU)':>15s}")
    for job in args.jobs:
        # SAC's random-action warm-up (2,560 transitions; the Experts' 10,000 steps of each of
        # 37 crawlers) is not what is timed: the policy acts once the replay holds a batch
        algo, su, robots, steps = build(job)
        if hasattr(algo.config, "learning_starts"):
            algo.config.learning_starts = algo.config.batch_size
        key = tuple(job.split("-"))
        (rw, rc), (uw, uc) = time_rollout(algo, args.quick), time_update(algo, n_up)
        rates[key], per_update[key] = rc, uc
        ups = _updates(su, job.split("-")[1], robots, steps) or 0
        t = steps / rc + ups * uc
        print(f"{job:22s} {len(robots):6d} {steps:12,d} {ups:9,d} {rw:14.0f} {rc:7.0f} "
              f"{uw:13.3f} {uc:7.3f} {t / 3600:13.1f} h", flush=True)
        algo.env.close()
    budgets.ROLLOUT_RATES.update(rates)
    budgets.UPDATE_S.update(per_update)
    print(f"\nload average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; projected wall "
          "time at --budget-scale 1, seeds 1-3, 2 workers, from the CPU-time rates (a core "
          "of its own per job):")
    for name in ("crawlers", "manipulators", "dov-sweep-manipulators"):
        fams = {"crawlers": "crawler"}.get(name, "manipulator")
        if all((fams, p) in rates for p in ("casnet", "hcp_i")):
            print(f"  {name:24s} {experiments.projected_s(name) / 3600:8.1f} h")
    print("\nROLLOUT_RATES =", {k: round(v, 1) for k, v in rates.items()})
    print("UPDATE_S =", {k: round(v, 4) for k, v in per_update.items()})
    return 0


if __name__ == "__main__":
    sys.exit(main())
