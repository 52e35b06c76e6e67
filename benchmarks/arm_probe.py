"""A short DDPG+HER run on one manipulator arm (the sanity run that did not pass).

    python benchmarks/arm_probe.py [--episodes 40] [--seeds 0 1 2] [--threshold 0.05]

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


def main() -> int:
    from casnet_warp.algos.ddpg_her import DDPGHER, DDPGHERConfig
    from casnet_warp.algos.utils import seed_everything
    from casnet_warp.envs import FamilyVecEnv

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--threshold", type=float, default=0.05)
    args = ap.parse_args()
    torch.set_num_threads(1)
    robot, T = "Manipulator-v5-00", 50
    task = {"max_steps": T, "distance_threshold": args.threshold}
    for seed in args.seeds:
        seed_everything(seed)
        env = FamilyVecEnv([robot], 4, task=task)
        cfg = DDPGHERConfig(lr_actor=1e-3, lr_critic=1e-3, batch_size=128, action_l2=0.05,
                            updates_per_world_episode=10, target_update_every=40)
        net = {"policy": {"hidden": (64, 64)}, "q": {"hidden": (64, 64)}}
        algo = DDPGHER(env, arch="expert", net_kwargs=net, config=cfg, seed=seed)
        t0 = time.perf_counter()
        algo.learn(args.episodes * 4 * T)
        wall = time.perf_counter() - t0
        ev = FamilyVecEnv([robot], 20, task=task)
        ids = torch.zeros(20, dtype=torch.long)
        res = {}
        for name, act in (("zero", lambda o, ev=ev: torch.zeros(20, ev.max_actuators)),
                          ("DDPG", lambda o, a=algo, ids=ids: a.predict(o, robot=ids))):
            obs = ev.reset(seed=99)
            for _ in range(T):
                obs, _, _, _, info = ev.step(act(obs))
            res[name] = (float(info["is_success"].mean()), float(info["distance"].mean()))
        print(f"seed {seed}: {wall:.0f} s, {algo.n_updates} updates; zero action success "
              f"{res['zero'][0]:.2f} ({res['zero'][1]:.3f} m), DDPG+HER {res['DDPG'][0]:.2f} "
              f"({res['DDPG'][1]:.3f} m)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
