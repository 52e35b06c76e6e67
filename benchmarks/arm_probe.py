"""Short DDPG+HER runs on one manipulator arm: the study's 5-DOF arm, and the test suite's
2-DOF sanity arm.

    python benchmarks/arm_probe.py [--episodes 40] [--seeds 0 1 2] [--threshold 0.05]
    python benchmarks/arm_probe.py --sanity [--seeds 0 1 2] [--steps 12000 16000 20000]

``--sanity``: the settings of ``tests/test_learners.py::
test_ddpg_her_expert_reaches_goals_with_a_two_joint_arm`` (2-DOF arm at the family's nominal
DOVs, HER recipe: lr 1e-3, batch 256, action penalty 1, 40 gradient steps per world-episode;
64x64, 2 worlds), evaluated on 50 goals after each of ``--steps`` env steps.

Without it:
Expert MLP 64x64, 4 worlds of Manipulator-v5-00, the study's DDPG+HER settings (lr 1e-3,
action L2 0.05, batch 128), 10 gradient steps per world-episode, target update every 40, TD
target clipped to the 0/1 reward's returns; ``--episodes`` vector episodes of 50 steps. Prints
success at the last step and the final fingertip distance on 20 goals against the zero action.
docs/learners.md quotes it.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def final_step(ev, act, T: int) -> tuple[float, float]:
    """Success and fingertip distance (m) at the last of ``T`` steps of ``act`` on the
    evaluation goals of ``ev`` (seed 99), averaged over its worlds."""
    obs = ev.reset(seed=99)
    for _ in range(T):
        obs, _, _, _, info = ev.step(act(obs))
    return float(info["is_success"].mean()), float(info["distance"].mean())


def expert(robot, worlds: int, task: dict, seed: int, **config):
    """A seeded DDPG+HER Expert (MLP 64x64, lr 1e-3) on ``worlds`` worlds of ``robot``;
    ``config``: the other DDPGHERConfig fields."""
    from casnet_warp.algos.ddpg_her import DDPGHER, DDPGHERConfig
    from casnet_warp.algos.utils import seed_everything
    from casnet_warp.envs import FamilyVecEnv

    seed_everything(seed)
    env = FamilyVecEnv([robot], worlds, task=task)
    cfg = DDPGHERConfig(lr_actor=1e-3, lr_critic=1e-3, **config)
    net = {"policy": {"hidden": (64, 64)}, "q": {"hidden": (64, 64)}}
    return DDPGHER(env, arch="expert", net_kwargs=net, config=cfg, seed=seed)


def main() -> int:
    from casnet_warp.envs import FamilyVecEnv

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--threshold", type=float, default=0.05)
    ap.add_argument("--sanity", action="store_true")
    ap.add_argument("--steps", nargs="+", type=int, default=[12_000, 16_000, 20_000])
    args = ap.parse_args()
    torch.set_num_threads(1)
    if args.sanity:
        return sanity(args)
    robot, T = "Manipulator-v5-00", 50
    task = {"max_steps": T, "distance_threshold": args.threshold}
    for seed in args.seeds:
        algo = expert(robot, 4, task, seed, batch_size=128, action_l2=0.05,
                      updates_per_world_episode=10, target_update_every=40)
        t0 = time.perf_counter()
        algo.learn(args.episodes * 4 * T)
        wall = time.perf_counter() - t0
        ev = FamilyVecEnv([robot], 20, task=task)
        ids = torch.zeros(20, dtype=torch.long)
        res = {"zero": final_step(ev, lambda o, ev=ev: torch.zeros(20, ev.max_actuators), T),
               "DDPG": final_step(ev, lambda o, a=algo, ids=ids: a.predict(o, robot=ids), T)}
        print(f"seed {seed}: {wall:.0f} s, {algo.n_updates} updates; zero action success "
              f"{res['zero'][0]:.2f} ({res['zero'][1]:.3f} m), DDPG+HER {res['DDPG'][0]:.2f} "
              f"({res['DDPG'][1]:.3f} m)", flush=True)
    return 0


def sanity(args) -> int:
    from casnet_warp.envs import FamilyVecEnv
    from robots.manipulator import make_manipulator

    T, n_eval = 50, 50
    robot = make_manipulator("Arm2-sanity", [0.3] * 2, [30.0] * 2, [10.0] * 2, [80.0] * 2)
    task = {"max_steps": T, "distance_threshold": args.threshold}
    for seed in args.seeds:
        algo = expert(robot, 2, task, seed, batch_size=256, action_l2=1.0,
                      updates_per_world_episode=40, target_update_every=40)
        ev = FamilyVecEnv([robot], n_eval, task=task)
        ids = torch.zeros(n_eval, dtype=torch.long)
        zero = final_step(ev, lambda o, ev=ev: torch.zeros(n_eval, ev.max_actuators), T)
        t0 = time.perf_counter()
        for steps in args.steps:
            algo.learn(steps)
            s, d = final_step(ev, lambda o, a=algo, ids=ids: a.predict(o, robot=ids), T)
            print(f"seed {seed}: {algo.num_steps} env steps, {algo.n_updates} updates, "
                  f"{time.perf_counter() - t0:.0f} s: success {s:.2f}, final distance {d:.3f} m "
                  f"(zero action {zero[0]:.2f}, {zero[1]:.3f} m)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
