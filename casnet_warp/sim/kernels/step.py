"""Stepping: the step kernel shared by the fixed-base and legged builders, the state's load
and store and the joints' forces (:func:`joints`, both layouts), the health check of a
world's state and the floating-point mode of a step.

A step kernel runs ``nsub`` physics steps of one world per thread holding the control (one
environment step: ``nsub = frame_skip``); a world whose state becomes non-finite or exceeds
``vmax`` is frozen at its last good state and flagged ``bad``. The differentiable kernel does
exactly one physics step per launch (``nsub`` must be 1): Warp does not differentiate
loop-carried state of runtime loops.
"""

import functools
import types
from typing import Any

import warp as wp

from casnet_warp.sim.kernels.types import K, fixed_model, legged_model, scalar

# x86 MXCSR: flush denormal results to zero (FTZ, bit 15) and read denormal inputs as zero
# (DAZ, bit 6) while a step kernel runs, then restore the caller's mode. A damped robot at
# rest has velocities decaying towards zero; in float32 their products become denormal, and
# every denormal operation costs ~100 cycles (a manipulator at rest stepped 3x slower than
# one in motion). The results differ from IEEE gradual underflow only below 1.2e-38.
_X86 = "\n#if (defined(__x86_64__) || defined(__i386__)) && !defined(__CUDA_ARCH__)\n"
_FTZ_ON = (
    _X86 + "unsigned int old = __builtin_ia32_stmxcsr();"
    " __builtin_ia32_ldmxcsr(old | 0x8040u); return (int)old;\n#else\nreturn 0;\n#endif\n"
)
_FTZ_RESTORE = _X86 + "__builtin_ia32_ldmxcsr((unsigned int)old);\n#endif\n"


@wp.func_native(_FTZ_ON)
def _ftz_on() -> int: ...


@wp.func_native(_FTZ_RESTORE)
def _fp_restore(old: int): ...


@functools.cache
def health(dtype: str, nq: int, nv: int, padded: bool):
    """``healthy(x, v, n, vmax) -> int``: 1 if the state vectors (``nq``, ``nv`` slots) are
    finite and ``|v| <= vmax`` (cached). ``padded``: only the leading ``n`` entries of each
    are a world's (fixed-base padding); otherwise every entry is checked."""
    S = scalar(dtype)
    vecQ = wp.types.vector(int(nq), S)
    vecV = wp.types.vector(int(nv), S)

    @wp.func
    def _healthy(x: vecQ, v: vecV, n: int, vmax: S) -> int:
        ok = wp.int32(1)
        for i in range(wp.static(nq)):
            if wp.static(padded):
                if i < n:
                    if not wp.isfinite(x[i]):
                        ok = 0
            elif not wp.isfinite(x[i]):
                ok = 0
        for i in range(wp.static(nv)):
            if wp.static(padded):
                if i < n:
                    if not wp.isfinite(v[i]):
                        ok = 0
                    elif wp.abs(v[i]) > vmax:
                        ok = 0
            elif not wp.isfinite(v[i]):
                ok = 0
            elif wp.abs(v[i]) > vmax:
                ok = 0
        return ok

    return _healthy


@functools.cache
def actuation(dtype: str):
    """``actuate(ctrl_in, ctrl_out, w, k, lo, hi, gear) -> S``: the force of world w's
    actuator ``k`` (its control clamped to ``[lo, hi]``, written to ``ctrl_out``, times
    ``gear``) (cached)."""
    S = scalar(dtype)

    @wp.func
    def _actuate(
        ctrl_in: wp.array2d(dtype=S),
        ctrl_out: wp.array2d(dtype=S),
        w: int,
        k: int,
        lo: S,
        hi: S,
        gear: S,
    ) -> S:
        u = wp.clamp(ctrl_in[w, k], lo, hi)
        ctrl_out[w, k] = u
        return gear * u

    return _actuate


@functools.cache
def joint_force(dtype: str):
    """``joint_force(tau, q, qd, gear, affine, b0, b1, b2, flo, fhi, jlo, jhi, k, ref) -> S``:
    the generalised force of one hinge from its actuator and spring (cached).

    ``tau``: what the step's ``load`` computed from the clamped control: ``gear * u`` for a
    motor (``affine == 0``), ``gain * u`` for an affine actuator, whose force then follows
    MuJoCo's ``mj_fwdActuation`` with a joint transmission (actuator length ``gear q``,
    velocity ``gear qd``): ``gear * clamp(gain u + b0 + b1 gear q + b2 gear qd, flo, fhi)``.
    The sum is clamped to the joint's actuator force range ``[jlo, jhi]`` (+-inf where
    unlimited), and the spring's passive ``-k (q - ref)`` is added (``mj_passive``).
    """
    S = scalar(dtype)

    @wp.func
    def _joint_force(
        tau: S, q: S, qd: S, gear: S, affine: int, b0: S, b1: S, b2: S, flo: S, fhi: S,
        jlo: S, jhi: S, k: S, ref: S,
    ) -> S:
        f = tau
        if affine == 1:
            f = gear * wp.clamp(tau + b0 + b1 * (gear * q) + b2 * (gear * qd), flo, fhi)
        return wp.clamp(f, jlo, jhi) - k * (q - ref)

    return _joint_force


@functools.cache
def joints(dtype: str, legged: bool, size: int):
    """The step kernel's ``load`` and ``store``, the state's gather from ``qpos`` / ``qvel``
    rows and the joints' actuator and spring forces, for one model layout (cached).

    Fixed base (``legged=False``, ``size`` links): entry ``i`` of a state vector is link
    ``i``, a world's leading ``n = ndof[w]`` entries. Legged (``size`` legs): the state
    vectors start with the free joint's 7 qpos / 6 qvel entries, then hold one entry per
    slot ``s = l * K + k``, hinge ``slot_dof[w, s]`` of MuJoCo's dof order (-1: an empty
    slot); ``n = nh[w]`` is passed on but not needed. The two layouts differ only in that
    map from entries to dofs (``gear`` and the state rows are in dof order, the rest of the
    actuator fields per entry).

    Returns:
        A namespace with ``gather_q(m, w, n, rows)`` and ``gather_v`` (a world's qpos or
        qvel row in the kernel layout), ``forces(m, w, n, x, v, tau)`` (the joints'
        generalised forces in worlds with affine actuators, joint actuator force limits or
        springs, :func:`joint_force`; ``tau`` as ``load`` made it), ``load`` and ``store``
        (:func:`step_kernel`'s).
    """
    S = scalar(dtype)
    if legged:
        Model = legged_model(dtype, size)
        N = int(size) * K
        NQF, NVF = 7, 6
    else:
        Model = fixed_model(dtype, size)
        N = int(size)
        NQF, NVF = 0, 0
    vecN = wp.types.vector(N, S)
    vecQ = wp.types.vector(NQF + N, S)
    vecV = wp.types.vector(NVF + N, S)
    _actuate = actuation(dtype)
    _joint_force = joint_force(dtype)

    # The per-entry helpers (_dof, _rows) take arrays, not the model struct: a struct
    # argument is copied at every call (kernels/__init__.py). The entry map travels as an
    # array, ``slot_dof`` (legged) or ``link_limb`` (fixed base: passed, never read).
    @wp.func(inline=True)
    def _dof(dofs: wp.array2d(dtype=int), w: int, n: int, s: int) -> int:
        """The dof (MuJoCo's order) of world w's entry ``s``, -1 for none."""
        d = s
        if wp.static(legged):
            d = dofs[w, s]
        elif s >= n:
            d = -1
        return d

    def _gatherer(vecX, nfree: int):
        @wp.func
        def _rows(dofs: wp.array2d(dtype=int), w: int, n: int, rows: wp.array2d(dtype=S)) -> vecX:
            """World w's qpos (or qvel) row, MuJoCo's dof order, in the kernel layout (the
            free joint's ``nfree`` entries, then the hinges; zeros past a world's own)."""
            x = vecX()
            for i in range(wp.static(nfree)):
                x[i] = rows[w, i]
            for s in range(wp.static(N)):
                d = _dof(dofs, w, n, s)
                if d >= 0:
                    x[nfree + s] = rows[w, nfree + d]
            return x

        @wp.func
        def _gather(m: Model, w: int, n: int, rows: wp.array2d(dtype=S)) -> vecX:
            """:func:`_rows` for a kernel (once per launch: the struct copy is no cost)."""
            if wp.static(legged):
                dofs = m.slot_dof
            else:
                dofs = m.link_limb
            return _rows(dofs, w, n, rows)

        return _rows, _gather

    _rows_q, _gather_q = _gatherer(vecQ, NQF)
    _rows_v, _gather_v = _gatherer(vecV, NVF)

    @wp.func
    def _forces(m: Model, w: int, n: int, x: vecQ, v: vecV, tau: vecN) -> vecN:
        act_bias0 = m.act_bias0
        act_bias1 = m.act_bias1
        act_bias2 = m.act_bias2
        act_frc_hi = m.act_frc_hi
        act_frc_lo = m.act_frc_lo
        affine = m.affine
        gear = m.gear
        jnt_frc_hi = m.jnt_frc_hi
        jnt_frc_lo = m.jnt_frc_lo
        springref = m.springref
        stiffness = m.stiffness
        if wp.static(legged):
            dofs = m.slot_dof
        else:
            dofs = m.link_limb
        out = vecN()
        for s in range(wp.static(N)):
            d = _dof(dofs, w, n, s)
            if d >= 0:
                out[s] = _joint_force(
                    tau[s], x[NQF + s], v[NVF + s], gear[w, d], affine[w, s], act_bias0[w, s],
                    act_bias1[w, s], act_bias2[w, s], act_frc_lo[w, s], act_frc_hi[w, s],
                    jnt_frc_lo[w, s], jnt_frc_hi[w, s], stiffness[w, s], springref[w, s],
                )
        return out

    @wp.func
    def _load(
        m: Model, w: int, qpos_in: wp.array2d(dtype=S), qvel_in: wp.array2d(dtype=S),
        ctrl_in: wp.array2d(dtype=S), ctrl_out: wp.array2d(dtype=S),
    ):
        """World w's (x, v, actuator forces, n); ``ctrl_out`` gets the clamped controls."""
        act_gain = m.act_gain
        act_index = m.act_index
        affine = m.affine
        ctrl_hi = m.ctrl_hi
        ctrl_lo = m.ctrl_lo
        gear = m.gear
        n = wp.int32(0)
        if wp.static(legged):
            dofs = m.slot_dof
            n = m.nh[w]
        else:
            dofs = m.link_limb
            n = m.ndof[w]
        x = _rows_q(dofs, w, n, qpos_in)
        v = _rows_v(dofs, w, n, qvel_in)
        tau = vecN()
        for s in range(wp.static(N)):
            d = _dof(dofs, w, n, s)
            if d >= 0:
                k = act_index[w, s]
                if k >= 0:
                    # A motor's torque gear * u; an affine actuator's gain * u (the rest of
                    # its force depends on the state: forces, every stage).
                    mul = gear[w, d]
                    if affine[w, s] == 1:
                        mul = act_gain[w, s]
                    tau[s] = _actuate(ctrl_in, ctrl_out, w, k, ctrl_lo[w, s], ctrl_hi[w, s], mul)
        return x, v, tau, n

    @wp.func
    def _store(
        m: Model, w: int, n: int, x: vecQ, v: vecV, qpos_out: wp.array2d(dtype=S),
        qvel_out: wp.array2d(dtype=S),
    ):
        if wp.static(legged):
            dofs = m.slot_dof
        else:
            dofs = m.link_limb
        for i in range(wp.static(NQF)):
            qpos_out[w, i] = x[i]
        for i in range(wp.static(NVF)):
            qvel_out[w, i] = v[i]
        for s in range(wp.static(N)):
            d = _dof(dofs, w, n, s)
            if d >= 0:
                qpos_out[w, NQF + d] = x[NQF + s]
                qvel_out[w, NVF + d] = v[NVF + s]

    return types.SimpleNamespace(
        gather_q=_gather_q, gather_v=_gather_v, forces=_forces, load=_load, store=_store
    )


def step_kernel(module: str, backward: bool, Model, dtype: str, load, physics_step, healthy,
                store, write_sites):
    """The step kernel of one builder configuration, in Warp module ``module``.

    Args:
        Model: the model struct.
        load: ``load(m, w, qpos_in, qvel_in, ctrl_in, ctrl_out) -> (x, v, tau, n)``: the
            world's state in kernel layout and its actuator forces (controls clamped to
            the ctrlrange, written to ``ctrl_out``); ``n`` is passed on to the others.
        physics_step: ``physics_step(m, w, n, x, v, tau, h, guess) -> (x, v, active set)``.
        healthy: ``healthy(x, v, n, vmax) -> int`` (:func:`health`).
        store: ``store(m, w, n, x, v, qpos_out, qvel_out)``.
        write_sites: ``write_sites(m, w, n, x, site_out, xpos_out)``.

    The kernel's arguments: ``(m, vmax, nsub, qpos_in, qvel_in, ctrl_in, bad_in, cls_in,
    sites)`` and the outputs ``(qpos_out, qvel_out, ctrl_out, bad_out, cls_out, site_out,
    xpos_out)``; ``cls`` is the constraint active set (:mod:`.constraints`), a warm start
    carried between steps that has no effect on the result; tip sites (and link frames
    where the builder has them) are written if ``sites == 1``.
    """
    S = scalar(dtype)
    vec3 = wp.types.vector(3, S)

    @wp.func(inline=True)
    def _advance(
        m: Model, w: int, n: int, x: Any, v: Any, tau: Any, h: S, cls: wp.vec3i, bad: int,
        vmax: S,
    ):
        """One physics step of a healthy world; a world whose new state is not healthy
        keeps its last good state and is flagged bad."""
        xo = x
        vo = v
        co = cls
        bo = bad
        if bad == 0:
            xn, vn, c = physics_step(m, w, n, x, v, tau, h, cls)
            if healthy(xn, vn, n, vmax) == 1:
                xo = xn
                vo = vn
                co = c
            else:
                bo = 1
        return xo, vo, co, bo

    @wp.kernel(enable_backward=backward, module=module)
    def step(
        m: Model,
        vmax: S,
        nsub: int,
        qpos_in: wp.array2d(dtype=S),
        qvel_in: wp.array2d(dtype=S),
        ctrl_in: wp.array2d(dtype=S),
        bad_in: wp.array(dtype=int),
        cls_in: wp.array(dtype=wp.vec3i),
        sites: int,
        qpos_out: wp.array2d(dtype=S),
        qvel_out: wp.array2d(dtype=S),
        ctrl_out: wp.array2d(dtype=S),
        bad_out: wp.array(dtype=int),
        cls_out: wp.array(dtype=wp.vec3i),
        site_out: wp.array2d(dtype=vec3),
        xpos_out: wp.array2d(dtype=vec3),
    ):
        w = wp.tid()
        fp_mode = _ftz_on()
        x, v, tau, n = load(m, w, qpos_in, qvel_in, ctrl_in, ctrl_out)
        bad = bad_in[w]
        h = m.timestep[w]
        cls = cls_in[w]
        if wp.static(backward):
            x, v, cls, bad = _advance(m, w, n, x, v, tau, h, cls, bad, vmax)
        else:
            for _s in range(nsub):
                x, v, cls, bad = _advance(m, w, n, x, v, tau, h, cls, bad, vmax)
        store(m, w, n, x, v, qpos_out, qvel_out)
        bad_out[w] = bad
        cls_out[w] = cls
        if sites == 1:
            write_sites(m, w, n, x, site_out, xpos_out)
        _fp_restore(fp_mode)

    return step
