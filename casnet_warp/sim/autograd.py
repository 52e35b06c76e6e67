"""Differentiable rollouts of a :class:`~casnet_warp.sim.warp_backend.WarpSimulator` in torch.

:func:`rollout` runs ``T`` environment steps of the simulator's batch under a control
sequence and returns the trajectory as torch tensors whose backward pass runs the Warp tape:
gradients of any state at any step with respect to the controls (all steps), the initial
state and the per-world morphology parameters (link lengths, damping, gear).

Every physics step is one kernel launch writing its own rows of the trajectory arrays
(nothing needed by the backward pass is overwritten); the adjoint of a launch recomputes the
step's RK4 stages from its inputs, so only physics-step states are stored. Link
mass properties and MuJoCo's ``dof_invweight0`` are recomputed from the parameters on the
tape, so a length gradient includes the capsule's mass and inertia changing with it.

Limits of the gradient: joint limits and friction loss are piecewise smooth (the active set
of the constraint problem changes at kinks; the gradient is that of the current piece), and
control clamping has zero gradient outside the control range, as in any clamp.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch
import warp as wp

from casnet_warp.sim.base import SimulationError


@dataclass
class _Buffers:
    ctrl: wp.array
    qpos: wp.array
    qvel: wp.array
    site: wp.array
    xpos: wp.array
    bad: wp.array
    cls: wp.array
    ctrl_scratch: wp.array
    params: dict[str, wp.array]


def _alloc(sim, k, T: int, own_params: bool) -> _Buffers:
    """The trajectory arrays of a ``T``-step rollout (one row per physics step) and, with
    ``own_params``, the parameter arrays whose gradients it returns."""
    S = k.scalar
    nw = sim.nworld
    nq, nv, npar = sim._rollout_widths()
    P = T * sim.frame_skip  # physics steps

    def z(shape, dtype=S, grad=True):
        return wp.zeros(shape, dtype=dtype, device=sim.wp_device, requires_grad=grad)

    return _Buffers(
        ctrl=z((T, nw, sim.nu_max)),
        qpos=z((P + 1, nw, nq)),
        qvel=z((P + 1, nw, nv)),
        site=z((P + 1, nw, sim.nsite_max), k.vec3),
        xpos=z((P + 1, nw, sim._xpos_width), k.vec3),
        bad=z((P + 1, nw), int, grad=False),
        cls=z((P + 1, nw), wp.vec3i, grad=False),
        ctrl_scratch=z((nw, sim.nu_max), grad=False),
        params={p: z((nw, npar)) for p in sim._rollout_names} if own_params else {},
    )


def _record(sim, k, buf: _Buffers, T: int) -> tuple[wp.Tape, object]:
    """Run the rollout on a new tape: the simulator's model (its parameter-dependent parts
    recomputed on the tape when the rollout has its own parameters), then one step launch
    per physics step. Returns the tape and the model."""
    nw = sim.nworld
    vmax = k.scalar(sim.max_qvel)
    tape = wp.Tape()
    with tape:
        m = sim._rollout_model(k, buf.params)
        fs = sim.frame_skip
        for t in range(T * fs):
            wp.launch(
                k.step,
                dim=nw,
                inputs=[
                    m,
                    vmax,
                    1,
                    buf.qpos[t],
                    buf.qvel[t],
                    buf.ctrl[t // fs],
                    buf.bad[t],
                    buf.cls[t],
                    1 if (t + 1) % fs == 0 else 0,
                ],
                outputs=[
                    buf.qpos[t + 1],
                    buf.qvel[t + 1],
                    buf.ctrl_scratch,
                    buf.bad[t + 1],
                    buf.cls[t + 1],
                    buf.site[t + 1],
                    buf.xpos[t + 1],
                ],
                device=sim.wp_device,
            )
    return tape, m


class _RolloutFn(torch.autograd.Function):
    """A differentiable rollout of a Warp simulator (fixed base or legged) through its
    rollout hooks (``WarpBatch``'s ``_rollout_*``)."""

    @staticmethod
    def forward(ctx, sim, T, check, own_params, ctrl_seq, qpos0, qvel0, *pvals):
        k = sim._rollout_kernels()
        buf = _alloc(sim, k, T, own_params)
        wp.to_torch(buf.ctrl).copy_(ctrl_seq)
        wp.to_torch(buf.qpos)[0].copy_(qpos0 * sim._qmask)
        wp.to_torch(buf.qvel)[0].copy_(qvel0 * sim._vmask)
        if own_params:
            for name, val in zip(sim._rollout_names, pvals, strict=True):
                wp.to_torch(buf.params[name]).copy_(val)
        tape, m = _record(sim, k, buf, T)
        bad = wp.to_torch(buf.bad)[-1]
        # Which worlds this rollout froze (check=False callers read it: DiffEnv).
        sim.rollout_bad = bad.clone().bool()
        if check and bool(bad.any()):
            names = [r.name for r in sim.robots]
            ws = torch.nonzero(bad).flatten().tolist()
            raise SimulationError(
                [(w, names[int(sim.world_robot[w])]) for w in ws],
                what=f"non-finite state or |qvel| > {sim.max_qvel:g} in a rollout",
            )
        ctx.sim = sim
        ctx.buf = buf
        ctx.model = m
        ctx.tape = tape
        fs = sim.frame_skip
        qpos = wp.to_torch(buf.qpos)[fs::fs].clone()
        qvel = wp.to_torch(buf.qvel)[fs::fs].clone()
        site = wp.to_torch(buf.site)[fs::fs].clone()
        return qpos, qvel, site

    @staticmethod
    def backward(ctx, g_qpos, g_qvel, g_site):
        buf, tape, sim = ctx.buf, ctx.tape, ctx.sim
        if ctx.tape is None:
            raise RuntimeError("rollout backward called twice (the Warp tape is released)")
        for arr, g in ((buf.qpos, g_qpos), (buf.qvel, g_qvel), (buf.site, g_site)):
            seed = wp.to_torch(arr.grad)
            seed.zero_()
            if g is not None:
                seed[sim.frame_skip :: sim.frame_skip].copy_(g)
        tape.backward()
        # Padded entries and worlds that went bad (their adjoints may hold NaN from the
        # non-finite state) get no gradient.
        ok = wp.to_torch(buf.bad)[-1] == 0
        g_ctrl = torch.where(ok[None, :, None], wp.to_torch(buf.ctrl.grad), 0.0)
        g_q0 = torch.where(sim._qmask & ok[:, None], wp.to_torch(buf.qpos.grad)[0], 0.0)
        g_v0 = torch.where(sim._vmask & ok[:, None], wp.to_torch(buf.qvel.grad)[0], 0.0)
        names = sim._rollout_names
        if buf.params:
            pmask = sim._pmask & ok[:, None]
            g_par = [torch.where(pmask, wp.to_torch(buf.params[p].grad), 0.0) for p in names]
        else:
            g_par = [None] * len(names)
        ctx.tape = None
        ctx.buf = None
        ctx.model = None
        return (None, None, None, None, g_ctrl, g_q0, g_v0, *g_par)


def _check_ctrl_seq(sim, ctrl_seq) -> tuple[torch.Tensor, int]:
    """``ctrl_seq`` as a tensor of shape (T, nworld, nu_max) and its T >= 1, or a clear error."""
    ctrl_seq = torch.as_tensor(ctrl_seq)
    if ctrl_seq.ndim != 3 or ctrl_seq.shape[1:] != (sim.nworld, sim.nu_max):
        raise ValueError(
            f"ctrl_seq must have shape (T, {sim.nworld}, {sim.nu_max}), got {tuple(ctrl_seq.shape)}"
        )
    T = int(ctrl_seq.shape[0])
    if T < 1:
        raise ValueError("ctrl_seq must hold at least one step")
    return ctrl_seq, T


def _initial(x, default: torch.Tensor, name: str, shape: tuple[int, int], dt) -> torch.Tensor:
    """An initial state or parameter ``x`` of ``shape`` in dtype ``dt`` (``None``: a copy of
    ``default``), or a clear error naming ``name``."""
    t = default.detach().clone() if x is None else torch.as_tensor(x)
    if tuple(t.shape) != shape:
        raise ValueError(f"{name} must have shape {shape}, got {tuple(t.shape)}")
    return t.to(dt)


def time_forward_backward(sim, ctrl_seq: torch.Tensor, repeats: int = 1) -> dict[str, float]:
    """Timing hook for benchmarks (``WarpSimulator.forward_backward`` and
    ``LeggedWarpSimulator.forward_backward``): a differentiable rollout of ``ctrl_seq``
    (T, nworld, nu_max) from the simulator's current state and its backward pass (loss: sum
    of the final qpos^2).

    Returns:
        dict with median ``forward_s`` and ``backward_s`` over ``repeats`` runs and
        ``world_steps`` (T * frame_skip * nworld physics world-steps per run).
    """
    fwd, bwd = [], []
    for _ in range(max(1, int(repeats))):
        c = ctrl_seq.detach().clone().requires_grad_(True)
        t0 = time.perf_counter()
        qpos, _ = rollout(sim, c)
        t1 = time.perf_counter()
        qpos[-1].pow(2).sum().backward()
        t2 = time.perf_counter()
        fwd.append(t1 - t0)
        bwd.append(t2 - t1)
    return {
        "forward_s": float(np.median(fwd)),
        "backward_s": float(np.median(bwd)),
        "world_steps": int(ctrl_seq.shape[0]) * sim.frame_skip * sim.nworld,
    }


def rollout(
    sim,
    ctrl_seq: torch.Tensor,
    qpos0: torch.Tensor | None = None,
    qvel0: torch.Tensor | None = None,
    params: dict[str, torch.Tensor] | None = None,
    *,
    sites: bool = False,
    check: bool = True,
):
    """Differentiable rollout of ``T = ctrl_seq.shape[0]`` environment steps.

    The simulator's own state is neither used (unless ``qpos0``/``qvel0`` are omitted) nor
    changed.

    Args:
        sim: a :class:`~casnet_warp.sim.warp_backend.WarpSimulator` or a
            :class:`~casnet_warp.sim.warp_legged.LeggedWarpSimulator` (floating base: qpos
            (nworld, nq_max), qvel (nworld, nv_max), parameters ``damping`` and ``gear`` of
            shape (nworld, nh_max); see :func:`~casnet_warp.sim.warp_legged.rollout_legged`).
        ctrl_seq: (T, nworld, nu_max) controls (clamped to the ctrlrange in the step).
        qpos0, qvel0: (nworld, nlink_max) initial state (default: the simulator's current).
        params: optional per-world parameters, each (nworld, nlink_max): ``"length"``,
            ``"damping"``, ``"gear"`` (missing ones: the simulator's current values). Tensors
            that require grad get gradients. ``None`` (default): the simulator's model as it
            is, without parameter gradients (and without recomputing the model on the tape).
        sites: also return the tip-site trajectory.
        check: raise :class:`~casnet_warp.sim.base.SimulationError` if a world's state
            became non-finite or exceeded ``sim.max_qvel``. With ``check=False`` such a
            world is frozen at its last good state and all its gradients are zero.

    Returns:
        ``(qpos_traj, qvel_traj)``, each (T, nworld, nlink_max): the state after each
        environment step; with ``sites=True`` also ``site_traj`` (T, nworld, nsite_max, 3).

    Each Warp simulator implements it as its ``rollout`` method (this function calls it;
    :func:`run_rollout` is the shared body).
    """
    return sim.rollout(ctrl_seq, qpos0, qvel0, params, sites=sites, check=check)


def run_rollout(sim, ctrl_seq, qpos0, qvel0, params, sites, check):
    """The body of a Warp simulator's differentiable :func:`rollout` (its ``rollout``
    method): checks and defaults the inputs, then applies :class:`_RolloutFn`. The
    simulator names its parameters (``_rollout_names``), the per-world widths of
    ``qpos0``, ``qvel0`` and each parameter (``_rollout_widths()``) and the words naming it in
    the unknown-parameter error (``_rollout_kind``)."""
    dt = sim._torch_dtype
    ctrl_seq, T = _check_ctrl_seq(sim, ctrl_seq)
    nq, nv, npar = sim._rollout_widths()
    names = sim._rollout_names

    def state(x, default, name, width):
        return _initial(x, default, name, (sim.nworld, width), dt)

    qpos0 = state(qpos0, sim.qpos, "qpos0", nq)
    qvel0 = state(qvel0, sim.qvel, "qvel0", nv)
    own_params = params is not None
    params = dict(params or {})
    unknown = set(params) - set(names)
    if unknown:
        raise ValueError(
            f"unknown parameters {sorted(unknown)}{sim._rollout_kind}: allowed {', '.join(names)}"
        )
    pvals = [state(params.get(p), sim.params[p], p, npar) for p in names]
    qpos, qvel, site = _RolloutFn.apply(
        sim, T, check, own_params, ctrl_seq.to(dt), qpos0, qvel0, *pvals
    )
    if sites:
        return qpos, qvel, site
    return qpos, qvel


#: The fixed-base simulator's rollout (the same function: :func:`rollout` dispatches on the
#: simulator).
rollout_fixed = rollout

__all__ = ["rollout", "rollout_fixed", "time_forward_backward"]
