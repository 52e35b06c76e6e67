"""Simulator throughput, side by side: warp, mjwarp and mujoco on the same robots and MJCF.

    python benchmarks/sim_throughput.py            # default run (a few minutes on 2 cores)
    python benchmarks/sim_throughput.py --quick    # smoke run (8 worlds per robot, few steps)

Throughput is world-steps per second: physics steps (``frame_skip`` per ``step()`` call) times
worlds, divided by wall-clock seconds of ``step()`` calls (median of several repeats after a
warm-up; construction and compilation are not timed). MuJoCo C on all cores (``mujoco``) is the
baseline of the ratio columns. Families: (a) the 18 reachers, (b) 30 manipulators (every 9th of
the 270, 10 per DOF count), (c) the 19 training crawlers; each robot gets the same number of
worlds, all backends the robot's own options (RK4, its timestep and frame_skip) and MJCF.

The last column is the warp backend's differentiable rollout: (forward + backward) time over
forward time, from ``WarpSimulator.forward_backward`` (``LeggedWarpSimulator.forward_backward``
for the crawlers; n/a where the hook or the backend is missing).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np
import torch

# Worlds per robot and step() calls per timed repeat, per family.
DEFAULTS = {
    "reachers": (64, 20),
    "manipulators": (32, 8),
    "crawlers": (32, 4),
}
QUICK = {"reachers": (8, 3), "manipulators": (8, 2), "crawlers": (8, 2)}
BACKENDS = ("warp", "mjwarp", "mujoco")


def family_robots(name: str):
    from robots import registry

    if name == "reachers":
        return list(registry.family("reacher").robots)
    if name == "manipulators":
        return list(registry.family("manipulator").robots[::9])
    if name == "crawlers":
        return list(registry.family("crawler").train)
    raise ValueError(f"unknown family {name!r}")


def make(backend: str, robots, wpr: int):
    """The simulator, or a string saying why there is none."""
    if backend == "warp":
        try:
            from casnet_warp.sim import make_simulator
        except ImportError as exc:
            return f"n/a (import failed: {exc})"
        # crawlers: the legged simulator (floating base, smooth contact)
        return make_simulator(robots, wpr, backend="warp")
    if backend == "mjwarp":
        from casnet_warp.sim.mjwarp_backend import MjWarpSimulator

        return MjWarpSimulator(robots, wpr)
    from casnet_warp.sim.mujoco_backend import MujocoSimulator

    return MujocoSimulator(robots, wpr, nthread=os.cpu_count())


def controls(sim, seed: int, n: int) -> list[torch.Tensor]:
    """``n`` random control tensors in [-1, 1] of the simulator's dtype (pre-generated, so
    drawing them is not timed)."""
    g = torch.Generator().manual_seed(seed)
    dtype = sim.qpos.dtype
    return [
        (torch.rand(tuple(sim.ctrl.shape), generator=g, dtype=torch.float64) * 2 - 1).to(dtype)
        for _ in range(n)
    ]


def throughput(sim, steps: int, repeats: int, warmup: int = 2) -> float:
    """Median world-steps per second of ``step()`` over ``repeats`` runs of ``steps`` calls."""
    fs = np.asarray([sim.robots[int(r)].options.frame_skip for r in sim.world_robot])
    world_steps = int(fs.sum()) * steps
    us = controls(sim, 0, steps)
    for u in us[:warmup]:
        sim.step(u)
    rates = []
    for _ in range(repeats):
        sim.reset()
        t0 = time.perf_counter()
        for u in us:
            sim.step(u)
        rates.append(world_steps / (time.perf_counter() - t0))
    return float(np.median(rates))


def fwd_bwd_ratio(sim, steps: int, repeats: int) -> str:
    hook = getattr(sim, "forward_backward", None)
    if hook is None:
        return "n/a (no hook)"
    seq = torch.stack(controls(sim, 1, steps)).to(sim.qpos.dtype)
    hook(seq, repeats=1)  # compile / capture
    sim.reset()
    r = hook(seq, repeats=repeats)
    return f"{(r['forward_s'] + r['backward_s']) / r['forward_s']:.2f}"


def fmt_rate(x) -> str:
    return f"{x / 1e3:,.1f}k" if isinstance(x, float) else str(x)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smoke run: 8 worlds/robot, few steps")
    ap.add_argument("--families", nargs="+", default=list(DEFAULTS), choices=list(DEFAULTS))
    ap.add_argument("--backends", nargs="+", default=list(BACKENDS), choices=list(BACKENDS))
    ap.add_argument("--worlds", type=int, default=None, help="worlds per robot (all families)")
    ap.add_argument("--steps", type=int, default=None, help="step() calls per repeat")
    ap.add_argument("--repeats", type=int, default=None, help="timed repeats (median)")
    args = ap.parse_args(argv)
    sizes = QUICK if args.quick else DEFAULTS
    repeats = args.repeats or (2 if args.quick else 3)

    import mujoco
    import warp as wp

    from casnet_warp.sim import quiet_warp

    quiet_warp()
    print(
        f"# Simulator throughput ({'quick' if args.quick else 'default'} run)\n\n"
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs (load average "
        f"{os.getloadavg()[0]:.1f} at start); python "
        f"{sys.version.split()[0]}, torch {torch.__version__}, warp {wp.__version__}, "
        f"mujoco {mujoco.__version__}.\n"
        f"World-steps/s = physics steps x worlds / wall-clock s of step() (median of {repeats}); "
        f"ratio = backend / mujoco (MuJoCo C, {os.cpu_count()} threads).\n",
        flush=True,
    )
    rows = []
    for fam in args.families:
        robots = family_robots(fam)
        wpr, steps = sizes[fam]
        wpr = args.worlds or wpr
        steps = args.steps or steps
        res: dict[str, object] = {}
        ratio = "n/a"
        for be in args.backends:
            t0 = time.perf_counter()
            sim = make(be, robots, wpr)
            build = time.perf_counter() - t0
            if isinstance(sim, str):
                res[be] = sim
                if be == "warp":
                    ratio = sim
                continue
            res[be] = throughput(sim, steps, repeats)
            if be == "warp":
                ratio = fwd_bwd_ratio(sim, steps, repeats)
            print(
                f"  {fam:12s} {be:7s} {sim.nworld:5d} worlds  build {build:5.1f} s  "
                f"{fmt_rate(res[be])} world-steps/s",
                file=sys.stderr,
                flush=True,
            )
            del sim
        rows.append((fam, len(robots), wpr, res, ratio))

    head = "| family | robots x worlds |"
    sep = "|---|---|"
    for be in args.backends:
        head += f" {be} (world-steps/s) |"
        sep += "---|"
        if be != "mujoco" and "mujoco" in args.backends:
            head += f" {be} / mujoco |"
            sep += "---|"
    head += " warp fwd+bwd / fwd |"
    sep += "---|"
    print(head)
    print(sep)
    for fam, n, wpr, res, ratio in rows:
        line = f"| {fam} | {n} x {wpr} |"
        base = res.get("mujoco")
        for be in args.backends:
            line += f" {fmt_rate(res[be])} |"
            if be != "mujoco" and "mujoco" in args.backends:
                ok = isinstance(res[be], float) and isinstance(base, float)
                line += f" {res[be] / base:.2f}x |" if ok else " n/a |"
        line += f" {ratio} |"
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
