"""Cost of building observations next to the cost of the simulator step, in one run.

For each family: the registry's robots x ``--worlds`` worlds each, on the family's default
backend (or ``--backend``). Timed separately, per world-step (total time / (steps * nworld)):

* ``sim``: ``Simulator.step`` alone;
* ``obs paper`` / ``obs rich``: ``ObsBuilder.build`` of the paper's / the rich feature set,
  as the env calls it (tip positions from the simulator's ``site_xpos``; the rich set runs
  batched forward kinematics over every world for ``link_end``);
* ``fk``: ``FamilyKinematics.forward`` alone;
* ``env``: a whole ``FamilyVecEnv.step`` (action checks, sim, reward, obs, autoreset).

Ratios are printed against ``sim``. Run:

    python benchmarks/obs_cost.py                    # all families, 16 worlds per robot
    python benchmarks/obs_cost.py --families reacher --worlds 64 --steps 50 --repeats 7
"""

from __future__ import annotations

import argparse
import time

import torch

from casnet_warp.envs.vector import FamilyVecEnv
from kinematics.features import ObsBuilder
from robots import registry


def _time_all(fns: dict, steps: int, repeats: int) -> dict[str, float]:
    """Seconds per call of each function: round-robin over ``repeats`` rounds of ``steps``
    calls each, the fastest round kept (the machine may be shared: the minimum is the least
    disturbed estimate, and interleaving exposes every function to the same load)."""
    best = {k: float("inf") for k in fns}
    for fn in fns.values():
        fn()
    for _ in range(repeats):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            for _ in range(steps):
                fn()
            best[k] = min(best[k], (time.perf_counter() - t0) / steps)
    return best


def bench_family(
    family: str, worlds: int, steps: int, repeats: int, backend: str | None, max_robots: int
):
    names = registry.names(family=family)[:max_robots]
    env = FamilyVecEnv(names, worlds, backend=backend, seed=0)
    env.reset(seed=0)
    n = env.num_envs
    gen = torch.Generator().manual_seed(0)
    actions = torch.rand(n, env.max_actuators, generator=gen) * 2 - 1
    ctrl = env.check_actions(actions).to(env.sim.qpos.dtype)
    rich = ObsBuilder(env.robots, env.world_robot, "rich", family=family,
                      kinematics=env.kinematics)
    goal = env.goal if env.goal_dim else None
    rich_goal = goal if rich.features.needs_goal else None

    sites = env.sim.site_xpos
    t = _time_all(
        {
            "sim": lambda: env.sim.step(ctrl),
            # As the env builds them: tips from the simulator's sites, FK only for link_end.
            "obs paper": lambda: env.builder.build(env.sim.qpos, env.sim.qvel, goal=goal,
                                                   site_xpos=sites),
            "obs rich": lambda: rich.build(env.sim.qpos, env.sim.qvel, goal=rich_goal,
                                           site_xpos=sites),
            "fk": lambda: env.kinematics.forward(env.sim.qpos),
            "env": lambda: env.step(actions),
        },
        steps,
        repeats,
    )
    return {
        "family": family,
        "backend": env.backend,
        "robots": len(names),
        "nworld": n,
        **{k: v / n for k, v in t.items()},
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--families", nargs="+", default=["reacher", "crawler", "manipulator"])
    p.add_argument("--worlds", type=int, default=16, help="worlds per robot")
    p.add_argument("--steps", type=int, default=20, help="timed calls per round")
    p.add_argument("--repeats", type=int, default=5, help="rounds (the fastest is kept)")
    p.add_argument("--backend", default=None, help="override the family default backend")
    p.add_argument("--max-robots", type=int, default=18, help="first N robots of each family")
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: torch default)")
    args = p.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    cols = ["sim", "obs paper", "obs rich", "fk", "env"]
    head = f"{'family':<12}{'backend':<9}{'nworld':>7}" + "".join(f"{c:>12}" for c in cols)
    print("us per world-step (ratio to sim step)")
    print(head)
    for fam in args.families:
        r = bench_family(fam, args.worlds, args.steps, args.repeats, args.backend, args.max_robots)
        line = f"{r['family']:<12}{r['backend']:<9}{r['nworld']:>7}"
        line += "".join(f"{r[c] * 1e6:>12.3f}" for c in cols)
        print(line)
        ratio = f"{'':<12}{'':<9}{'':>7}" + "".join(
            f"{r[c] / r['sim']:>11.2f}x" for c in cols
        )
        print(ratio)


if __name__ == "__main__":
    main()
