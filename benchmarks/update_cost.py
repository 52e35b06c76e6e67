"""Seconds per gradient step of the off-policy learners, before and after the update-path work.

    python benchmarks/update_cost.py             # default run (~3-5 min on 2 cores)
    python benchmarks/update_cost.py --quick     # smoke run (under a minute)

Gradient steps, not physics, set the off-policy studies' training time (docs/experiments.md).
This times one gradient step (``algo._update()``: replay sample, critic and actor steps) on a
filled replay buffer, for

- ``arm-expert-256``: DDPG+HER Expert, 3x256 networks, batch 256, on Manipulator-v5-00 (the
  learner check's arm pair);
- ``arm2-expert-64``: DDPG+HER Expert, 64x64, batch 256, on the 2-DOF arm of the test suite's
  DDPG+HER sanity run;
- ``crawler-expert-256``: SAC Expert, 256x256, batch 256, on Quadruped-v10 (the crawler pair);
- ``crawler-casnet``: SAC CASNET (default networks), batch 256, on 4 training crawlers;
- ``study-crawler-casnet``, ``study-manipulator-expert``: the crawlers study's CASNET job (19
  training crawlers) and the manipulators study's Expert job (30 Experts, one per test arm,
  batch 64 per arm), configured exactly as ``casnet-warp experiment`` runs them
  (``experiments.studies.setup(...).config``);

each in two variants built from the same seed in this process, timed in alternating repeats:

- ``before``: the update path as it was: torch's default (unfused, per-tensor) Adam, and the
  link <-> actuator layout by ``nonzero`` + ``index_put`` / advanced indexing, rebuilt on
  every call;
- ``now``: ``casnet_warp.algos.utils.adam`` (torch's fused Adam on the CPU) and the cached
  single-``index_select`` layout of ``casnet_warp.nn.casnet``.

The one-Expert shortcut of ``FlatBackbone`` and ``per_robot_mean`` on one robot are in both
variants, so the ratio understates the change since before them. Medians of ``--repeats``
repeats of ``--steps`` gradient steps; torch on one thread. The machine is shared: compare the
two columns of one run, not runs of different days.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _index_put_links_to_actions(x, n_links, width):
    """The layout before: nonzero + index_put, computed on every call."""
    from casnet_warp.nn.casnet import actuator_layout

    B, L, K = x.shape[:3]
    if B and int(n_links.sum(1).max()) > width:
        raise ValueError("too many actuators")
    index, real = actuator_layout(n_links, K)
    bi, li, ki = real.nonzero(as_tuple=True)
    out = x.new_zeros((B, width) + tuple(x.shape[3:]))
    return out.index_put((bi, index[bi, li, ki]), x[bi, li, ki])


def _advanced_index_actions_to_links(a, n_links, max_links):
    from casnet_warp.nn.casnet import actuator_layout

    B, A = a.shape[:2]
    L = n_links.shape[1]
    index, real = actuator_layout(n_links, max_links)
    idx = torch.where(real, index, torch.zeros_like(index)).clamp_max(max(A - 1, 0))
    b = torch.arange(B, device=a.device)[:, None, None].expand(B, L, max_links)
    g = a[b, idx]
    r = real.view(real.shape + (1,) * (a.dim() - 2))
    return torch.where(r, g, torch.zeros((), dtype=a.dtype, device=a.device))


@contextlib.contextmanager
def before():
    """Patch in the update path as it was (module attributes, restored on exit)."""
    import casnet_warp.algos.ddpg_her as ddpg_mod
    import casnet_warp.algos.sac as sac_mod
    import casnet_warp.nn.baselines as base_mod
    import casnet_warp.nn.casnet as cas_mod

    patches = [
        (ddpg_mod, "adam", torch.optim.Adam),
        (sac_mod, "adam", torch.optim.Adam),
        (cas_mod, "links_to_actions", _index_put_links_to_actions),
        (cas_mod, "actions_to_links", _advanced_index_actions_to_links),
        (base_mod, "links_to_actions", _index_put_links_to_actions),
        (base_mod, "_every_actuator_real", lambda obs, n: False),
    ]
    saved = [(m, k, getattr(m, k)) for m, k, _ in patches]
    try:
        for m, k, v in patches:
            setattr(m, k, v)
        yield
    finally:
        for m, k, v in saved:
            setattr(m, k, v)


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
    if cfg.algo == "ddpg_her":
        algo._collect_episode()
    else:  # rollouts only: no gradient step owed while filling
        algo.updates_due = lambda: 0
        while len(algo.buffer) < max(int(algo.config.learning_starts), algo.config.batch_size):
            algo._iteration()
        del algo.updates_due
    return algo


def build(case: str, fill: int):
    if case.startswith("study-"):
        return build_study(case)
    from casnet_warp.algos.ddpg_her import DDPGHER, DDPGHERConfig
    from casnet_warp.algos.sac import SAC, SACConfig
    from casnet_warp.algos.utils import seed_everything
    from casnet_warp.envs import FamilyVecEnv
    from robots import registry
    from robots.manipulator import make_manipulator

    seed_everything(0)
    if case.startswith("arm"):
        if case == "arm2-expert-64":
            robot, hidden = make_manipulator("Arm2", [0.3] * 2, [30.0] * 2, [10.0] * 2,
                                             [80.0] * 2), (64, 64)
        else:
            robot, hidden = "Manipulator-v5-00", (256, 256, 256)
        env = FamilyVecEnv([robot], 2, task={"max_steps": 50})
        cfg = DDPGHERConfig(lr_actor=1e-3, lr_critic=1e-3, batch_size=256, action_l2=1.0,
                            updates_per_world_episode=1)
        net = {"policy": {"hidden": hidden}, "q": {"hidden": hidden}}
        algo = DDPGHER(env, arch="expert", net_kwargs=net, config=cfg, seed=0)
    else:
        if case == "crawler-expert-256":
            robots, arch, net = ["Quadruped-v10"], "expert", {
                "policy": {"hidden": (256, 256)}, "q": {"hidden": (256, 256)}}
        else:
            robots, arch, net = registry.names("crawler", split="train")[:4], "casnet", None
        env = FamilyVecEnv(robots, 2, backend="mujoco", task={"max_steps": 50})
        cfg = SACConfig(batch_size=256, learning_starts=256, updates_per_env_step=0.01,
                        steps_per_iteration=25)
        algo = SAC(env, arch=arch, net_kwargs=net, config=cfg, seed=0)
    algo.learn(fill)
    return algo


def time_steps(algo, steps: int) -> float:
    t0 = time.perf_counter()
    for _ in range(steps):
        algo._update()
    return (time.perf_counter() - t0) / steps


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", nargs="+", default=["arm-expert-256", "arm2-expert-64",
                                                   "crawler-expert-256", "crawler-casnet",
                                                   "study-crawler-casnet",
                                                   "study-manipulator-expert"])
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    if args.quick:
        args.steps, args.repeats = 5, 2
    torch.set_num_threads(1)
    print("| case | before: ms per gradient step | now | before / now |")
    print("|---|---:|---:|---:|")
    for case in args.cases:
        with before():
            old = build(case, 600)
        new = build(case, 600)
        times = {"before": [], "now": []}
        with before():
            time_steps(old, 2)
        time_steps(new, 2)
        for _ in range(args.repeats):
            with before():
                times["before"].append(time_steps(old, args.steps))
            times["now"].append(time_steps(new, args.steps))
        b, n = (statistics.median(times[k]) * 1e3 for k in ("before", "now"))
        print(f"| {case} | {b:.2f} | {n:.2f} | {b / n:.2f}x |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
