"""Crawler physics side by side: MuJoCo C's rollout, our MuJoCo C backend, the legged Warp
simulator on one and two threads, and the crawler vector env on both backends.

    python benchmarks/crawler_throughput.py                 # 19 training crawlers x 32 worlds
    python benchmarks/crawler_throughput.py --worlds 2      # the crawler study's 2 worlds
    python benchmarks/crawler_throughput.py --quick         # smoke run

Every system steps the same robots (the 19 training crawlers), the same number of worlds of
each, with uniform random controls in [-1, 1] held for an env step (``frame_skip`` = 5
physics steps of 10 ms). Figures are env steps per second (world-steps of one env step each;
multiply by 5 for physics steps), the median over repeats, the systems timed in turns (one
repeat of each, then the next) so that the shared machine's load falls on all alike.

* ``mujoco.rollout``: MuJoCo C's own batched rollout (``mujoco.rollout.Rollout`` with a
  persistent pool of ``--threads`` threads), one call per group of same-sized models (it
  needs one size signature per call), ``nstep = steps * frame_skip`` per call: the baseline of
  the ratio column. It records the state after every physics step and keeps no state between
  calls; nothing here resets or observes anything.
* ``MujocoSimulator``: the project's MuJoCo C backend (``mujoco.batch.Batch``), as before this
  change (one ``Batch`` per group, each with a ``--threads`` pool: ``per-group pools``) and
  now (groups cut into pieces, one thread each, stepped by a ``--threads`` Python pool).
* ``LeggedWarpSimulator``: the legged Warp kernels (float32, the training dtype), graph
  captured, on 1 and ``--threads`` threads.
* ``FamilyVecEnv``: a full env step (controls checked and clamped, physics, reward,
  termination, same-step autoreset, CascadeObs of the paper features) on ``mujoco`` and
  ``warp``.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np
import torch


def _robots():
    from robots import registry

    return list(registry.family("crawler").train)


class _RolloutBaseline:
    """mujoco.rollout over groups of same-sized models."""

    def __init__(self, robots, worlds: int, steps: int, threads: int, seed: int = 0):
        import mujoco
        from mujoco import rollout

        from casnet_warp.sim.mujoco_backend import compile_robots, group_key

        compiled = compile_robots(robots)
        groups: dict = {}
        for c in compiled:
            groups.setdefault(group_key(c.model), []).append(c)
        rng = np.random.default_rng(seed)
        self.calls = []
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        for cs in groups.values():
            models = [c.model for c in cs for _ in range(worlds)]
            fs = cs[0].robot.options.frame_skip
            d = mujoco.MjData(models[0])
            states = []
            for m in models:
                dm = mujoco.MjData(m)
                mujoco.mj_forward(m, dm)
                s = np.empty(mujoco.mj_stateSize(m, spec))
                mujoco.mj_getState(m, dm, s, spec)
                states.append(s)
            ctrl = rng.uniform(-1, 1, (len(models), steps, models[0].nu))
            ctrl = np.repeat(ctrl, fs, axis=1)  # held for the env step's physics steps
            datas = [mujoco.MjData(models[0]) for _ in range(threads)]
            self.calls.append((models, datas, np.stack(states), ctrl))
            del d
        self.nworld = sum(len(m) for m, *_ in self.calls)
        self.steps = steps
        self._pool = rollout.Rollout(nthread=threads) if threads > 1 else None
        self._rollout = rollout

    def run(self) -> None:
        for models, datas, s0, ctrl in self.calls:
            if self._pool is not None:
                self._pool.rollout(models, datas, s0, ctrl)
            else:
                self._rollout.rollout(models, datas[0], s0, ctrl)


class _PerGroupPools:
    """The MuJoCo C backend as it was: one Batch per group, each with its own thread pool."""

    def __init__(self, robots, worlds: int, threads: int):
        import mujoco
        from mujoco import batch as mj_batch

        from casnet_warp.sim.mujoco_backend import compile_robots, group_key

        compiled = compile_robots(robots)
        groups: dict = {}
        for c in compiled:
            groups.setdefault(group_key(c.model), []).append(c)
        self.batches = []
        for cs in groups.values():
            models = [c.model for c in cs for _ in range(worlds)]
            b = mj_batch.Batch(models[0], nsim=len(models), nthread=threads)
            b.set_models(models)
            b.reset()
            self.batches.append((b, b.bind("ctrl"), cs[0].robot.options.frame_skip))
        self.nworld = sum(b.nsim for b, *_ in self.batches)
        self._stage = mujoco.mjtStage.mjSTAGE_POS
        self._rng = np.random.default_rng(0)

    def step(self) -> None:
        for b, ctrl, fs in self.batches:
            ctrl[:] = self._rng.uniform(-1, 1, ctrl.shape)
            b.step(None, nstep=fs, stage=self._stage)


def _timed(label: str, fn, nworld: int, calls: int, steps_per_call: int = 1) -> dict:
    """A system timed as ``calls`` calls of ``fn``, each ``steps_per_call`` env steps of
    ``nworld`` worlds."""
    return {"label": label, "fn": fn, "nworld": nworld, "calls": calls,
            "per_call": steps_per_call, "rates": []}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--worlds", type=int, default=32, help="worlds per robot")
    ap.add_argument("--steps", type=int, default=None, help="env steps per repeat")
    ap.add_argument("--repeats", type=int, default=None)
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 2)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    steps = args.steps or (2 if args.quick else 10)
    repeats = args.repeats or (2 if args.quick else 5)
    worlds = 4 if args.quick and args.worlds == 32 else args.worlds

    import mujoco
    import warp as wp

    from casnet_warp.envs import FamilyVecEnv
    from casnet_warp.sim import quiet_warp
    from casnet_warp.sim.mujoco_backend import MujocoSimulator
    from casnet_warp.sim.warp_legged import LeggedWarpSimulator

    quiet_warp()
    robots = _robots()
    print(
        f"# Crawler physics throughput ({len(robots)} training crawlers x {worlds} worlds)\n\n"
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs (load average "
        f"{os.getloadavg()[0]:.1f} at start); torch {torch.__version__}, warp {wp.__version__}, "
        f"mujoco {mujoco.__version__}; {args.threads} threads where a system has threads. Env "
        f"steps/s (one env step = 5 physics steps per world), median of {repeats} repeats of "
        f"{steps} env steps, random controls.\n",
        flush=True,
    )
    g = torch.Generator().manual_seed(0)
    systems = []

    base = _RolloutBaseline(robots, worlds, steps, args.threads)
    systems.append(_timed(f"mujoco.rollout ({args.threads} threads)", base.run, base.nworld, 1,
                          steps))

    old = _PerGroupPools(robots, worlds, args.threads)
    systems.append(_timed("MujocoSimulator, per-group pools (before)", old.step, old.nworld,
                          steps))
    mj = MujocoSimulator(robots, worlds, nthread=args.threads)
    u_mj = torch.rand(mj.nworld, mj.ctrl.shape[1], generator=g, dtype=torch.float64) * 2 - 1
    systems.append(_timed("MujocoSimulator, pieces over a thread pool (now)",
                          lambda: mj.step(u_mj), mj.nworld, steps))
    for nt in sorted({1, args.threads}):
        sim = LeggedWarpSimulator(robots, worlds, nthread=nt)
        u = torch.rand(sim.nworld, sim.nu_max, generator=g) * 2 - 1
        sim.step(u)  # compile / capture
        systems.append(_timed(f"LeggedWarpSimulator, {nt} thread{'s' if nt > 1 else ''}",
                              lambda s=sim, u=u: s.step(u), sim.nworld, steps))
    for be in ("mujoco", "warp"):
        env = FamilyVecEnv(robots, worlds, backend=be)
        env.reset(seed=0)
        acts = [torch.rand(env.num_envs, env.max_actuators, generator=g) * 2 - 1
                for _ in range(steps)]
        it = iter([])

        def env_step(env=env, acts=acts):
            nonlocal it
            a = next(it, None)
            if a is None:
                it = iter(acts)
                a = next(it)
            env.step(a)

        env.step(acts[0])
        systems.append(_timed(f"FamilyVecEnv on {be} (full env step)", env_step,
                              env.num_envs, steps))

    for s in systems:  # warm-up
        s["fn"]()
    for _ in range(repeats):
        for s in systems:
            t0 = time.perf_counter()
            for _ in range(s["calls"]):
                s["fn"]()
            el = time.perf_counter() - t0
            s["rates"].append(s["nworld"] * s["calls"] * s["per_call"] / el)
        print("  " + ", ".join(f"{s['label'].split(' (')[0]}: {s['rates'][-1]:,.0f}"
                               for s in systems), file=sys.stderr, flush=True)
    ref = float(np.median(systems[0]["rates"]))
    print("| system | env steps/s | x mujoco.rollout |")
    print("|---|---|---|")
    for s in systems:
        r = float(np.median(s["rates"]))
        print(f"| {s['label']} | {r:,.0f} | {r / ref:.2f}x |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
