"""Kernels of fixed-base trees (planar reachers, 3-D manipulators): one configuration's
kernels from the shared building blocks (private; see ``warp_backend.py``).

One thread per world. Kernels are generated per (dtype, nlink_max, integrator, backward) by
:func:`build`, all of one configuration in one Warp module. Every loop over links is
unrolled at code-generation time (``wp.static``) over the compile-time ``nlink_max`` and
guarded by ``if i < ndof[w]``, so a world of any DOF up to ``nlink_max`` runs in the same
launch and only does its own work.

Per stage: kinematics and dynamics terms (:mod:`.dynamics`: mass matrix by composite rigid
bodies plus armature, bias forces by recursive Newton-Euler), ``qacc = M^-1 (gear *
clamp(ctrl) - damping * qd - C + qfrc_constraint)`` by Cholesky (in worlds with servos,
joint actuator force limits or springs, ``gear * clamp(ctrl)`` becomes
:func:`.step.joint_force` of the stage's state: :func:`.step.joints`) (:mod:`.linalg`), joint
limits and friction loss solved exactly (:mod:`.constraints`), then MuJoCo's RK4 (4 stages,
everything recomputed per stage) or its semi-implicit Euler with implicit joint damping
``(M + h D) qacc = ...`` inside the shared step kernel (:mod:`.step`).
"""

import functools
import math
import types

import warp as wp

from casnet_warp.sim.kernels import constraints, dynamics, linalg, step
from casnet_warp.sim.kernels.types import fixed_model, scalar


@functools.cache
def build(dtype: str, nlink: int, integrator: str, backward: bool):
    """Generate the kernels for one configuration (cached).

    Args:
        dtype: ``"float32"`` or ``"float64"``.
        nlink: compile-time link count (``nlink_max`` of the batch).
        integrator: ``"RK4"`` or ``"Euler"``.
        backward: whether Warp generates adjoint kernels (needed for ``wp.Tape``). The
            forward-only ``step`` fuses ``nsub`` physics steps (a runtime loop); the
            differentiable one does exactly one physics step per launch (``nsub`` must be
            1), since Warp does not differentiate loop-carried state of runtime loops.

    Returns:
        A namespace with ``Model`` (the struct of model arrays), ``step`` (one environment
        step, :func:`casnet_warp.sim.kernels.step.step_kernel`), ``kinematics``, ``inertia``
        and ``invweight`` (model set-up), ``terms`` (mass matrix and bias forces, for tests)
        and the Warp types used.
    """
    S = scalar(dtype)
    if integrator not in ("RK4", "Euler"):
        raise ValueError(f"integrator must be 'RK4' or 'Euler', got {integrator!r}")
    N = int(nlink)
    RK4 = integrator == "RK4"
    MODULE = f"casnet_warp_sim_{dtype}_n{N}_{integrator}_{'bwd' if backward else 'fwd'}"

    vec2 = wp.types.vector(2, S)
    vec3 = wp.types.vector(3, S)
    vec6 = wp.types.vector(6, S)
    mat33 = wp.types.matrix((3, 3), S)
    vecN = wp.types.vector(N, S)

    PI = math.pi
    C_4_3 = 4.0 / 3.0
    C_2_5 = 2.0 / 5.0
    C_3_8 = 3.0 / 8.0
    C_83_320 = 83.0 / 320.0

    Model = fixed_model(dtype, N)
    _la = linalg.dense(dtype, N)
    _tree = dynamics.tree(dtype, N)
    _cf = constraints.constraint_funcs(dtype, N)
    _solver = constraints.dense_solver(dtype, N)
    _io = step.joints(dtype, False, N)

    @wp.func(inline=True)
    def _acc(
        m: Model, w: int, n: int, q: vecN, qd: vecN, tau: vecN, grav: vec3, h: S, guess: wp.vec3i
    ):
        """qacc of one world (MuJoCo's forward dynamics for this model class) and the active
        set of its constraint problem (empty without constraints); ``guess``: a warm start."""
        damping = m.damping
        fr_b = m.fr_b
        frictionloss = m.frictionloss
        invweight0 = m.invweight0
        lim_b = m.lim_b
        lim_k = m.lim_k
        limited = m.limited
        range_hi = m.range_hi
        range_lo = m.range_lo
        M, C = _tree.mass_bias(m, w, n, q, qd, grav)
        tq = tau
        if m.extra[w] == 1:
            tq = _io.forces(m, w, n, q, qd, tau)
        fs = vecN()
        damp = vecN()
        for i in range(wp.static(N)):
            if i < n:
                dmp = damping[w, i]
                damp[i] = dmp
                fs[i] = tq[i] - dmp * qd[i] - C[i]
        has, ls, laref, lD, fD, faref, floss = _cf.rows(
            w, n, q, qd, invweight0, frictionloss, limited, range_lo, range_hi, lim_k[w],
            lim_b[w], fr_b[w],
        )
        acc = vecN()
        cls = wp.vec3i(0, 0, 0)
        if has == 0:
            if wp.static(RK4):
                acc = _la.spd_solve(M, vecN(), fs, n)
            else:
                # MuJoCo's Euler integrates damping implicitly: (M + h D) qacc = qfrc_smooth.
                acc = _la.spd_solve(M, h * damp, fs, n)
        else:
            if wp.static(backward):
                cls = _solver.classify(M, fs, n, guess, ls, laref, lD, fD, faref, floss)
                acc = _solver.piece(M, fs, n, cls, ls, laref, lD, fD, faref, floss)
            else:
                # The same computation as the differentiable branch (the same piece call).
                cls, acc = _solver.solve_constraints(
                    M, fs, n, guess, ls, laref, lD, fD, faref, floss
                )
            if wp.static(not RK4):
                # The constraint force comes from the problem with M, the velocity update
                # from (M + h D) qacc = qfrc_smooth + qfrc_constraint = M qacc_constrained.
                acc = _la.spd_solve(M, h * damp, _la.sym_mul(M, acc, n), n)
        return acc, cls

    @wp.func(inline=True)
    def _physics_step(
        m: Model, w: int, n: int, q: vecN, qd: vecN, tau: vecN, h: S, guess: wp.vec3i
    ):
        """One MuJoCo RK4 or Euler step; returns (qpos, qvel, last active set)."""
        grav = m.gravity[w]
        qn = q
        vn = qd
        c = guess
        if wp.static(RK4):
            half = S(0.5) * h
            a1, c = _acc(m, w, n, q, qd, tau, grav, h, c)
            v2 = qd + half * a1
            a2, c = _acc(m, w, n, q + half * qd, v2, tau, grav, h, c)
            v3 = qd + half * a2
            a3, c = _acc(m, w, n, q + half * v2, v3, tau, grav, h, c)
            v4 = qd + h * a3
            a4, c = _acc(m, w, n, q + h * v3, v4, tau, grav, h, c)
            sixth = h / S(6.0)
            qn = q + sixth * (qd + S(2.0) * v2 + S(2.0) * v3 + v4)
            vn = qd + sixth * (a1 + S(2.0) * a2 + S(2.0) * a3 + a4)
        else:
            a, c = _acc(m, w, n, q, qd, tau, grav, h, c)
            vn = qd + h * a
            qn = q + h * vn
        return qn, vn, c

    healthy = step.health(dtype, N, N, True)
    step_k = step.step_kernel(
        MODULE, backward, Model, dtype, _io.load, _physics_step, healthy, _io.store,
        _tree.write_sites,
    )

    @wp.kernel(enable_backward=backward, module=MODULE)
    def kinematics(
        m: Model,
        qpos: wp.array2d(dtype=S),
        site_out: wp.array2d(dtype=vec3),
        xpos_out: wp.array2d(dtype=vec3),
    ):
        w = wp.tid()
        ndof = m.ndof
        n = ndof[w]
        _tree.write_sites(m, w, n, _io.gather_q(m, w, n, qpos), site_out, xpos_out)

    @wp.kernel(enable_backward=backward, module=MODULE)
    def inertia(
        m: Model,
        mass_out: wp.array2d(dtype=S),
        com_out: wp.array2d(dtype=vec3),
        inertia_out: wp.array2d(dtype=mat33),
        planar_out: wp.array2d(dtype=vec3),
    ):
        """Link mass properties: from the capsule at the current length (MuJoCo's capsule
        formula, as robots.model.capsule_inertial) or the explicit ones (held fixed)."""
        w, i = wp.tid()
        capsule = m.capsule
        com_in = m.com_in
        density = m.density
        direction = m.direction
        inertia_in = m.inertia_in
        length = m.length
        mass_in = m.mass_in
        ndof = m.ndof
        pl_e1 = m.pl_e1
        pl_e2 = m.pl_e2
        pl_n = m.pl_n
        radius = m.radius
        if i < ndof[w]:
            d = direction[w, i]
            v = inertia_in[w, i]
            bm = mass_in[w, i]
            bc = com_in[w, i]
            bI = mat33(v[0], v[3], v[4], v[3], v[1], v[5], v[4], v[5], v[2])
            if capsule[w, i] == 1:
                r = radius[w, i]
                hh = S(0.5) * length[w, i]
                rho = density[w, i]
                pi = S(PI)
                m_cyl = rho * pi * r * r * S(2.0) * hh
                m_sph = rho * S(C_4_3) * pi * r * r * r
                i_ax = m_cyl * r * r / S(2.0) + m_sph * S(C_2_5) * r * r
                e = hh + S(C_3_8) * r
                i_tr = m_cyl * (S(3.0) * r * r + S(4.0) * hh * hh) / S(12.0) + m_sph * (
                    S(C_83_320) * r * r + e * e
                )
                dd = wp.outer(d, d)
                bm = m_cyl + m_sph
                bc = hh * d
                bI = i_tr * (wp.identity(n=3, dtype=S) - dd) + i_ax * dd
            mass_out[w, i] = bm
            com_out[w, i] = bc
            inertia_out[w, i] = bI
            # Planar worlds: inertia about the plane normal through the com, and the com in
            # the plane coordinates of the link at q = 0.
            nl = pl_n[w, i]
            planar_out[w, i] = vec3(
                wp.dot(nl, bI @ nl), wp.dot(pl_e1[w, i], bc), wp.dot(pl_e2[w, i], bc)
            )

    @wp.kernel(enable_backward=backward, module=MODULE)
    def invweight(m: Model, out: wp.array2d(dtype=S)):
        """diag(M(qpos0)^-1): MuJoCo's dof_invweight0 for hinges, the constraints' scale."""
        w = wp.tid()
        ndof = m.ndof
        n = ndof[w]
        M, C = _tree.terms_3d(m, w, n, vecN(), vecN(), vec3())
        L, invd = _la.chol(M, vecN(), n)
        for i in range(wp.static(N)):
            if i < n:
                e = vecN()
                e[i] = S(1.0)
                x = _la.chol_solve(L, invd, e, n)
                out[w, i] = x[i]

    @wp.kernel(enable_backward=False, module=MODULE)
    def terms(
        m: Model,
        qpos: wp.array2d(dtype=S),
        qvel: wp.array2d(dtype=S),
        M_out: wp.array3d(dtype=S),
        C_out: wp.array2d(dtype=S),
        acc_out: wp.array2d(dtype=S),
    ):
        """Mass matrix (full), bias forces and qacc at zero control (for tests)."""
        w = wp.tid()
        gravity = m.gravity
        ndof = m.ndof
        timestep = m.timestep
        n = ndof[w]
        q = _io.gather_q(m, w, n, qpos)
        qd = _io.gather_v(m, w, n, qvel)
        grav = gravity[w]
        M, C = _tree.mass_bias(m, w, n, q, qd, grav)
        acc, cls = _acc(m, w, n, q, qd, vecN(), grav, timestep[w], wp.vec3i(0, 0, 0))
        for i in range(wp.static(N)):
            if i < n:
                C_out[w, i] = C[i]
                acc_out[w, i] = acc[i]
                for j in range(wp.static(i + 1)):
                    M_out[w, i, j] = M[i, j]
                    M_out[w, j, i] = M[i, j]

    return types.SimpleNamespace(
        Model=Model, step=step_k, kinematics=kinematics, inertia=inertia, invweight=invweight,
        terms=terms, scalar=S, vec2=vec2, vec3=vec3, vec6=vec6, mat33=mat33, nlink=N,
    )
