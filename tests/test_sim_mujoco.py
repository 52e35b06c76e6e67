"""The MuJoCo C backend equals single-threaded ``mj_step`` bit for bit.

Reference: for every world its own ``MjModel`` compiled from the same MJCF and one ``MjData``,
stepped in a plain Python loop (``nthread`` = 1, no batching).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch

from casnet_warp.sim import SimulationError, Simulator, make_simulator
from casnet_warp.sim.mujoco_backend import MujocoSimulator
from robots import registry
from robots.mjcf import to_mjcf

STEPS = 25


def _robots():
    # every reacher, manipulators of each DOF count, crawlers of several leg counts
    man = registry.family("manipulator").robots
    crawl = registry.family("crawler").train
    return list(registry.family("reacher").robots) + man[::45] + crawl[::3]


def random_state(sim: Simulator, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Padded (qpos, qvel) with hinges inside their ranges and random velocities; a floating
    base keeps its initial pose with a small random velocity."""
    qp = np.zeros(tuple(sim.qpos.shape))
    qv = np.zeros(tuple(sim.qvel.shape))
    for w in range(sim.nworld):
        r = sim.robots[int(sim.world_robot[w])]
        off_q, off_v = (7, 6) if r.base.floating else (0, 0)
        if r.base.floating:
            qp[w, :3] = r.base.pos
            qp[w, 3] = 1.0
            qv[w, :6] = rng.normal(0.0, 0.1, 6)
        for k, lk in enumerate(r.links):
            lo, hi = lk.joint.range if lk.joint.range is not None else (-np.pi, np.pi)
            qp[w, off_q + k] = rng.uniform(lo, hi) * 0.9
        qv[w, off_v : off_v + r.dof] = rng.normal(0.0, 1.0, r.dof)
    return qp, qv


class Reference:
    """One MjData per world, stepped one world after the other."""

    def __init__(self, sim: MujocoSimulator):
        self.sim = sim
        self.worlds = []
        for w in range(sim.nworld):
            c = sim.compiled[int(sim.world_robot[w])]
            m = mujoco.MjModel.from_xml_string(to_mjcf(c.robot))
            self.worlds.append((m, mujoco.MjData(m), c.site_ids))

    def reset(self, qp: np.ndarray, qv: np.ndarray) -> None:
        for w, (m, d, _) in enumerate(self.worlds):
            mujoco.mj_resetData(m, d)
            d.qpos[:] = qp[w, : m.nq]
            d.qvel[:] = qv[w, : m.nv]

    def step(self, u: np.ndarray) -> None:
        for w, (m, d, _) in enumerate(self.worlds):
            d.ctrl[:] = u[w, : m.nu]  # raw: MuJoCo clamps (ctrllimited)
            fs = self.sim.robots[int(self.sim.world_robot[w])].options.frame_skip
            for _ in range(fs):
                mujoco.mj_step(m, d)

    def check_equal(self, sim: MujocoSimulator, worlds=None) -> None:
        for w, (m, d, sites) in enumerate(self.worlds):
            if worlds is not None and w not in worlds:
                continue
            name = sim.robots[int(sim.world_robot[w])].name
            assert np.array_equal(sim.qpos.numpy()[w, : m.nq], d.qpos), name
            assert np.array_equal(sim.qvel.numpy()[w, : m.nv], d.qvel), name
            assert not sim.qpos.numpy()[w, m.nq :].any(), f"padding of {name}"
            mujoco.mj_kinematics(m, d)
            assert np.array_equal(sim.site_xpos.numpy()[w, : len(sites)], d.site_xpos[sites]), name


@pytest.fixture(scope="module")
def sim_and_ref():
    robots = _robots()
    sim = MujocoSimulator(robots, worlds_per_robot=2, nthread=2)
    return sim, Reference(sim)


def test_groups_cover_mixed_batch(sim_and_ref):
    sim, _ = sim_and_ref
    worlds = np.sort(np.concatenate(sim.groups))
    assert np.array_equal(worlds, np.arange(sim.nworld))
    assert len(sim.groups) > 6  # reachers of 6 sizes, manipulators, crawlers
    assert sim.qpos.dtype == torch.float64
    assert sim.qpos.shape == (sim.nworld, int(sim.nq.max()))
    assert sim.site_xpos.shape == (sim.nworld, int(sim.nsite.max()), 3)


def reset_both(sim, ref, qp: np.ndarray, qv: np.ndarray) -> None:
    """Reset the simulator and the reference to the same state (nworld, nq) / (nworld, nv)."""
    sim.reset(qpos=torch.from_numpy(qp), qvel=torch.from_numpy(qv))
    ref.reset(qp, qv)


def test_bit_identical_to_single_threaded_mj_step(sim_and_ref):
    sim, ref = sim_and_ref
    rng = np.random.default_rng(0)
    reset_both(sim, ref, *random_state(sim, rng))
    ref.check_equal(sim)
    for _ in range(STEPS):
        # beyond the ctrlrange on purpose: clamping must be MuJoCo's
        u = rng.uniform(-1.5, 1.5, tuple(sim.ctrl.shape))
        sim.step(torch.from_numpy(u))
        ref.step(u)
        lo, hi = sim._ctrl_lo, sim._ctrl_hi
        valid = np.arange(u.shape[1])[None] < sim.nu.numpy()[:, None]
        assert np.array_equal(sim.ctrl.numpy(), np.where(valid, np.clip(u, lo, hi), 0.0))
    ref.check_equal(sim)
    assert sim.bad_worlds() == []


def test_masked_reset_and_initial_state(sim_and_ref):
    sim, ref = sim_and_ref
    rng = np.random.default_rng(1)
    reset_both(sim, ref, *random_state(sim, rng))
    u = rng.uniform(-1, 1, tuple(sim.ctrl.shape))
    sim.step(torch.from_numpy(u))
    ref.step(u)
    mask = torch.zeros(sim.nworld, dtype=torch.bool)
    mask[::3] = True
    ids = np.flatnonzero(mask.numpy())
    # rows for the masked worlds only
    qp2, qv2 = random_state(sim, rng)
    sim.reset(mask, qpos=torch.from_numpy(qp2[ids]), qvel=torch.from_numpy(qv2[ids]))
    for w in ids:
        m, d, _ = ref.worlds[w]
        mujoco.mj_resetData(m, d)
        d.qpos[:] = qp2[w, : m.nq]
        d.qvel[:] = qv2[w, : m.nv]
    ref.check_equal(sim)
    # no state given: each robot's initial state (zero hinges, base at Robot.base.pos)
    sim.reset(mask)
    for w in ids:
        r = sim.robots[int(sim.world_robot[w])]
        expect = np.zeros(int(sim.nq[w]))
        if r.base.floating:
            expect[:3], expect[3] = r.base.pos, 1.0
        assert np.array_equal(sim.qpos.numpy()[w, : len(expect)], expect)
        assert not sim.qvel.numpy()[w].any()
    # the others were not touched
    others = [w for w in range(sim.nworld) if w not in ids]
    ref.check_equal(sim, worlds=set(others))


def test_exploding_world_is_frozen_and_reported():
    robots = [registry.get("Reacher-v21"), registry.get("Reacher-v22")]
    sim = MujocoSimulator(robots, worlds_per_robot=2, nthread=2)
    ref = Reference(sim)
    qp = np.zeros(tuple(sim.qpos.shape))
    qv = np.zeros(tuple(sim.qvel.shape))
    qv[1, 0] = 1e8  # finite, but the first step blows up (MuJoCo flags it and resets)
    qv[3, 1] = 1e12  # beyond MuJoCo's mjMAXVAL already: rejected at reset
    sim.reset(qpos=torch.from_numpy(qp), qvel=torch.from_numpy(qv))
    assert sim.bad_worlds() == [(3, "Reacher-v22")]
    ref.reset(qp, qv)
    u = np.full(tuple(sim.ctrl.shape), 0.5)
    for _ in range(3):
        sim.step(torch.from_numpy(u))
        ref.step(u)
    assert sim.bad_worlds() == [(1, "Reacher-v21"), (3, "Reacher-v22")]
    # frozen at the last state before the blow-up, not at MuJoCo's own reset
    assert sim.qvel[1].tolist() == [1e8, 0.0]
    assert sim.qvel[3].tolist() == [0.0, 1e12]
    ref.check_equal(sim, worlds={0, 2})
    sim.reset(torch.tensor([False, True, False, True]))
    assert sim.bad_worlds() == []
    sim.step(torch.from_numpy(u))
    assert np.isfinite(sim.qpos.numpy()).all()


def test_bad_input_is_named():
    sim = MujocoSimulator([registry.get("Reacher-v31")], worlds_per_robot=2)
    with pytest.raises(ValueError, match="ctrl must have shape"):
        sim.step(torch.zeros(2, 5))
    u = torch.zeros(2, 3)
    u[1, 2] = float("nan")
    with pytest.raises(ValueError, match=r"world 1 \(Reacher-v31\)"):
        sim.step(u)
    with pytest.raises(ValueError, match="mask must be a bool tensor"):
        sim.reset(torch.tensor([1, 0]))
    with pytest.raises(ValueError, match="qpos must have shape"):
        sim.reset(qpos=torch.zeros(2, 4))
    with pytest.raises(ValueError, match="need at least 1 world"):
        MujocoSimulator([registry.get("Reacher-v31")], worlds_per_robot=0)
    with pytest.raises(ValueError, match="has no site"):
        xml = to_mjcf(registry.get("Reacher-v31")).replace('name="arm_tip"', 'name="x"')
        MujocoSimulator([registry.get("Reacher-v31")], mjcf=[xml])


def test_make_simulator_backends():
    crawler = registry.get("Quadruped-v10")
    reacher = registry.get("Reacher-v21")
    assert isinstance(make_simulator([crawler, reacher], 1), MujocoSimulator)  # contact: C
    assert type(make_simulator([reacher], 1)).__name__ == "WarpSimulator"
    assert isinstance(make_simulator([reacher], 1, backend="mujoco", nthread=1), MujocoSimulator)
    with pytest.raises(ValueError, match="cannot mix floating-base robots"):
        make_simulator([crawler, reacher], 1, backend="warp")
    with pytest.raises(ValueError, match="unknown backend"):
        make_simulator([reacher], 1, backend="physx")
    assert issubclass(SimulationError, RuntimeError)
