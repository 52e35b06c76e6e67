"""Kernels of floating-base legged robots with smooth ground contact: one configuration's
kernels from the shared building blocks (private; see ``warp_legged.py`` and the "Floating
base and ground contact" section of ``docs/sim.md``).

One thread per world. A world is a torso on MuJoCo's free joint plus up to ``nleg`` legs of
up to ``K = 3`` hinge links each; internally every hinge lives in a *slot* ``l * K + k``
(leg ``l``, link ``k``) and the model maps slots to MuJoCo's dof order (``slot_dof``). Every
loop over legs and links is unrolled at code generation (``wp.static``) and guarded by the
world's own leg sizes, as in the fixed-base kernels (Warp does not differentiate
loop-carried variables of runtime loops).

Per stage (:mod:`.dynamics` ``floating``): the free joint in MuJoCo's convention (qpos
``(x, y, z, qw, qx, qy, qz)``, qvel ``(v, w)`` with ``v`` the linear velocity of the torso
origin in the world frame and ``w`` the angular velocity in the torso frame); bias forces by
recursive Newton-Euler with the contact wrenches (:mod:`.contact`) as external forces; the
arrow-shaped mass matrix by composite rigid bodies, solved by block elimination
(:mod:`.linalg` ``arrow``); joint limits and friction loss minimised exactly over the active
set (:mod:`.constraints`); MuJoCo's RK4 (``mj_RungeKutta``, quaternions integrated with
``mju_quatIntegrate``) inside the shared step kernel (:mod:`.step`).

The state's load and store and the joints' actuator and spring forces are the fixed-base
builder's (:func:`.step.joints`, whose slot layout moves the state between MuJoCo's dof
order and slots by ``slot_dof``); the physics step keeps the fixed-base one's shape (the
step kernel's interface) but not its algebra: positions integrate through the quaternion
(``integrate``).
"""

import functools
import types

import warp as wp

from casnet_warp.sim.kernels import constraints, dynamics, step
from casnet_warp.sim.kernels import linalg as _linalg
from casnet_warp.sim.kernels.types import K, legged_model, scalar


@functools.cache
def build(dtype: str, nleg: int, backward: bool):
    """Generate the legged kernels for one configuration (cached).

    Args:
        dtype: ``"float32"`` or ``"float64"``.
        nleg: compile-time number of legs (the batch's largest).
        backward: generate adjoints (``wp.Tape``); the differentiable ``step`` does exactly
            one physics step per launch.

    Returns:
        A namespace with ``Model``, ``step``, ``sites`` (tip sites from qpos), ``terms``
        (mass matrix and bias forces in MuJoCo's dof order, for tests and ``dof_invweight0``)
        and the Warp types.
    The joint-constraint solve: MuJoCo's cost (a limit row ``0.5 D x^2`` while active, a
    friction row Huber-like) is convex and piecewise quadratic in ``qacc``; it is minimised
    exactly as for fixed-base trees (warm-started active set, certificate, Newton with an
    exact line search). Differentiable kernels recompute the solution of the final active
    set by one differentiable solve (the set itself has no gradient).
    """
    S = scalar(dtype)
    NL = int(nleg)
    NS = NL * K
    NQ = 7 + NS
    NV = 6 + NS
    MODULE = f"casnet_warp_legged_{dtype}_l{NL}_{'bwd' if backward else 'fwd'}"

    vec3 = wp.types.vector(3, S)
    vecS = wp.types.vector(NS, S)
    vecQ = wp.types.vector(NQ, S)
    vecV = wp.types.vector(NV, S)

    Model = legged_model(dtype, NL)
    # The rows (unrolled over NS) and the solve, as the fixed-base kernels use them (the
    # solve's loops over the slots run at run time: the active set has no gradient).
    _cf = constraints.constraint_funcs(dtype, NS)
    _solver = constraints.arrow_solver(dtype, NL)
    _as = constraints.active_set(dtype, NS)
    _arrow = _linalg.arrow(dtype, NL)
    _fl = dynamics.floating(dtype, NL)
    _io = step.joints(dtype, True, NL)
    # Loops over the slots (18 for hexapods) and the state (25) must be unrolled like the
    # others: Warp's default limit (16) would leave them dynamic, and the adjoint of a dynamic
    # loop does not replay its loop-carried variables (the gradients would be wrong). The
    # option applies to every function compiled into the module, the shared ones included.
    # (The solver's iteration loops and the shared line search's loops over the slots,
    # runtime counts, stay dynamic: the active set has no gradient.)
    wp.set_module_options({"max_unroll": NQ + 1}, module=MODULE)

    @wp.func
    def _acc(m: Model, w: int, n: int, x: vecQ, v: vecV, tau: vecS, guess: wp.vec3i):
        """qacc (a0 (6,), ah (NS,)) and the active set of the joint constraints."""
        tq = tau
        if m.extra[w] == 1:
            tq = _io.forces(m, w, n, x, v, tau)
        M00, M0h, Mhh, f0, fh = _fl.dyn(m, w, x, v, tq, m.c_enable[w])
        qh = vecS()
        vh = vecS()
        for s in range(wp.static(NS)):
            qh[s] = x[7 + s]
            vh[s] = v[6 + s]
        has, ls, laref, lD, fD, faref, floss = _cf.rows(
            w, NS, qh, vh, m.invweight0, m.frictionloss, m.limited, m.range_lo, m.range_hi,
            m.lim_k[w], m.lim_b[w], m.fr_b[w],
        )
        cls = wp.vec3i(0, 0, 0)
        if has == 1:
            cls = _solver.active(
                m.leg_n, w, M00, M0h, Mhh, f0, fh, guess, ls, laref, lD, fD, faref, floss
            )
        dq, rhs = _as.piece_terms(cls, fh, NS, ls, laref, lD, fD, faref, floss)
        a0, ah = _arrow.solve(m.leg_n, w, M00, M0h, Mhh, f0, rhs, dq)
        return a0, ah, cls

    @wp.func
    def _physics_step(
        m: Model, w: int, n: int, x: vecQ, v: vecV, tau: vecS, h: S, guess: wp.vec3i
    ):
        """One MuJoCo RK4 step (mj_RungeKutta with A = diag(1/2, 1/2, 1), B = 1/6 (1 2 2 1))."""
        half = S(0.5) * h
        a1, b1, c = _acc(m, w, n, x, v, tau, guess)
        k1 = _fl.vel(a1, b1)
        v2 = v + half * k1
        x2 = _fl.integrate(x, v, half)
        a2, b2, c = _acc(m, w, n, x2, v2, tau, c)
        k2 = _fl.vel(a2, b2)
        v3 = v + half * k2
        x3 = _fl.integrate(x, v2, half)
        a3, b3, c = _acc(m, w, n, x3, v3, tau, c)
        k3 = _fl.vel(a3, b3)
        v4 = v + h * k3
        x4 = _fl.integrate(x, v3, h)
        a4, b4, c = _acc(m, w, n, x4, v4, tau, c)
        k4 = _fl.vel(a4, b4)
        sixth = h / S(6.0)
        vbar = (v + S(2.0) * v2 + S(2.0) * v3 + v4) * S(1.0 / 6.0)
        xn = _fl.integrate(x, vbar, h)
        vn = v + sixth * (k1 + S(2.0) * k2 + S(2.0) * k3 + k4)
        return xn, vn, c

    healthy = step.health(dtype, NQ, NV, False)
    step_k = step.step_kernel(
        MODULE, backward, Model, dtype, _io.load, _physics_step, healthy, _io.store,
        _fl.write_sites,
    )

    @wp.kernel(enable_backward=False, module=MODULE)
    def sites(m: Model, qpos: wp.array2d(dtype=S), site_out: wp.array2d(dtype=vec3)):
        w = wp.tid()
        _fl.write_sites(m, w, 0, _io.gather_q(m, w, 0, qpos), site_out, site_out)

    @wp.kernel(enable_backward=False, module=MODULE)
    def terms(
        m: Model,
        qpos: wp.array2d(dtype=S),
        qvel: wp.array2d(dtype=S),
        contact: int,
        M_out: wp.array3d(dtype=S),
        f_out: wp.array2d(dtype=S),
    ):
        """Mass matrix (full, MuJoCo's dof order, armature included) and ``qfrc_smooth``
        at zero control (``-qfrc_bias - damping qd`` plus contact forces if ``contact``)."""
        w = wp.tid()
        slot_dof = m.slot_dof
        x = _io.gather_q(m, w, 0, qpos)
        v = _io.gather_v(m, w, 0, qvel)
        M00, M0h, Mhh, f0, fh = _fl.dyn(m, w, x, v, vecS(), contact)
        for i in range(wp.static(6)):
            f_out[w, i] = f0[i]
            for j in range(wp.static(6)):
                M_out[w, i, j] = M00[i, j]
        for s in range(wp.static(NS)):
            d = slot_dof[w, s]
            if d >= 0:
                f_out[w, 6 + d] = fh[s]
                for i in range(wp.static(6)):
                    M_out[w, i, 6 + d] = M0h[s][i]
                    M_out[w, 6 + d, i] = M0h[s][i]
                k = wp.static(s % K)
                for j in range(wp.static(K)):
                    if wp.static(j <= k):
                        dj = slot_dof[w, wp.static(s - k + j)]
                        M_out[w, 6 + d, 6 + dj] = Mhh[s][j]
                        M_out[w, 6 + dj, 6 + d] = Mhh[s][j]

    return types.SimpleNamespace(
        Model=Model, step=step_k, sites=sites, terms=terms, scalar=S, vec3=vec3, NS=NS
    )
