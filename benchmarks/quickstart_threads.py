"""The quickstart's PPO iteration on one torch thread against two, side by side in one process.

    python benchmarks/quickstart_threads.py [--repeats 5] [--worlds 8]

Builds the quickstart's run (CASNET + PPO on the 5 training reachers, its tuned settings and
worlds, ``casnet_warp.commands.quickstart.quickstart_config``) as ``casnet_warp.training.train``
builds it, then times whole PPO iterations: the rollout (torch on one thread beside the
physics, as in training) and the update (PPO's epochs of minibatches) with 1 and with 2 torch
threads, alternating 1, 2, 1, 2, ... so both see the same machine. Prints the median time of
each part, the end-to-end env-steps/s and the ratios 2 threads / 1 thread, with the load
average before and after (``os.getloadavg``): two OpenMP threads pay only where the second
core is free, so the load decides the answer (docs/throughput.md, "Two torch threads").
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> int:
    from casnet_warp.algos.utils import update_threads
    from casnet_warp.commands.quickstart import QUICKSTART_WORLDS, quickstart_config
    from casnet_warp.config import algorithm_class
    from casnet_warp.runs import make_env

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=5, help="timed iterations per thread count")
    ap.add_argument("--worlds", type=int, default=QUICKSTART_WORLDS)
    ap.add_argument("--backend", default=None)
    args = ap.parse_args()
    ns = argparse.Namespace(minutes=10.0, seed=1, steps=2_000_000, worlds=args.worlds,
                            device="cpu", out="/nonexistent", backend=args.backend, episodes=1)
    cfg = quickstart_config(ns).resolved()
    torch.set_num_threads(1)
    load0 = os.getloadavg()
    env = make_env(cfg, cfg.robots, cfg.worlds_per_robot)
    algo_cls = algorithm_class(cfg.algo)
    algo = algo_cls(env, cfg.policy, cfg.net, cfg.algo_config(), cfg.seed, None)
    steps = algo.config.n_steps * env.num_envs

    def iteration(threads: int) -> tuple[float, float]:
        t0 = time.perf_counter()
        obs, flat = algo.collect_rollout()
        t1 = time.perf_counter()
        with update_threads(threads):
            algo._update(obs, flat)
        return t1 - t0, time.perf_counter() - t1

    iteration(1)  # warm-up: kernels loaded, allocator warm
    iteration(2)
    times: dict[int, list[tuple[float, float]]] = {1: [], 2: []}
    for _ in range(args.repeats):
        for n in (1, 2):
            times[n].append(iteration(n))
    env.close()
    load1 = os.getloadavg()
    print(f"quickstart PPO iteration: {len(cfg.robots)} robots x {cfg.worlds_per_robot} worlds, "
          f"{steps:,} env steps per iteration, median of {args.repeats} alternating repeats; "
          f"load average {load0[0]:.1f} before, {load1[0]:.1f} after ({os.cpu_count()} cores)")
    med = {n: (statistics.median(r for r, _ in t), statistics.median(u for _, u in t),
               statistics.median(r + u for r, u in t)) for n, t in times.items()}
    print("| update threads | rollout s | update s | iteration s | env steps/s |")
    print("|---:|---:|---:|---:|---:|")
    for n, (r, u, tot) in med.items():
        print(f"| {n} | {r:.2f} | {u:.2f} | {tot:.2f} | {steps / tot:,.0f} |")
    print(f"2 threads / 1 thread: update {med[1][1] / med[2][1]:.2f}x as fast, end to end "
          f"{med[1][2] / med[2][2]:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
