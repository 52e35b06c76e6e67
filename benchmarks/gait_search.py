"""How fast can a crawler walk at all? Cross-entropy search over open-loop gaits.

    python benchmarks/gait_search.py [--robot Quadruped-v10] [--gear 150 75] [--min-z 0.2 0]

Each gait drives every actuator with ``offset + amplitude * sin(2 pi f t + phase)`` (one
frequency per gait, per-actuator amplitude, phase and offset), clipped to the control range.
The search (cross-entropy method, 64 gaits per generation, the best 8 refit a diagonal
Gaussian) maximises the mean forward speed along +y over ``--steps`` env steps on the mujoco
backend, counting a gait that leaves the survival band as stopped there (its speed is its
travel over the whole horizon). For every (gear, survival band) pair it prints the best
gait's speed, its task return over the horizon, and the zero action's return beside it: an
upper-bound-free, learner-free check of whether the env admits walking, and how much walking
is worth in return.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from casnet_warp.envs.rollout import first_episode_totals  # noqa: E402


def with_gear(robot, gear: float):
    """``robot`` with every actuator's gear set to ``gear``."""
    return robot.map_links(
        lambda _, ln: ln if ln.actuator is None
        else dataclasses.replace(ln, actuator=dataclasses.replace(ln.actuator, gear=gear)))


def evaluate(env, params: np.ndarray, T: int):
    """Mean speed (m/s) and return of each gait in ``params`` (N, 1 + 3A)."""
    A = env.max_actuators
    freq = params[:, 0]
    amp, phase, off = params[:, 1:1 + A], params[:, 1 + A:1 + 2 * A], params[:, 1 + 2 * A:]
    dt = float(env.dt[0])
    tot = first_episode_totals(env, sine_gait(freq, amp, phase, off, dt), T, seed=0)
    return (tot.forward / (T * dt)).numpy(), tot.returns.numpy(), (~tot.ended).numpy()


def sine_gait(freq: np.ndarray, amp: np.ndarray, phase: np.ndarray, off: np.ndarray,
              dt: float):
    """The open-loop policy ``clip(off + amp sin(2 pi freq t + phase), -1, 1)`` of N gaits
    (freq (N,), the others (N, A)) as ``act(obs)``, advancing ``t`` by ``dt`` a call."""
    t = 0

    def act(obs):
        nonlocal t
        a = np.clip(off + amp * np.sin(2 * np.pi * freq[:, None] * t * dt + phase), -1, 1)
        t += 1
        return torch.from_numpy(a).float()

    return act


def search(robot, T: int, gens: int, pop: int, seed: int, task: dict):
    from casnet_warp.envs import FamilyVecEnv

    env = FamilyVecEnv([robot], pop, backend="mujoco", task={"max_steps": T, **task},
                       autoreset=False)
    A = env.max_actuators
    rng = np.random.default_rng(seed)
    lo = np.r_[0.5, np.zeros(A), np.full(A, -np.pi), np.full(A, -1.0)]
    hi = np.r_[4.0, np.ones(A), np.full(A, np.pi), np.ones(A)]
    mu = (lo + hi) / 2
    sd = (hi - lo) / 4
    best = (-np.inf, None, None, None)
    for _ in range(gens):
        x = np.clip(mu + sd * rng.standard_normal((pop, mu.size)), lo, hi)
        v, ret, alive = evaluate(env, x, T)
        elite = np.argsort(-v)[: pop // 8]
        mu, sd = x[elite].mean(0), x[elite].std(0) + 0.02 * (hi - lo)
        i = int(np.argmax(v))
        if v[i] > best[0]:
            best = (float(v[i]), float(ret[i]), bool(alive[i]), x[i])
    zero = np.zeros((1, mu.size))
    zenv = FamilyVecEnv([robot], 1, backend="mujoco", task={"max_steps": T, **task},
                        autoreset=False)
    zv, zret, _ = evaluate(zenv, zero, T)
    return best, float(zret[0])


def main() -> int:
    from robots import registry

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robot", default="Quadruped-v10")
    # default: the robot's own gear (150 on the authors' crawlers; the old robots had 3)
    p.add_argument("--gear", type=float, nargs="+", default=[150.0])
    p.add_argument("--min-z", type=float, nargs="+", default=[None])
    p.add_argument("--ctrl-weight", type=float, default=None)
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--gens", type=int, default=8)
    p.add_argument("--pop", type=int, default=64)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    base = registry.get(args.robot)
    task = {} if args.ctrl_weight is None else {"ctrl_weight": args.ctrl_weight}
    print(f"# gait search on {args.robot}: {args.gens} x {args.pop} gaits, {args.steps} steps")
    print("| gear | survival band min z | best speed (m/s) | its return | survived | "
          "zero-action return | wall (s) |")
    print("|---:|---:|---:|---:|---|---:|---:|")
    for gear in args.gear:
        for mz in args.min_z:
            robot = with_gear(base, gear)
            if mz is not None:
                robot = dataclasses.replace(robot, tags={**robot.tags, "healthy_min_z": mz})
            t0 = time.perf_counter()
            (v, ret, alive, _), zret = search(robot, args.steps, args.gens, args.pop,
                                               args.seed, task)
            band = robot.tags.get("healthy_min_z")
            print(f"| {gear:g} | {band:g} | {v:.3f} | {ret:.1f} | {alive} | {zret:.1f} | "
                  f"{time.perf_counter() - t0:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
