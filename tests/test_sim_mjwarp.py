"""MuJoCo Warp backend against MuJoCo C on the same MJCF.

Reference: :class:`MujocoSimulator` (itself checked bit for bit against single-threaded
``mj_step`` in ``test_sim_mujoco.py``). MuJoCo Warp computes in float32, MuJoCo C in float64.
Inputs (initial states, controls) are float32-representable so both start from the same numbers.

Tolerances and why (numbers measured with MuJoCo 4.0.1 / MuJoCo Warp 4.0.0 on CPU):

* Limits and dry friction disabled (``disable=("limit", "frictionloss")``), 18 reachers and 30
  manipulators, 300 steps of random control from random states, RK4 and Euler: |dqpos| <= 1e-4
  rad at every step. Measured at most 1e-5 rad, the same as MuJoCo C itself drifts when its state
  is rounded to float32 after every physics step: float32 round-off is the whole difference.
* Full models (limits and frictionloss on), same runs:
  - one step from the same state (MuJoCo C restarted from MuJoCo Warp's state before every
    step): |dqpos| <= 1e-5 rad. Measured at most 2e-6 rad.
  - free-running: |dqpos| <= max(1e-4 rad, 50 x sensitivity), where the sensitivity of a
    trajectory is how far MuJoCo C with its state rounded to float32 after every physics step
    departs from MuJoCo C in float64. Reachers hitting their soft joint limits at full torque
    amplify that 1e-7 perturbation to 1e-3..3e-1 rad within 300 steps in MuJoCo C alone, so no
    fixed tolerance below that could hold for them; MuJoCo Warp's error on a world is within
    1-20x of that world's sensitivity (measured), and <= 1e-5 rad (all manipulators, most
    reachers) where the sensitivity is <= 1e-5. The one-step check covers their physics.
* Crawlers (ground contact), the 19 training crawlers, zero control (standing, most then settle
  onto the torso) for 200 steps: torso position within 0.1 m of MuJoCo C at every step and the
  median over robots of the largest error <= 1e-4 m. Measured: median 4e-6 m, worst 4e-2 m.
  The worst cases are a modelling difference, not round-off: for a capsule on the plane MuJoCo C
  and MuJoCo Warp choose different tangent directions of the contact frame, and with the default
  pyramidal friction cone that turns the friction pyramid (identical efc_pos and efc_D, different
  Jacobian rows), so sliding feet feel slightly different friction. With an elliptic cone (which
  does not depend on the tangent directions) one step from the same state agrees to 1e-4 m
  (measured 1.1e-5 m; the rest is solver tolerance, 1e-6 in MuJoCo Warp vs 1e-8, at impacts).
"""

from __future__ import annotations

import dataclasses
import warnings

import mujoco
import numpy as np
import pytest
import torch

from casnet_warp.sim.mjwarp_backend import MjWarpSimulator
from casnet_warp.sim.mujoco_backend import MujocoSimulator
from robots import registry
from robots.mjcf import to_mjcf
from robots.samples import servo_arm, servo_quadruped

STEPS = 300
CRAWLER_STEPS = 200
OFF = ("limit", "frictionloss")


def _f32(x: np.ndarray) -> np.ndarray:
    return x.astype(np.float32).astype(np.float64)


def _fixed_base(integrator: str):
    robots = list(registry.family("reacher").robots) + registry.family("manipulator").robots[::9]
    opts = lambda r: dataclasses.replace(r.options, integrator=integrator)  # noqa: E731
    return [r.replace(options=opts(r)) for r in robots]


def random_state(sim, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Padded (qpos, qvel): hinges inside their ranges, random velocities (float32 values)."""
    qp = np.zeros(tuple(sim.qpos.shape))
    qv = np.zeros(tuple(sim.qvel.shape))
    for w in range(sim.nworld):
        r = sim.robots[int(sim.world_robot[w])]
        for k, lk in enumerate(r.links):
            lo, hi = lk.joint.range if lk.joint.range is not None else (-np.pi, np.pi)
            qp[w, k] = rng.uniform(lo, hi) * 0.9
        qv[w, : r.dof] = rng.normal(0.0, 1.0, r.dof)
    return _f32(qp), _f32(qv)


class Float32MuJoCo:
    """MuJoCo C with its state rounded to float32 after every physics step: how much a
    trajectory amplifies float32 round-off by itself."""

    def __init__(self, sim: MujocoSimulator, qp: np.ndarray, qv: np.ndarray):
        self.worlds = []
        for w in range(sim.nworld):
            c = sim.compiled[int(sim.world_robot[w])]
            m = mujoco.MjModel.from_xml_string(c.xml)
            d = mujoco.MjData(m)
            d.qpos[:] = qp[w, : m.nq]
            d.qvel[:] = qv[w, : m.nv]
            self.worlds.append((m, d, c.robot.options.frame_skip))

    def step(self, u: np.ndarray) -> None:
        for w, (m, d, fs) in enumerate(self.worlds):
            d.ctrl[:] = u[w, : m.nu]
            for _ in range(fs):
                mujoco.mj_step(m, d)
                d.qpos[:] = _f32(d.qpos)
                d.qvel[:] = _f32(d.qvel)

    def qpos(self, w: int) -> np.ndarray:
        return self.worlds[w][1].qpos


def _run_fixed_base(integrator: str, disable: tuple[str, ...], seed: int):
    """Free-running and one-step errors of MuJoCo Warp vs MuJoCo C, (nworld,) each."""
    robots = _fixed_base(integrator)
    wpr = [2 if r.family == "reacher" else 1 for r in robots]
    sw = MjWarpSimulator(robots, wpr, disable=disable)
    sc = MujocoSimulator(robots, wpr, disable=disable)
    shadow = MujocoSimulator(robots, wpr, disable=disable)
    rng = np.random.default_rng(seed)
    qp, qv = random_state(sc, rng)
    for s in (sw, sc):
        s.reset(qpos=torch.from_numpy(qp), qvel=torch.from_numpy(qv))
    f32 = Float32MuJoCo(sc, qp, qv) if not disable else None
    free = np.zeros(sc.nworld)
    one = np.zeros(sc.nworld)
    sens = np.zeros(sc.nworld)
    for _ in range(STEPS):
        u = torch.from_numpy(_f32(rng.uniform(-1.0, 1.0, tuple(sc.ctrl.shape))))
        shadow.reset(qpos=sw.qpos.double(), qvel=sw.qvel.double())
        for s in (sw, sc, shadow):
            s.step(u)
        free = np.maximum(free, (sw.qpos.double() - sc.qpos).abs().amax(dim=1).numpy())
        one = np.maximum(one, (sw.qpos.double() - shadow.qpos).abs().amax(dim=1).numpy())
        if f32 is not None:
            f32.step(u.numpy())
            for w in range(sc.nworld):
                n = int(sc.nq[w])
                sens[w] = max(sens[w], np.abs(f32.qpos(w) - sc.qpos.numpy()[w, :n]).max())
    assert sw.bad_worlds() == [] and sc.bad_worlds() == []
    names = [sc.robots[int(r)].name for r in sc.world_robot]
    return names, free, one, sens, sw


@pytest.fixture(scope="module")
def runs():
    cache = {}

    def get(integrator: str, variant: str):
        if (integrator, variant) not in cache:
            disable = OFF if variant == "off" else ()
            cache[integrator, variant] = _run_fixed_base(integrator, disable, seed=len(cache))
        return cache[integrator, variant]

    return get


def test_one_model_per_topology(runs):
    sw = runs("RK4", "off")[-1]
    # reachers of 1..6 links, manipulators of 5..7 DOF: one MuJoCo Warp model each
    assert len(sw.groups) == 9
    sizes = sorted(len(g) for g in sw.groups)
    assert sizes == [6, 6, 6, 6, 6, 6, 10, 10, 10]  # 2 worlds per reacher, 1 per manipulator
    assert all(nconmax == 0 for nconmax, _ in sw.buffer_sizes)  # no contact without ground


# Euler in the slow tier (pyproject addopts): RK4 covers the same models in the default run
@pytest.mark.parametrize("integrator", ["RK4", pytest.param("Euler", marks=pytest.mark.slow)])
def test_fixed_base_no_limits_no_friction(runs, integrator):
    names, free, one, _, _ = runs(integrator, "off")
    worst = int(np.argmax(free))
    assert free.max() <= 1e-4, f"{names[worst]}: |dqpos| = {free.max():.2e} rad"


@pytest.mark.parametrize("integrator", ["RK4", pytest.param("Euler", marks=pytest.mark.slow)])
def test_fixed_base_full_models(runs, integrator):
    names, free, one, sens, _ = runs(integrator, "full")
    worst = int(np.argmax(one))
    assert one.max() <= 1e-5, f"one step, {names[worst]}: |dqpos| = {one.max():.2e} rad"
    assert (sens <= 1e-5).mean() >= 0.5  # most trajectories do not amplify round-off
    bound = np.maximum(1e-4, 50.0 * sens)
    bad = [(names[w], free[w], sens[w]) for w in np.flatnonzero(free > bound)]
    assert not bad, f"free-running |dqpos| beyond max(1e-4, 50 x float32 sensitivity): {bad}"


@pytest.mark.slow  # the training crawlers over CRAWLER_STEPS; the elliptic-cone step stays default
def test_crawlers_standing_default_pyramidal_cone():
    """The training crawlers under zero control with MuJoCo Warp's defaults (pyramidal cone).
    The authors' crawlers start with their ankles 10 deg outside the joint range, so the first
    ~100 steps are a landing under a strongly violated limit, which the two solvers resolve
    differently (one-step torso differences up to ~8 mm there, float32 against float64): that
    part is only checked to end standing in both. Standing after it, one step from the same
    state agrees to 0.3 mm at worst and 1.5e-7 m in the median (measured); bounds 1e-3 / 1e-5."""
    robots = registry.family("crawler").train
    sw = MjWarpSimulator(robots, 1)
    sc = MujocoSimulator(robots, 1)
    u = torch.zeros(tuple(sc.ctrl.shape), dtype=torch.float64)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # calibrated buffers must not overflow here
        for _ in range(CRAWLER_STEPS // 2):  # the landing, free-running in both
            sw.step(u)
            sc.step(u)
        # they did stand on the ground, not fall through it or fly off (start: 0.75 m)
        for s in (sw, sc):
            z = s.qpos[:, 2].double()
            assert (z > 0.2).all() and (z < 0.8).all(), z
        err = np.zeros(sc.nworld)
        for _ in range(CRAWLER_STEPS // 2):  # standing: one step from the same state
            sc.reset(qpos=sw.qpos.double(), qvel=sw.qvel.double())
            sw.step(u)
            sc.step(u)
            d = (sw.qpos[:, :3].double() - sc.qpos[:, :3]).norm(dim=1).numpy()
            err = np.maximum(err, d)
    assert sw.bad_worlds() == []
    worst = int(np.argmax(err))
    assert err.max() <= 1e-3, f"{robots[worst].name}: torso off by {err.max():.2e} m"
    assert np.median(err) <= 1e-5


def test_crawlers_one_step_elliptic_cone():
    robots = [registry.get(n) for n in ("Quadruped-v10", "Quadruped-v44", "Hexapod-v44")]
    xml = [to_mjcf(r).replace("<option ", '<option cone="elliptic" ', 1) for r in robots]
    sw = MjWarpSimulator(robots, 1, mjcf=xml)
    sc = MujocoSimulator(robots, 1, mjcf=xml)
    err = np.zeros(sc.nworld)
    u = torch.zeros(tuple(sc.ctrl.shape), dtype=torch.float64)
    for _ in range(CRAWLER_STEPS // 2):  # the landing (ankles start outside their range)
        sw.step(u)
    for _ in range(CRAWLER_STEPS // 2):  # standing: one step from the same state
        sc.reset(qpos=sw.qpos.double(), qvel=sw.qvel.double())
        sw.step(u)
        sc.step(u)
        err = np.maximum(err, (sw.qpos[:, :3].double() - sc.qpos[:, :3]).norm(dim=1).numpy())
    assert err.max() <= 1e-4, f"one-step torso errors {err}"


def test_overflow_grows_buffers_and_redoes_the_step():
    robots = [registry.get("Quadruped-v10")]
    big = MjWarpSimulator(robots, 4, nconmax=32, njmax=128)
    small = MjWarpSimulator(robots, 4, nconmax=1, njmax=2)
    u = torch.full(tuple(big.ctrl.shape), 0.3)
    with pytest.warns(RuntimeWarning, match="overflowed"):
        for _ in range(20):
            big.step(u)
            small.step(u)
    assert small.buffer_sizes[0][0] > 1 and small.buffer_sizes[0][1] > 2
    assert torch.allclose(small.qpos, big.qpos, atol=1e-5)


def test_exploding_world_is_frozen_and_others_unaffected():
    robots = [registry.get("Reacher-v31")]
    sw = MjWarpSimulator(robots, 3)
    ref = MjWarpSimulator(robots, 3)
    qv = torch.zeros(3, 3, dtype=torch.float64)
    for s in (sw, ref):
        s.reset(qvel=qv)
    qv[1, 0] = 1e12
    sw.reset(torch.tensor([False, True, False]), qvel=qv[1:2])
    before = sw.qpos[1].clone()
    u = torch.full((3, 3), 0.5)
    for _ in range(5):
        sw.step(u)
        ref.step(u)
    assert sw.bad_worlds() == [(1, "Reacher-v31")]
    assert torch.equal(sw.qpos[1], before)  # frozen
    assert torch.equal(sw.qpos[[0, 2]], ref.qpos[[0, 2]])  # worlds are independent
    sw.reset(torch.tensor([False, True, False]))
    sw.step(u)
    assert sw.bad_worlds() == [] and torch.isfinite(sw.qpos).all()


def test_ctrl_is_clamped_and_float32():
    sw = MjWarpSimulator([registry.get("Reacher-v21")], 2)
    sw.step(torch.tensor([[3.0, -0.5], [-2.0, 0.25]]))
    assert sw.qpos.dtype == torch.float32
    assert sw.ctrl.tolist() == [[1.0, -0.5], [-1.0, 0.25]]


def test_springs_servos_and_actuator_force_limits_match_mujoco():
    """Joint springs, joint actuatorfrcrange, position / velocity / general servos and an
    actuator forcerange (robots.samples.servo_arm, RK4 in 3-D and Euler planar, and
    servo_quadruped in flight), 300 steps from random states under random controls beyond
    the control ranges. Measured: free-running |dqpos| 1.5e-6 (arms) and 9.4e-6 (quadruped),
    one step 1.9e-6."""
    sq = servo_quadruped()
    sq = sq.replace(options=dataclasses.replace(sq.options, ground=False, frame_skip=1))
    robots = [servo_arm("RK4"), servo_arm("Euler", planar=True), sq]
    sw = MjWarpSimulator(robots, 1)
    sc = MujocoSimulator(robots, 1)
    shadow = MujocoSimulator(robots, 1)
    rng = np.random.default_rng(0)
    qp = sc.qpos.numpy().copy()
    qv = np.zeros(tuple(sc.qvel.shape))
    for w, r in enumerate(robots):
        q0, v0 = (7, 6) if r.base.floating else (0, 0)
        qp[w, q0:q0 + r.dof] = rng.uniform(-0.3, 0.3, r.dof)
        qv[w, v0:v0 + r.dof] = rng.normal(size=r.dof)
    qp, qv = _f32(qp), _f32(qv)
    for s in (sw, sc):
        s.reset(qpos=torch.from_numpy(qp), qvel=torch.from_numpy(qv))
    free = one = 0.0
    for _ in range(STEPS):
        u = torch.from_numpy(_f32(rng.uniform(-1.3, 1.3, tuple(sc.ctrl.shape))))
        shadow.reset(qpos=sw.qpos.double(), qvel=sw.qvel.double())
        for s in (sw, sc, shadow):
            s.step(u)
        free = max(free, float((sw.qpos.double() - sc.qpos).abs().max()))
        one = max(one, float((sw.qpos.double() - shadow.qpos).abs().max()))
    assert sw.bad_worlds() == [] and sc.bad_worlds() == []
    assert free <= 1e-4 and one <= 1e-5, (free, one)
