"""Environments: gymnasium checks, vector env == single env, seeding, autoreset, bad actions,
rewards against hand-computed values, the algorithms' env protocol, and SB3 PPO on a reacher."""

from __future__ import annotations

import math
import warnings

import gymnasium
import mujoco
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import casnet_warp.envs as envs
from casnet_warp.envs.single import CasnetEnv
from casnet_warp.envs.tasks import (
    crawler_reward,
    make_task,
    manipulator_reward,
    reacher_reward,
)
from casnet_warp.envs.vector import FamilyVecEnv
from robots import registry
from robots.mjcf import to_mjcf

# One per family on its default backend (reachers/manipulators: warp), the rest on MuJoCo C.
CHECKED = [
    ("Reacher-v10", None),
    ("Reacher-v41", "mujoco"),
    ("Reacher-v62", "mujoco"),
    ("Quadruped-v10", None),
    ("Quadruped-v53", None),
    ("Hexapod-v26", None),
    ("Manipulator-v5-00", None),
    ("Manipulator-v7-85", "mujoco"),
]


@pytest.mark.parametrize("name,backend", CHECKED)
def test_gymnasium_check_env(name, backend):
    env = CasnetEnv(name, backend=backend)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*Box observation space (min|max)imum.*")
        check_env(env, skip_render_check=True)
    assert env.action_space.shape == (registry.get(name).nu,)
    assert env.action_space.dtype == np.float32
    if name.startswith("Manipulator"):
        assert isinstance(env.observation_space, gymnasium.spaces.Dict)
    else:
        assert env.observation_space.shape == (int(env.builder.flat_dim[0]),)


def test_every_robot_is_registered():
    ids = set(envs.register_envs())
    assert ids == {f"casnet_warp/{n}" for n in registry.names()}
    assert "casnet_warp/Reacher-v21" in gymnasium.registry
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "out of date" warning from envs.make
        env = envs.make("casnet_warp/Reacher-v10", backend="mujoco")
    assert env.unwrapped.robot.name == "Reacher-v10"


def _rollout_single(env, seed, actions):
    """Observations after each step, the next episode's first one where an episode ended
    (what a same-step autoreset vector env returns), and the rewards."""
    obs, _ = env.reset(seed=seed)
    out, rewards, ends = [obs], [], 0
    for a in actions:
        obs, r, term, trunc, _ = env.step(a)
        rewards.append(r)
        if term or trunc:
            obs, _ = env.reset()
            ends += 1
        out.append(obs)
    return out, rewards, ends


@pytest.mark.parametrize(
    "names,target,backend",
    [
        (["Reacher-v10", "Reacher-v52", "Reacher-v21"], "Reacher-v52", None),
        (["Quadruped-v10", "Hexapod-v12"], "Hexapod-v12", "mujoco"),
        (["Manipulator-v6-81", "Manipulator-v5-02"], "Manipulator-v5-02", "mujoco"),
    ],
)
def test_vector_env_equals_single_env(names, target, backend):
    seed, steps, task = 123, 12, {"max_steps": 5}
    vec = FamilyVecEnv(names, 3, backend=backend, task=task)
    single = CasnetEnv(target, backend=backend, task=task)
    w = vec.robot_names.index(target)  # replica 0 of the target robot
    rng = np.random.default_rng(0)
    nu = single.nu
    acts = rng.uniform(-1.2, 1.2, (steps, vec.num_envs, vec.max_actuators))
    s_obs, s_rew, ends = _rollout_single(single, seed, [a[w, :nu] for a in acts])
    assert ends == 2  # the comparison crosses episode boundaries (autoreset vs reset())
    obs = vec.reset(seed=seed)
    v_obs, v_rew = [obs], []
    for a in acts:
        obs, r, *_ = vec.step(torch.tensor(a))
        v_obs.append(obs)
        v_rew.append(float(r[w]))
    assert len(v_obs) == len(s_obs)
    for so, vo in zip(s_obs, v_obs, strict=True):
        flat = vec.flat(vo)[w, : single.flat_dim].numpy()
        if isinstance(so, dict):
            ext = vo.external[w].numpy()
            sl = vec.builder.external_slices()
            assert np.array_equal(so["desired_goal"], ext[sl["goal"]])
            assert np.array_equal(so["achieved_goal"], ext[sl["fingertip"]])
            assert np.array_equal(so["observation"], flat[single._obs_cols])
        else:
            assert np.array_equal(so, flat)
    assert np.allclose(s_rew, v_rew, rtol=0, atol=1e-6)


def test_same_seed_same_episode_and_different_seed_differs():
    def run(seed):
        env = FamilyVecEnv(["Reacher-v20", "Reacher-v31"], 2, backend="mujoco")
        obs = env.reset(seed=seed)
        traj = [obs.external.clone()]
        rng = np.random.default_rng(7)
        for _ in range(15):
            obs, r, *_ = env.step(torch.tensor(rng.uniform(-1, 1, (4, 3))))
            traj.append(torch.cat([obs.link.flatten(1), r[:, None]], 1))
        return traj

    a, b, c = run(5), run(5), run(6)
    assert all(torch.equal(x, y) for x, y in zip(a, b, strict=True))
    assert not torch.equal(a[0], c[0])  # other goals
    # replicas of one robot draw different goals
    assert not torch.equal(a[0][0], a[0][1])


def test_reset_without_seed_continues_the_streams():
    env = FamilyVecEnv(["Reacher-v20"], 1, backend="mujoco")
    g1 = env.reset(seed=3).external.clone()
    g2 = env.reset().external.clone()
    g3 = env.reset(seed=3).external.clone()
    assert torch.equal(g1, g3) and not torch.equal(g1, g2)


@pytest.mark.parametrize("backend", [None, "mujoco"])
def test_same_step_autoreset_and_episode_stats(backend):
    env = FamilyVecEnv(["Reacher-v20", "Reacher-v30"], 1, backend=backend,
                       task={"max_steps": 4})
    assert env.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.SAME_STEP
    obs = env.reset(seed=0)
    goals0 = obs.external.clone()
    total = torch.zeros(2, dtype=torch.float64)
    a = torch.full((2, 3), 0.7)
    for t in range(4):
        obs, r, term, trunc, info = env.step(a)
        total += r.double()
        if t < 3:
            assert not trunc.any() and "final_obs" not in info
    assert trunc.all() and not term.any()
    assert torch.equal(info["_final_obs"], torch.tensor([True, True]))
    final = info["final_obs"]
    assert (final.link[:, 0, :, 0].abs().sum() > 0)  # moved joints in the final obs
    assert torch.all(obs.link[..., 0] == 0) and torch.all(obs.link[..., 1] == 0)  # q=0, at rest
    assert not torch.equal(obs.external, goals0)  # new goals
    assert torch.allclose(info["episode_return"].double(), total, atol=1e-5)
    assert torch.equal(info["episode_length"], torch.tensor([4, 4]))
    assert torch.equal(env.elapsed, torch.zeros(2, dtype=torch.long))


def test_algorithm_protocol():
    from casnet_warp.envs.protocol import check_env as check_protocol
    from casnet_warp.envs.protocol import check_step

    env = FamilyVecEnv(["Manipulator-v5-00", "Manipulator-v6-00"], 2, backend="mujoco")
    check_protocol(env, goal=True)
    obs = env.reset(seed=0)
    out = check_step(env, env.step(torch.zeros(env.num_envs, env.max_actuators)), env.num_envs)
    obs, r, _, _, info = out
    ag, dg = env.achieved_goal(obs), env.desired_goal(obs)
    assert torch.allclose(ag, info["achieved_goal"]) and torch.allclose(dg, info["desired_goal"])
    new = ag + 0.01
    relabelled = env.with_goal(obs, new)
    assert torch.allclose(env.desired_goal(relabelled), new)
    assert torch.equal(env.compute_reward(ag, new, {}), torch.ones(env.num_envs))
    assert torch.equal(env.compute_reward(ag, ag + 0.1, {}), torch.zeros(env.num_envs))


def test_bad_actions_are_refused_with_clear_messages():
    env = FamilyVecEnv(["Reacher-v20", "Reacher-v30"], 1, backend="mujoco")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions must have shape \(2, 3\)"):
        env.step(torch.zeros(2, 2))
    a = torch.zeros(2, 3)
    a[1, 2] = float("nan")
    a[0, 0] = float("inf")
    with pytest.raises(ValueError, match=r"NaN or inf at \(world, actuator\) \(0, 0\), \(1, 2\)"):
        env.step(a)
    a = torch.zeros(2, 3)
    a[0, 2] = float("nan")  # padding of the 2-link reacher: ignored
    env.step(a)

    single = CasnetEnv("Reacher-v31", backend="mujoco")
    single.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must have shape \(3,\)"):
        single.step(np.zeros(4))
    with pytest.raises(ValueError, match=r"NaN or inf at actuator indices \[1\]"):
        single.step(np.array([0.0, np.nan, 0.0]))


def test_out_of_range_actions_are_clamped():
    def after(a):
        env = FamilyVecEnv(["Reacher-v30"], 1, backend="mujoco")
        env.reset(seed=0)
        obs, r, *_ = env.step(torch.tensor([a]))
        return obs.link, r, env.sim.ctrl.clone()

    l1, r1, c1 = after([5.0, -3.0, 0.5])
    l2, r2, c2 = after([1.0, -1.0, 0.5])
    assert torch.equal(l1, l2) and torch.equal(r1, r2)
    assert torch.allclose(c1, torch.tensor([[1.0, -1.0, 0.5]], dtype=c1.dtype))


# --- rewards against hand-computed values ----------------------------------------------------


def test_reacher_reward_by_hand():
    tip = torch.tensor([[0.3, 0.4], [0.0, 0.1]], dtype=torch.float64)
    goal = torch.tensor([[0.0, 0.0], [0.0, 0.1]], dtype=torch.float64)
    ctrl = torch.tensor([[0.5, -0.5, 9.0], [1.0, 0.0, 0.0]], dtype=torch.float64)
    nu = torch.tensor([2, 3])
    r, terms = reacher_reward(tip, goal, ctrl, nu)
    # world 0: dist 0.5, mean(a^2) over 2 actuators = 0.25 (padding 9.0 ignored)
    # world 1: dist 0, mean over 3 = 1/3
    assert torch.allclose(r, torch.tensor([-0.75, -1.0 / 3.0], dtype=torch.float64))
    assert torch.allclose(terms["distance"], torch.tensor([0.5, 0.0], dtype=torch.float64))


def test_crawler_reward_by_hand():
    y0 = torch.tensor([0.0, 1.0], dtype=torch.float64)
    y1 = torch.tensor([0.05, 0.9], dtype=torch.float64)
    z = torch.tensor([0.25, 0.15], dtype=torch.float64)
    ctrl = torch.tensor([[0.6, 0.8, 0.5], [1.0, 1.0, 1.0]], dtype=torch.float64)
    nu = torch.tensor([2, 3])  # world 0's third entry is padding
    n_legs = torch.tensor([4, 6])
    dt = torch.tensor([0.05, 0.05], dtype=torch.float64)
    lo = torch.tensor([0.2, 0.2], dtype=torch.float64)
    hi = torch.tensor([math.inf, math.inf], dtype=torch.float64)
    r, t = crawler_reward(y0, y1, z, ctrl, nu, dt, lo, hi, n_legs=n_legs)
    # world 0: v = 1.0 m/s -> 2.0; healthy +1; cost (0.36 + 0.64) / 4 legs -> -0.5 * 0.25
    # world 1: v = -2 m/s -> -4; fallen 0; cost 3 / 6 legs -> -0.5 * 0.5
    want = torch.tensor([2.0 + 1.0 - 0.125, -4.0 - 0.25], dtype=torch.float64)
    assert torch.allclose(r, want)
    assert torch.allclose(t["survive"], torch.tensor([1.0, 0.0], dtype=torch.float64))
    assert torch.allclose(t["ctrl_cost"], torch.tensor([0.25, 0.5], dtype=torch.float64))


def test_manipulator_reward_by_hand():
    a = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.03, 0.04, 0.0]])
    d = np.zeros((3, 3))
    assert np.array_equal(manipulator_reward(a, d), np.array([1.0, 0.0, 0.0], np.float32))
    assert np.array_equal(manipulator_reward(a, d, threshold=0.051),
                          np.array([1.0, 0.0, 1.0], np.float32))
    single = CasnetEnv("Manipulator-v5-00", backend="mujoco")
    batch = single.compute_reward(a[None].repeat(2, 0), d[None].repeat(2, 0), {})
    assert batch.shape == (2, 3) and batch.dtype == np.float32


def _mj_tip(robot, qpos):
    m = mujoco.MjModel.from_xml_string(to_mjcf(robot))
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(m, d)
    return d.site_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, robot.limbs[0].tip_site)]


def test_env_rewards_equal_hand_computation_on_set_states():
    # Reacher: put the arm at a chosen state, step with a chosen control, compare the reward
    # with -|tip - goal| - mean(a^2) where tip is MuJoCo's fingertip of the resulting qpos.
    robot = registry.get("Reacher-v30")
    env = FamilyVecEnv([robot], 1, backend="mujoco")
    env.reset(seed=0)
    env.sim.reset(qpos=torch.tensor([[0.3, -0.7, 1.1]]), qvel=torch.tensor([[0.5, 0.0, -1.0]]))
    a = np.array([0.4, -0.2, 1.0])
    _, r, *_ = env.step(torch.tensor(a)[None])
    q = env.sim.qpos[0].numpy()
    tip = _mj_tip(robot, q)[:2]
    want = -np.linalg.norm(tip - env.goal[0].double().numpy()) - np.mean(a**2)
    assert abs(float(r[0]) - want) < 1e-5

    # Crawler: a torso below the band earns no survival bonus and, by default (the paper's
    # 512-step episodes), does not end the episode; with terminate_when_unhealthy it does. The
    # reward is then 2 * (y_after - y_before) / dt - 0.5 * sum(ctrl^2) / n_legs.
    base = registry.get("Quadruped-v10")
    # A survival band above the start height: the torso is "fallen" from the first step.
    crawler = base.replace(tags={**base.tags, "healthy_min_z": 0.8, "healthy_max_z": 1.0})
    dt = crawler.options.timestep * crawler.options.frame_skip
    for autoreset, stop in ((False, True), (True, True), (False, False)):
        cenv = FamilyVecEnv([crawler], 1, backend="mujoco", autoreset=autoreset,
                            task={"reset_noise": 0.0, "terminate_when_unhealthy": stop})
        cenv.reset(seed=0)
        qpos = cenv.sim.qpos.clone()
        qvel = torch.zeros_like(cenv.sim.qvel)
        qvel[0, 1] = 0.4
        cenv.sim.reset(qpos=qpos, qvel=qvel)
        y0 = float(cenv.sim.qpos[0, 1])
        a = torch.zeros(1, cenv.max_actuators)
        a[0, :2] = torch.tensor([0.6, -0.8])
        _, r, term, trunc, info = cenv.step(a)
        assert bool(term[0]) == stop and not bool(trunc[0])
        assert float(info["survive"][0]) == 0.0
        cost = (0.36 + 0.64) / crawler.n_legs
        if not autoreset:
            y1 = float(cenv.sim.qpos[0, 1])
            assert abs(float(r[0]) - (2.0 * (y1 - y0) / dt - 0.5 * cost)) < 1e-5
        else:
            assert bool(info["_final_obs"][0])
            # reset in the same step: the torso is back at its start height
            assert abs(float(cenv.sim.qpos[0, 2]) - crawler.base.pos[2]) < 1e-9
            assert abs(float(info["ctrl_cost"][0]) - cost) < 1e-6


def test_goal_is_reachable_fingertip_of_a_configuration():
    robot = registry.get("Manipulator-v5-00")
    env = FamilyVecEnv([robot], 4, backend="mujoco")
    env.reset(seed=11)
    task = make_task("manipulator")
    for w in range(4):
        rng = envs.vector.world_rng(11, robot.name, w)
        q = task.sample_goal_configuration(robot, rng)
        assert np.allclose(env.goal[w].numpy(), _mj_tip(robot, q), atol=1e-5)
        lo = np.array([lk.joint.range[0] for lk in robot.links])
        hi = np.array([lk.joint.range[1] for lk in robot.links])
        assert np.all(q >= lo) and np.all(q <= hi)


def test_manipulator_task_is_solvable_by_joint_pd_control():
    """Reference controller: PD on the joint angles towards the goal's configuration, within
    the actuators' [-1, 1] control range, brings the fingertip inside the success radius in
    most of the 50-step episodes (so a learner's zero success is the learner's, not the
    task's); doing nothing never succeeds."""
    names = ["Manipulator-v5-00", "Manipulator-v6-00", "Manipulator-v7-00"]
    env = FamilyVecEnv(names, 8)
    goals = {}
    initial_rows = env._initial_rows

    def capture(ids):
        q, v, g = initial_rows(ids)
        goals["q"] = g.clone()
        return q, v, g

    env._initial_rows = capture
    for gains, lo, hi in (((5.0, 0.5), 0.75, 1.0), ((0.0, 0.0), 0.0, 0.0)):
        env.reset(seed=0)
        qg = goals["q"]
        for _ in range(env.task.max_steps):
            q, v = env.sim.qpos.to(torch.float64), env.sim.qvel.to(torch.float64)
            u = (gains[0] * (qg - q) - gains[1] * v)[:, : env.max_actuators].clamp(-1, 1)
            _, reward, _, _, info = env.step(u.to(torch.float32))
        success = float((reward > 0).double().mean())
        assert lo <= success <= hi, (gains, success)
        assert torch.equal(info["is_success"].bool(), reward > 0)


def test_sb3_ppo_smoke():
    from stable_baselines3 import PPO

    from casnet_warp.envs.sb3 import make_sb3_env

    env = make_sb3_env("Reacher-v21", backend="mujoco")
    model = PPO("MlpPolicy", env, n_steps=128, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=256)
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (2,)


@pytest.mark.parametrize("backend", [None, "mujoco"])
def test_get_state_set_state_resumes_exactly(backend):
    def make():
        return FamilyVecEnv(["Reacher-v20", "Reacher-v31"], 2, backend=backend,
                            task={"max_steps": 7})

    rng = np.random.default_rng(4)
    acts = torch.tensor(rng.uniform(-1, 1, (20, 4, 3)))
    env = make()
    env.reset(seed=9)
    for a in acts[:10]:
        env.step(a)
    state = {k: v.clone() for k, v in env.get_state().items()}
    ref = [env.step(a) for a in acts[10:]]
    other = make()
    other.reset(seed=1)
    other.set_state(state)
    got = [other.step(a) for a in acts[10:]]
    for (o1, r1, *_), (o2, r2, *_) in zip(ref, got, strict=True):
        assert torch.equal(o1.link, o2.link) and torch.equal(o1.external, o2.external)
        assert torch.equal(r1, r2)


def test_sb3_her_smoke_on_the_goal_dict():
    from stable_baselines3 import DDPG, HerReplayBuffer

    from casnet_warp.envs.sb3 import make_sb3_env

    env = make_sb3_env("Manipulator-v5-00", backend="mujoco")
    model = DDPG(
        "MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
        learning_starts=100, batch_size=32, seed=0, device="cpu",
    )
    model.learn(total_timesteps=120)
    assert model.replay_buffer.size() >= 100


def test_backend_when_none_is_named_follows_contact():
    import dataclasses

    from casnet_warp.sim import default_backend

    reacher, crawler = registry.get("Reacher-v21"), registry.get("Quadruped-v10")
    grounded = dataclasses.replace(
        reacher, name="grounded", options=dataclasses.replace(reacher.options, ground=True))
    assert default_backend([reacher]) == "warp"
    assert default_backend([crawler]) == "mujoco"
    assert default_backend([grounded]) == "mujoco"  # a fixed base on a ground plane: contact
    env = FamilyVecEnv([crawler], 1)
    try:
        assert env.backend == "mujoco"
    finally:
        env.close()
