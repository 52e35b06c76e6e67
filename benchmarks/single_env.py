"""The single-robot gymnasium env against gymnasium's own MuJoCo envs, side by side.

    python benchmarks/single_env.py             # default run (about 3 minutes on 2 cores)
    python benchmarks/single_env.py --quick     # smoke run
    python benchmarks/single_env.py --no-sb3    # env steps only

Part 1, env steps/s with random actions (pre-drawn, uniform in the action space; a reset on
every episode end is timed with the steps, as a learner sees it), each env made with
``gymnasium.make`` (same wrappers for both sides): ``casnet_warp/<robot>`` on its default
backend with the fast path (``fast=True``, the default) and the vector-env path
(``fast=False``, what the env was before), and gymnasium's env of the same robot class:

* Reacher-v20 (2 links, planar, warp backend) vs gymnasium ``Reacher-v5`` (2 links);
* Manipulator-v5-40 (warp backend) vs ``Pusher-v5`` (a 7-DOF arm);
* Quadruped-v10 and Hexapod-v26 (crawlers, MuJoCo C backend) vs ``Ant-v5``.

The envs are timed in turns (one repeat of each, then the next repeat) so that the shared
machine's load falls on all of them alike; each figure is the median over the repeats.

Part 2, Stable-Baselines3 PPO (``MlpPolicy``, 8 envs in a ``DummyVecEnv``, each env wrapped in
``Monitor``; ``n_steps=256``, SB3's other defaults: batch 64, 10 epochs): env-steps/s of
``model.learn`` end to end and of its rollouts alone (``collect_rollouts``), on
``casnet_warp/Reacher-v20`` and on gymnasium's ``Reacher-v5``, in turns as above.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
import warnings

import numpy as np

PAIRS = [
    ("casnet_warp/Reacher-v20", "Reacher-v5"),
    ("casnet_warp/Manipulator-v5-40", "Pusher-v5"),
    ("casnet_warp/Quadruped-v10", "Ant-v5"),
    ("casnet_warp/Hexapod-v26", "Ant-v5"),
]


def make_env(env_id: str, **kw):
    import gymnasium as gym

    import casnet_warp.envs  # noqa: F401  (registers the ids)

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*is out of date.*")
        return gym.make(env_id, **kw)


class Timed:
    """An env stepped ``steps`` times per repeat with pre-drawn random actions."""

    def __init__(self, label: str, env, steps: int, seed: int = 0):
        self.label, self.env, self.steps = label, env, steps
        space = env.action_space
        rng = np.random.default_rng(seed)
        self.actions = rng.uniform(space.low, space.high, (steps, *space.shape)).astype(
            space.dtype)
        env.reset(seed=seed)
        self.rates: list[float] = []

    def run(self) -> None:
        env, acts = self.env, self.actions
        t0 = time.perf_counter()
        for a in acts:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()
        self.rates.append(self.steps / (time.perf_counter() - t0))

    @property
    def median(self) -> float:
        return float(np.median(self.rates))


def env_steps(steps: int, repeats: int) -> list[tuple[str, dict[str, float]]]:
    rows = []
    for ours, theirs in PAIRS:
        timed = [
            Timed("fast", make_env(ours), steps),
            Timed("vector env", make_env(ours, fast=False), steps),
            Timed("gymnasium", make_env(theirs), steps),
        ]
        for t in timed:
            t.run()  # warm-up (kernel loading, first resets)
            t.rates.clear()
        for _ in range(repeats):
            for t in timed:
                t.run()
        res = {t.label: t.median for t in timed}
        rows.append((f"{ours.split('/')[1]} vs {theirs}", res))
        print(f"  {ours} {res}", file=sys.stderr, flush=True)
        for t in timed:
            t.env.close()
    return rows


def sb3_ppo(total: int, repeats: int) -> dict[str, dict[str, float]]:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    torch.set_num_threads(1)
    out: dict[str, dict[str, list[float]]] = {}
    models = {}
    for env_id in ("casnet_warp/Reacher-v20", "Reacher-v5"):
        vec = DummyVecEnv([lambda e=env_id: Monitor(make_env(e)) for _ in range(8)])
        vec.seed(0)
        models[env_id] = PPO("MlpPolicy", vec, n_steps=256, seed=0, device="cpu", verbose=0)
        models[env_id].learn(256 * 8)  # warm-up
        out[env_id] = {"learn": [], "rollout": []}
    for _ in range(repeats):
        for env_id, model in models.items():
            t0 = time.perf_counter()
            model.learn(total, reset_num_timesteps=False)
            out[env_id]["learn"].append(total / (time.perf_counter() - t0))
            # rollouts alone: SB3's own collection loop (policy inference + env steps)
            from stable_baselines3.common.callbacks import BaseCallback

            class _Nop(BaseCallback):
                def _on_step(self) -> bool:
                    return True

            cb = _Nop()
            cb.init_callback(model)
            t0 = time.perf_counter()
            model.collect_rollouts(model.env, cb, model.rollout_buffer, model.n_steps)
            out[env_id]["rollout"].append(model.n_steps * 8 / (time.perf_counter() - t0))
    for model in models.values():
        model.env.close()
    return {k: {m: float(np.median(v)) for m, v in d.items()} for k, d in out.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smoke run")
    ap.add_argument("--steps", type=int, default=None, help="env steps per repeat (part 1)")
    ap.add_argument("--repeats", type=int, default=None, help="timed repeats (median)")
    ap.add_argument("--no-sb3", action="store_true", help="skip part 2 (SB3 PPO)")
    args = ap.parse_args(argv)
    steps = args.steps or (200 if args.quick else 2000)
    repeats = args.repeats or (2 if args.quick else 5)

    import gymnasium
    import mujoco
    import torch
    import warp as wp

    from casnet_warp.sim import quiet_warp

    quiet_warp()
    print(
        f"# Single-robot env throughput ({'quick' if args.quick else 'default'} run)\n\n"
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs (load average "
        f"{os.getloadavg()[0]:.1f} at start); python {sys.version.split()[0]}, torch "
        f"{torch.__version__}, warp {wp.__version__}, mujoco {mujoco.__version__}, gymnasium "
        f"{gymnasium.__version__}. Env steps/s, median of {repeats} repeats of {steps} steps "
        "(random actions, resets included).\n",
        flush=True,
    )
    rows = env_steps(steps, repeats)
    print("| ours vs gymnasium | ours, fast | ours, vector-env path | gymnasium | fast / "
          "gymnasium | fast / vector-env path |")
    print("|---|---|---|---|---|---|")
    for name, r in rows:
        print(f"| {name} | {r['fast']:,.0f} | {r['vector env']:,.0f} | {r['gymnasium']:,.0f} | "
              f"{r['fast'] / r['gymnasium']:.2f}x | {r['fast'] / r['vector env']:.2f}x |")
    if not args.no_sb3:
        total = 256 * 8 * (1 if args.quick else 4)
        res = sb3_ppo(total, 1 if args.quick else 3)
        ours, theirs = res["casnet_warp/Reacher-v20"], res["Reacher-v5"]
        print(f"\nSB3 PPO (MlpPolicy, 8 envs, n_steps 256, 1 torch thread), env-steps/s, median "
              f"of {1 if args.quick else 3} repeats of learn({total}) and of one rollout:\n")
        print("| env | learn (end to end) | rollouts alone |")
        print("|---|---|---|")
        print(f"| casnet_warp/Reacher-v20 | {ours['learn']:,.0f} | {ours['rollout']:,.0f} |")
        print(f"| gymnasium Reacher-v5 | {theirs['learn']:,.0f} | {theirs['rollout']:,.0f} |")
        print(f"| ours / gymnasium | {ours['learn'] / theirs['learn']:.2f}x | "
              f"{ours['rollout'] / theirs['rollout']:.2f}x |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
