"""Evaluation metrics a person checks (a crawler's forward distance and speed, the zero-action
baseline) against independent references, on the MuJoCo C backend.

Reference for the forward distance: the torso's y coordinate read from the simulator
(``sim.qpos[:, 1]``) at the start and at the end of each episode of a second env without
autoreset, stepped with the same actions; the evaluation sums the reward's forward-speed term
times the step duration instead.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from casnet_warp import api
from casnet_warp.config import TrainConfig
from casnet_warp.envs import FamilyVecEnv
from casnet_warp.envs.rollout import first_episode_totals
from casnet_warp.evaluation import run_episodes

CRAWLER = "Quadruped-v10"
T = 40


def _cfg(**kw) -> TrainConfig:
    return TrainConfig(family="crawler", robots=(CRAWLER,), backend="mujoco",
                       task={"max_steps": T}, **kw).resolved()


def _actions(t: int, B: int, A: int) -> torch.Tensor:
    # a fixed gait-like pattern (not a policy): phase-shifted sines per actuator and world
    j = torch.arange(A, dtype=torch.float64)[None]
    w = torch.arange(B, dtype=torch.float64)[:, None]
    return (0.9 * torch.sin(0.4 * t + 1.3 * j + 0.7 * w)).to(torch.float32)


def test_forward_distance_and_speed_match_the_torso_displacement():
    cfg = _cfg()
    B = 3
    env = api.make_env(cfg, [CRAWLER], B, device="cpu")
    step = [0]

    def act(obs):
        a = _actions(step[0], B, env.max_actuators)
        step[0] += 1
        return a

    stats = run_episodes(env, act, 7, "eval", None)
    assert stats.successes is None and stats.final_distances is None
    ref = FamilyVecEnv([CRAWLER], B, backend="mujoco", task={"max_steps": T}, autoreset=False)
    ref.reset(seed=7)
    y0 = ref.sim.qpos[:, 1].detach().double().clone()
    y_end = y0.clone()
    steps = torch.zeros(B)
    done = torch.zeros(B, dtype=torch.bool)
    for t in range(T):
        _, _, term, trunc, _ = ref.step(_actions(t, B, ref.max_actuators))
        y = ref.sim.qpos[:, 1].detach().double()
        y_end = torch.where(done, y_end, y)
        steps += (~done).float()
        done |= term | trunc
        if bool(done.all()):
            break
    moved = (y_end - y0).numpy()
    np.testing.assert_allclose(stats.forward_distances, moved, rtol=1e-5, atol=1e-6)
    dt = float(ref.dt[0])
    np.testing.assert_allclose(stats.mean_speeds, moved / (steps.numpy() * dt), rtol=1e-5,
                               atol=1e-6)
    assert np.abs(moved).max() > 1e-3  # the pattern does move the torso


def test_zero_action_baseline_on_crawler_and_arm():
    # zero actions: the crawler stays close to where it starts, earns the survival bonus at
    # every step it does not fall; the arm's fingertip stays at its start (hinges at 0, at
    # rest, no gravity), so its final distance is the start's distance to the goal
    z = api.evaluate_zero(_cfg(), [CRAWLER], episodes=2, seed=3)
    r = z[CRAWLER]
    assert z.method == api.ZERO_METHOD
    assert r.forward_distances is not None and r.mean_speeds is not None
    # the start's ankle kick (docs/robots.md, "Task") lands the robot a few cm from its start
    assert np.all(np.abs(r.forward_distances) < 0.2)
    # no control cost, so return = steps alive (healthy) + 2 (forward weight) x distance / dt
    dt = float(FamilyVecEnv([CRAWLER], 1, backend="mujoco").dt[0])
    alive = r.forward_distances / (r.mean_speeds * dt)
    np.testing.assert_allclose(alive, T, rtol=1e-6)  # Quadruped-v10 stands for 40 steps
    np.testing.assert_allclose(r.returns, T + 2.0 * r.forward_distances / dt, rtol=1e-5)
    arm_cfg = TrainConfig(family="manipulator", robots=("Manipulator-v5-00",),
                          task={"max_steps": 10}).resolved()
    za = api.evaluate_zero(arm_cfg, ["Manipulator-v5-00"], episodes=3, seed=3)
    ra = za["Manipulator-v5-00"]
    assert ra.forward_distances is None
    env = FamilyVecEnv(["Manipulator-v5-00"], 3, task={"max_steps": 10}, autoreset=False)
    env.reset(seed=3)
    tip0 = env.sim.site_xpos[:, 0, :3].detach().double()
    start = torch.linalg.vector_norm(tip0 - env.goal.double(), dim=-1).numpy()
    np.testing.assert_allclose(ra.final_distances, start, atol=1e-4)
    # the same numbers survive eval.json
    d = ra.to_dict()
    assert d["forward_distances"] is None and len(d["final_distances"]) == 3
    assert math.isfinite(float(np.mean(r.mean_speeds)))


@pytest.mark.parametrize("kind", ["random", "zero"])
def test_baselines_write_walk_metrics_to_eval_json(tmp_path, kind):
    cfg = _cfg(out=str(tmp_path / "run"))
    fn = api.evaluate_random if kind == "random" else api.evaluate_zero
    res = fn(cfg, [CRAWLER], episodes=2, seed=5)
    cfg.save(tmp_path / "run" / "config.json")
    api.write_eval(tmp_path / "run", res, merge=False)
    back = api.read_eval(tmp_path / "run")[CRAWLER]
    np.testing.assert_allclose(back.forward_distances, res[CRAWLER].forward_distances)
    np.testing.assert_allclose(back.mean_speeds, res[CRAWLER].mean_speeds)


def test_return_converged_rule_by_hand():
    from experiments.jobs import return_converged

    # S = 100: last window (90, 100], previous (80, 90]
    rising = [(s, float(s)) for s in range(5, 101, 5)]  # 97.5 vs 87.5: +11 %
    assert not return_converged(rising, 0.1, 0.01)
    flat = [(s, 500.0 + (0.5 if s > 90 else 0.0)) for s in range(5, 101, 5)]  # +0.1 %
    assert return_converged(flat, 0.1, 0.01)
    assert not return_converged(flat, 0.1, 0.0001)
    falling = [(s, -float(s)) for s in range(5, 101, 5)]
    assert return_converged(falling, 0.1, 0.01)
    assert not return_converged([(100, 1.0)], 0.1, 0.01)  # one window empty
    assert not return_converged([], 0.1, 0.01)


# ---------------------------------------------------------------------------------------------
# One-robot sanity runs (seconds to a minute alone on one core; measured beside other work)


def _walk_rollout(env, act, T: int) -> tuple[float, float]:
    """Mean return and forward travel (m) of the deterministic first episodes of ``T`` steps."""
    tot = first_episode_totals(env, act, T, seed=99)
    return float(tot.returns.mean()), float(tot.forward.mean())


@pytest.mark.slow  # a learning check: the slow tier (pyproject addopts)
def test_ddpg_her_expert_reaches_goals_with_a_two_joint_arm():
    """DDPG+HER (Expert MLP 64x64, the HER recipe's learning rates 1e-3, batch 256, action
    penalty 1, 40 gradient steps per world-episode, target update every 40) on a 2-DOF arm of
    the manipulator family (yaw + pitch, the family's nominal link length 0.3 m, damping 30,
    friction loss 10, gear 80), 2 worlds, 20,000 env steps = 400 episodes of 50 steps, 16,000
    gradient steps; success = fingertip within 0.05 m of the goal at the last step, on 50
    goals. Measured (``python benchmarks/arm_probe.py --sanity``: seeds 0, 1, 2, evaluated at
    12k / 16k / 20k steps): success 0.66 / 0.70 / 0.36, 0.88 / 0.92 / 0.56 and 0.96 / 0.98 /
    0.64; final distance at 20k 0.026 / 0.021 / 0.161 m against the zero action's 0.323 m
    (success 0.04: a few goals lie near the start); 100-124 s each beside another job. The
    test runs seed 0. Thresholds: success >= max(0.5, zero action + 0.4), final distance
    <= half the zero action's (seed 2 meets it by 0.001 m).

    The 5-7 DOF arms of the studies learn far slower (docs/learners.md, "Short sanity runs in
    the test suite"): none reaches a success worth asserting in minutes."""
    from casnet_warp.algos.ddpg_her import DDPGHER, DDPGHERConfig
    from casnet_warp.algos.utils import seed_everything
    from robots.manipulator import make_manipulator

    seed, T, n_eval = 0, 50, 50
    torch.set_num_threads(1)
    robot = make_manipulator("Arm2-sanity", [0.3] * 2, [30.0] * 2, [10.0] * 2, [80.0] * 2)
    task = {"max_steps": T, "distance_threshold": 0.05}
    seed_everything(seed)
    env = FamilyVecEnv([robot], 2, task=task)
    cfg = DDPGHERConfig(lr_actor=1e-3, lr_critic=1e-3, batch_size=256, action_l2=1.0,
                        updates_per_world_episode=40, target_update_every=40)
    net = {"policy": {"hidden": (64, 64)}, "q": {"hidden": (64, 64)}}
    algo = DDPGHER(env, arch="expert", net_kwargs=net, config=cfg, seed=seed)
    algo.learn(20_000)
    assert algo.n_updates == 40 * 20_000 // T == 16_000
    ev = FamilyVecEnv([robot], n_eval, task=task)
    ids = torch.zeros(n_eval, dtype=torch.long)
    final = {}
    for name, act in (("zero", lambda o: torch.zeros(n_eval, ev.max_actuators)),
                      ("ddpg", lambda o: algo.predict(o, robot=ids))):
        obs = ev.reset(seed=99)
        for _ in range(T):
            obs, _, _, _, info = ev.step(act(obs))
        final[name] = (float(info["is_success"].mean()), float(info["distance"].mean()))
    assert final["ddpg"][0] >= max(0.5, final["zero"][0] + 0.4), final
    assert final["ddpg"][1] <= 0.5 * final["zero"][1], final
