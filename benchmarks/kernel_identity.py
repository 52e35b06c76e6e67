"""Bit-identity check of the Warp simulator's kernels across a code change.

Records, for reachers, manipulators and legged crawlers in float32 and float64, the states
after a few environment steps (single- and multi-threaded stepping, captured graphs), the
dynamics terms (mass matrix, bias forces, qacc) and the ``wp.Tape`` gradients of a
differentiable rollout (controls, initial state, morphology parameters) into an ``.npz``;
``compare`` reruns the same and checks every array with ``np.array_equal`` (exact, not a
tolerance).

A refactoring of the kernels (moving Warp functions between modules, sharing building blocks
between the fixed-base and legged builders) must leave every number unchanged:

    git stash  # or check out the old code
    python benchmarks/kernel_identity.py record /tmp/kernel_identity.npz
    git stash pop
    python benchmarks/kernel_identity.py compare /tmp/kernel_identity.npz

Compiles the forward and backward kernels of six configurations (fixed base: float32 and
float64 with 5 links, RK4; float32 and float64 with 4 links, Euler; legged: float32 and
float64 with 6 legs): a few minutes on a cold kernel cache. Besides the families'
motor-driven robots, the cases cover joint springs, actuator force limits and servos
(``servo_f64_rk4``, ``legged_servo_float64``: robots.samples.servo_arm, servo_quadruped).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import torch

from casnet_warp.sim.autograd import rollout
from casnet_warp.sim.warp_backend import WarpSimulator
from casnet_warp.sim.warp_legged import LeggedWarpSimulator
from robots import registry
from robots.model import Robot
from robots.samples import limited_arm, servo_arm, servo_quadruped

STEPS = 20  # environment steps of the stepping check
GRAD_STEPS = 4  # environment steps of the differentiable rollout
LEGGED = ["Quadruped-v10", "Hexapod-v10", "Hexapod-v53"]
REACHERS = ["Reacher-v20", "Reacher-v30", "Reacher-v50"]
MANIPULATORS = ["Manipulator-v5-00", "Manipulator-v5-07"]


def _with_integrator(robot: Robot, integrator: str) -> Robot:
    import dataclasses

    return robot.replace(options=dataclasses.replace(robot.options, integrator=integrator))


def _fixed_cases():
    reachers = [registry.get(n) for n in REACHERS]
    arms = [registry.get(n) for n in MANIPULATORS]
    euler = [_with_integrator(registry.get(n), "Euler") for n in ("Reacher-v20", "Reacher-v40")]
    euler.append(limited_arm("Euler"))
    servos = [servo_arm("RK4"), servo_arm("RK4", planar=True)]
    return [
        ("reacher_f32_rk4", reachers, "float32", 5),
        ("servo_f64_rk4", servos, "float64", 5),
        ("manipulator_f32_rk4", arms, "float32", 5),
        ("reacher_f64_rk4", reachers, "float64", 5),
        ("manipulator_f64_rk4", arms, "float64", 5),
        ("fixed_f64_euler", euler, "float64", 4),
        ("fixed_f32_euler", euler, "float32", 4),
    ]


def _fixed_state(sim, rng):
    """A random state with every joint near or past a range edge (limits active)."""
    qp = np.zeros((sim.nworld, sim.nlink_max))
    for w in range(sim.nworld):
        r = sim.robots[int(sim.world_robot[w])]
        for i, link in enumerate(r.links):
            rg = link.joint.range if link.joint.limited else (-2.0, 2.0)
            qp[w, i] = rng.uniform(rg[0] - 0.02, rg[1] + 0.02)
    qv = rng.normal(size=qp.shape) * sim._qmask.numpy()
    return torch.as_tensor(qp), torch.as_tensor(qv)


def _legged_state(sim, rng):
    """Standing near the ground (contacts active), small hinge angles and velocities."""
    qp = sim.initial_qpos().double().numpy()
    qv = np.zeros((sim.nworld, sim.nv_max))
    for w in range(sim.nworld):
        r = sim.robots[int(sim.world_robot[w])]
        qp[w, 2] = 0.3 + 0.2 * rng.uniform()
        qp[w, 7 : 7 + r.dof] = rng.uniform(-0.3, 0.3, r.dof)
        qv[w, : 6 + r.dof] = 0.5 * rng.normal(size=6 + r.dof)
    return torch.as_tensor(qp), torch.as_tensor(qv)


def _stepping(out, key, sim, state, rng):
    dt = sim._torch_dtype
    qp, qv = state(sim, rng)
    sim.reset(qpos=qp.to(dt), qvel=qv.to(dt))
    ctrl = torch.as_tensor(rng.uniform(-1.2, 1.2, (STEPS, sim.nworld, sim.nu_max)), dtype=dt)
    for t in range(STEPS):
        sim.step(ctrl[t])
    out[f"{key}/qpos"] = sim.qpos.numpy().copy()
    out[f"{key}/qvel"] = sim.qvel.numpy().copy()
    out[f"{key}/ctrl"] = sim.ctrl.numpy().copy()
    out[f"{key}/site"] = sim.site_xpos.numpy().copy()
    out[f"{key}/bad"] = sim._bad_t.numpy().copy()
    if hasattr(sim, "xpos"):
        out[f"{key}/xpos"] = sim.xpos.numpy().copy()
    terms = sim.dynamics_terms()
    for name, t in zip(("M", "C", "acc"), terms, strict=False):
        out[f"{key}/terms_{name}"] = t.numpy().copy()


def _gradients(out, key, sim, state, params, rng):
    dt = sim._torch_dtype
    qp, qv = state(sim, rng)
    qp = qp.to(dt).requires_grad_(True)
    qv = qv.to(dt).requires_grad_(True)
    ctrl = torch.as_tensor(
        rng.uniform(-1.2, 1.2, (GRAD_STEPS, sim.nworld, sim.nu_max)), dtype=dt
    ).requires_grad_(True)
    pv = {p: sim.params[p].detach().clone().requires_grad_(True) for p in params}
    q, v, s = rollout(sim, ctrl, qp, qv, pv, sites=True)
    wq, wv, ws = (torch.as_tensor(rng.normal(size=x.shape), dtype=dt) for x in (q, v, s))
    loss = (wq * q).sum() + (wv * v).sum() + (ws * s).sum()
    loss.backward()
    out[f"{key}/roll_qpos"] = q.detach().numpy().copy()
    out[f"{key}/roll_qvel"] = v.detach().numpy().copy()
    out[f"{key}/roll_site"] = s.detach().numpy().copy()
    out[f"{key}/grad_ctrl"] = ctrl.grad.numpy().copy()
    out[f"{key}/grad_qpos0"] = qp.grad.numpy().copy()
    out[f"{key}/grad_qvel0"] = qv.grad.numpy().copy()
    for p, t in pv.items():
        out[f"{key}/grad_{p}"] = t.grad.numpy().copy()


def run() -> dict[str, np.ndarray]:
    torch.set_num_threads(1)
    out: dict[str, np.ndarray] = {}
    for key, robots, dtype, nlink in _fixed_cases():
        rng = np.random.default_rng(0)
        # Many worlds on two threads (chunked, captured), the 3-D path for every world, and
        # the gradients of a small batch.
        big = WarpSimulator(robots, 130 // len(robots) + 1, dtype=dtype, nlink_max=nlink, nthread=2)
        _stepping(out, f"{key}/threads", big, _fixed_state, rng)
        big.close()
        one = WarpSimulator(robots, 2, dtype=dtype, nlink_max=nlink, nthread=1, capture=False)
        _stepping(out, f"{key}/one", one, _fixed_state, rng)
        flat = WarpSimulator(robots, 1, dtype=dtype, nlink_max=nlink, planar=False)
        _stepping(out, f"{key}/nonplanar", flat, _fixed_state, rng)
        _gradients(out, f"{key}/grad", one, _fixed_state, ("length", "damping", "gear"), rng)
    for key, dtype, robots in (
        ("legged_float32", "float32", [registry.get(n) for n in LEGGED]),
        ("legged_float64", "float64", [registry.get(n) for n in LEGGED]),
        ("legged_servo_float64", "float64", [servo_quadruped(), registry.get(LEGGED[1])]),
    ):
        rng = np.random.default_rng(1)
        big = LeggedWarpSimulator(robots, 43, dtype=dtype, nleg_max=6, nthread=2)
        _stepping(out, f"{key}/threads", big, _legged_state, rng)
        big.close()
        one = LeggedWarpSimulator(robots, 1, dtype=dtype, nleg_max=6, nthread=1, capture=False)
        _stepping(out, f"{key}/one", one, _legged_state, rng)
        _gradients(out, f"{key}/grad", one, _legged_state, ("damping", "gear"), rng)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mode", choices=("record", "compare"))
    ap.add_argument("path", help=".npz file of reference values")
    args = ap.parse_args(argv)
    out = run()
    if args.mode == "record":
        np.savez_compressed(args.path, **out)
        print(f"recorded {len(out)} arrays to {args.path}")
        return 0
    ref = np.load(args.path)
    failed = []
    for name in sorted(set(ref.files) | set(out)):
        if name not in ref.files or name not in out:
            failed.append(f"{name}: missing on one side")
        elif not np.array_equal(ref[name], out[name]):
            a, b = ref[name], out[name]
            d = np.abs(a.astype(np.float64) - b.astype(np.float64))
            failed.append(f"{name}: max |diff| {np.nanmax(d):.3g} in {int((a != b).sum())} entries")
    for line in failed:
        print("DIFFERENT", line)
    nonfinite = sum(int((~np.isfinite(v)).sum()) for v in out.values() if v.dtype.kind == "f")
    print(f"{len(out) - len(failed)} of {len(out)} arrays bit-identical ({nonfinite} non-finite)")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
