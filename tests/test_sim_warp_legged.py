"""The warp backend's floating-base crawlers against MuJoCo C and finite differences.

References: MuJoCo C on the same MJCF (``robots.mjcf.to_mjcf``): ``mj_fullM`` and
``qfrc_bias`` at random airborne states, MuJoCo's RK4 tableau evaluated on ``mj_forward``
accelerations in free flight, and ``mj_step`` side by side for standing, a drop and an
open-loop gait (``casnet_warp.sim.legged_check``); central finite differences in float64
for the gradients. The contact is a penalty model, not MuJoCo's constraint solver: the
bounds of the contact scenarios sit a little above the gaps measured with
``python benchmarks/legged_vs_mujoco.py`` (docs/sim.md, "Floating base and ground contact"),
and a run without friction must break them.

Robots (the authors' designs): Quadruped-v10 (the Ant: sphere torso, 2-DOF legs), Hexapod-v10
(radial hexapod), Hexapod-v53 (asymmetric: a moved leg base, changed ranges, 3-DOF legs) and
Quadruped-v20 (bilateral: a box torso, whose corners are its contacts), all in one mixed batch;
every simulator here is float64 with ``nleg_max=6`` so that the tests share two compiled
modules (forward and backward).
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest
import torch

from casnet_warp.sim import make_simulator
from casnet_warp.sim.autograd import rollout
from casnet_warp.sim.legged_check import compare
from casnet_warp.sim.warp_legged import LeggedWarpSimulator
from robots import registry
from robots.mjcf import to_mjcf
from robots.model import Actuator
from robots.samples import servo_quadruped

NAMES = ["Quadruped-v10", "Hexapod-v10", "Hexapod-v53", "Quadruped-v20"]


def make(names=NAMES, **kw) -> LeggedWarpSimulator:
    return LeggedWarpSimulator([registry.get(n) for n in names], 1, dtype="float64",
                               nleg_max=6, **kw)


@pytest.fixture(scope="module")
def sim():
    return make()


def random_airborne(sim, rng, lift=1.0, speed=1.0):
    """Random states (qpos, qvel) with the torso lifted by ``lift`` and hinges inside their
    ranges; random torso orientation and velocities."""
    qp = sim.initial_qpos().numpy()
    qv = np.zeros((sim.nworld, sim.nv_max))
    for w in range(sim.nworld):
        r = sim.robots[int(sim.world_robot[w])]
        q = rng.normal(size=4)
        qp[w, 2] += lift
        qp[w, 3:7] = q / np.linalg.norm(q)
        qp[w, 7:7 + r.dof] = rng.uniform(-0.1, 0.1, r.dof)
        qv[w, :6 + r.dof] = speed * rng.normal(size=6 + r.dof)
    return torch.tensor(qp), torch.tensor(qv)


def mj_model(robot, tight=True):
    m = mujoco.MjModel.from_xml_string(to_mjcf(robot))
    if tight:
        m.opt.tolerance = 1e-15
        m.opt.iterations = 1000
        m.opt.ls_tolerance = 1e-6
    return m


def test_make_simulator_builds_a_mixed_legged_batch():
    s = make_simulator([registry.get(n) for n in NAMES], 2, backend="warp", dtype="float64",
                       nleg_max=6)
    assert isinstance(s, LeggedWarpSimulator)
    nw = 2 * len(NAMES)
    assert s.qpos.shape == (nw, 7 + 18) and s.qvel.shape == (nw, 6 + 18)
    torch.testing.assert_close(s.qpos[:, 3], torch.ones(nw, dtype=torch.float64))
    for w in range(nw):
        r = s.robots[int(s.world_robot[w])]
        m = mj_model(r)
        d = mujoco.MjData(m)
        np.testing.assert_allclose(s.qpos[w, :m.nq].numpy(), d.qpos, atol=1e-15)
        mujoco.mj_forward(m, d)
        tips = [d.site_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, lb.tip_site)]
                for lb in r.limbs]
        np.testing.assert_allclose(s.site_xpos[w, :len(tips)].numpy(), np.array(tips),
                                   atol=1e-12)


def test_mass_matrix_and_bias_forces_match_mujoco(sim):
    # free joint in MuJoCo's convention (linear velocity in the world, angular in the torso
    # frame), random orientations, velocities and hinge angles, airborne (no contact)
    rng = np.random.default_rng(0)
    qp, qv = random_airborne(sim, rng)
    M, f = sim.dynamics_terms(qp, qv)
    for w in range(sim.nworld):
        m = mj_model(sim.robots[int(sim.world_robot[w])])
        d = mujoco.MjData(m)
        d.qpos[:] = qp[w, :m.nq].numpy()
        d.qvel[:] = qv[w, :m.nv].numpy()
        mujoco.mj_forward(m, d)
        full = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, full)
        np.testing.assert_allclose(M[w, :m.nv, :m.nv].numpy(), full, rtol=0, atol=1e-12)
        ref = -d.qfrc_bias - m.dof_damping * d.qvel
        np.testing.assert_allclose(f[w, :m.nv].numpy(), ref, rtol=0, atol=1e-11)
        # the hinges' dof_invweight0 (the constraints' scale) as MuJoCo's compiler computes it
        iw = sim._wp["invweight0"].numpy()[w]
        sd = sim._wp["slot_dof"].numpy()[w]
        mine = np.zeros(m.nv - 6)
        mine[sd[sd >= 0]] = iw[sd >= 0]
        np.testing.assert_allclose(mine, m.dof_invweight0[6:], rtol=1e-12)


def rk4_tableau(m, q, v, u, steps):
    """MuJoCo's mj_RungeKutta (A = diag(1/2, 1/2, 1), B = (1, 2, 2, 1) / 6, positions by
    mj_integratePos) on mj_forward accelerations, in Python."""
    d = mujoco.MjData(m)
    h = m.opt.timestep

    def acc(qq, vv):
        d.qpos[:] = qq
        d.qvel[:] = vv
        d.ctrl[:] = u
        mujoco.mj_forward(m, d)
        return d.qacc.copy()

    def ip(qq, vv, s):
        out = qq.copy()
        mujoco.mj_integratePos(m, out, vv, s)
        return out

    for _ in range(steps):
        a1 = acc(q, v)
        v2 = v + h / 2 * a1
        a2 = acc(ip(q, v, h / 2), v2)
        v3 = v + h / 2 * a2
        a3 = acc(ip(q, v2, h / 2), v3)
        v4 = v + h * a3
        a4 = acc(ip(q, v3, h), v4)
        q = ip(q, (v + 2 * v2 + 2 * v3 + v4) / 6, h)
        v = v + h * (a1 + 2 * a2 + 2 * a3 + a4) / 6
    return q, v


def test_free_flight_matches_mujocos_rk4_and_mj_step(sim):
    # Spinning, with random hinge motion (joint friction loss sliding and sticking) and
    # controls beyond the control range, 0.1 s airborne. Against MuJoCo's RK4 tableau on
    # mj_forward accelerations (mj_integratePos for the positions): measured 2.5e-8 (qpos)
    # and 5e-7 (qvel) after 10 steps (one step: 1e-9 / 3e-14). Against mj_step of MuJoCo
    # 4.0.1, which itself differs from that tableau by ~2e-6 per step in qpos on a spinning
    # free body: measured 2e-5 after 0.1 s. A sign error in gravity, a quaternion convention
    # or a free-joint velocity frame mix-up gives > 1e-2.
    rng = np.random.default_rng(1)
    qp, qv = random_airborne(sim, rng)
    ctrl = rng.uniform(-1.3, 1.3, (sim.nworld, sim.nu_max))
    sim.reset(qpos=qp, qvel=qv)
    for _ in range(2):
        sim.step(torch.tensor(ctrl))
    steps = 2 * sim.frame_skip
    for w in range(sim.nworld):
        m = mj_model(sim.robots[int(sim.world_robot[w])])
        q, v = rk4_tableau(m, qp[w, :m.nq].numpy(), qv[w, :m.nv].numpy(), ctrl[w, :m.nu],
                           steps)
        np.testing.assert_allclose(sim.qpos[w, :m.nq].numpy(), q, rtol=0, atol=1e-7)
        np.testing.assert_allclose(sim.qvel[w, :m.nv].numpy(), v, rtol=0, atol=2e-6)
        d = mujoco.MjData(m)
        d.qpos[:] = qp[w, :m.nq].numpy()
        d.qvel[:] = qv[w, :m.nv].numpy()
        d.ctrl[:] = ctrl[w, :m.nu]
        for _ in range(steps):
            mujoco.mj_step(m, d)
        assert np.abs(sim.qpos[w, :m.nq].numpy() - d.qpos).max() < 1e-4
        assert np.abs(sim.qvel[w, :m.nv].numpy() - d.qvel).max() < 1e-3


# Bounds of the contact scenarios (2 s each); measured gaps in docs/sim.md. The robots start
# with their ankles 10 deg outside the range (the authors' start): the limit kicks the legs
# down within 0.2 s, an impact the penalty contact and MuJoCo's solver resolve differently in
# detail (the transient height gap), before both settle standing on their legs.
STAND_DZ_FINAL = 0.010  # m, torso height difference at the end
STAND_DZ = 0.08  # m, at any env step (the kick's transient)
STAND_TILT = 0.02  # rad, torso up axes at the end
STAND_XY = 0.2  # m (Hexapod-v53 slides 0.17 m in warp during the kick, 0.03 m in MuJoCo)
DROP_FREEFALL = 1e-6  # max |qpos, qvel difference| before MuJoCo's first contact
GAIT_AMPLITUDE = 0.05  # the open-loop gait's control amplitude (gear 150: 7.5 N m)
GAIT_DZ = 0.15  # m
GAIT_DZ_FINAL = 0.06  # m
GAIT_YAW = 0.4  # rad, final heading
GAIT_XY = 0.55  # m, final torso positions


def test_standing_matches_mujoco(sim):
    for name, r in zip(NAMES, compare(sim, "stand"), strict=True):
        assert r["dz_final"] < STAND_DZ_FINAL and r["dz_max"] < STAND_DZ, (name, r)
        assert r["tilt_final"] < STAND_TILT, (name, r)
        assert r["dxy_final"] < STAND_XY, (name, r)
        assert 0.35 < r["z_final"] < 0.7, (name, r)  # standing on its legs, not on the torso


def test_drop_free_fall_and_settling_match_mujoco(sim):
    for name, r in zip(NAMES, compare(sim, "drop"), strict=True):
        assert r["freefall_steps"] >= 4, (name, r)
        assert r["freefall_err"] < DROP_FREEFALL, (name, r)
        assert r["dz_final"] < STAND_DZ_FINAL and r["dz_max"] < STAND_DZ, (name, r)
        assert r["tilt_final"] < STAND_TILT, (name, r)
        assert 0.35 < r["z_final"] < 0.7, (name, r)


def gait_ok(res):
    fails = []
    for name, r in zip(NAMES, res, strict=True):
        if not (r["dz_max"] < GAIT_DZ and r["dz_final"] < GAIT_DZ_FINAL
                and r["dyaw_final"] < GAIT_YAW and r["dxy_final"] < GAIT_XY):
            fails.append((name, r))
    return fails


def test_open_loop_gait_matches_mujoco_within_the_documented_gap(sim):
    res = compare(sim, "gait", amplitude=GAIT_AMPLITUDE)
    assert not gait_ok(res), gait_ok(res)
    for name, r in zip(NAMES, res, strict=True):  # the gait moves every robot in both
        assert r["travel"] > 0.04 and r["travel_mj"] > 0.04, (name, r)


def test_the_gait_bounds_catch_missing_friction():
    s = make()
    s._wp["c_mu"].zero_()
    assert gait_ok(compare(s, "gait", amplitude=GAIT_AMPLITUDE))


# ---------------------------------------------------------------------------- gradients
def _fd_check(sim, qp, qv, T, rng, eps=1e-6, rel=1e-4):
    g = torch.Generator().manual_seed(int(rng.integers(1 << 30)))
    c = 0.3 * torch.randn(T, sim.nworld, sim.nu_max, generator=g, dtype=torch.float64)
    par = {k: sim.params[k].clone() for k in ("damping", "gear")}
    wq = torch.randn(sim.nworld, sim.nq_max, generator=g, dtype=torch.float64)
    wv = torch.randn(sim.nworld, sim.nv_max, generator=g, dtype=torch.float64)
    ws = torch.randn(sim.nworld, sim.nsite_max, 3, generator=g, dtype=torch.float64)

    def loss(c, q0, v0, p):
        qpos, qvel, site = rollout(sim, c, q0, v0, p, sites=True)
        return ((qpos[-1] * wq).sum() + 0.1 * (qvel[-1] * wv).sum() + (qpos[T // 2] * wq).sum()
                + (site[-1] * ws).sum())

    xs = [c.clone().requires_grad_(), qp.clone().requires_grad_(),
          qv.clone().requires_grad_(), {k: p.clone().requires_grad_() for k, p in par.items()}]
    loss(*xs).backward()
    masks = {1: sim._qmask, 2: sim._vmask, "damping": sim._hmask, "gear": sim._hmask}
    errs = {}
    for key in (0, 1, 2, "damping", "gear"):
        x = xs[3][key] if isinstance(key, str) else xs[key]
        d = torch.randn(x.shape, generator=g, dtype=torch.float64)
        if key in masks:
            d = d * masks[key]

        def at(s, key=key, d=d):
            a = [c.clone(), qp.clone(), qv.clone(), {k: p.clone() for k, p in par.items()}]
            if isinstance(key, str):
                a[3][key] = a[3][key] + s * d
            else:
                a[key] = a[key] + s * d
            with torch.no_grad():
                return float(loss(*a))

        fd = (at(eps) - at(-eps)) / (2 * eps)
        ad = float((x.grad * d).sum())
        errs[key] = abs(ad - fd) / max(abs(fd), 1e-8)
        assert ad == pytest.approx(fd, rel=rel, abs=1e-8), (key, ad, fd)
    return errs


def settled(sim):
    """Reset, then 20 env steps (1 s) of zero controls: every robot standing on its feet.
    Returns ``sim.qpos`` (nworld, nq_max)."""
    sim.reset()
    for _ in range(20):
        sim.step(torch.zeros(sim.nworld, sim.nu_max, dtype=torch.float64))
    return sim.qpos


def test_gradients_in_free_fall_match_finite_differences(sim):
    # 4 env steps (0.2 s) airborne: spinning torso, hinge friction loss active
    rng = np.random.default_rng(2)
    qp, qv = random_airborne(sim, rng, lift=0.5, speed=0.5)
    _fd_check(sim, qp, qv, 4, rng)


def test_gradients_in_steady_contact_match_finite_differences(sim):
    # standing on the ground after settling for 1 s (every foot in contact throughout),
    # small velocities and controls: contact forces, friction and friction loss on the tape
    rng = np.random.default_rng(3)
    qp = settled(sim).clone()
    qv = sim.qvel.clone() + 0.01 * torch.tensor(rng.normal(size=sim.qvel.shape)) * sim._vmask
    _fd_check(sim, qp, qv, 4, rng)


def test_gradients_from_rest_are_finite_and_match_finite_differences(sim):
    # exactly zero velocities (a robot started at rest; a symmetric one keeps a zero angular
    # velocity): the quaternion integration's |w| must not put 0/0 on the tape
    # (standing after settling, so that no foot makes or breaks contact during the check)
    rng = np.random.default_rng(5)
    qp = settled(sim).clone()
    qv = torch.zeros_like(sim.qvel)
    _fd_check(sim, qp, qv, 3, rng)
    c = torch.zeros(3, sim.nworld, sim.nu_max, dtype=torch.float64)
    v0 = qv.clone().requires_grad_()
    qpos, qvel = rollout(sim, c, qp, v0)
    (qpos[-1].sum() + qvel[-1].sum()).backward()
    assert torch.isfinite(v0.grad).all(), v0.grad


def test_rollout_integrates_the_same_trajectory_as_step(sim):
    rng = np.random.default_rng(4)
    qp, qv = random_airborne(sim, rng, lift=0.05, speed=0.3)
    ctrl = torch.tensor(rng.uniform(-1, 1, (3, sim.nworld, sim.nu_max)))
    q_traj, v_traj = rollout(sim, ctrl, qp, qv)
    sim.reset(qpos=qp, qvel=qv)
    for t in range(3):
        sim.step(ctrl[t])
        torch.testing.assert_close(sim.qpos, q_traj[t], rtol=0, atol=1e-12)
        torch.testing.assert_close(sim.qvel, v_traj[t], rtol=0, atol=1e-12)
    assert math.isfinite(float(q_traj.sum()))


def _servo_pair():
    """robots.samples.servo_quadruped (springs, actuatorfrcrange, position / velocity /
    general servos, forcerange) without the ground and with one physics step per env step,
    and the same robot with plain motors of the same gears and no springs."""
    sq = servo_quadruped()
    sq = sq.replace(options=dataclasses.replace(sq.options, ground=False, frame_skip=1))
    plain = sq.map_links(lambda _, lk: dataclasses.replace(
        lk, joint=dataclasses.replace(lk.joint, stiffness=0.0, actuatorfrcrange=None),
        actuator=Actuator(gear=lk.actuator.gear))).replace(name="PlainQuadruped")
    return [sq, plain]


def test_springs_servos_and_actuator_force_limits_match_mujoco_in_flight():
    # 300 steps (1.5 s) airborne from random hinge angles and rates, random controls beyond
    # the control ranges. Measured: 1.5e-7 rad (hinges) and 2e-5 (torso) for the servo
    # robot, 1.4e-5 / 6e-6 for the motor one (the free body's RK4 gap to mj_step, see
    # test_free_flight_matches_mujocos_rk4_and_mj_step).
    robots = _servo_pair()
    sim = LeggedWarpSimulator(robots, 1, dtype="float64", nleg_max=6)
    rng = np.random.default_rng(0)
    qp = sim.initial_qpos().numpy()
    qv = np.zeros((2, sim.nv_max))
    for w in range(2):
        qp[w, 7:15] = rng.uniform(-0.3, 0.3, 8)
        qv[w, 6:14] = rng.normal(size=8)
    steps = 300
    ctrl = rng.uniform(-1.3, 1.3, (steps, 2, sim.nu_max))
    sim.reset(qpos=torch.tensor(qp), qvel=torch.tensor(qv))
    ours = []
    for t in range(steps):
        sim.step(torch.tensor(ctrl[t]))
        ours.append(sim.qpos.numpy().copy())
    ours = np.array(ours)
    assert sim.bad_worlds() == []
    for w, r in enumerate(robots):
        m = mj_model(r)
        d = mujoco.MjData(m)
        d.qpos[:] = qp[w, :m.nq]
        d.qvel[:] = qv[w, :m.nv]
        for t in range(steps):
            d.ctrl[:] = ctrl[t, w, :m.nu]
            mujoco.mj_step(m, d)
            assert np.abs(ours[t, w, :m.nq] - d.qpos).max() < 1e-4, (r.name, t)
    # the servos and springs matter: the hinges move differently from the motor robot's
    assert np.abs(ours[:, 0, 7:15] - ours[:, 1, 7:15]).max() > 0.1


def test_gradients_through_springs_servos_and_force_limits_in_flight():
    # the servo quadruped (and its motor twin) airborne for 4 env steps: the servo, spring
    # and force-clamp terms on the tape, against central finite differences
    sim = LeggedWarpSimulator(_servo_pair(), 1, dtype="float64", nleg_max=6)
    rng = np.random.default_rng(4)
    qp, qv = random_airborne(sim, rng, lift=0.5, speed=0.5)
    _fd_check(sim, qp, qv, 4, rng)


def test_free_joint_damping_and_armature_match_mujoco_in_flight():
    # Base.damping / Base.armature (Unitree B2's free joint: damping 1, armature 0.1 from a
    # childclass default): the mass matrix's torso block gets the armature on its diagonal,
    # the free dofs the force -damping * qvel, as MuJoCo's compile of to_mjcf. Then 300
    # airborne env steps (frame_skip physics steps each) against mj_step (the free body's
    # RK4 gap, as above).
    base = _servo_pair()[1]  # no ground, one physics step per env step
    robot = dataclasses.replace(base, name="damped", base=dataclasses.replace(
        base.base, damping=1.5, armature=0.3))
    sim = LeggedWarpSimulator([robot, base], 1, dtype="float64", nleg_max=6)
    rng = np.random.default_rng(3)
    qp, qv = random_airborne(sim, rng)
    M, f = sim.dynamics_terms(qp, qv)
    m = mj_model(robot)
    assert np.all(m.dof_damping[:6] == 1.5) and np.all(m.dof_armature[:6] == 0.3)
    d = mujoco.MjData(m)
    d.qpos[:] = qp[0, :m.nq].numpy()
    d.qvel[:] = qv[0, :m.nv].numpy()
    mujoco.mj_forward(m, d)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    np.testing.assert_allclose(M[0, :m.nv, :m.nv].numpy(), full, rtol=0, atol=1e-12)
    np.testing.assert_allclose(f[0, :m.nv].numpy(), -d.qfrc_bias - m.dof_damping * d.qvel,
                               rtol=0, atol=1e-11)
    steps = 300
    ctrl = rng.uniform(-1.3, 1.3, (steps, 2, sim.nu_max))
    qp = sim.initial_qpos().numpy()
    qp[:, 7:15] = rng.uniform(-0.3, 0.3, 8)
    qv = np.zeros((2, sim.nv_max))
    qv[:, :14] = rng.normal(size=14)  # the torso moves and turns too
    qp, qv = torch.tensor(qp), torch.tensor(qv)
    sim.reset(qpos=qp, qvel=qv)
    ours = []
    for t in range(steps):
        sim.step(torch.tensor(ctrl[t]))
        ours.append(sim.qpos.numpy().copy())
    ours = np.array(ours)
    d = mujoco.MjData(m)
    d.qpos[:] = qp[0, :m.nq].numpy()
    d.qvel[:] = qv[0, :m.nv].numpy()
    for t in range(steps):
        d.ctrl[:] = ctrl[t, 0, :m.nu]
        for _ in range(sim.frame_skip):
            mujoco.mj_step(m, d)
        err = np.abs(ours[t, 0, :m.nq] - d.qpos).max()
        assert err < 1e-4, (t, err)
    print(f"free-joint damping/armature, 300 steps: last |qpos| gap {err:.1e}")
    # the undamped twin (same start, same controls) ends elsewhere
    assert np.abs(ours[-1, 0, :7] - ours[-1, 1, :7]).max() > 1e-2
