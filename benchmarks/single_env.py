"""The single-robot gymnasium env against gymnasium's own MuJoCo envs, side by side.

    python benchmarks/single_env.py             # default run (about 8 minutes, loaded 2 cores)
    python benchmarks/single_env.py --quick     # smoke run
    python benchmarks/single_env.py --no-sb3    # env steps only

Part 1, env steps/s with random actions (pre-drawn, uniform in the action space; a reset on
every episode end is timed with the steps, as a learner sees it), each env made with
``gymnasium.make`` (same wrappers on every side): ``casnet_warp/<robot>`` on its default
backend with the fast path (``fast=True``, the default) and the vector-env path
(``fast=False``, what the env was before), and

* gymnasium's env of the same robot class: Reacher-v20 (2 links, planar, warp backend) vs
  ``Reacher-v5`` (2 links); Manipulator-v5-40 (5 DOF, warp backend) vs ``Pusher-v5`` (a 7-DOF
  arm pushing an object); Quadruped-v10 (8 DOF) and Hexapod-v26 (18 DOF) (crawlers, MuJoCo C
  backend) vs ``Ant-v5`` (8 DOF). gymnasium's TimeLimit is set to our task's episode length
  (300, 50, 512 steps) so both sides reset as often where neither terminates;
* the like-for-like peer, ``gymnasium MujocoEnv``: gymnasium's ``MujocoEnv`` machinery
  (``do_simulation``: ``mj_step`` with the frame skip in one call, ``mj_rnePostConstraint``;
  ``reset``: ``mj_resetData``, ``set_state``) on our very MJCF (``robots.mjcf.to_mjcf``, as
  the MuJoCo C backend compiles it), same frame skip and episode length, observation ``qpos,
  qvel`` (and fingertip, goal for the manipulator), our task's reward and termination:
  crawlers ``2 v_y + 1[z_lo <= z <= z_hi] - 0.5 sqrt(mean ctrl^2)``, terminated below
  ``z_lo`` where our crawler task terminates, start noise +-0.1 rad on the hinges and
  0.1 N(0, 1) on the velocities;
  manipulator ``1[|tip - goal| < 0.05]`` with a goal drawn as ours (uniform in the joint
  ranges, its fingertip by ``mj_kinematics`` on a scratch ``MjData``). For the Hexapod, which
  gymnasium has no env of its size for, and the manipulator (Pusher is a larger arm with an
  object and contacts), this is the comparison that holds the model fixed; for the
  Quadruped it checks the Ant row (same DOF).

The envs of a robot are timed in turns (one repeat of each in a shuffled order, then the next
repeat; an env's episodes run on across its repeats) so that the shared machine's load falls on
all of them alike; each figure is the median over the repeats,
in wall-clock steps/s; the ratios are also given in steps per second of the process's CPU time
(``time.process_time``), which other processes' load changes less. The mean episode length of
each env (steps per reset in the timed runs) is printed beside it.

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
import tempfile
import time
import warnings

import numpy as np

#: (our id, gymnasium's env of the same class, whether a like-for-like MujocoEnv peer is timed)
PAIRS = [
    ("casnet_warp/Reacher-v20", "Reacher-v5", False),
    ("casnet_warp/Manipulator-v5-40", "Pusher-v5", True),
    ("casnet_warp/Quadruped-v10", "Ant-v5", True),
    ("casnet_warp/Hexapod-v26", "Ant-v5", True),
]


def make_env(env_id: str, **kw):
    import gymnasium as gym

    import casnet_warp.envs  # noqa: F401  (registers the ids)

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*is out of date.*")
        return gym.make(env_id, **kw)


def peer_env_class():
    """A minimal gymnasium ``MujocoEnv`` on one of our robots' MJCF (see the docstring)."""
    import mujoco
    from gymnasium import spaces
    from gymnasium.envs.mujoco.mujoco_env import MujocoEnv

    from casnet_warp.envs.tasks import healthy_band, make_task
    from robots import registry
    from robots.mjcf import to_mjcf

    class PeerMujocoEnv(MujocoEnv):
        metadata = {"render_modes": ["human", "rgb_array", "depth_array", "rgbd_tuple"]}

        def __init__(self, robot: str, **kw):
            r = registry.get(robot)
            self.robot = r
            self.family = r.family
            with tempfile.NamedTemporaryFile("w", suffix=".xml", delete=False) as f:
                f.write(to_mjcf(r))
                path = f.name
            try:
                MujocoEnv.__init__(self, path, r.options.frame_skip, None, **kw)
            finally:
                os.unlink(path)
            self.metadata = {**self.metadata, "render_fps": int(np.round(1.0 / self.dt))}
            m = self.model
            self.tip = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, r.limbs[0].tip_site)
            hinge = np.flatnonzero(m.jnt_type == mujoco.mjtJoint.mjJNT_HINGE)
            self.hinge_q = m.jnt_qposadr[hinge]
            limited = m.jnt_limited[hinge].astype(bool)
            rng_ = m.jnt_range[hinge]
            self.q_lo = np.where(limited, rng_[:, 0], -np.inf)
            self.q_hi = np.where(limited, rng_[:, 1], np.inf)
            self.g_lo = np.where(limited, rng_[:, 0], -np.pi)
            self.g_hi = np.where(limited, rng_[:, 1], np.pi)
            self.task = make_task(self.family)
            # our task's rule: terminated below z_lo where the task says so
            self.terminate = bool(getattr(self.task, "terminate_when_unhealthy", True))
            dim = m.nq + m.nv
            if self.family == "crawler":
                self.z_lo, self.z_hi = healthy_band(r)
                self.n_legs = r.n_legs
            else:
                dim += 6
                self.scratch = mujoco.MjData(m)
                self.goal = np.zeros(3)
            self.observation_space = spaces.Box(-np.inf, np.inf, (dim,), np.float64)

        def _obs(self):
            d = self.data
            if self.family == "crawler":
                return np.concatenate([d.qpos, d.qvel])
            return np.concatenate([d.qpos, d.qvel, d.site_xpos[self.tip], self.goal])

        def step(self, action):
            d = self.data
            y0 = d.qpos[1]
            self.do_simulation(action, self.frame_skip)
            cc = float(np.mean(np.square(action)))
            if self.family == "crawler":
                y, z = d.qpos[1], d.qpos[2]
                speed = (y - y0) / self.dt
                healthy = float(self.z_lo <= z <= self.z_hi)
                cost = cc * len(action) / self.n_legs  # sum(a^2) / n_legs, the authors' rule
                reward = 2.0 * speed + healthy - 0.5 * cost
                info = {"forward_speed": speed, "survive": healthy, "ctrl_cost": cost}
                return self._obs(), reward, bool(z < self.z_lo) and self.terminate, False, info
            dist = float(np.linalg.norm(d.site_xpos[self.tip] - self.goal))
            reward = float(dist < 0.05)
            info = {"distance": dist, "is_success": reward}
            return self._obs(), reward, False, False, info

        def reset_model(self):
            qpos, qvel = self.init_qpos.copy(), self.init_qvel.copy()
            rng = self.np_random
            if self.family == "crawler":
                hq = self.hinge_q
                qpos[hq] = np.clip(qpos[hq] + rng.uniform(-0.1, 0.1, len(hq)), self.q_lo,
                                   self.q_hi)
                qvel = qvel + 0.1 * rng.standard_normal(self.model.nv)
            else:
                s = self.scratch
                s.qpos[self.hinge_q] = self.g_lo + (self.g_hi - self.g_lo) * rng.random(
                    len(self.hinge_q))
                mujoco.mj_kinematics(self.model, s)
                self.goal = s.site_xpos[self.tip].copy()
            self.set_state(qpos, qvel)
            return self._obs()

    return PeerMujocoEnv


def register_peers() -> None:
    import gymnasium as gym

    from casnet_warp.envs.tasks import make_task
    from robots import registry

    cls = peer_env_class()
    for ours, _, peer in PAIRS:
        name = ours.split("/")[1]
        eid = f"peer/{name}"
        if peer and eid not in gym.registry:
            steps = make_task(registry.get(name).family).max_steps
            gym.register(eid, entry_point=cls, kwargs={"robot": name},
                         max_episode_steps=steps)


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
        self.cpu_rates: list[float] = []
        self.resets = 0
        self.stepped = 0

    def run(self) -> None:
        env, acts = self.env, self.actions
        resets = 0
        c0, t0 = time.process_time(), time.perf_counter()
        for a in acts:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()
                resets += 1
        t1, c1 = time.perf_counter(), time.process_time()
        self.rates.append(self.steps / (t1 - t0))
        self.cpu_rates.append(self.steps / max(c1 - c0, 1e-9))
        self.resets += resets
        self.stepped += self.steps

    def clear(self) -> None:
        self.rates.clear()
        self.cpu_rates.clear()
        self.resets = self.stepped = 0

    @property
    def median(self) -> float:
        return float(np.median(self.rates))

    @property
    def cpu_median(self) -> float:
        """Steps per second of this process's CPU time (what the load of other processes
        changes least)."""
        return float(np.median(self.cpu_rates))

    @property
    def episode_length(self) -> str:
        """Mean steps per episode in the timed runs."""
        if not self.resets:
            return f"> {self.stepped}"
        return f"{self.stepped / self.resets:.0f}"


def env_steps(steps: int, repeats: int) -> list[tuple[str, str, dict[str, Timed]]]:
    from casnet_warp.envs.tasks import make_task
    from robots import registry

    register_peers()
    rows = []
    for ours, theirs, peer in PAIRS:
        name = ours.split("/")[1]
        max_steps = make_task(registry.get(name).family).max_steps
        timed = [
            Timed("fast", make_env(ours), steps),
            Timed("vector env", make_env(ours, fast=False), max(steps // 2, 100)),
            Timed("gymnasium", make_env(theirs, max_episode_steps=max_steps), steps),
        ]
        if peer:
            timed.append(Timed("peer", make_env(f"peer/{name}"), steps))
        for t in timed:
            t.run()  # warm-up (kernel loading, first resets)
            t.clear()
        order = np.random.default_rng(0)
        for _ in range(repeats):
            for i in order.permutation(len(timed)):  # turns in a new order every repeat
                timed[i].run()
        res = {t.label: t for t in timed}
        rows.append((name, theirs, res))
        print(f"  {ours} " + ", ".join(f"{k} {t.median:,.0f}/s (episodes of "
                                        f"{t.episode_length})" for k, t in res.items()),
              file=sys.stderr, flush=True)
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
    steps = args.steps or (200 if args.quick else 400)
    repeats = args.repeats or (2 if args.quick else 25)

    import gymnasium
    import mujoco
    import torch
    import warp as wp

    from casnet_warp.sim import quiet_warp

    quiet_warp()
    load0 = os.getloadavg()[0]
    print(
        f"# Single-robot env throughput ({'quick' if args.quick else 'default'} run)\n\n"
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs (load average "
        f"{load0:.1f} at start); python {sys.version.split()[0]}, torch "
        f"{torch.__version__}, warp {wp.__version__}, mujoco {mujoco.__version__}, gymnasium "
        f"{gymnasium.__version__}. Env steps/s, median of {repeats} repeats of {steps} steps "
        f"({max(steps // 2, 100)} on the vector-env path; random actions, resets included); "
        "mean episode length in steps in brackets.\n",
        flush=True,
    )
    rows = env_steps(steps, repeats)

    def cell(t) -> str:
        return f"{t.median:,.0f} ({t.episode_length})"

    def ratio(a, b) -> str:
        return f"{a.median / b.median:.2f}x ({a.cpu_median / b.cpu_median:.2f}x)"

    print("| ours | ours, fast | ours, vector-env path | gymnasium env of the class | fast / "
          "gymnasium | gymnasium MujocoEnv on our MJCF | fast / MujocoEnv on our MJCF | "
          "fast / vector-env path |")
    print("|---|---|---|---|---|---|---|---|")
    for name, theirs, r in rows:
        f, v, g = r["fast"], r["vector env"], r["gymnasium"]
        p = r.get("peer")
        print(f"| {name} | {cell(f)} | {cell(v)} | {theirs}: {cell(g)} | {ratio(f, g)} | "
              f"{cell(p) if p else '-'} | {ratio(f, p) if p else '-'} | {ratio(f, v)} |")
    print("\nRatios of wall-clock steps/s, in brackets of steps per second of CPU time.")
    print(f"\nload average at the end: {os.getloadavg()[0]:.1f}", flush=True)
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
