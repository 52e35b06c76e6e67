"""Our learners against Stable-Baselines3 on the very same robots, budgets, networks and ratios.

Three pairs, each on one robot, ``--seeds`` seeds (default 1 2 3), each side evaluated
deterministically ``--points`` times during training on the same evaluation episodes
(``CasnetEnv`` reset with seeds 10_000 + i for both sides):

===========  ==================  =================================  ===========================
task         robot               SB3                                ours (Expert MLP)
===========  ==================  =================================  ===========================
crawler      Quadruped-v10       SAC, MlpPolicy 256x256             ``algos.sac.SAC``
             (a training         (``casnet_warp.envs.sb3`` adapter,  ``arch="expert"``, 1 world
             crawler; mujoco)    one env)
arm          Manipulator-v5-00   DDPG + ``HerReplayBuffer``         ``algos.ddpg_her.DDPGHER``
                                 (future, k = 4), 3x256              1 world
reacher      Reacher-v20         PPO, MlpPolicy 64x64 tanh,         ``algos.ppo.PPO``, 8 worlds
                                 8 envs (DummyVecEnv)
===========  ==================  =================================  ===========================

Settings shared by both sides (``SETTINGS``), chosen where SB3 and our learner can be set
alike: SAC the authors' Expert settings: lr 3e-4, batch 256, gamma 0.99, tau 0.005, fixed
temperature 0.2, 10,000 random-action steps, one gradient step per env step; DDPG+HER lr
1e-3, batch 256,
gamma 0.98, tau 0.005 after every gradient step, Gaussian noise 0.2, no random actions, no
action penalty, no observation normalisation, no target clipping (SB3 has none of these), 40
gradient steps per 50-step episode (the paper's ratio); PPO lr 3e-4, 256 steps x 8 envs per
rollout, 10 epochs of 4 minibatches (512), gamma 0.99, lambda 0.95, clip 0.2, no observation
normalisation. Known remaining differences: SB3's SAC actor has a state-dependent log-std head,
ours a learned per-actuator log-std; SB3's DDPG starts learning after ``learning_starts`` = one
episode, as ours does.

Metrics, per evaluation: mean return, forward distance (m) and mean speed (m/s) for the
crawler, success at the last step and final fingertip distance (m) for the arm; the zero-action
("stand still") and random policies on the same episodes beside them. The verdict per task
compares the final figures of the two sides as independent samples (seed k of ours and seed
k of SB3 share nothing), measured from the random policy's figure R0 on the same episodes (a
return of 512 for standing still is not "90 %" of anything): (mean(ours) - R0) - 0.9
(mean(sb3) - R0) with Welch's 95 % interval; "ours >= 90 % of SB3" if the interval lies
above 0, "below 90 %" if below, "unresolved at this budget"
otherwise. Beside it, as a robustness check, the same rule on each seed's mean over the
evaluations in the last 20 % of the budget (one snapshot can dip on either side).

    python benchmarks/learning_vs_sb3.py --budget crawler=6000 arm=5000 reacher=20000
    python benchmarks/learning_vs_sb3.py --tasks crawler --impls sb3 --seeds 1   # one part
    python benchmarks/learning_vs_sb3.py --report-only
    python benchmarks/learning_vs_sb3.py --corners   # final distances of constant +-1 actions

``--action-l2 X`` (arm only) gives both sides the HER recipe's action penalty, X * mean(a^2)
added to the actor loss (ours: ``DDPGHERConfig.action_l2``; SB3: ``sb3_action_penalty``); its
runs are recorded apart (``arm-<impl>-s<seed>-b<budget>-l2_<X>.json``) and reported in their
own section. Every evaluation also records ``saturated``, the share of action components at
their bounds: an actor stalled with every action at +-1 holds one pose whatever the goal.

Each (task, implementation, seed) writes ``<out>/runs/<task>-<impl>-s<seed>.json`` and is
skipped when present with the same budget (rerun = resume); the table ``<out>/table.md`` and the
plot ``<out>/curves.png`` are rebuilt from all present runs. Default out:
``results/learning_vs_sb3``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from analysis.claims import welch_t  # noqa: E402  (after the path set-up above)

#: The paper's training budget per robot for each pair's robot, in its env steps, and where it
#: comes from (the authors' protocol, docs/experiments.md "The authors' protocol").
PAPER_STEPS = {"crawler": 200_000, "arm": 625_000, "reacher": 600_000}
PAPER_STEPS_TEXT = {
    "crawler": "the authors' Expert SAC: 200,000 steps of its crawler",
    "arm": "the authors' manipulator protocol: 250 epochs x 50 cycles of one 50-step episode",
    "reacher": "the paper's 2,000 episodes of 300 steps per training reacher",
}

TASKS = {
    "crawler": {"robot": "Quadruped-v10", "algo": "sac", "backend": "mujoco", "worlds": 1,
                "metric": "return", "episodes": 3, "budget": 6_000},
    "arm": {"robot": "Manipulator-v5-00", "algo": "ddpg_her", "backend": None, "worlds": 1,
            "metric": "success", "episodes": 20, "budget": 5_000},
    "reacher": {"robot": "Reacher-v20", "algo": "ppo", "backend": None, "worlds": 8,
                "metric": "return", "episodes": 5, "budget": 20_000},
}

SETTINGS = {
    # The authors' Expert SAC (``2. Crawlers/Expert_policies/main.py``): fixed temperature 0.2,
    # tau 0.005, 10,000 random-action steps, one update per step, 256 x 256.
    "sac": {"lr": 3e-4, "batch_size": 256, "gamma": 0.99, "tau": 0.005, "alpha": 0.2,
            "learning_starts": 10_000, "updates_per_env_step": 1.0, "hidden": [256, 256]},
    "ddpg_her": {"lr": 1e-3, "batch_size": 256, "gamma": 0.98, "tau": 0.005, "noise": 0.2,
                 "updates_per_episode": 40, "episode_steps": 50, "replay_k": 4,
                 "hidden": [256, 256, 256]},
    "ppo": {"lr": 3e-4, "n_steps": 256, "n_epochs": 10, "n_minibatches": 4, "gamma": 0.99,
            "gae_lambda": 0.95, "clip_range": 0.2, "hidden": [64, 64]},
}
EVAL_SEED = 10_000
#: |a| at or above this counts as an action at its bound (tanh actors: pre-activation ~2.6).
SATURATED = 0.99
T_975 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306,
         9: 2.262}


# ------------------------------------------------------------------------------------------
# evaluation on CasnetEnv, the same episodes for every policy

def make_env(task: str, flatten_goal: bool = False, monitor: bool = False):
    from casnet_warp.envs.sb3 import make_sb3_env

    t = TASKS[task]
    kw = {"backend": t["backend"]} if t["backend"] else {}
    return make_sb3_env(t["robot"], flatten_goal=flatten_goal, monitor=monitor, **kw)


def evaluate(task: str, act, episodes: int) -> dict:
    """Deterministic episodes on ``CasnetEnv`` seeded EVAL_SEED + i; ``act(env, obs) ->
    action (nu,)``. Returns means of: return, success (last step), final distance (m),
    forward distance (m), mean speed (m/s) where defined, and ``saturated``: the share of
    action components at the bounds (|a| >= SATURATED) over the episode's steps."""
    env = make_env(task)
    base = env
    dt = float(base.vector_env.dt[0])
    out: dict[str, list[float]] = {"return": [], "saturated": []}
    for i in range(episodes):
        obs, _ = env.reset(seed=EVAL_SEED + i)
        ret, fwd, n, sat = 0.0, 0.0, 0, 0.0
        info: dict = {}
        while True:
            a = np.asarray(act(env, obs), dtype=np.float64)
            sat += float(np.mean(np.abs(a) >= SATURATED))
            obs, r, term, trunc, info = env.step(a.astype(np.float32))
            ret += r
            n += 1
            if "forward_speed" in info:
                fwd += float(info["forward_speed"]) * dt
            if term or trunc:
                break
        out["return"].append(ret)
        out["saturated"].append(sat / max(1, n))
        if "is_success" in info:
            out.setdefault("success", []).append(float(info["is_success"]))
            out.setdefault("final_distance", []).append(float(info["distance"]))
        if "forward_speed" in info:
            out.setdefault("forward_distance", []).append(fwd)
            out.setdefault("mean_speed", []).append(fwd / (n * dt))
    env.close()
    return {k: float(np.mean(v)) for k, v in out.items()}


def baseline_rows(task: str, episodes: int) -> dict:
    env = make_env(task)
    nu = env.action_space.shape[0]
    env.close()
    rng = np.random.default_rng(0)
    return {
        "Zero action": evaluate(task, lambda e, o: np.zeros(nu, np.float32), episodes),
        "Random": evaluate(task, lambda e, o: rng.uniform(-1, 1, nu).astype(np.float32),
                           episodes),
    }


def corner_rows(task: str, episodes: int) -> list[tuple[tuple[float, ...], dict]]:
    """Every constant bang-bang policy (each control held at -1 or +1, the corners of the
    action box) on the evaluation episodes: the final poses an actor saturated at its bounds
    ends in, whatever the goal (``--corners``)."""
    import itertools

    env = make_env(task)
    nu = env.action_space.shape[0]
    env.close()
    rows = []
    for c in itertools.product((-1.0, 1.0), repeat=nu):
        a = np.asarray(c, dtype=np.float32)
        rows.append((c, evaluate(task, lambda e, o, a=a: a, episodes)))
    return rows


# ------------------------------------------------------------------------------------------
# SB3

def sb3_action_penalty(critic, action_l2: float) -> None:
    """Give an SB3 TD3/DDPG the HER recipe's action penalty: its actor loss is
    ``-critic.q1_forward(obs, actor(obs)).mean()`` and ``q1_forward`` serves nothing else, so
    returning ``Q1(s, a) - action_l2 * mean_j a_j^2`` from it makes the loss
    ``-mean Q + action_l2 * mean(a^2)``, ours (``algos.ddpg_her.actor_loss``)."""
    q1 = critic.q1_forward

    def q1_penalised(obs, actions):
        return q1(obs, actions) - action_l2 * (actions * actions).mean(dim=1, keepdim=True)

    critic.q1_forward = q1_penalised


#: Where the evaluations of the run in progress go as they come (one JSON line each), so a run
#: cut short still leaves its curve; set by main per run.
PROGRESS: dict[str, Path | None] = {"path": None}


def _progress(row: dict) -> dict:
    p = PROGRESS["path"]
    if p is not None:
        with p.open("a") as f:
            f.write(json.dumps({"time": time.strftime("%H:%M:%S"), **row}) + "\n")
    return row


def run_sb3(task: str, seed: int, budget: int, points: list[int], episodes: int,
            action_l2: float = 0.0) -> dict:
    import stable_baselines3 as sb3
    from stable_baselines3.common.callbacks import BaseCallback

    t = TASKS[task]
    s = SETTINGS[t["algo"]]
    curve: list[dict] = []

    def act(model):
        return lambda e, o: model.predict(o, deterministic=True)[0]

    class Eval(BaseCallback):
        def __init__(self):
            super().__init__()
            self.todo = list(points)

        def _on_step(self) -> bool:
            while self.todo and self.num_timesteps >= self.todo[0]:
                self.todo.pop(0)
                curve.append(_progress({"steps": int(self.num_timesteps),
                                        **evaluate(task, act(self.model), episodes)}))
            return True

    if t["algo"] == "sac":
        env = make_env(task, monitor=True)
        model = sb3.SAC("MlpPolicy", env, learning_rate=s["lr"], batch_size=s["batch_size"],
                        gamma=s["gamma"], tau=s["tau"], ent_coef=s["alpha"],
                        learning_starts=s["learning_starts"], train_freq=1,
                        gradient_steps=int(s["updates_per_env_step"]),
                        policy_kwargs={"net_arch": list(s["hidden"])}, seed=seed, device="cpu")
    elif t["algo"] == "ddpg_her":
        from stable_baselines3 import HerReplayBuffer
        from stable_baselines3.common.noise import NormalActionNoise

        env = make_env(task, monitor=True)
        nu = env.action_space.shape[0]
        model = sb3.DDPG("MultiInputPolicy", env, learning_rate=s["lr"],
                         batch_size=s["batch_size"], gamma=s["gamma"], tau=s["tau"],
                         learning_starts=s["episode_steps"],
                         train_freq=(1, "episode"), gradient_steps=s["updates_per_episode"],
                         action_noise=NormalActionNoise(np.zeros(nu), s["noise"] * np.ones(nu)),
                         replay_buffer_class=HerReplayBuffer,
                         replay_buffer_kwargs={"n_sampled_goal": s["replay_k"],
                                               "goal_selection_strategy": "future"},
                         policy_kwargs={"net_arch": list(s["hidden"])}, seed=seed, device="cpu")
        if action_l2:
            sb3_action_penalty(model.critic, action_l2)
    else:
        from stable_baselines3.common.vec_env import DummyVecEnv

        env = DummyVecEnv([lambda: make_env(task, monitor=True) for _ in range(t["worlds"])])
        env.seed(seed)
        model = sb3.PPO("MlpPolicy", env, learning_rate=s["lr"], n_steps=s["n_steps"],
                        batch_size=s["n_steps"] * t["worlds"] // s["n_minibatches"],
                        n_epochs=s["n_epochs"], gamma=s["gamma"], gae_lambda=s["gae_lambda"],
                        clip_range=s["clip_range"],
                        policy_kwargs={"net_arch": list(s["hidden"])}, seed=seed, device="cpu")
    t0 = time.perf_counter()
    model.learn(budget, callback=Eval())
    wall = time.perf_counter() - t0
    n_updates = int(getattr(model, "_n_updates", 0))
    if t["algo"] == "ppo":  # SB3 counts PPO epochs; gradient steps = epochs x minibatches
        n_updates *= s["n_minibatches"]
    if not curve or curve[-1]["steps"] < model.num_timesteps:
        curve.append({"steps": int(model.num_timesteps), **evaluate(task, act(model), episodes)})
    return {"curve": curve, "wall_s": wall, "n_updates": n_updates,
            "steps": int(model.num_timesteps)}


# ------------------------------------------------------------------------------------------
# ours

def run_ours(task: str, seed: int, budget: int, points: list[int], episodes: int,
             action_l2: float = 0.0) -> dict:
    from casnet_warp.algos.utils import seed_everything
    from casnet_warp.envs import FamilyVecEnv

    t = TASKS[task]
    s = SETTINGS[t["algo"]]
    seed_everything(seed)
    kw = {"backend": t["backend"]} if t["backend"] else {}
    env = FamilyVecEnv([t["robot"]], t["worlds"], **kw)
    if t["algo"] == "sac":
        from casnet_warp.algos.sac import SAC, SACConfig

        cfg = SACConfig(lr=s["lr"], batch_size=s["batch_size"], gamma=s["gamma"], tau=s["tau"],
                        alpha=s["alpha"], learn_alpha=False,
                        learning_starts=s["learning_starts"],
                        updates_per_env_step=s["updates_per_env_step"], steps_per_iteration=50)
        net = {"policy": {"hidden": s["hidden"], "activation": "relu"},
               "q": {"hidden": s["hidden"], "activation": "relu"}}
        algo = SAC(env, arch="expert", net_kwargs=net, config=cfg, seed=seed)
    elif t["algo"] == "ddpg_her":
        from casnet_warp.algos.ddpg_her import DDPGHER, DDPGHERConfig

        cfg = DDPGHERConfig(lr_actor=s["lr"], lr_critic=s["lr"], batch_size=s["batch_size"],
                            gamma=s["gamma"], polyak=1.0 - s["tau"], target_update_every=1,
                            episode_steps=s["episode_steps"],
                            updates_per_world_episode=float(s["updates_per_episode"]),
                            replay_k=s["replay_k"], noise_eps=s["noise"], random_eps=0.0,
                            action_l2=float(action_l2), normalize_obs=False,
                            target_clip=None)
        net = {"policy": {"hidden": s["hidden"], "activation": "relu"},
               "q": {"hidden": s["hidden"], "activation": "relu"}}
        algo = DDPGHER(env, arch="expert", net_kwargs=net, config=cfg, seed=seed)
    else:
        from casnet_warp.algos.ppo import PPO, PPOConfig

        cfg = PPOConfig(lr=s["lr"], n_steps=s["n_steps"], n_epochs=s["n_epochs"],
                        n_minibatches=s["n_minibatches"], gamma=s["gamma"],
                        gae_lambda=s["gae_lambda"], clip_range=s["clip_range"],
                        normalize_obs=False)
        net = {"policy": {"hidden": s["hidden"]}, "value": {"hidden": s["hidden"]}}
        algo = PPO(env, arch="expert", net_kwargs=net, config=cfg, seed=seed)
    robot = torch.zeros(1, dtype=torch.long)

    def act(e, o):
        a = algo.predict(e.cascade_obs(), deterministic=True, robot=robot)
        return a[0, : e.action_space.shape[0]].numpy()

    curve: list[dict] = []
    todo = list(points)

    def cb(step, metrics):
        while todo and step >= todo[0]:
            todo.pop(0)
            curve.append(_progress({"steps": int(step), **evaluate(task, act, episodes)}))

    t0 = time.perf_counter()
    algo.learn(budget, callback=cb)
    wall = time.perf_counter() - t0
    if not curve or curve[-1]["steps"] < algo.num_steps:
        curve.append({"steps": int(algo.num_steps), **evaluate(task, act, episodes)})
    n_up = getattr(algo, "n_updates", None)
    if n_up is None:  # PPO: gradient steps = rollouts x epochs x minibatches
        n_up = algo.iteration * s["n_epochs"] * s["n_minibatches"]
    return {"curve": curve, "wall_s": wall, "n_updates": int(n_up),
            "steps": int(algo.num_steps)}


# ------------------------------------------------------------------------------------------
# report

def unpaired_verdict(ours: list[float], ref: list[float], floor: float = 0.0
                     ) -> tuple[float, float, str]:
    """(mean(ours) - floor) - 0.9 (mean(ref) - floor): value, 95 % half-width, verdict.

    Seed k of our learner and seed k of SB3 share nothing (other code, networks, random
    streams), so the two sides are independent samples: Welch's t
    (:func:`analysis.claims.welch_t` of ``ours`` against ``0.9 ref + 0.1 floor``, whose mean
    difference is the value above), not a paired t over seed numbers."""
    o = np.asarray(ours, float)
    r = np.asarray(ref, float)
    if o.size < 2 or r.size < 2:
        m = float(o.mean() - floor - 0.9 * (r.mean() - floor)) if o.size and r.size else float(
            "nan")
        return m, float("inf"), "unresolved (fewer than 2 seeds a side)"
    d = welch_t(o, 0.9 * r + 0.1 * floor, "ours", "0.9 SB3")
    hw = (d.high - d.low) / 2
    if d.low > 0:
        return d.mean, hw, "ours >= 90 % of SB3"
    if d.high < 0:
        return d.mean, hw, "ours below 90 % of SB3"
    return d.mean, hw, "unresolved at this budget"


def unpaired_gap(ours: list[float], ref: list[float]) -> tuple[float, float]:
    """mean(ours) - mean(ref) and its Welch 95 % half-width (inf with under 2 seeds a side)."""
    if len(ours) < 2 or len(ref) < 2:
        m = float(np.mean(ours) - np.mean(ref)) if len(ours) and len(ref) else float("nan")
        return m, float("inf")
    d = welch_t(ours, ref, "ours", "SB3")
    return d.mean, (d.high - d.low) / 2


def _distance_line(o: list[float], r: list[float]) -> str:
    """Goal tasks: the final-distance gap (the metric a person checks for an arm), unpaired."""
    m, hw = unpaired_gap(o, r)
    what = ("ours closer, resolved" if m + hw < 0 else "SB3 closer, resolved" if m - hw > 0
            else "unresolved")
    return (f"Final distance, ours - SB3 (Welch, unpaired): {m:+.3g} ± {hw:.3g} m "
            f"(95 %): **{what}**; ours {np.mean(o):.3g} m, SB3 {np.mean(r):.3g} m.")


def _late_mean(curve: list[dict], key: str, budget: int) -> float:
    """Mean of ``key`` over the evaluations at >= 80 % of ``budget`` (the last one at least)."""
    late = [c[key] for c in curve if c["steps"] >= 0.8 * budget and key in c]
    return float(np.mean(late)) if late else float(curve[-1][key])


def _l2(run: dict) -> float:
    """A run record's action penalty (records before the option have none: 0)."""
    return float(run.get("action_l2", 0.0))


def report(out: Path) -> str:
    runs = {}
    for p in sorted((out / "runs").glob("*.json")):
        runs[p.stem] = json.loads(p.read_text())
    base = {}
    for p in sorted((out / "baselines").glob("*.json")):
        base[p.stem] = json.loads(p.read_text())
    lines = ["# Our learners vs Stable-Baselines3 (same robot, budget, network, update ratio)",
             "", "Written by `python benchmarks/learning_vs_sb3.py` (module docstring: settings, "
             "evaluation, verdict rule). Final figures: deterministic evaluation at the end of "
             "training, mean ± std over seeds (per seed: the mean over the evaluation "
             "episodes).", ""]
    for task, t in TASKS.items():
        have = {k: v for k, v in runs.items() if k.startswith(task + "-")}
        if not have:
            continue
        metrics = ["return"] + (["forward_distance", "mean_speed"] if task == "crawler" else [])
        if task == "arm":
            metrics = ["success", "final_distance", "saturated", "return"]
        # one section per budget, the smallest first (a pair at a larger budget sits beside
        # the one it extends; run records are told apart by their "budget", not their name)
        for budget, l2 in sorted({(int(v["budget"]), _l2(v)) for v in have.values()}):
            paper = PAPER_STEPS[task]
            lines += [f"## {task}: {t['robot']}, {t['algo']}, budget {budget:,} env steps"
                      + (f", action penalty {l2:g} on both sides" if l2 else ""), "",
                      f"Scale: {100 * budget / paper:.3g} % of the paper's {paper:,} env steps "
                      f"per robot ({PAPER_STEPS_TEXT[task]}).", "",
                      "| policy | seeds | " + " | ".join(metrics) + " | wall s | updates |",
                      "|---|---:|" + "---:|" * (len(metrics) + 2)]
            finals: dict[str, dict[int, dict]] = {}
            curves: dict[str, dict[int, list]] = {}
            for impl in ("sb3", "ours"):
                sel = {v["seed"]: v for v in have.values() if v["impl"] == impl
                       and v["budget"] == budget and _l2(v) == l2}
                if not sel:
                    continue
                finals[impl] = {s: v["curve"][-1] for s, v in sel.items()}
                curves[impl] = {s: v["curve"] for s, v in sel.items()}
                cells = []
                for m in metrics:
                    vals = [c[m] for c in finals[impl].values() if m in c]
                    cells.append(f"{np.mean(vals):.3g} ± {np.std(vals):.2g}" if vals else "")
                wall = np.mean([v["wall_s"] for v in sel.values()])
                upd = np.mean([v["n_updates"] for v in sel.values()])
                name = "SB3" if impl == "sb3" else "ours (Expert)"
                lines.append(f"| {name} | {len(sel)} | " + " | ".join(cells)
                             + f" | {wall:.0f} | {upd:,.0f} |")
            for name, row in (base.get(task) or {}).items():
                lines.append(f"| {name} | - | " + " | ".join(
                    f"{row[m]:.3g}" if m in row else "" for m in metrics) + " | | |")
            if "sb3" in finals and "ours" in finals:
                key = t["metric"]
                seeds_o = sorted(finals["ours"])
                seeds_r = sorted(finals["sb3"])
                o = [finals["ours"][s][key] for s in seeds_o]
                r = [finals["sb3"][s][key] for s in seeds_r]
                floor = float((base.get(task) or {}).get("Random", {}).get(key, 0.0))
                m, hw, verdict = unpaired_verdict(o, r, floor)
                per_side = "; ".join(
                    side + " " + ", ".join(f"s{s} {v:.3g}" for s, v in zip(sd, vals, strict=True))
                    for side, sd, vals in (("ours", seeds_o, o), ("SB3", seeds_r, r)))
                lines += ["", f"Verdict on the final {key} ({len(o)} + {len(r)} independent "
                          f"seeds, Welch; R0 = random = {floor:.3g}): (ours - R0) - 0.9 (SB3 - "
                          f"R0) = {m:.3g} ± {hw:.3g} (95 %): **{verdict}**. Per seed: "
                          f"{per_side}."]
                # Robustness check: one evaluation snapshot dips on both sides (policy noise), so
                # the same rule on the mean of every evaluation in the last 20 % of the budget.
                ol = [_late_mean(curves["ours"][s], key, budget) for s in seeds_o]
                rl = [_late_mean(curves["sb3"][s], key, budget) for s in seeds_r]
                ml, hwl, vl = unpaired_verdict(ol, rl, floor)
                lines += ["", f"Same rule on the mean {key} of the evaluations in the last "
                          f"20 % of the budget: {ml:.3g} ± {hwl:.3g} (95 %): **{vl}**; ours "
                          f"{np.mean(ol):.3g}, SB3 {np.mean(rl):.3g}."]
                if all("final_distance" in c for i in ("ours", "sb3") for c in finals[i].values()):
                    lines += ["", _distance_line(
                        [finals["ours"][s]["final_distance"] for s in seeds_o],
                        [finals["sb3"][s]["final_distance"] for s in seeds_r])]
            lines.append("")
    partial = [p for p in sorted((out / "runs").glob("*.progress.jsonl"))
               if not p.with_name(p.name.replace(".progress.jsonl", ".json")).is_file()]
    if partial:
        lines += ["## Runs in progress or cut short (their evaluations so far)", "",
                  "| run | evaluation at env steps | return | forward distance (m) | time |",
                  "|---|---:|---:|---:|---|"]
        for p in partial:
            for row in (json.loads(x) for x in p.read_text().splitlines() if x.strip()):
                fwd = row.get("forward_distance")
                lines.append(f"| {p.name.replace('.progress.jsonl', '')} | {row['steps']:,} | "
                             f"{row['return']:.1f} | {'' if fwd is None else f'{fwd:.2f}'} | "
                             f"{row.get('time', '')} |")
        lines.append("")
    lines.append("![](curves.png)")
    text = "\n".join(lines) + "\n"
    (out / "table.md").write_text(text)
    _plot(out, runs, base)
    return text


def _plot(out: Path, runs: dict, base: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = [t for t in TASKS if any(k.startswith(t + "-") for k in runs)]
    if not tasks:
        return
    fig, axes = plt.subplots(1, len(tasks), figsize=(5 * len(tasks), 3.8), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        key = TASKS[task]["metric"]
        several = len({(v["budget"], _l2(v)) for v in runs.values() if v["task"] == task}) > 1
        for impl, color in (("sb3", "tab:blue"), ("ours", "tab:orange")):
            for v in runs.values():
                if v["task"] != task or v["impl"] != impl:
                    continue
                xs = [c["steps"] for c in v["curve"]]
                ys = [c[key] for c in v["curve"]]
                ax.plot(xs, ys, "-o", color=color, ms=3, alpha=0.8,
                        label=("SB3" if impl == "sb3" else "ours") + f" s{v['seed']}"
                        + (f" ({v['budget'] // 1000}k" + (f", l2 {_l2(v):g}" if _l2(v) else "")
                           + ")" if several else ""))
        for name, style in (("Zero action", "--"), ("Random", ":")):
            row = (base.get(task) or {}).get(name)
            if row and key in row:
                ax.axhline(row[key], color="gray", ls=style, label=name)
        ax.set_title(f"{task}: {TASKS[task]['robot']} ({TASKS[task]['algo']})")
        ax.set_xlabel("env steps (thousands)")
        ax.xaxis.set_major_formatter(lambda x, _pos: f"{x / 1000:g}")
        ax.set_ylabel(key)
        ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(out / "curves.png", dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    ap.add_argument("--impls", nargs="+", default=["sb3", "ours"], choices=["sb3", "ours"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3])
    ap.add_argument("--budget", nargs="*", default=[],
                    help="env steps per task, e.g. crawler=20000 arm=20000 reacher=100000")
    ap.add_argument("--points", type=int, default=3, help="evaluations during training")
    ap.add_argument("--out", default=str(ROOT / "results" / "learning_vs_sb3"))
    ap.add_argument("--action-l2", type=float, default=0.0,
                    help="arm pair: the HER recipe's action penalty on both sides (ours: "
                    "DDPGHERConfig.action_l2; SB3: sb3_action_penalty); default 0, none")
    ap.add_argument("--report-only", action="store_true")
    ap.add_argument("--corners", action="store_true",
                    help="print the final distance of every constant +-1 action on the arm's "
                    "evaluation episodes (the poses of a saturated actor) and exit")
    args = ap.parse_args(argv)
    if args.corners:
        for c, r in sorted(corner_rows("arm", TASKS["arm"]["episodes"]),
                           key=lambda cr: cr[1]["final_distance"]):
            print(" ".join(f"{v:+.0f}" for v in c), f"final distance {r['final_distance']:.3f} m,"
                  f" success {r['success']:.2f}")
        return 0
    if args.action_l2 < 0 or (args.action_l2 and set(args.tasks) != {"arm"}):
        ap.error("--action-l2 takes a value >= 0 and is for --tasks arm alone")
    torch.set_num_threads(1)
    out = Path(args.out)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    (out / "baselines").mkdir(parents=True, exist_ok=True)
    budgets = {k: int(t["budget"]) for k, t in TASKS.items()}
    for b in args.budget:
        k, _, v = b.partition("=")
        if k not in TASKS or not v.isdigit():
            ap.error(f"--budget takes task=steps with task in {list(TASKS)}, got {b!r}")
        budgets[k] = int(v)
    if not args.report_only:
        for task in args.tasks:
            eps = TASKS[task]["episodes"]
            bpath = out / "baselines" / f"{task}.json"
            if not bpath.is_file():
                bpath.write_text(json.dumps(baseline_rows(task, eps), indent=1) + "\n")
            budget = budgets[task]
            points = [int(round(budget * (k + 1) / args.points)) for k in range(args.points)]
            for seed in args.seeds:
                for impl in args.impls:
                    l2 = args.action_l2
                    path = out / "runs" / (f"{task}-{impl}-s{seed}"
                                           + (f"-b{budget}-l2_{l2:g}" if l2 else "") + ".json")
                    if path.is_file() and (lambda d: d.get("budget") == budget and float(
                            d.get("action_l2", 0.0)) == l2)(json.loads(path.read_text())):
                        continue
                    print(f"[{time.strftime('%H:%M:%S')}] {task} {impl} seed {seed}, "
                          f"{budget:,} steps" + (f", action penalty {l2:g}" if l2 else ""),
                          flush=True)
                    fn = run_sb3 if impl == "sb3" else run_ours
                    PROGRESS["path"] = path.with_suffix(".progress.jsonl")
                    res = fn(task, seed, budget, points, eps, **({"action_l2": l2} if l2 else {}))
                    res.update(task=task, impl=impl, seed=seed, budget=budget, action_l2=l2,
                               settings=SETTINGS[TASKS[task]["algo"]], robot=TASKS[task]["robot"])
                    path.write_text(json.dumps(res, indent=1) + "\n")
                    last = res["curve"][-1]
                    print(f"  -> {json.dumps(last)} in {res['wall_s']:.0f} s, "
                          f"{res['n_updates']:,} updates", flush=True)
    print(report(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
