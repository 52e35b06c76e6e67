"""The single-robot env's fast path against its vector-env path, and MujocoWorld against
MujocoSimulator (the reference: one world of the batched MuJoCo C backend).

Tolerances: observations, goals, simulator states, terminations, truncations and info keys are
compared exactly (the fast path's numpy resets and goal forward kinematics do the vector env's
float64 operations in the same order); rewards and info values to rtol 1e-6 / atol 1e-7 (the
same float64 formulas summed in another order, then rounded to float32)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from casnet_warp.envs.single import CasnetEnv
from casnet_warp.envs.tasks import CrawlerTask
from casnet_warp.sim.mujoco_backend import MujocoSimulator, MujocoWorld
from robots import registry

MANIPULATOR = "Manipulator-v5-40"


def _state(sim):
    return [t.clone() for t in (sim.qpos, sim.qvel, sim.site_xpos, sim.ctrl)]


@pytest.mark.parametrize("name", ["Reacher-v20", "Quadruped-v10", MANIPULATOR])
def test_mujoco_world_equals_mujoco_simulator_bit_for_bit(name):
    robot = registry.get(name)
    ref, one = MujocoSimulator([robot], 1), MujocoWorld(robot)
    g = torch.Generator().manual_seed(0)
    q0 = ref.qpos.clone()
    q0[0, -robot.dof:] += 0.2 * torch.rand(robot.dof, generator=g, dtype=torch.float64)
    v0 = 0.3 * torch.randn(1, ref.qvel.shape[1], generator=g, dtype=torch.float64)
    for sim in (ref, one):
        sim.reset(qpos=q0, qvel=v0)
    for t in range(150):
        # beyond the control range: MuJoCo's clamping is part of the comparison
        c = torch.rand(1, robot.nu, generator=g, dtype=torch.float64) * 2.6 - 1.3
        ref.step(c)
        one.step(c)
        for a, b in zip(_state(ref), _state(one), strict=True):
            assert torch.equal(a, b), t
        if t == 70:
            for sim in (ref, one):
                sim.reset()
    assert one.bad_worlds() == ref.bad_worlds() == []


def test_mujoco_world_freezes_a_bad_world_as_mujoco_simulator():
    robot = registry.get("Reacher-v20")
    ref, one = MujocoSimulator([robot], 1), MujocoWorld(robot)
    v = torch.full((1, robot.dof), 1e11, dtype=torch.float64)  # above MuJoCo's 1e10 check
    c = torch.full((1, robot.nu), 0.5, dtype=torch.float64)
    for sim in (ref, one):
        sim.reset(qvel=v)
        before = _state(sim)
        sim.step(c)
        assert sim.bad_worlds() == [(0, robot.name)]
        assert torch.equal(sim.qvel, before[1]) and torch.equal(sim.qpos, before[0])
        sim.step(c)  # frozen: not stepped again
        assert torch.equal(sim.qpos, before[0])
    for a, b in zip(_state(ref), _state(one), strict=True):
        assert torch.equal(a, b)
    one.reset()
    assert one.bad_worlds() == []


def _flat(obs):
    if isinstance(obs, dict):
        return np.concatenate([obs[k] for k in ("observation", "achieved_goal", "desired_goal")])
    return obs


def _compare(slow, fast, seed, steps, rng, every_reset=None):
    """Step both envs with the same actions; observations, flags and info keys must be equal,
    rewards and info values equal up to float32 rounding of float64 sums taken in another
    order. Returns the number of episode ends seen."""
    o1, _ = slow.reset(seed=seed)
    o2, _ = fast.reset(seed=seed)
    np.testing.assert_array_equal(_flat(o1), _flat(o2))
    ends = 0
    for t in range(steps):
        a = rng.uniform(-1.3, 1.3, slow.nu).astype(np.float32)
        r1, r2 = slow.step(a), fast.step(a)
        np.testing.assert_array_equal(_flat(r1[0]), _flat(r2[0]), err_msg=f"step {t}")
        np.testing.assert_allclose(r1[1], r2[1], rtol=1e-6, atol=1e-7)
        assert r1[2:4] == r2[2:4], t
        assert list(r1[4]) == list(r2[4])
        for k, v in r1[4].items():
            assert type(v) is type(r2[4][k]), k
            np.testing.assert_allclose(np.asarray(v, dtype=np.float64),
                                       np.asarray(r2[4][k], dtype=np.float64),
                                       rtol=1e-6, atol=1e-7, err_msg=k)
        if r1[2] or r1[3]:
            ends += 1
            o1, _ = slow.reset()
            o2, _ = fast.reset()
            np.testing.assert_array_equal(_flat(o1), _flat(o2))
    c1, c2 = slow.cascade_obs(), fast.cascade_obs()
    for f in ("link", "limb", "external", "n_links", "n_limbs"):
        assert torch.equal(getattr(c1, f), getattr(c2, f)), f
    return ends


@pytest.mark.parametrize(
    "name, kw",
    [
        ("Reacher-v20", {}),                                   # warp, float32
        ("Reacher-v21", {"backend": "mujoco", "features": "rich"}),  # sincos, fingertip
        ("Quadruped-v10", {}),                                 # mujoco (MujocoWorld)
        ("Hexapod-v26", {"features": "rich"}),                 # limb tip: builder fallback
        (MANIPULATOR, {}),                                     # warp, goal Dict
        (MANIPULATOR, {"backend": "mujoco", "goal_conditioned": False}),
    ],
)
def test_fast_path_equals_vector_env_path(name, kw):
    task = {"max_steps": 40}
    slow = CasnetEnv(name, fast=False, task=task, **kw)
    fast = CasnetEnv(name, fast=True, task=task, **kw)
    assert fast.observation_space == slow.observation_space
    rng = np.random.default_rng(1)
    assert _compare(slow, fast, seed=3, steps=130, rng=rng) >= 3


def test_fast_path_terminates_as_vector_env_path():
    """A crawler whose healthy band starts above its standing height terminates at the first
    step on both paths, with the same reward (no survival bonus)."""
    base = registry.get("Quadruped-v10")
    robot = dataclasses.replace(base, tags={**base.tags, "healthy_min_z": 0.8,
                                                  "healthy_max_z": 1.0})
    task = {"terminate_when_unhealthy": True}
    slow = CasnetEnv(robot, fast=False, task=task)
    fast = CasnetEnv(robot, fast=True, task=task)
    rng = np.random.default_rng(4)
    for _ in range(3):
        o1, _ = slow.reset(seed=5)
        o2, _ = fast.reset(seed=5)
        np.testing.assert_array_equal(o1, o2)
        a = rng.uniform(-1, 1, slow.nu).astype(np.float32)
        r1, r2 = slow.step(a), fast.step(a)
        assert r1[2] and r2[2] and not r1[3] and not r2[3]
        assert r1[4]["survive"] == r2[4]["survive"] == 0.0
        np.testing.assert_array_equal(r1[0], r2[0])
        np.testing.assert_allclose(r1[1], r2[1], rtol=1e-6)


def test_fast_path_resumes_from_set_state_like_vector_env_path():
    slow = CasnetEnv(MANIPULATOR, fast=False)
    fast = CasnetEnv(MANIPULATOR, fast=True)
    rng = np.random.default_rng(2)
    _compare(slow, fast, seed=7, steps=20, rng=rng)
    state = slow.vector_env.get_state()
    for env in (slow, fast):
        for _ in range(3):
            env.step(np.zeros(env.nu, dtype=np.float32))
        env.vector_env.set_state(state)  # replaces the vector env's goal/elapsed tensors
    for t in range(40):
        a = rng.uniform(-1, 1, slow.nu).astype(np.float32)
        r1, r2 = slow.step(a), fast.step(a)
        np.testing.assert_array_equal(_flat(r1[0]), _flat(r2[0]), err_msg=f"step {t}")
        assert r1[2:4] == r2[2:4]
        if r1[3]:
            break
    assert r1[3], "the restored episode should end at max_steps on both paths"


@pytest.mark.parametrize(
    "names, backend",
    [
        (["Reacher-v10", "Reacher-v31", "Reacher-v62"], "warp"),
        (["Reacher-v22", "Reacher-v41"], "mujoco"),
        ([MANIPULATOR, "Manipulator-v6-07", "Manipulator-v7-88"], "warp"),
    ],
)
def test_fast_resets_draw_the_vector_env_goals_bit_for_bit(names, backend):
    """The numpy reset (goal configuration, start state, goal forward kinematics) gives the
    vector env's goals exactly, over many episodes of robots with 1-7 links."""
    for name in names:
        slow = CasnetEnv(name, fast=False, backend=backend)
        fast = CasnetEnv(name, fast=True, backend=backend)
        o1, _ = slow.reset(seed=11)
        o2, _ = fast.reset(seed=11)
        for k in range(60):
            np.testing.assert_array_equal(_flat(o1), _flat(o2), err_msg=f"{name} reset {k}")
            assert torch.equal(slow.vector_env.goal, fast.vector_env.goal), (name, k)
            assert torch.equal(slow.vector_env.sim.qpos, fast.vector_env.sim.qpos)
            assert torch.equal(slow.vector_env.sim.site_xpos, fast.vector_env.sim.site_xpos)
            o1, _ = slow.reset()
            o2, _ = fast.reset()
        # the generators advanced alike
        assert slow.np_random.random() == fast.np_random.random()


@pytest.mark.parametrize("name", ["Reacher-v20", "Quadruped-v10", MANIPULATOR])
def test_reset_row_equals_reset(name):
    """``reset_row`` (numpy rows, the fast path's reset) leaves the simulator as ``reset``."""
    from casnet_warp.sim import make_simulator

    robot = registry.get(name)
    for backend in ("mujoco", "warp") if not robot.base.floating else ("mujoco",):
        ref = make_simulator([robot], 1, backend=backend)
        one = (MujocoWorld(robot) if backend == "mujoco"
               else make_simulator([robot], 1, backend=backend))
        g = torch.Generator().manual_seed(3)
        for _ in range(3):
            q = ref.qpos.clone()
            q[0, -robot.dof:] += 0.3 * torch.rand(robot.dof, generator=g, dtype=q.dtype)
            v = 0.2 * torch.randn(ref.qvel.shape, generator=g, dtype=q.dtype)
            c = torch.rand(1, ref.ctrl.shape[1], generator=g, dtype=q.dtype)
            for sim in (ref, one):
                sim.step(c.to(sim.qpos.dtype))  # a state and controls to be reset
            ref.reset(mask=torch.ones(1, dtype=torch.bool), qpos=q, qvel=v)
            one.reset_row(q[0].double().numpy(), v[0].double().numpy())
            for a, b in zip(_state(ref), _state(one), strict=True):
                assert torch.equal(a, b)
            assert ref.bad_worlds() == one.bad_worlds() == []
            for sim in (ref, one):
                sim.step(c.to(sim.qpos.dtype))
            for a, b in zip(_state(ref), _state(one), strict=True):
                assert torch.equal(a, b)


@dataclasses.dataclass(frozen=True)
class _WideStart(CrawlerTask):
    """A user's task with its own start states (the fast reset must call it)."""

    def start_hinges(self, robot, rng):
        q, v = super().start_hinges(robot, rng)
        return q + 0.05 * rng.standard_normal(q.shape), v


def test_fast_path_calls_a_tasks_own_start_states_and_works_without_reset_row():
    rng = np.random.default_rng(5)
    slow = CasnetEnv("Quadruped-v10", fast=False, task=_WideStart(max_steps=30))
    fast = CasnetEnv("Quadruped-v10", fast=True, task=_WideStart(max_steps=30))
    assert not fast._own_draws
    assert _compare(slow, fast, seed=2, steps=70, rng=rng) >= 2
    # a simulator without reset_row: the fast path resets through Simulator.reset
    fast._reset_row = None
    slow2 = CasnetEnv(MANIPULATOR, fast=False)
    fast2 = CasnetEnv(MANIPULATOR, fast=True)
    fast2._reset_row = None
    assert _compare(slow2, fast2, seed=4, steps=110, rng=rng) >= 2


def test_fast_hexapod_paper_features_and_observations_are_not_aliased():
    """The crawler with most links on the paper features (flat fast path, frequent falls), and
    an observation returned by step keeps its values after later steps."""
    task = {"max_steps": 25}
    slow = CasnetEnv("Hexapod-v26", fast=False, task=task)
    fast = CasnetEnv("Hexapod-v26", fast=True, task=task)
    assert fast._flat_fast
    rng = np.random.default_rng(8)
    assert _compare(slow, fast, seed=9, steps=80, rng=rng) >= 3
    o, _ = fast.reset(seed=1)
    kept = o.copy()
    r = fast.step(np.ones(fast.nu, dtype=np.float32))
    kept_step = r[0].copy()
    fast.step(-np.ones(fast.nu, dtype=np.float32))
    np.testing.assert_array_equal(o, kept)
    np.testing.assert_array_equal(r[0], kept_step)
    env = CasnetEnv(MANIPULATOR)
    o, _ = env.reset(seed=1)
    kept = {k: v.copy() for k, v in o.items()}
    env.step(np.ones(env.nu, dtype=np.float32))
    for k in o:
        np.testing.assert_array_equal(o[k], kept[k])
