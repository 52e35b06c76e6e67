"""The project's Warp simulator against MuJoCo C on the same MJCF (robots.mjcf.to_mjcf).

Every simulator here pads to ``NLINK`` links so that the tests share compiled kernels
(float64 RK4 and Euler, float32 RK4). Tolerances (see docs/sim.md for why):

* no joint limits and no friction loss, float64: qpos within 1e-9 rad of MuJoCo at every
  step (measured ~1e-14; the acceptance bound is 1e-4);
* full models (limits and friction loss), float64: within 1e-4 rad with MuJoCo's default
  solver settings (measured <= 3e-6: MuJoCo stops its Newton solver at tolerance 1e-8 and
  chaotic chains amplify that), and within 1e-9 once MuJoCo's solver tolerance is tightened
  to 1e-15 (measured ~1e-13), which shows that the kernels solve MuJoCo's constraint problem
  exactly rather than approximately;
* float32: within 1e-4 rad for the 30 manipulators over 300 steps and for the reachers over
  the first 100 steps (rounding is amplified by the long chaotic reacher chains afterwards).
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest
import torch

from casnet_warp.sim.base import SimulationError
from casnet_warp.sim.warp_backend import WarpSimulator
from robots import registry
from robots.mjcf import to_mjcf
from robots.model import Actuator, Robot, forward_kinematics
from robots.samples import inertial_arm, servo_arm, two_limb_tree

NLINK = 7
REACHERS = registry.family("reacher").robots
MANIPULATORS = registry.family("manipulator").robots[::9]


# ---------------------------------------------------------------------------- robots
def strip_constraints(robot: Robot) -> Robot:
    """The same robot without joint limits and friction loss."""
    return robot.map_links(lambda _, lk: dataclasses.replace(
        lk, joint=dataclasses.replace(lk.joint, range=None, frictionloss=0.0)))


def with_integrator(robot: Robot, integrator: str) -> Robot:
    return robot.replace(options=dataclasses.replace(robot.options, integrator=integrator))


# ---------------------------------------------------------------------------- helpers
def random_state(sim: WarpSimulator, rng, scale_q=1.0, scale_v=1.0):
    shape = (sim.nworld, sim.nlink_max)
    q = torch.as_tensor(rng.uniform(-scale_q, scale_q, shape)) * sim._qmask
    v = torch.as_tensor(rng.uniform(-scale_v, scale_v, shape)) * sim._qmask
    return q, v


def mujoco_trajectories(robots, world_robot, q0, v0, ctrl, disable=(), tolerance=None):
    """Step each world with MuJoCo C: (T, nworld, NLINK) qpos (zero padded), float64."""
    models = {}
    for ri in sorted(set(world_robot)):
        m = mujoco.MjModel.from_xml_string(to_mjcf(robots[ri], disable=disable))
        if tolerance is not None:
            m.opt.tolerance = tolerance
            m.opt.iterations = 1000
            m.opt.ls_tolerance = 1e-6
        models[ri] = m
    T, nw = ctrl.shape[0], len(world_robot)
    out = np.zeros((T, nw, NLINK))
    for w, ri in enumerate(world_robot):
        m = models[ri]
        d = mujoco.MjData(m)
        d.qpos[:] = q0[w, : m.nq]
        d.qvel[:] = v0[w, : m.nv]
        fs = robots[ri].options.frame_skip
        for t in range(T):
            d.ctrl[:] = ctrl[t, w, : m.nu]
            for _ in range(fs):
                mujoco.mj_step(m, d)
            out[t, w, : m.nq] = d.qpos
    return out


def warp_trajectories(sim: WarpSimulator, q0, v0, ctrl) -> np.ndarray:
    sim.reset(qpos=q0, qvel=v0)
    out = np.zeros((ctrl.shape[0], sim.nworld, sim.nlink_max))
    for t in range(ctrl.shape[0]):
        sim.step(torch.as_tensor(ctrl[t]))
        out[t] = sim.qpos.double().numpy()
    return out


def compare_with_mujoco(
    robots, integrator, full, dtype="float64", steps=300, seed=0, tolerance=None
):
    robots = [with_integrator(r, integrator) for r in robots]
    warp_robots = robots if full else [strip_constraints(r) for r in robots]
    sim = WarpSimulator(warp_robots, 1, dtype=dtype, nlink_max=NLINK)
    rng = np.random.default_rng(seed)
    q0, v0 = random_state(sim, rng)
    # Controls beyond the control range exercise the clamp.
    ctrl = rng.uniform(-1.3, 1.3, (steps, sim.nworld, sim.nu_max))
    ours = warp_trajectories(sim, q0, v0, ctrl)
    assert sim.bad_worlds() == []
    disable = () if full else ("limit", "frictionloss")
    ref = mujoco_trajectories(
        robots, list(range(len(robots))), q0.numpy(), v0.numpy(), ctrl, disable, tolerance
    )
    return np.abs(ours - ref).max(axis=(0, 2)), ours, ref


# ---------------------------------------------------------------------------- dynamics terms
def _terms_batch():
    robots = REACHERS + MANIPULATORS[:6] + [inertial_arm(), two_limb_tree()]
    robots = [with_integrator(r, "RK4") for r in robots]
    # One frame_skip per simulator: give every robot the same.
    return [r.replace(options=dataclasses.replace(r.options, frame_skip=2)) for r in robots]


@pytest.mark.parametrize("planar", [True, False])
def test_mass_matrix_bias_and_constrained_qacc_match_mujoco(planar):
    """M (with armature), qfrc_bias (Coriolis + gravity), dof_invweight0 and qacc at zero
    control, with limits violated and friction loss active, against mj_forward."""
    robots = _terms_batch()
    sim = WarpSimulator(robots, 1, dtype="float64", nlink_max=NLINK, planar=planar)
    assert bool(sim._wp["planar"].numpy()[: len(REACHERS)].all()) == planar
    assert not sim._wp["planar"].numpy()[len(REACHERS) :].any()
    rng = np.random.default_rng(1)
    iw = sim._wp["invweight0"].numpy()
    seen_limit = 0
    for trial in range(4):
        # Wide angles put many joints beyond their limits.
        q, v = random_state(sim, rng, scale_q=2.0 if trial % 2 else 0.5, scale_v=2.0)
        M, C, acc = sim.dynamics_terms(q, v)
        for w, r in enumerate(robots):
            m = mujoco.MjModel.from_xml_string(to_mjcf(r))
            d = mujoco.MjData(m)
            n = r.dof
            d.qpos[:] = q[w, :n].numpy()
            d.qvel[:] = v[w, :n].numpy()
            mujoco.mj_forward(m, d)
            full = np.zeros((n, n))
            mujoco.mj_fullM(m, d, full)
            scale_m = np.abs(full).max()
            np.testing.assert_allclose(M[w, :n, :n].numpy(), full, rtol=0, atol=1e-12 * scale_m)
            scale_c = max(np.abs(d.qfrc_bias).max(), 1.0)
            np.testing.assert_allclose(C[w, :n].numpy(), d.qfrc_bias, rtol=0, atol=1e-12 * scale_c)
            np.testing.assert_allclose(iw[w, :n], m.dof_invweight0, rtol=1e-9)
            scale_a = max(np.abs(d.qacc).max(), 1.0)
            # MuJoCo's Newton solver stops at tolerance 1e-8 (relative to the cost scale).
            np.testing.assert_allclose(
                acc[w, :n].numpy(), d.qacc, rtol=0, atol=1e-7 * scale_a, err_msg=r.name
            )
            seen_limit += int(np.sum(d.efc_type == mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT))
    assert seen_limit > 20  # the constrained path was exercised


# ---------------------------------------------------------------------------- trajectories
@pytest.mark.parametrize("integrator", ["RK4", "Euler"])
@pytest.mark.parametrize("family", ["reacher", "manipulator"])
def test_trajectories_without_limits_match_mujoco(family, integrator):
    robots = REACHERS if family == "reacher" else MANIPULATORS
    err, _, _ = compare_with_mujoco(robots, integrator, full=False)
    assert err.max() <= 1e-9, dict(zip([r.name for r in robots], err, strict=True))


@pytest.mark.parametrize("integrator", ["RK4", "Euler"])
@pytest.mark.parametrize("family", ["reacher", "manipulator"])
def test_trajectories_with_limits_and_frictionloss_match_mujoco(family, integrator):
    robots = REACHERS if family == "reacher" else MANIPULATORS
    err, ours, _ = compare_with_mujoco(robots, integrator, full=True)
    assert err.max() <= 1e-4, dict(zip([r.name for r in robots], err, strict=True))
    # The constraints were active: some joint went beyond a limit.
    lo = np.array(
        [
            [lk.joint.range[0] if lk.joint.range else -np.inf for lk in r.links]
            + [-np.inf] * (NLINK - r.dof)
            for r in robots
        ]
    )
    assert (ours < lo[None] - 1e-3).any()


@pytest.mark.parametrize("family", ["reacher", "manipulator"])
def test_constraint_solution_is_mujocos_exact_solution(family):
    """With MuJoCo's solver tolerance tightened, the full models agree to ~1e-13: the
    residual 1e-6-level differences at MuJoCo's defaults are MuJoCo's own solver tolerance."""
    robots = REACHERS if family == "reacher" else MANIPULATORS
    err, _, _ = compare_with_mujoco(robots, "RK4", full=True, tolerance=1e-15)
    assert err.max() <= 1e-9


@pytest.mark.parametrize("integrator", ["RK4", "Euler"])
def test_3d_tree_arm_with_gravity_and_passive_joint_matches_mujoco(integrator):
    robots = [inertial_arm(integrator=integrator), two_limb_tree(integrator)]
    err, _, _ = compare_with_mujoco(robots, integrator, full=True, steps=200)
    assert err.max() <= 1e-6
    err, _, _ = compare_with_mujoco(robots, integrator, full=False, steps=200)
    assert err.max() <= 1e-9


def test_euler_integrates_damping_implicitly_like_mujoco():
    """MuJoCo's Euler solves (M + h D) qacc = f; an explicit-damping Euler (MuJoCo with the
    eulerdamp flag disabled) is clearly different, so the agreement above is not luck."""
    robot = with_integrator(strip_constraints(MANIPULATORS[0]), "Euler")
    sim = WarpSimulator([robot], 1, dtype="float64", nlink_max=NLINK)
    rng = np.random.default_rng(3)
    q0, v0 = random_state(sim, rng)
    ctrl = rng.uniform(-1, 1, (40, 1, sim.nu_max))
    ours = warp_trajectories(sim, q0, v0, ctrl)
    implicit = mujoco_trajectories([robot], [0], q0.numpy(), v0.numpy(), ctrl)
    explicit = mujoco_trajectories(
        [robot], [0], q0.numpy(), v0.numpy(), ctrl, disable=("eulerdamp",)
    )
    assert np.abs(ours - implicit).max() <= 1e-9
    assert np.abs(ours - explicit).max() > 1e-3


@pytest.mark.parametrize("family", ["reacher", "manipulator"])
def test_float32_agrees_with_mujoco(family):
    robots = REACHERS if family == "reacher" else MANIPULATORS
    steps = 100 if family == "reacher" else 300
    err, _, _ = compare_with_mujoco(robots, "RK4", full=True, dtype="float32", steps=steps)
    assert err.max() <= 1e-4


def test_per_world_parameters_match_mujoco_on_the_rewritten_robot():
    """Different link lengths, damping and gear per world of the same robot equal MuJoCo on
    the MJCF written for each changed robot (the capsule inertia follows the length)."""
    base = [REACHERS[10], MANIPULATORS[3], inertial_arm()]
    base = [
        strip_constraints(r.replace(options=dataclasses.replace(r.options, frame_skip=2)))
        for r in base
    ]
    sim = WarpSimulator(base, 3, dtype="float64", nlink_max=NLINK)
    rng = np.random.default_rng(4)
    scale = {
        k: torch.as_tensor(rng.uniform(0.7, 1.4, (sim.nworld, NLINK)))
        for k in ("length", "damping", "gear")
    }
    sim.set_params(**{k: sim.params[k] * s for k, s in scale.items()})
    changed = []
    for w in range(sim.nworld):
        r = base[int(sim.world_robot[w])]

        def scaled(k, lk, w=w):
            act = lk.actuator
            if act is not None:
                act = dataclasses.replace(act, gear=act.gear * float(scale["gear"][w, k]))
            return dataclasses.replace(
                lk,
                length=lk.length * float(scale["length"][w, k]),
                joint=dataclasses.replace(
                    lk.joint, damping=lk.joint.damping * float(scale["damping"][w, k])
                ),
                actuator=act,
            )

        changed.append(r.map_links(scaled).replace(name=f"{r.name}-w{w}"))
    q0, v0 = random_state(sim, rng, 0.5, 0.5)
    ctrl = rng.uniform(-1, 1, (100, sim.nworld, sim.nu_max))
    ours = warp_trajectories(sim, q0, v0, ctrl)
    ref = mujoco_trajectories(changed, list(range(sim.nworld)), q0.numpy(), v0.numpy(), ctrl)
    assert np.abs(ours - ref).max() <= 1e-9
    # And the site positions follow the new lengths.
    for w in range(sim.nworld):
        fk = forward_kinematics(changed[w], sim.qpos[w, : changed[w].dof].double().numpy())
        for s, limb in enumerate(changed[w].limbs):
            np.testing.assert_allclose(
                sim.site_xpos[w, s].numpy(), fk[limb.tip_site][0], atol=1e-12
            )


# ---------------------------------------------------------------------------- batching
def test_mixed_reacher_batch_equals_each_robot_alone():
    """All 18 reachers (1-6 DOF) in one launch: each world is bit-identical to the same
    robot simulated on its own (no cross-world reads; padding inert)."""
    sim = WarpSimulator(REACHERS, 3, nlink_max=NLINK)
    rng = np.random.default_rng(5)
    q0, v0 = random_state(sim, rng)
    ctrl = torch.as_tensor(rng.uniform(-1, 1, (60, sim.nworld, sim.nu_max)), dtype=torch.float32)
    sim.reset(qpos=q0, qvel=v0)
    for t in range(60):
        sim.step(ctrl[t])
    assert set(sim.nq.tolist()) == {1, 2, 3, 4, 5, 6}
    for ri, robot in enumerate(REACHERS):
        rows = torch.nonzero(sim.world_robot == ri).flatten()
        alone = WarpSimulator([robot], 3, nlink_max=NLINK)
        alone.reset(qpos=q0[rows], qvel=v0[rows])
        for t in range(60):
            alone.step(ctrl[t][rows][:, : alone.nu_max])
        assert torch.equal(alone.qpos, sim.qpos[rows]), robot.name
        assert torch.equal(alone.qvel, sim.qvel[rows]), robot.name
        assert torch.equal(alone.site_xpos, sim.site_xpos[rows][:, : alone.nsite_max])
        # Padded entries stay zero.
        assert not sim.qpos[rows, robot.dof :].any()


def test_two_threads_and_graph_capture_are_bit_identical():
    runs = []
    for nthread, capture in [(1, False), (1, True), (2, True), (2, False)]:
        sim = WarpSimulator(REACHERS, 8, nlink_max=NLINK, nthread=nthread, capture=capture)
        assert sim.nthread == nthread
        rng = np.random.default_rng(6)
        q0, v0 = random_state(sim, rng)
        sim.reset(qpos=q0, qvel=v0)
        for _ in range(20):
            sim.step(torch.as_tensor(rng.uniform(-1, 1, (sim.nworld, sim.nu_max))))
        runs.append((sim.qpos.clone(), sim.qvel.clone()))
        sim.close()
    for q, v in runs[1:]:
        assert torch.equal(q, runs[0][0]) and torch.equal(v, runs[0][1])


# ---------------------------------------------------------------------------- state, health
def test_sites_and_link_frames_follow_forward_kinematics():
    robots = [REACHERS[15], MANIPULATORS[7], two_limb_tree()]
    robots = [r.replace(options=dataclasses.replace(r.options, frame_skip=2)) for r in robots]
    sim = WarpSimulator(robots, 2, dtype="float64", nlink_max=NLINK)
    rng = np.random.default_rng(7)
    q0, v0 = random_state(sim, rng, 2.0, 1.0)
    sim.reset(qpos=q0, qvel=v0)
    for _ in range(3):
        for w in range(sim.nworld):
            r = robots[int(sim.world_robot[w])]
            fk = forward_kinematics(r, sim.qpos[w, : r.dof].numpy())
            for s, limb in enumerate(r.limbs):
                np.testing.assert_allclose(
                    sim.site_xpos[w, s].numpy(), fk[limb.tip_site][0], atol=1e-12
                )
            for i, lk in enumerate(r.links):
                np.testing.assert_allclose(sim.xpos[w, i].numpy(), fk[lk.name][0], atol=1e-12)
            assert int(sim.nsite[w]) == len(r.limbs)
        sim.step(torch.as_tensor(rng.uniform(-1, 1, (sim.nworld, sim.nu_max))))


def test_ctrl_is_clamped_to_ctrlrange():
    sim = WarpSimulator([inertial_arm(), REACHERS[0]], 1, dtype="float64", nlink_max=NLINK)
    u = torch.tensor(
        [[-3.0, 0.2, 2.0, 0.7, 5.0], [1.5, -0.5, -1.0, 0.8, 0.81]], dtype=torch.float64
    )
    sim.step(u)
    np.testing.assert_array_equal(sim.ctrl[0].numpy(), torch.clamp(u[0], -1.0, 0.8).numpy())
    assert sim.ctrl[1, 0] == 1.0  # the reacher's range is [-1, 1]
    assert not sim.ctrl[1, 1:].any()  # padded control columns


def test_reset_with_mask_resets_only_masked_worlds():
    sim = WarpSimulator(REACHERS[:6], 2, nlink_max=NLINK)
    rng = np.random.default_rng(8)
    q0, v0 = random_state(sim, rng)
    sim.reset(qpos=q0, qvel=v0)
    for _ in range(5):
        sim.step(torch.as_tensor(rng.uniform(-1, 1, (sim.nworld, sim.nu_max))))
    before_q, before_v = sim.qpos.clone(), sim.qvel.clone()
    mask = torch.zeros(sim.nworld, dtype=torch.bool)
    mask[[1, 4, 9]] = True
    sim.reset(mask)  # to the initial state
    assert not sim.qpos[mask].any() and not sim.qvel[mask].any()
    assert torch.equal(sim.qpos[~mask], before_q[~mask])
    assert torch.equal(sim.qvel[~mask], before_v[~mask])
    # Rows for the masked worlds only, or a full batch; padded entries are forced to zero.
    rows = torch.full((3, NLINK), 0.25)
    sim.reset(mask, qpos=rows, qvel=-rows)
    valid = sim._qmask[mask]
    assert torch.equal(sim.qpos[mask], 0.25 * valid.float())
    assert torch.equal(sim.qvel[mask], -0.25 * valid.float())
    full = torch.full((sim.nworld, NLINK), 0.5)
    sim.reset(mask, qpos=full)
    assert torch.equal(sim.qpos[mask], 0.5 * valid.float())
    assert torch.equal(sim.qpos[~mask], before_q[~mask])
    # Sites follow the reset state.
    w = 4
    r = REACHERS[int(sim.world_robot[w])]
    fk = forward_kinematics(r, sim.qpos[w, : r.dof].double().numpy())
    np.testing.assert_allclose(sim.site_xpos[w, 0].numpy(), fk[r.limbs[0].tip_site][0], atol=1e-6)
    with pytest.raises(ValueError, match="qpos must have shape"):
        sim.reset(mask, qpos=torch.zeros(2, NLINK))
    with pytest.raises(ValueError, match="mask must have shape"):
        sim.reset(torch.ones(3, dtype=torch.bool))


def test_bad_worlds_are_reported_frozen_and_isolated():
    robots = REACHERS[:9]
    rng = np.random.default_rng(9)
    ctrl = torch.as_tensor(rng.uniform(-1, 1, (30, 9 * 2, 6)), dtype=torch.float32)

    def run(poison: bool, raise_on_bad=False):
        sim = WarpSimulator(robots, 2, nlink_max=NLINK, raise_on_bad=raise_on_bad)
        q0, v0 = random_state(sim, np.random.default_rng(10))
        if poison:
            q0[3, 0] = float("nan")  # world 3: non-finite state
            gear = sim.params["gear"].clone()
            gear[12] *= 1e6  # world 12: explodes beyond max_qvel
            sim.set_params(gear=gear)
        sim.reset(qpos=q0, qvel=v0)
        for t in range(30):
            sim.step(ctrl[t, :, : sim.nu_max])
        return sim

    clean, bad = run(False), run(True)
    assert clean.bad_worlds() == []
    names = [r.name for r in robots]
    expected = [(3, names[int(bad.world_robot[3])]), (12, names[int(bad.world_robot[12])])]
    assert bad.bad_worlds() == expected
    others = torch.ones(bad.nworld, dtype=torch.bool)
    others[[3, 12]] = False
    assert torch.equal(bad.qpos[others], clean.qpos[others])
    assert torch.equal(bad.qvel[others], clean.qvel[others])
    # Frozen at the last good state (finite, below the bound) and no longer stepped.
    frozen = bad.qpos[12].clone()
    assert torch.isfinite(frozen).all() and bad.qvel[12].abs().max() <= bad.max_qvel
    bad.step(ctrl[0, :, : bad.nu_max])
    assert torch.equal(bad.qpos[12], frozen)
    with pytest.raises(SimulationError) as exc:
        bad.check()
    assert exc.value.bad == expected
    assert names[int(bad.world_robot[12])] in str(exc.value)
    # Reset clears the flag of the reset worlds only.
    mask = torch.zeros(bad.nworld, dtype=torch.bool)
    mask[3] = True
    bad.reset(mask)
    assert bad.bad_worlds() == expected[1:]
    with pytest.raises(SimulationError, match=names[int(bad.world_robot[3])]):
        run(True, raise_on_bad=True)


# ---------------------------------------------------------------------------- errors
def test_unsupported_robots_and_bad_input_are_rejected_clearly():
    crawler = registry.family("crawler").robots[0]
    with pytest.raises(ValueError, match="floating base"):
        WarpSimulator([crawler])
    grounded = REACHERS[0].replace(options=dataclasses.replace(REACHERS[0].options, ground=True))
    with pytest.raises(ValueError, match="ground plane"):
        WarpSimulator([grounded])
    with pytest.raises(ValueError, match="same integrator"):
        WarpSimulator([REACHERS[0], with_integrator(REACHERS[1], "Euler")])
    with pytest.raises(ValueError, match="same frame_skip"):
        WarpSimulator([REACHERS[0], MANIPULATORS[0]])
    with pytest.raises(ValueError, match="nlink_max = 2"):
        WarpSimulator([REACHERS[-1]], nlink_max=2)
    sim = WarpSimulator(REACHERS[:2], 1, nlink_max=NLINK)
    with pytest.raises(ValueError, match=r"ctrl must have shape \(2, 1\)"):
        sim.step(torch.zeros(2, 3))
    with pytest.raises(ValueError, match="unknown parameter 'mass'"):
        sim.set_params(mass=1.0)
    with pytest.raises(ValueError, match="'length' must be > 0"):
        sim.set_params(length=0.0)
    assert math.isfinite(sim.max_qvel)


# ---------------------------------------------------------------------------- servos, springs
@pytest.mark.parametrize("integrator", ["RK4", "Euler"])
def test_springs_servos_and_actuator_force_limits_match_mujoco(integrator):
    """Joint springs (stiffness, springref), joint actuatorfrcrange, position and velocity
    servos, a general gain/bias actuator and an actuator forcerange (robots.samples.servo_arm,
    3-D with limits and friction loss, and planar), against MuJoCo C over 300 steps."""
    robots = [servo_arm(integrator), servo_arm(integrator, planar=True)]
    err, ours, ref = compare_with_mujoco(robots, integrator, full=True)
    assert err.max() <= 1e-6
    err, _, _ = compare_with_mujoco(robots, integrator, full=False)
    assert err.max() <= 1e-9
    # Not luck: the servos and springs move the arm far from where motors alone would.
    motors = [r.map_links(lambda _, lk: dataclasses.replace(
        lk, joint=dataclasses.replace(lk.joint, stiffness=0.0, actuatorfrcrange=None),
        actuator=None if lk.actuator is None else Actuator(gear=lk.actuator.gear)))
        for r in robots]
    _, plain, _ = compare_with_mujoco(motors, integrator, full=True)
    assert np.abs(plain - ours).max() > 0.1
