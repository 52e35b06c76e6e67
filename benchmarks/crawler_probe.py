"""Why the crawlers stand still: open-loop gaits and short SAC runs on one crawler.

    python benchmarks/crawler_probe.py gaits [--robot Quadruped-v10]
    python benchmarks/crawler_probe.py sac [--seeds 0 1 2] [--ant-band] [--ctrl-weight 0]

``gaits``: 64 open-loop sinusoid gaits (0.5-4 Hz, amplitude 0.3-1, random phases and
offsets, seed 0) for 200 steps on the mujoco backend: how many terminate because the torso sank
below the survival band, the band, and the fastest mean speeds before the episode ended.
``sac``: the sanity run of ``tests/test_learners.py`` (SAC Expert MLP 64x64, 4 worlds, 4,000
env steps, 25-step episodes) over several seeds, with the default task or the Ant-like band
(``healthy_min_z`` 0) and control weight; prints return and forward travel against the zero
action. docs/learners.md quotes both.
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

from gait_search import sine_gait  # noqa: E402  (the script beside this one)


def gaits(robot_name: str) -> None:
    from casnet_warp.envs import FamilyVecEnv

    N, T = 64, 200
    env = FamilyVecEnv([robot_name], N, backend="mujoco", task={"max_steps": T},
                       autoreset=False)
    env.reset(seed=0)
    A = env.max_actuators
    rng = np.random.default_rng(0)
    freq = rng.uniform(0.5, 4.0, N)
    amp = rng.uniform(0.3, 1.0, (N, A))
    phase = rng.uniform(0, 2 * np.pi, (N, A))
    off = rng.uniform(-0.5, 0.5, (N, A))
    dt = float(env.dt[0])
    lo, hi = float(env._z_lo[0]), float(env._z_hi[0])
    y0 = env.sim.qpos[:, 1].double().clone()
    y_end = y0.clone()
    steps = torch.zeros(N, dtype=torch.float64)
    alive = torch.ones(N, dtype=torch.bool)
    low = torch.zeros(N, dtype=torch.bool)
    act = sine_gait(freq, amp, phase, off, dt)
    for _ in range(T):
        _, _, term, _, _ = env.step(act(None))
        z = env.sim.qpos[:, 2].double()
        y = env.sim.qpos[:, 1].double()
        y_end = torch.where(alive, y, y_end)
        steps += alive.double()
        low |= alive & term & (z < lo)
        alive &= ~term
    v = ((y_end - y0) / (steps * dt)).numpy()
    order = np.argsort(-v)[:5]
    print(f"{robot_name}: survival band [{lo}, {hi}] m")
    print(f"{int(low.sum())}/{N} gaits terminated low within {T} steps")
    print("fastest mean speeds (m/s):", np.round(v[order], 3).tolist(),
          "over steps", steps.numpy()[order].astype(int).tolist())


def _rollout(env, act, T: int) -> tuple[float, float]:
    from casnet_warp.envs.rollout import first_episode_totals

    tot = first_episode_totals(env, act, T, seed=99)
    return float(tot.returns.mean()), float(tot.forward.mean())


def sac(robot_name: str, seeds: list[int], ant_band: bool, ctrl_weight: float) -> None:
    from casnet_warp.algos.sac import SAC, SACConfig
    from casnet_warp.algos.utils import seed_everything
    from casnet_warp.envs import FamilyVecEnv
    from robots import registry

    T = 25
    robot = registry.get(robot_name)
    if ant_band:
        robot = dataclasses.replace(robot, tags={**robot.tags, "healthy_min_z": 0.0})
    task = {"max_steps": T, "ctrl_weight": ctrl_weight}
    for seed in seeds:
        seed_everything(seed)
        env = FamilyVecEnv([robot], 4, backend="mujoco", task=task)
        cfg = SACConfig(lr=1e-3, batch_size=128, learning_starts=400, updates_per_env_step=0.25,
                        learn_alpha=True, tau=0.02, steps_per_iteration=25)
        net = {"policy": {"hidden": (64, 64)}, "q": {"hidden": (64, 64)}}
        algo = SAC(env, arch="expert", net_kwargs=net, config=cfg, seed=seed)
        t0 = time.perf_counter()
        algo.learn(4000)
        wall = time.perf_counter() - t0
        ev = FamilyVecEnv([robot], 8, backend="mujoco", task=task)
        z = _rollout(ev, lambda o, ev=ev: torch.zeros(8, ev.max_actuators), T)
        ids = torch.zeros(8, dtype=torch.long)
        p = _rollout(ev, lambda o, a=algo, ids=ids: a.predict(o, robot=ids), T)
        print(f"seed {seed}: {wall:.0f} s, {algo.n_updates} updates; zero action return "
              f"{z[0]:.2f} ({100 * z[1]:.1f} cm), SAC {p[0]:.2f} ({100 * p[1]:.1f} cm)",
              flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("what", choices=["gaits", "sac"])
    ap.add_argument("--robot", default="Quadruped-v10")
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--ant-band", action="store_true")
    ap.add_argument("--ctrl-weight", type=float, default=0.5)
    args = ap.parse_args()
    torch.set_num_threads(1)
    if args.what == "gaits":
        gaits(args.robot)
    else:
        sac(args.robot, args.seeds, args.ant_band, args.ctrl_weight)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
