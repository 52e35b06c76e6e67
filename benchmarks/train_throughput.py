"""Training throughput of the learners, side by side with Stable-Baselines3 on the same robots.

    python benchmarks/train_throughput.py                  # default run (~15-25 min, 2 cores)
    python benchmarks/train_throughput.py --quick          # smoke run (a minute or two)
    python benchmarks/train_throughput.py --families reacher --policies casnet --settings paper
    python benchmarks/train_throughput.py --compare-packed # also the update path before stacking

For each family's algorithm (reacher: PPO, crawler: SAC, manipulator: DDPG+HER) and each policy
(casnet, hcp_i, expert) on the family's training robots, at the paper's settings and at the
settings the studies use (``experiments.studies``), it measures

- rollout env-steps/s: stochastic policy inference + env step (worlds x vector steps / s);
- update: gradient steps/s and samples/s at the batch size used (PPO: the minibatches of one
  rollout, samples counted once per epoch; SAC, DDPG+HER: replay minibatches);
- end to end env-steps/s: ``learn`` for one whole iteration (PPO: a rollout and its update;
  SAC: ``steps_per_iteration`` vector steps with their gradient steps; DDPG+HER: a vector
  episode and its gradient steps), after the replay holds its first minibatches.

and, in the same process, Stable-Baselines3 (PPO, SAC, DDPG+HER through
``casnet_warp.envs.sb3``) on one robot of each family, plus SB3 PPO on gymnasium's MuJoCo
``Reacher-v5`` (8 envs, MlpPolicy) twice: at SB3's default settings (n_steps 2048, 10 epochs
of minibatch 64: ten times our gradient steps per sample) and like for like (8 envs, our
reacher PPO's rollout length per env, epochs and minibatch size at the paper's settings; the
minibatch capped at the rollout). The last two columns of the end-to-end table are the rate
over those two rows.

Rates are medians of ``--repeats`` timed repeats after a warm-up. The machine is shared and its
speed varies 2-3x between days: compare rows of one run, not runs of different days.
``--threads`` is torch's thread count during updates (rollouts run torch on one thread while
the physics takes the other core); the default is the run's default (the machine's cores).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time

import torch

FAMILY_ALGO = {"reacher": "ppo", "crawler": "sac", "manipulator": "ddpg_her"}
SB3_ROBOT = {"reacher": "Reacher-v20", "crawler": "Quadruped-v10",
             "manipulator": "Manipulator-v6-00"}


#: Largest number of gradient steps an end-to-end iteration may make before its rate is
#: computed from the measured rollout and update rates instead.
MAX_E2E_UPDATES = 500


def _updates_per_iteration(algo: str, c, num_envs: int, n_robots: int = 1) -> float:
    """Gradient steps one ``learn`` iteration makes, from the config (its update clock:
    per step or episode of all ``n_robots`` or of one world; older fields otherwise)."""
    if algo == "ppo":
        return float(c.n_epochs * c.n_minibatches)
    if hasattr(c, "schedule"):
        ratio, unit = c.schedule()
        ticks = num_envs if unit == "world" else num_envs / max(n_robots, 1)
        per_iter = (c.steps_per_iteration if algo == "sac" else c.episodes_per_iteration)
        return float(ratio) * ticks * per_iter
    if algo == "sac":
        per = getattr(c, "updates_per_env_step", None)
        if per is not None:
            return float(per) * c.steps_per_iteration * num_envs
        return float(c.steps_per_iteration * c.gradient_steps / max(c.train_freq, 1))
    per = getattr(c, "updates_per_world_episode", None)
    episodes = c.episodes_per_iteration
    if per is not None:
        return float(per) * episodes * num_envs
    return float(c.updates_per_episode * episodes)


def log(*a):
    print(*a, file=sys.stderr, flush=True)


def median_rate(fn, count: float, repeats: int) -> float:
    """``count / seconds`` of ``fn()``, median over ``repeats`` (after one warm-up call)."""
    fn()
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        rates.append(count / max(time.perf_counter() - t0, 1e-9))
    return statistics.median(rates)


# ----------------------------------------------------------------------------------------------
# Settings


def settings(family: str, which: str, quick: bool) -> dict:
    """{"hparams", "worlds", "backend"} of a family's training runs at ``which`` settings."""
    from casnet_warp.config import TUNED_HPARAMS
    from experiments import budgets

    worlds = budgets.BUDGETS[family]["worlds"]
    hp: dict = {}
    backend = None
    if family == "reacher":
        if which == "study":
            hp = dict(TUNED_HPARAMS["reacher"])
        else:
            worlds = 64  # the paper gives no world count; a full rollout of 300 steps each
    elif family == "crawler":
        backend = "mujoco"  # what the crawler study uses
    else:
        if which == "study":
            hp = dict(TUNED_HPARAMS["manipulator"])
    if quick:
        worlds = min(worlds, 4)
        if family == "reacher":
            hp["n_steps"] = 20
        if family == "crawler":
            hp["learning_starts"] = 64
        if family == "manipulator":
            hp["episode_steps"] = 10
    return {"hparams": hp, "worlds": worlds, "backend": backend}


def training_robots(family: str, quick: bool) -> list[str]:
    from robots import registry

    names = registry.names(family, "train")
    if quick:
        return names[:2] if family != "manipulator" else [names[0], names[-1]]
    return names


def build(family: str, policy: str, which: str, quick: bool, seed: int = 1):
    from casnet_warp.config import TrainConfig, algorithm_class
    from casnet_warp.envs import FamilyVecEnv

    st = settings(family, which, quick)
    robots = training_robots(family, quick)
    cfg = TrainConfig(family=family, algo=FAMILY_ALGO[family], policy=policy, robots=robots,
                      worlds_per_robot=st["worlds"], hparams=st["hparams"],
                      backend=st["backend"], seed=seed).resolved()
    env = FamilyVecEnv(list(cfg.robots), cfg.worlds_per_robot, backend=cfg.backend,
                       features=cfg.features, task=dict(cfg.task) or None, family=cfg.family)
    algo = algorithm_class(cfg.algo)(env, cfg.policy, cfg.net, cfg.algo_config(), cfg.seed)
    return cfg, env, algo


# ----------------------------------------------------------------------------------------------
# Our learners


def measure_ours(family: str, policy: str, which: str, quick: bool, repeats: int,
                 threads: int | None, old_path: bool = False) -> dict:
    from casnet_warp.algos.utils import update_threads, use_one_call_per_network

    cfg, env, algo = build(family, policy, which, quick)
    if old_path:
        use_one_call_per_network(algo)
    algo.update_threads = int(threads) if threads is not None else cfg.update_threads()
    B = env.num_envs
    A = algo.spec.max_actuators
    row = {"family": family, "algo": cfg.algo, "policy": policy, "settings": which,
           "worlds": B, "robots": len(cfg.robots)}
    try:
        steps = 3 if quick else 20

        def rollout():
            obs = algo._last_obs
            with torch.no_grad():
                for _ in range(steps):
                    act = algo._predict(obs, False, algo.env_robot, A)
                    obs, *_ = algo._step_env(act)
            algo._last_obs = obs

        row["rollout"] = median_rate(rollout, steps * B, repeats)

        c = algo.config
        if cfg.algo == "ppo":
            obs, flat = algo.collect_rollout()
            n = flat["act"].shape[0]
            mb = max(n // c.n_minibatches, 1)
            grads = c.n_epochs * (n // mb)

            def update():
                with update_threads(algo.update_threads):
                    algo._update(obs, flat)

            u = median_rate(update, 1.0, max(1, repeats - 1))
            row["batch"] = mb
            row["grad_steps"] = u * grads
            row["samples"] = u * grads * mb
            e2e_steps = c.n_steps * B
        else:
            # fill the replay with a few random-action steps (off-policy warm-up)
            if cfg.algo == "sac":
                need = max(c.batch_size, 4 * B)
                while len(algo.buffer) < need:
                    o = algo._last_obs
                    a = algo._random_actions(o)
                    nxt, rew, term, trunc, info = algo._step_env(a)
                    from casnet_warp.algos.obs import obs_where
                    done = term.bool() | trunc.bool()
                    true_next = (obs_where(done, info["final_obs"], nxt) if bool(done.any())
                                 else nxt)
                    algo.buffer.add(o, a, rew, true_next, term.bool(), algo.env_robot)
                    algo._last_obs = nxt
            else:
                while len(algo.buffer) < 1:
                    algo._collect_episode()
            k = 5 if quick else 20

            def update():
                with update_threads(algo.update_threads):
                    for _ in range(k):
                        algo._update()

            g = median_rate(update, k, repeats)
            row["batch"] = c.batch_size
            row["grad_steps"] = g
            row["samples"] = g * c.batch_size
            e2e_steps = (c.steps_per_iteration * B if cfg.algo == "sac"
                         else c.episode_steps * B * c.episodes_per_iteration)
        # end to end: one whole iteration (already warm: the parts above ran first). An
        # iteration whose gradient steps would take too long here (DDPG+HER at the paper's 40
        # per world episode on 240 arms: 9,600) is computed from the measured parts instead.
        updates = _updates_per_iteration(cfg.algo, c, B, len(cfg.robots))
        if updates > (100 if quick else MAX_E2E_UPDATES):
            row["e2e"] = e2e_steps / (e2e_steps / row["rollout"] + updates / row["grad_steps"])
            row["e2e_from_parts"] = True
        else:
            if cfg.algo == "sac":
                algo.config.learning_starts = min(algo.config.learning_starts, len(algo.buffer))
            t0 = time.perf_counter()
            algo.learn(algo.num_steps + e2e_steps)
            row["e2e"] = e2e_steps / max(time.perf_counter() - t0, 1e-9)
        row["updates_per_iteration"] = updates
    finally:
        env.close()
    return row


# ----------------------------------------------------------------------------------------------
# Stable-Baselines3


def measure_sb3(family: str, quick: bool, repeats: int) -> dict:
    from stable_baselines3 import DDPG, PPO, SAC, HerReplayBuffer
    from stable_baselines3.common.noise import NormalActionNoise

    from casnet_warp.envs.sb3 import make_sb3_env, make_sb3_vec_env

    robot = SB3_ROBOT[family]
    torch.set_num_threads(1)
    row = {"family": family, "algo": "sb3 " + FAMILY_ALGO[family], "policy": "MlpPolicy",
           "settings": "sb3 defaults", "robot": robot}
    if family == "reacher":
        n = 256 if quick else 2048
        env = make_sb3_vec_env(robot, n_envs=8, seed=0)
        model = PPO("MlpPolicy", env, n_steps=n // 8 if quick else 2048, seed=0, device="cpu")
        steps = model.n_steps * 8
    elif family == "crawler":
        env = make_sb3_env(robot)
        model = SAC("MlpPolicy", env, learning_starts=100, seed=0, device="cpu",
                    policy_kwargs={"net_arch": [256, 256]})
        steps = 50 if quick else 500
    else:
        env = make_sb3_env(robot)
        import numpy as np

        nA = env.action_space.shape[0]
        model = DDPG("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer,
                     replay_buffer_kwargs={"n_sampled_goal": 4,
                                           "goal_selection_strategy": "future"},
                     action_noise=NormalActionNoise(np.zeros(nA), 0.2 * np.ones(nA)),
                     learning_starts=100, seed=0, device="cpu")
        steps = 50 if quick else 500
    model.learn(steps if family == "reacher" else 200)  # warm-up (fills learning_starts)

    def run():
        model.learn(steps, reset_num_timesteps=False)

    row["e2e"] = median_rate(run, steps, max(1, repeats - 1))
    row["worlds"] = 8 if family == "reacher" else 1
    return row


def ppo_like_for_like(quick: bool) -> dict:
    """Our reacher PPO's rollout length per env, epochs and minibatch size (paper settings)."""
    cfg, env, algo = build("reacher", "casnet", "paper", quick)
    try:
        c = algo.config
        n = c.n_steps * env.num_envs
        return {"n_steps": c.n_steps, "n_epochs": c.n_epochs,
                "batch_size": max(n // c.n_minibatches, 1)}
    finally:
        env.close()


def measure_sb3_gym_reacher(quick: bool, repeats: int, like: dict | None = None) -> dict | None:
    """SB3 PPO on gymnasium's Reacher-v5, 8 envs: SB3's defaults, or ``like`` (n_steps,
    n_epochs, batch_size; the batch capped at the 8-env rollout)."""
    try:
        import gymnasium as gym
        from stable_baselines3 import PPO
        from stable_baselines3.common.env_util import make_vec_env

        gym.make("Reacher-v5").close()
    except Exception as exc:  # gymnasium's MuJoCo envs are optional
        log(f"gymnasium Reacher-v5 unavailable: {exc}")
        return None
    torch.set_num_threads(1)
    env = make_vec_env("Reacher-v5", n_envs=8, seed=0)
    if like is None:
        model = PPO("MlpPolicy", env, n_steps=32 if quick else 2048, seed=0, device="cpu")
        label = "SB3 defaults (n_steps 2048, 10 epochs, minibatch 64)"
    else:
        batch = min(like["batch_size"], like["n_steps"] * 8)
        model = PPO("MlpPolicy", env, n_steps=like["n_steps"], n_epochs=like["n_epochs"],
                    batch_size=batch, seed=0, device="cpu")
        label = (f"like for like (n_steps {like['n_steps']}, {like['n_epochs']} epochs, "
                 f"minibatch {batch})")
    steps = model.n_steps * 8
    model.learn(steps)

    def run():
        model.learn(steps, reset_num_timesteps=False)

    return {"family": "reacher", "algo": "sb3 ppo", "policy": "MlpPolicy",
            "settings": label, "robot": "Reacher-v5", "worlds": 8,
            "like": like is not None, "e2e": median_rate(run, steps, max(1, repeats - 1))}


# ----------------------------------------------------------------------------------------------


def fmt(x) -> str:
    if x is None:
        return "n/a"
    if isinstance(x, str):
        return x
    return f"{x:,.0f}" if x >= 100 else f"{x:.1f}"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="smoke run: 2 robots, few steps")
    p.add_argument("--families", nargs="+", default=list(FAMILY_ALGO), choices=FAMILY_ALGO)
    p.add_argument("--policies", nargs="+", default=["casnet", "hcp_i", "expert"])
    p.add_argument("--settings", nargs="+", default=["paper", "study"],
                   choices=["paper", "study"])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=None,
                   help="torch threads in updates (default: the run's default)")
    p.add_argument("--no-sb3", action="store_true", help="skip Stable-Baselines3")
    p.add_argument("--compare-packed", action="store_true",
                   help="also run on the update path before stacking (one call per network, "
                        "CASNET's packed GRU)")
    args = p.parse_args(argv)
    repeats = 2 if args.quick else args.repeats


    from casnet_warp.sim import quiet_warp

    quiet_warp()  # no module-load lines
    # as casnet_warp.api.train does: rollouts on one torch thread (the physics takes the other
    # core), updates on ``update_threads``
    torch.set_num_threads(1)

    print(f"# train_throughput: {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cores, torch {torch.__version__}, quick={args.quick}")
    rows = []
    for fam in args.families:
        for which in args.settings:
            for pol in args.policies:
                paths = ["stacked"] + (["one call per network"] if args.compare_packed else [])
                for path in paths:
                    log(f"{fam} {which} {pol} ({path}) ...")
                    try:
                        r = measure_ours(fam, pol, which, args.quick, repeats, args.threads,
                                         old_path=path != "stacked")
                    except Exception as exc:  # report, go on with the other rows
                        r = {"family": fam, "policy": pol, "settings": which,
                             "algo": FAMILY_ALGO[fam], "error": f"{type(exc).__name__}: {exc}"}
                    r["path"] = path
                    rows.append(r)
                    log("   ", r)
    sb3_rows = []
    if not args.no_sb3:
        for fam in args.families:
            log(f"sb3 {fam} ...")
            try:
                sb3_rows.append(measure_sb3(fam, args.quick, repeats))
            except Exception as exc:
                sb3_rows.append({"family": fam, "algo": "sb3 " + FAMILY_ALGO[fam],
                                 "error": f"{type(exc).__name__}: {exc}"})
            log("   ", sb3_rows[-1])
        if "reacher" in args.families:
            for like in (None, ppo_like_for_like(args.quick)):
                g = measure_sb3_gym_reacher(args.quick, repeats, like)
                if g is not None:
                    sb3_rows.append(g)
                    log("   ", g)
    gym_rows = [r for r in sb3_rows if r.get("robot") == "Reacher-v5" and "e2e" in r]
    ref = next((r["e2e"] for r in gym_rows if not r["like"]), None)
    ref_like = next((r["e2e"] for r in gym_rows if r["like"]), None)

    def over(x):
        return (f"{x / ref_like:.2f}" if ref_like else "n/a") + " | " + (
            f"{x / ref:.2f}" if ref else "n/a")

    print()
    print("| family | algo | policy | update path | settings | worlds | rollout env-steps/s | "
          "batch | grad steps/s | samples/s | grad steps per iteration | "
          "end-to-end env-steps/s | x SB3 PPO Reacher-v5 like for like | "
          "x SB3 PPO Reacher-v5 SB3 defaults |")
    print("|---|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        if "error" in r:
            print(f"| {r['family']} | {r['algo']} | {r['policy']} | {r.get('path', '')} | "
                  f"{r['settings']} | | {r['error']} | | | | | | | |")
            continue
        x = over(r["e2e"])
        e2e = fmt(r["e2e"]) + (" (from parts)" if r.get("e2e_from_parts") else "")
        print(f"| {r['family']} | {r['algo']} | {r['policy']} | {r['path']} | {r['settings']} | "
              f"{r['worlds']} | {fmt(r['rollout'])} | {r['batch']} | {fmt(r['grad_steps'])} | "
              f"{fmt(r['samples'])} | {fmt(r['updates_per_iteration'])} | {e2e} | {x} |")
    for r in sb3_rows:
        if "error" in r:
            print(f"| {r['family']} | {r['algo']} | | | | | {r['error']} | | | | | | | |")
            continue
        x = over(r["e2e"])
        print(f"| {r['family']} | {r['algo']} ({r['robot']}) | {r['policy']} | | "
              f"{r['settings']} | {r['worlds']} | | | | | | {fmt(r['e2e'])} | {x} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
