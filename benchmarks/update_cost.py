"""Cost of one off-policy gradient step, the old update path beside the new one in one run.

    python benchmarks/update_cost.py            # the study jobs, each beside the SB3 SAC step
    python benchmarks/update_cost.py --quick    # smoke run (a few minutes)
    python benchmarks/update_cost.py --cases crawler-casnet --steps 10

Gradient steps, not physics, set the off-policy studies' training time (docs/experiments.md).
For each case this builds the learner twice from the same seed, fills its replay without
updates, and times ``algo._update()`` (replay sample, critic and actor steps, target update
where the learner does it per step) on the

- ``old`` path: every network called on its own (twin critics, twin targets, target actor,
  each of a study's Experts in a loop over robots) and CASNET's GRUs on the packed path
  (``rnn_path="packed"``: the valid steps gathered per network, ``fastrnn.PackedGRU``);
- ``new`` path: the defaults: twin critics / targets and DDPG+HER's target and online
  networks as one stacked pass each (``nn.q_values``, ``nn.policy_means``), a study's
  Experts as one batched ensemble (``FlatBackbone.grouped``), CASNET's GRUs on the packed
  valid steps with every ensemble member in one batched product (``fastrnn.EnsembleGRU``).

Both paths compute the same function (``tests/test_fastrnn.py``, ``tests/test_algos.py``).
Cases:

- ``study-crawler-casnet``: the crawlers study's CASNET SAC job (19 training crawlers, batch
  256), configured exactly as ``casnet-warp experiment`` runs it
  (``experiments.studies.setup(...).config``);
- ``study-manipulator-expert``: the manipulators study's Expert DDPG+HER job (30 Experts, one
  per test arm, batch 64 per arm);
- ``study-manipulator-casnet``: the manipulators study's CASNET DDPG+HER job;
- ``crawler-casnet``: SAC CASNET (default networks), batch 256, on 4 training crawlers;
- ``crawler-expert``: SAC Expert (SAC's 256x256 MLPs), batch 256, on Quadruped-v10 alone;
- ``sb3-sac``: Stable-Baselines3 SAC, MlpPolicy 256x256, batch 256, 64-dim observations,
  12 actions: one ``model.train(gradient_steps=1)`` (the peer; one path only). Unless
  ``--no-sb3``, this step is also timed beside every case, in the same alternation as the
  case's old and new paths (the row ``SB3 SAC (same run)``; last column: a path's step over
  it).

Per case and path: ms per gradient step (wall clock, median of ``--repeats`` repeats of
``--steps`` steps, the two paths alternating) and the CPU ms of the timing thread (less
disturbed by other work on a shared machine), aten calls per step and matrix-product GFLOP per step
(``torch.profiler`` with FLOP counting over ``--profile-steps`` more steps: every ``aten::``
call, nested ones included; FLOPs of ``mm`` / ``addmm`` / ``bmm`` / ``baddbmm``), and the
achieved GFLOP/s (those FLOPs over the step's wall time, and over its CPU time). Torch on one
thread unless ``--threads``; ``--two-threads`` adds the new path on two threads to the
alternation. The load average is printed at the start and the end. The machine is shared:
compare the columns of one run, not runs of different days.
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

MATMULS = ("aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm")


def build_study(case: str):
    """A study's training job as the study configures it, its replay filled without updates."""
    from casnet_warp.api import make_env
    from casnet_warp.config import TrainConfig, algorithm_class
    from experiments.core import Context
    from experiments.studies import setup

    _, family, policy = case.split("-")
    ctx = Context(name="bench", out=Path("/tmp/update_cost"), seeds=(1,), smoke=False, jobs=1,
                  budget_scale=1.0, progress=None, argv=[])
    su = setup(family, ctx)
    robots = su.test if policy == "expert" else su.train
    cfg = TrainConfig.from_dict({**su.config(policy, 1, robots, su.steps), "out": "unused"})
    cfg = cfg.resolved()
    env = make_env(cfg, cfg.robots, cfg.worlds_per_robot)
    algo = algorithm_class(cfg.algo)(env, cfg.policy, cfg.net, cfg.algo_config(), cfg.seed, None)
    fill(algo)
    return algo


def fill(algo) -> None:
    """Collect experience until a minibatch can be drawn, with no gradient step."""
    if algo.algo_name == "ddpg_her":
        algo._collect_episode()
        return
    algo.updates_due = lambda: 0
    while len(algo.buffer) < max(int(algo.config.learning_starts), algo.config.batch_size):
        algo._iteration()
    del algo.updates_due


def build(case: str):
    if case.startswith("study-"):
        return build_study(case)
    if case == "sb3-sac":
        return build_sb3_sac()
    from casnet_warp.algos.sac import SAC, SACConfig
    from casnet_warp.algos.utils import seed_everything
    from casnet_warp.envs import FamilyVecEnv
    from robots import registry

    if case not in ("crawler-casnet", "crawler-expert"):
        raise SystemExit(f"unknown case {case!r}")
    seed_everything(0)
    if case == "crawler-expert":  # one robot, SAC's 256x256 MLPs (sac.MLP_NET)
        robots, arch = ["Quadruped-v10"], "expert"
    else:
        robots, arch = registry.names("crawler", split="train")[:4], "casnet"
    env = FamilyVecEnv(robots, 2, backend="mujoco", task={"max_steps": 50})
    cfg = SACConfig(batch_size=256, learning_starts=256, steps_per_iteration=25)
    algo = SAC(env, arch=arch, config=cfg, seed=0)
    fill(algo)
    return algo


class _Sb3Step:
    """One SB3 SAC gradient step behind the learners' ``_update`` name."""

    def __init__(self, model):
        self.model = model

    def _update(self):
        self.model.train(gradient_steps=1, batch_size=256)


def build_sb3_sac():
    import gymnasium as gym
    import numpy as np
    from stable_baselines3 import SAC as SB3SAC

    class Box64(gym.Env):
        observation_space = gym.spaces.Box(-1.0, 1.0, (64,), np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, (12,), np.float32)

        def reset(self, seed=None, options=None):
            super().reset(seed=seed)
            return self.observation_space.sample(), {}

        def step(self, action):
            return self.observation_space.sample(), 0.0, False, False, {}

    model = SB3SAC("MlpPolicy", Box64(), batch_size=256, learning_starts=0, seed=0,
                   policy_kwargs={"net_arch": [256, 256]}, device="cpu")
    model.learn(300)  # fills the replay (and makes its first steps)
    return _Sb3Step(model)


def time_steps(algo, steps: int) -> tuple[float, float]:
    """(wall seconds, this thread's CPU seconds) per step."""
    t0, c0 = time.perf_counter(), time.thread_time()
    for _ in range(steps):
        algo._update()
    return (time.perf_counter() - t0) / steps, (time.thread_time() - c0) / steps


def profile_steps(algo, steps: int) -> tuple[float, float]:
    """(aten calls per step, matrix-product GFLOP per step)."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU], with_flops=True) as prof:
        for _ in range(steps):
            algo._update()
    calls = flops = 0
    for ev in prof.key_averages():
        if ev.key.startswith("aten::"):
            calls += ev.count
            if ev.key in MATMULS:
                flops += ev.flops
    return calls / steps, flops / steps / 1e9


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", nargs="+", default=["study-crawler-casnet",
                                                   "study-manipulator-expert",
                                                   "study-manipulator-casnet"])
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--profile-steps", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--two-threads", action="store_true",
                    help="also time the new path on two torch threads (alternating with the "
                         "others; profiled on one)")
    ap.add_argument("--no-sb3", action="store_true",
                    help="without the SB3 SAC step timed beside every case")
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    if args.quick:
        args.steps, args.repeats, args.profile_steps = 3, 2, 1
    from casnet_warp.sim import quiet_warp

    quiet_warp()
    torch.set_num_threads(args.threads)
    from casnet_warp.algos.utils import use_one_call_per_network

    print(f"# update_cost: torch {torch.__version__}, {args.threads} thread(s), "
          f"{args.steps} steps x {args.repeats} repeats, profile over {args.profile_steps}; "
          f"load average {os.getloadavg()[0]:.1f} at the start")
    print("| case | path | ms per gradient step | CPU ms per step | aten calls per step | "
          "GFLOP per step (matmul) | achieved GFLOP/s (CPU) | old / this (CPU) | "
          "this / SB3 SAC (CPU) |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    # the peer, timed in the same alternation as every case's paths
    sb3 = None
    if not args.no_sb3 and "sb3-sac" not in args.cases:
        sb3 = build("sb3-sac")
        time_steps(sb3, 2)
        sb3_prof = profile_steps(sb3, args.profile_steps)
    for case in args.cases:
        if case == "sb3-sac":
            variants = {"sb3": (build(case), args.threads)}
        else:
            old = build(case)
            use_one_call_per_network(old)
            new = build(case)
            variants = {"old": (old, args.threads), "new": (new, args.threads)}
            if args.two_threads:
                variants["new, 2 threads"] = (new, 2)
            if sb3 is not None:
                variants["SB3 SAC (same run)"] = (sb3, args.threads)
        for algo, _ in variants.values():
            time_steps(algo, 2)  # warm-up: layouts, allocator, Adam state
        times: dict[str, list[tuple[float, float]]] = {k: [] for k in variants}
        for _ in range(args.repeats):
            for k, (algo, threads) in variants.items():
                torch.set_num_threads(threads)
                times[k].append(time_steps(algo, args.steps))
                torch.set_num_threads(args.threads)
        ms = {k: statistics.median(w for w, _ in v) * 1e3 for k, v in times.items()}
        cpu = {k: statistics.median(c for _, c in v) * 1e3 for k, v in times.items()}
        peer = next((k for k in variants if k.startswith("SB3") or k == "sb3"), None)
        profiled: dict[int, tuple[float, float]] = {}  # by learner: one profile each
        for k, (algo, _) in variants.items():
            if k.startswith("SB3"):
                calls, gflop = sb3_prof
            else:
                if id(algo) not in profiled:
                    profiled[id(algo)] = profile_steps(algo, args.profile_steps)
                calls, gflop = profiled[id(algo)]
            ratio = (f"{ms['old'] / ms[k]:.2f}x ({cpu['old'] / cpu[k]:.2f}x)"
                     if "old" in ms and k.startswith("new") else "")
            vs = (f"{ms[k] / ms[peer]:.2f}x ({cpu[k] / cpu[peer]:.2f}x)"
                  if peer is not None and k != peer else "")
            print(f"| {case} | {k} | {ms[k]:.1f} | {cpu[k]:.1f} | {calls:,.0f} | {gflop:.2f} | "
                  f"{gflop / (ms[k] / 1e3):.1f} ({gflop / (cpu[k] / 1e3):.1f}) | {ratio} | {vs} |",
                  flush=True)
    print(f"# load average {os.getloadavg()[0]:.1f} at the end")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
