"""Gradients of the Warp simulator's differentiable rollout against central finite
differences (float64: relative error <= 1e-3 required, measured ~1e-7 or better).

Each check contracts the gradient with a few random directions and compares with
``(L(x + eps d) - L(x - eps d)) / (2 eps)`` of a loss that mixes final and intermediate
positions, velocities and fingertip sites. The 3-D arm runs with joint limits and friction
loss active, so gradients through MuJoCo's soft constraints (both the quadratic and the
saturated friction regimes) are covered. Simulators here pad to 4 links to share kernels.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from casnet_warp.sim.autograd import rollout
from casnet_warp.sim.base import SimulationError
from casnet_warp.sim.warp_backend import WarpSimulator
from robots import samples
from robots.model import Robot

NLINK = 4
EPS = 1e-6


def planar_reacher(integrator: str) -> Robot:
    return samples.planar_reacher(3, integrator=integrator, length_step=0.02, name="Reacher3")


def make_sim(integrator: str) -> WarpSimulator:
    robots = [planar_reacher(integrator), samples.limited_arm(integrator)]
    return WarpSimulator(robots, 2, dtype="float64", nlink_max=NLINK)


def inputs(sim: WarpSimulator, T: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    nw, n = sim.nworld, sim.nlink_max
    mask = sim._qmask
    ctrl = torch.as_tensor(rng.uniform(-0.9, 0.9, (T, nw, sim.nu_max)))
    q0 = torch.as_tensor(rng.uniform(-0.5, 0.5, (nw, n))) * mask
    v0 = torch.as_tensor(rng.uniform(-2.0, 2.0, (nw, n))) * mask
    return [ctrl, q0, v0] + [sim.params[p].clone() for p in ("length", "damping", "gear")]


NAMES = ["ctrl", "qpos0", "qvel0", "length", "damping", "gear"]


def make_loss(sim: WarpSimulator, T: int, seed: int = 1):
    rng = np.random.default_rng(seed)
    wq = torch.as_tensor(rng.normal(size=(sim.nworld, sim.nlink_max)))
    wv = torch.as_tensor(rng.normal(size=(sim.nworld, sim.nlink_max)))
    ws = torch.as_tensor(rng.normal(size=(sim.nworld, sim.nsite_max, 3)))

    def loss(ctrl, q0, v0, length, damping, gear):
        params = {"length": length, "damping": damping, "gear": gear}
        qpos, qvel, site = rollout(sim, ctrl, q0, v0, params, sites=True)
        return (
            (qpos[-1] * wq).sum()
            + 0.3 * (qvel[T // 2] * wv).sum()
            + 2.0 * (site[-1] * ws).sum()
            + 0.1 * (qpos[0] ** 2).sum()
        )

    return loss


@pytest.mark.parametrize("integrator", ["RK4", "Euler"])
def test_gradients_match_finite_differences(integrator):
    check_gradients(make_sim(integrator))


@pytest.mark.parametrize("integrator", ["RK4", "Euler"])
def test_gradients_through_springs_servos_and_force_limits(integrator):
    """Joint springs, position / velocity / general servos, an actuator forcerange and a
    joint actuatorfrcrange (robots.samples.servo_arm, 4 links, 3-D and planar)."""
    robots = [samples.servo_arm(integrator, n=4), samples.servo_arm(integrator, True, n=4)]
    sim = WarpSimulator(robots, 1, dtype="float64", nlink_max=NLINK)
    check_gradients(sim)
    # The velocity servo's forcerange clamp was both active and inactive in the rollout
    # (so both branches of the clamp are on the tape): force = kv (u - gear qd), range
    # (-9, 8), on the second joint.
    ctrl, q0, v0 = inputs(sim, 12)[:3]
    _, qvel = rollout(sim, ctrl, q0, v0)
    a = robots[0].links[1].actuator
    f = a.kv * (ctrl[:, :, 1] - a.gear * qvel[:, :, 1])
    assert ((f < a.forcerange[0]) | (f > a.forcerange[1])).any()
    assert ((f > a.forcerange[0]) & (f < a.forcerange[1])).any()


def check_gradients(sim: WarpSimulator) -> None:
    T = 12
    args = inputs(sim, T)
    loss = make_loss(sim, T)
    leaves = [a.clone().requires_grad_(True) for a in args]
    value = loss(*leaves)
    value.backward()
    rng = np.random.default_rng(2)
    for i, name in enumerate(NAMES):
        grad = leaves[i].grad
        assert grad is not None and torch.isfinite(grad).all(), name
        if i > 0:  # padded entries carry no gradient
            assert not grad[~sim._qmask].any(), name
        for _ in range(3):
            d = torch.as_tensor(rng.normal(size=args[i].shape))
            if i > 0:
                d = d * sim._qmask
            plus = [a.clone() for a in args]
            minus = [a.clone() for a in args]
            plus[i] += EPS * d
            minus[i] -= EPS * d
            with torch.no_grad():
                fd = (loss(*plus) - loss(*minus)).item() / (2 * EPS)
            ad = float((grad * d).sum())
            assert abs(ad - fd) <= 1e-3 * max(abs(fd), 1e-6), (name, ad, fd)


def test_constraints_were_active_in_the_gradient_check():
    """The arm's joints pass their limits and its friction rows both stick and slide during
    the checked rollout (otherwise the test above would not cover the constraint path)."""
    sim = make_sim("RK4")
    T = 12
    ctrl, q0, v0 = inputs(sim, T)[:3]
    qpos, qvel = rollout(sim, ctrl, q0, v0)
    arm_rows = sim.world_robot == 1
    q = qpos[:, arm_rows, :4]
    assert ((q < -0.25) | (q > 0.3)).any()
    v = qvel[:, arm_rows, :4].abs()
    assert (v < 0.05).any() and (v > 0.5).any()


def test_rollout_forward_equals_step():
    """The differentiable kernels (one launch per physics step) and the fused forward
    kernel integrate the same trajectory."""
    sim = make_sim("RK4")
    T = 15
    ctrl, q0, v0 = inputs(sim, T)[:3]
    qpos, qvel, site = rollout(sim, ctrl, q0, v0, sites=True)
    # With the parameters passed explicitly (recomputed on the tape) the trajectory is the
    # same as with the simulator's own model.
    params = {p: sim.params[p].clone() for p in ("length", "damping", "gear")}
    qpos_p, _ = rollout(sim, ctrl, q0, v0, params)
    np.testing.assert_allclose(qpos_p.numpy(), qpos.numpy(), rtol=0, atol=1e-12)
    sim.reset(qpos=q0, qvel=v0)
    for t in range(T):
        sim.step(ctrl[t])
        np.testing.assert_allclose(qpos[t].numpy(), sim.qpos.numpy(), rtol=0, atol=1e-12)
        np.testing.assert_allclose(qvel[t].numpy(), sim.qvel.numpy(), rtol=0, atol=1e-10)
        np.testing.assert_allclose(site[t].numpy(), sim.site_xpos.numpy(), rtol=0, atol=1e-12)


def test_gradient_of_a_late_state_wrt_every_step_control():
    """d qpos[T-1] / d ctrl[t] is nonzero for every t (causality reaches back to the start)
    and zero for the controls of steps after the state."""
    sim = make_sim("RK4")
    T = 10
    ctrl, q0, v0 = inputs(sim, T)[:3]
    ctrl = ctrl.requires_grad_(True)
    qpos, _ = rollout(sim, ctrl, q0, v0)
    qpos[5].sum().backward()
    per_step = ctrl.grad.abs().sum(dim=(1, 2))
    assert (per_step[:6] > 0).all()
    assert not per_step[6:].any()


def test_backward_twice_and_bad_worlds_are_errors():
    sim = make_sim("RK4")
    ctrl, q0, v0 = inputs(sim, 3)[:3]
    ctrl = ctrl.requires_grad_(True)
    qpos, _ = rollout(sim, ctrl, q0, v0)
    loss = qpos.sum()
    loss.backward(retain_graph=True)
    with pytest.raises(RuntimeError, match="backward called twice"):
        loss.backward()
    v_bad = v0.clone()
    v_bad[1, 0] = float("nan")
    with pytest.raises(SimulationError, match="Reacher3"):
        rollout(sim, ctrl, q0, v_bad)
    # With check=False the bad world is frozen and the others keep finite gradients.
    ctrl2 = ctrl.detach().clone().requires_grad_(True)
    qpos, _ = rollout(sim, ctrl2, q0, v_bad, check=False)
    qpos[:, [0, 2, 3]].sum().backward()
    assert torch.isfinite(ctrl2.grad).all()
    assert not ctrl2.grad[:, 1].any()  # a world that went bad gets no gradient
    with pytest.raises(ValueError, match="ctrl_seq must have shape"):
        rollout(sim, torch.zeros(3, 2, 2))
    with pytest.raises(ValueError, match="unknown parameters"):
        rollout(sim, ctrl.detach(), params={"mass": torch.zeros(4, NLINK)})


def test_forward_backward_timing_hook():
    sim = make_sim("RK4")
    ctrl = inputs(sim, 4)[0]
    out = sim.forward_backward(ctrl, repeats=2)
    assert out["forward_s"] > 0 and out["backward_s"] > 0
    assert out["world_steps"] == 4 * sim.frame_skip * sim.nworld
