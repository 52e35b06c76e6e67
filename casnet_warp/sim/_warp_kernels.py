"""Warp kernels of the project's own simulator (private; see ``warp_backend.py``).

One thread per world. Kernels are generated per (dtype, nlink_max, integrator, backward) by
:func:`build`, all of one configuration in one Warp module. Every loop over links is
unrolled at code-generation time (``wp.static``) over the compile-time ``nlink_max`` and
guarded by ``if i < ndof[w]``, so a world of any DOF up to ``nlink_max`` runs in the same
launch and only does its own work.
Unrolled loops are what make ``wp.Tape`` gradients exact: Warp does not differentiate
loop-carried variables of dynamic (runtime-bounded) loops.

Dynamics (all quantities in world coordinates, spatial vectors in Plücker form about the
world origin, ``(angular, linear)``):

* kinematics: link frames from the parent frame, ``frame_rot`` and the joint rotation;
* bias forces ``C(q, qd)`` (Coriolis, centrifugal, gravity): recursive Newton-Euler with the
  base accelerating at ``-g``;
* mass matrix: composite-rigid-body algorithm, plus armature on the diagonal;
* ``qacc = M^-1 (gear * clamp(ctrl) - damping * qd - C + qfrc_constraint)`` by Cholesky;
* joint limits and friction loss: MuJoCo's soft-constraint model (default ``solref`` and
  ``solimp``) solved exactly, see :func:`_solve_constraints` and ``docs/sim.md``;
* MuJoCo's RK4 (4 stages, everything recomputed per stage) or its semi-implicit Euler with
  implicit joint damping ``(M + h D) qacc = ...``.
"""

import functools
import math
import types

import warp as wp

from casnet_warp.sim.model_arrays import SOLIMP

# MuJoCo's mjMINVAL, mjMINIMP and mjMAXIMP.
_MINVAL = 1.0e-15
_MINIMP = 0.0001
_MAXIMP = 0.9999

#: Safety cap on the Newton iterations of the constraint solve (MuJoCo's default is 100); the
#: loop ends as soon as the optimality certificate holds.
_MAX_NEWTON = 30

# MuJoCo's solimp as getimpedance clamps it, and the friction-loss row's R / invweight0
# (``R = (1 - dmin) / dmin * invweight0``); shared with ``_warp_legged``. Constants as Python
# floats wrapped in S(...) keep full float64 precision.
_IMP_DMIN = float(min(max(SOLIMP[0], _MINIMP), _MAXIMP))
_IMP_DMAX = float(min(max(SOLIMP[1], _MINIMP), _MAXIMP))
_FR_RSCALE = (1.0 - _IMP_DMIN) / _IMP_DMIN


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


def _scalar(dtype: str):
    if dtype == "float32":
        return wp.float32
    if dtype == "float64":
        return wp.float64
    raise ValueError(f"dtype must be 'float32' or 'float64', got {dtype!r}")


@functools.cache
def model_struct(dtype: str, nlink: int):
    """The Warp struct of per-world model arrays for one (dtype, nlink) (cached)."""
    S = _scalar(dtype)
    vec2 = wp.types.vector(2, S)
    vec3 = wp.types.vector(3, S)
    vec6 = wp.types.vector(6, S)
    mat33 = wp.types.matrix((3, 3), S)

    @wp.struct
    class Model:
        ndof: wp.array(dtype=int)
        link_root: wp.array2d(dtype=int)
        link_limb: wp.array2d(dtype=int)
        frame_rot: wp.array2d(dtype=mat33)
        frame_qk: wp.array2d(dtype=mat33)
        frame_qk2: wp.array2d(dtype=mat33)
        frame_axis: wp.array2d(dtype=vec3)
        root_pos: wp.array2d(dtype=vec3)
        axis: wp.array2d(dtype=vec3)
        direction: wp.array2d(dtype=vec3)
        length: wp.array2d(dtype=S)
        radius: wp.array2d(dtype=S)
        density: wp.array2d(dtype=S)
        capsule: wp.array2d(dtype=int)
        mass_in: wp.array2d(dtype=S)
        com_in: wp.array2d(dtype=vec3)
        inertia_in: wp.array2d(dtype=vec6)
        body_mass: wp.array2d(dtype=S)
        body_com: wp.array2d(dtype=vec3)
        body_inertia: wp.array2d(dtype=mat33)
        invweight0: wp.array2d(dtype=S)
        armature: wp.array2d(dtype=S)
        damping: wp.array2d(dtype=S)
        frictionloss: wp.array2d(dtype=S)
        limited: wp.array2d(dtype=int)
        range_lo: wp.array2d(dtype=S)
        range_hi: wp.array2d(dtype=S)
        act_index: wp.array2d(dtype=int)
        gear: wp.array2d(dtype=S)
        ctrl_lo: wp.array2d(dtype=S)
        ctrl_hi: wp.array2d(dtype=S)
        site_link: wp.array2d(dtype=int)
        site_offset: wp.array2d(dtype=S)
        timestep: wp.array(dtype=S)
        gravity: wp.array(dtype=vec3)
        lim_k: wp.array(dtype=S)
        lim_b: wp.array(dtype=S)
        fr_b: wp.array(dtype=S)
        planar: wp.array(dtype=int)
        pl_sign: wp.array2d(dtype=S)
        pl_dir: wp.array2d(dtype=vec2)
        pl_e1: wp.array2d(dtype=vec3)
        pl_e2: wp.array2d(dtype=vec3)
        pl_n: wp.array2d(dtype=vec3)
        pl_root: wp.array2d(dtype=vec2)
        pl_grav: wp.array(dtype=vec2)
        body_planar: wp.array2d(dtype=vec3)

    return Model


@functools.cache
def constraint_funcs(dtype: str, n: int):
    """The joint-constraint functions shared by :func:`build` and ``_warp_legged.build``, for
    constraint vectors of ``n`` slots (cached per (dtype, n)).

    Returns:
        A namespace with ``impedance(dist)`` (MuJoCo's getimpedance for the default solimp),
        ``joint_rows`` (one hinge's limit and friction-loss rows) and
        ``line_search(dMd, dMr, a, d, n, ls, laref, lD, fD, faref, floss)`` (the exact line
        search of the Newton step ``d`` from ``a`` on the piecewise-quadratic cost;
        vectors of length ``n``, loops over the runtime count ``n``), with its helpers
        ``dphi`` and ``next_break``.

    The limit rows are ``ls`` (sign; 0: inactive slot), ``laref``, ``lD``; the friction rows
    ``fD`` (0: none), ``faref``, ``floss``. The line search runs only inside the active-set
    search, which has no gradient, so its loops over ``n`` may stay dynamic (the
    differentiable ``impedance`` and ``joint_rows`` have no loops).
    """
    S = _scalar(dtype)
    vecN = wp.types.vector(n, S)
    IMP_DMIN = _IMP_DMIN
    IMP_DMAX = _IMP_DMAX
    IMP_WIDTH = float(SOLIMP[2])
    IMP_MID = float(SOLIMP[3])
    IMP_POW = float(SOLIMP[4])
    IMP_FLAT = SOLIMP[0] == SOLIMP[1] or SOLIMP[2] <= _MINVAL
    IMP_A = 1.0 / IMP_MID ** (IMP_POW - 1.0)
    IMP_B = 1.0 / (1.0 - IMP_MID) ** (IMP_POW - 1.0)
    IMP_SPAN = IMP_DMAX - IMP_DMIN
    IMP_FLATV = 0.5 * (IMP_DMIN + IMP_DMAX)

    @wp.func
    def _impedance(dist: S) -> S:
        """MuJoCo's getimpedance for solimp at |dist| (margin 0)."""
        if wp.static(IMP_FLAT):
            return S(IMP_FLATV)
        x = wp.abs(dist) / S(IMP_WIDTH)
        if x >= S(1.0):
            return S(IMP_DMAX)
        y = S(0.0)
        if wp.static(IMP_POW == 1.0):
            y = x
        else:
            if x <= S(IMP_MID):
                y = S(IMP_A) * wp.pow(x, S(IMP_POW))
            else:
                y = S(1.0) - S(IMP_B) * wp.pow(S(1.0) - x, S(IMP_POW))
        return S(IMP_DMIN) + y * S(IMP_SPAN)

    @wp.func
    def _joint_rows(
        q: S, qd: S, iw: S, fl: S, limited: int, lo: S, hi: S, lk: S, lb: S, fb: S
    ):
        """MuJoCo's limit and friction-loss rows of one hinge at (q, qd): ``iw`` its
        dof_invweight0, ``fl`` its friction loss, ``(lo, hi)`` its range if ``limited``,
        ``lk, lb`` the limit's and ``fb`` the friction row's reference dynamics.

        Returns:
            (1 if a row is present else 0, ls, laref, lD, fD, faref, floss), zeros for an
            absent row.
        """
        has = wp.int32(0)
        ls = S(0.0)
        laref = S(0.0)
        lD = S(0.0)
        fD = S(0.0)
        faref = S(0.0)
        floss = S(0.0)
        if fl > S(0.0):
            has = 1
            floss = fl
            fD = S(1.0) / wp.max(S(_MINVAL), S(_FR_RSCALE) * iw)
            faref = -fb * qd
        if limited == 1:
            dlo = q - lo
            dhi = hi - q
            s = S(0.0)
            dist = S(0.0)
            if dlo < S(0.0):
                s = S(1.0)
                dist = dlo
            elif dhi < S(0.0):
                s = S(-1.0)
                dist = dhi
            if s != S(0.0):
                has = 1
                imp = _impedance(dist)
                ls = s
                lD = S(1.0) / wp.max(S(_MINVAL), (S(1.0) - imp) / imp * iw)
                laref = -lb * s * qd - lk * imp * dist
        return has, ls, laref, lD, fD, faref, floss

    @wp.func
    def _dphi(
        alpha: S,
        dMd: S,
        dMr: S,
        a: vecN,
        d: vecN,
        n: int,
        ls: vecN,
        laref: vecN,
        lD: vecN,
        fD: vecN,
        faref: vecN,
        floss: vecN,
    ):
        """Derivative of the cost along a + alpha d, and its slope (piecewise linear)."""
        g = dMr + alpha * dMd
        k = dMd
        for i in range(n):
            if ls[i] != S(0.0):
                dl = ls[i] * d[i]
                x = ls[i] * a[i] - laref[i] + alpha * dl
                if x < S(0.0):
                    g = g + dl * lD[i] * x
                    k = k + dl * dl * lD[i]
            if fD[i] > S(0.0):
                x = a[i] - faref[i] + alpha * d[i]
                f = fD[i] * x
                if f >= floss[i]:
                    g = g + d[i] * floss[i]
                elif f <= -floss[i]:
                    g = g - d[i] * floss[i]
                else:
                    g = g + d[i] * f
                    k = k + d[i] * d[i] * fD[i]
        return g, k

    @wp.func
    def _next_break(
        alpha: S,
        a: vecN,
        d: vecN,
        n: int,
        ls: vecN,
        laref: vecN,
        fD: vecN,
        faref: vecN,
        floss: vecN,
    ) -> S:
        """Smallest breakpoint of the piecewise-quadratic cost along d beyond alpha (or -1)."""
        best = S(-1.0)
        for i in range(n):
            if ls[i] != S(0.0):
                dl = ls[i] * d[i]
                if dl != S(0.0):
                    t = -(ls[i] * a[i] - laref[i]) / dl
                    if t > alpha and (best < S(0.0) or t < best):
                        best = t
            if fD[i] > S(0.0) and d[i] != S(0.0):
                x0 = a[i] - faref[i]
                rf = floss[i] / fD[i]
                t1 = (rf - x0) / d[i]
                t2 = (-rf - x0) / d[i]
                if t1 > alpha and (best < S(0.0) or t1 < best):
                    best = t1
                if t2 > alpha and (best < S(0.0) or t2 < best):
                    best = t2
        return best

    @wp.func
    def _line_search(
        dMd: S,
        dMr: S,
        a: vecN,
        d: vecN,
        n: int,
        ls: vecN,
        laref: vecN,
        lD: vecN,
        fD: vecN,
        faref: vecN,
        floss: vecN,
    ) -> S:
        """Exact minimiser alpha >= 0 of the cost along a + alpha d: walk the breakpoints
        until the piece holding the root of the derivative (at most 3 n breakpoints)."""
        alpha = S(0.0)
        for _k in range(3 * n + 2):
            nb = _next_break(alpha, a, d, n, ls, laref, fD, faref, floss)
            mid = alpha + S(1.0)
            if nb > S(0.0):
                mid = alpha + S(0.5) * (nb - alpha)
            g, k = _dphi(mid, dMd, dMr, a, d, n, ls, laref, lD, fD, faref, floss)
            root = mid - g / k
            if nb < S(0.0) or root <= nb:
                alpha = wp.max(root, alpha)
                break
            alpha = nb
        return alpha

    return types.SimpleNamespace(
        impedance=_impedance,
        joint_rows=_joint_rows,
        dphi=_dphi,
        next_break=_next_break,
        line_search=_line_search,
    )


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
        step), ``kinematics``, ``inertia`` and ``invweight`` (model set-up), ``terms`` (mass
        matrix and bias forces, for tests) and the Warp types used.
    """
    S = _scalar(dtype)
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
    matNN = wp.types.matrix((N, N), S)
    matN3 = wp.types.matrix((N, 3), S)

    PI = math.pi
    C_4_3 = 4.0 / 3.0
    C_2_5 = 2.0 / 5.0
    C_3_8 = 3.0 / 8.0
    C_83_320 = 83.0 / 320.0

    Model = model_struct(dtype, N)
    # The constraint solve's impedance and exact line search (shared with _warp_legged).
    _cf = constraint_funcs(dtype, N)
    _impedance = _cf.impedance
    _joint_rows = _cf.joint_rows
    _line_search = _cf.line_search

    # ------------------------------------------------------------------ linear algebra
    @wp.func
    def _chol(A: matNN, dq: vecN, n: int):
        """Cholesky factor of A + diag(dq) (leading n x n block, lower triangle of A read).

        Returns:
            (L, 1 / diag(L)): the strictly lower part of L and the inverse diagonal, so that
            solves multiply instead of divide (the factorisation is a serial dependency
            chain; divisions and square roots dominate its latency).
        """
        L = matNN()
        invd = vecN()
        for i in range(wp.static(N)):
            if i < n:
                for j in range(wp.static(i + 1)):
                    s = A[i, j]
                    for k in range(wp.static(j)):
                        s = s - L[i, k] * L[j, k]
                    if wp.static(i == j):
                        invd[i] = S(1.0) / wp.sqrt(s + dq[i])
                    else:
                        L[i, j] = s * invd[j]
        return L, invd

    @wp.func
    def _chol_solve(L: matNN, invd: vecN, b: vecN, n: int) -> vecN:
        y = vecN()
        for i in range(wp.static(N)):
            if i < n:
                s = b[i]
                for k in range(wp.static(i)):
                    s = s - L[i, k] * y[k]
                y[i] = s * invd[i]
        x = vecN()
        for ii in range(wp.static(N)):
            i = wp.static(N - 1 - ii)
            if i < n:
                s = y[i]
                for k in range(wp.static(i + 1), wp.static(N)):
                    if k < n:
                        s = s - L[k, i] * x[k]
                x[i] = s * invd[i]
        return x

    @wp.func
    def _spd_solve(A: matNN, dq: vecN, b: vecN, n: int) -> vecN:
        """x = (A + diag(dq))^-1 b for a symmetric positive-definite A (lower triangle)."""
        L, invd = _chol(A, dq, n)
        return _chol_solve(L, invd, b, n)

    @wp.func_grad(_spd_solve)
    def _adj_spd_solve(A: matNN, dq: vecN, b: vecN, n: int, adj_ret: vecN):
        # The adjoint of a linear solve, instead of differentiating the factorisation
        # operation by operation (about half the cost): with H = A + diag(dq), x = H^-1 b
        # and y = H^-1 adj_x, adj_b = y and adj_H = -y x' (symmetrised onto the lower
        # triangle that A is read from).
        L, invd = _chol(A, dq, n)
        x = _chol_solve(L, invd, b, n)
        y = _chol_solve(L, invd, adj_ret, n)
        gA = matNN()
        gd = vecN()
        for i in range(wp.static(N)):
            if i < n:
                gd[i] = -y[i] * x[i]
                for j in range(wp.static(i + 1)):
                    if wp.static(i == j):
                        gA[i, i] = -y[i] * x[i]
                    else:
                        gA[i, j] = -(y[i] * x[j] + y[j] * x[i])
        wp.adjoint[A] += gA
        wp.adjoint[dq] += gd
        wp.adjoint[b] += y

    @wp.func
    def _sym_mul(A: matNN, x: vecN, n: int) -> vecN:
        """A x for a symmetric A given by its lower triangle."""
        y = vecN()
        for i in range(wp.static(N)):
            if i < n:
                s = S(0.0)
                for j in range(wp.static(N)):
                    if j < n:
                        if wp.static(j <= i):
                            s = s + A[i, j] * x[j]
                        else:
                            s = s + A[j, i] * x[j]
                y[i] = s
        return y

    # ------------------------------------------------------------------ kinematics & dynamics
    @wp.func
    def _local_rot(Q: mat33, QK: mat33, QK2: mat33, angle: S) -> mat33:
        """Link frame relative to its parent: ``Q Rot(axis, angle)`` by Rodrigues' formula,
        ``Q + sin(angle) Q K + (1 - cos(angle)) Q K^2`` with K = skew(axis), from the
        precomputed Q, Q K and Q K^2 (``frame_rot``, ``frame_qk``, ``frame_qk2``)."""
        return Q + wp.sin(angle) * QK + (S(1.0) - wp.cos(angle)) * QK2

    @wp.func
    def _terms(
        w: int,
        n: int,
        q: vecN,
        qd: vecN,
        grav: vec3,
        armature: wp.array2d(dtype=S),
        body_com: wp.array2d(dtype=vec3),
        body_inertia: wp.array2d(dtype=mat33),
        body_mass: wp.array2d(dtype=S),
        direction: wp.array2d(dtype=vec3),
        frame_axis: wp.array2d(dtype=vec3),
        frame_qk: wp.array2d(dtype=mat33),
        frame_qk2: wp.array2d(dtype=mat33),
        frame_rot: wp.array2d(dtype=mat33),
        length: wp.array2d(dtype=S),
        link_limb: wp.array2d(dtype=int),
        link_root: wp.array2d(dtype=int),
        root_pos: wp.array2d(dtype=vec3),
    ):
        """Mass matrix (lower triangle, armature included) and bias forces C(q, qd).

        Returns:
            (M (N, N) lower triangle, C (N,)) of the world's leading n DOF.
        """
        SA = matN3()  # motion subspace, angular part: world joint axis
        SL = matN3()  # linear part: p x axis
        FA = matN3()  # RNEA body forces, then subtree sums (angular, about the origin)
        FL = matN3()  # (linear)
        CM = vecN()  # composite mass
        CH = matN3()  # composite first moment (mass * com)
        CX = matN3()  # composite rotational inertia about the origin, rows x, y, z
        CY = matN3()
        CZ = matN3()
        R = wp.identity(n=3, dtype=S)
        p = vec3()
        vw = vec3()
        vv = vec3()
        aw = vec3()
        av = vec3()
        for i in range(wp.static(N)):
            if i < n:
                Lr = _local_rot(frame_rot[w, i], frame_qk[w, i], frame_qk2[w, i], q[i])
                ax = frame_axis[w, i]
                if link_root[w, i] == 1:
                    p = root_pos[w, i]
                    R = Lr
                    vw = vec3()
                    vv = vec3()
                    aw = vec3()
                    av = -grav
                else:
                    if wp.static(i > 0):
                        p = p + R @ (length[w, i - 1] * direction[w, i - 1])
                    ax = R @ ax
                    R = R @ Lr
                sl = wp.cross(p, ax)
                # velocity and velocity-product acceleration (qdd = 0)
                ua = ax * qd[i]
                ul = sl * qd[i]
                vw = vw + ua
                vv = vv + ul
                aw = aw + wp.cross(vw, ua)
                av = av + wp.cross(vw, ul) + wp.cross(vv, ua)
                # body inertia about the world origin
                mass = body_mass[w, i]
                c = p + R @ body_com[w, i]
                h = mass * c
                Io = R @ body_inertia[w, i] @ wp.transpose(R) + mass * (
                    wp.dot(c, c) * wp.identity(n=3, dtype=S) - wp.outer(c, c)
                )
                # f = I a + v x* (I v)
                iva = Io @ vw + wp.cross(h, vv)
                ivl = mass * vv - wp.cross(h, vw)
                iaa = Io @ aw + wp.cross(h, av)
                ial = mass * av - wp.cross(h, aw)
                FA[i] = iaa + wp.cross(vw, iva) + wp.cross(vv, ivl)
                FL[i] = ial + wp.cross(vw, ivl)
                SA[i] = ax
                SL[i] = sl
                CM[i] = mass
                CH[i] = h
                CX[i] = Io[0]
                CY[i] = Io[1]
                CZ[i] = Io[2]
        M = matNN()
        C = vecN()
        # Subtree sums of link i + 1, carried down the chain (each container entry is
        # written once: Warp's adjoint of in-place component stores assumes that).
        tfa = vec3()
        tfl = vec3()
        tm = S(0.0)
        th = vec3()
        tI = mat33()
        for ii in range(wp.static(N)):
            i = wp.static(N - 1 - ii)
            if i < n:
                child = wp.int32(0)
                if wp.static(i + 1 < N):
                    if i + 1 < n:
                        child = 1 - link_root[w, i + 1]
                fa_i = FA[i]
                fl_i = FL[i]
                cm_i = CM[i]
                ch_i = CH[i]
                ci_i = wp.matrix_from_rows(CX[i], CY[i], CZ[i])
                if child == 1:
                    fa_i = fa_i + tfa
                    fl_i = fl_i + tfl
                    cm_i = cm_i + tm
                    ch_i = ch_i + th
                    ci_i = ci_i + tI
                tfa = fa_i
                tfl = fl_i
                tm = cm_i
                th = ch_i
                tI = ci_i
                sa = SA[i]
                sl = SL[i]
                C[i] = wp.dot(sa, fa_i) + wp.dot(sl, fl_i)
                fa = ci_i @ sa + wp.cross(ch_i, sl)
                fl = cm_i * sl - wp.cross(ch_i, sa)
                M[i, i] = wp.dot(sa, fa) + wp.dot(sl, fl) + armature[w, i]
                limb = link_limb[w, i]
                for j in range(wp.static(i)):
                    if link_limb[w, j] == limb:
                        M[i, j] = wp.dot(SA[j], fa) + wp.dot(SL[j], fl)
        return M, C

    @wp.func
    def _terms_planar(
        w: int,
        n: int,
        q: vecN,
        qd: vecN,
        armature: wp.array2d(dtype=S),
        body_mass: wp.array2d(dtype=S),
        body_planar: wp.array2d(dtype=vec3),
        length: wp.array2d(dtype=S),
        link_limb: wp.array2d(dtype=int),
        link_root: wp.array2d(dtype=int),
        pl_dir: wp.array2d(dtype=vec2),
        pl_grav: wp.array(dtype=vec2),
        pl_root: wp.array2d(dtype=vec2),
        pl_sign: wp.array2d(dtype=S),
    ):
        """:func:`_terms` for a planar world: every joint axis is +-n (the plane's normal),
        so spatial vectors reduce to (angular about n, in-plane linear) and each link's
        orientation to one angle. Exact for such chains (out-of-plane forces are taken by
        the joints and never reach qacc); about 3x faster than the 3-D path."""

        SW = vecN()
        SX = vecN()
        SY = vecN()
        FW = vecN()
        FX = vecN()
        FY = vecN()
        CM = vecN()
        CHX = vecN()
        CHY = vecN()
        CI = vecN()
        g = pl_grav[w]
        phi = S(0.0)
        cp = S(1.0)
        sp = S(0.0)
        px = S(0.0)
        py = S(0.0)
        vw = S(0.0)
        vx = S(0.0)
        vy = S(0.0)
        aw = S(0.0)
        ax = S(0.0)
        ay = S(0.0)
        for i in range(wp.static(N)):
            if i < n:
                if link_root[w, i] == 1:
                    r = pl_root[w, i]
                    px = r[0]
                    py = r[1]
                    phi = S(0.0)
                    vw = S(0.0)
                    vx = S(0.0)
                    vy = S(0.0)
                    aw = S(0.0)
                    ax = -g[0]
                    ay = -g[1]
                else:
                    if wp.static(i > 0):
                        d = length[w, i - 1] * pl_dir[w, i - 1]
                        px = px + cp * d[0] - sp * d[1]
                        py = py + sp * d[0] + cp * d[1]
                sg = pl_sign[w, i]
                phi = phi + sg * q[i]
                cp = wp.cos(phi)
                sp = wp.sin(phi)
                bp = body_planar[w, i]  # (I about n through the com, com in the plane)
                cx = px + cp * bp[1] - sp * bp[2]
                cy = py + sp * bp[1] + cp * bp[2]
                mass = body_mass[w, i]
                hx = mass * cx
                hy = mass * cy
                io = bp[0] + mass * (cx * cx + cy * cy)
                sx = sg * py
                sy = -sg * px
                u = qd[i]
                uw = sg * u
                ux = sx * u
                uy = sy * u
                vw = vw + uw
                vx = vx + ux
                vy = vy + uy
                ax = ax - vw * uy + uw * vy
                ay = ay + vw * ux - uw * vx
                ivx = mass * vx - vw * hy
                ivy = mass * vy + vw * hx
                FW[i] = io * aw + hx * ay - hy * ax + vx * ivy - vy * ivx
                FX[i] = mass * ax - aw * hy - vw * ivy
                FY[i] = mass * ay + aw * hx + vw * ivx
                SW[i] = sg
                SX[i] = sx
                SY[i] = sy
                CM[i] = mass
                CHX[i] = hx
                CHY[i] = hy
                CI[i] = io
        M = matNN()
        C = vecN()
        tfw = S(0.0)
        tfx = S(0.0)
        tfy = S(0.0)
        tm = S(0.0)
        thx = S(0.0)
        thy = S(0.0)
        ti = S(0.0)
        for ii in range(wp.static(N)):
            i = wp.static(N - 1 - ii)
            if i < n:
                child = wp.int32(0)
                if wp.static(i + 1 < N):
                    if i + 1 < n:
                        child = 1 - link_root[w, i + 1]
                fw_i = FW[i]
                fx_i = FX[i]
                fy_i = FY[i]
                cm_i = CM[i]
                hx_i = CHX[i]
                hy_i = CHY[i]
                ci_i = CI[i]
                if child == 1:
                    fw_i = fw_i + tfw
                    fx_i = fx_i + tfx
                    fy_i = fy_i + tfy
                    cm_i = cm_i + tm
                    hx_i = hx_i + thx
                    hy_i = hy_i + thy
                    ci_i = ci_i + ti
                tfw = fw_i
                tfx = fx_i
                tfy = fy_i
                tm = cm_i
                thx = hx_i
                thy = hy_i
                ti = ci_i
                sw = SW[i]
                sx = SX[i]
                sy = SY[i]
                C[i] = sw * fw_i + sx * fx_i + sy * fy_i
                fw = ci_i * sw + hx_i * sy - hy_i * sx
                fx = cm_i * sx - sw * hy_i
                fy = cm_i * sy + sw * hx_i
                M[i, i] = sw * fw + sx * fx + sy * fy + armature[w, i]
                limb = link_limb[w, i]
                for j in range(wp.static(i)):
                    if link_limb[w, j] == limb:
                        M[i, j] = SW[j] * fw + SX[j] * fx + SY[j] * fy
        return M, C

    @wp.func
    def _frames(m: Model, w: int, n: int, q: vecN):
        """Link frame origins (rows of the returned matrix) and the tip sites' positions."""
        direction = m.direction
        frame_qk = m.frame_qk
        frame_qk2 = m.frame_qk2
        frame_rot = m.frame_rot
        length = m.length
        link_root = m.link_root
        root_pos = m.root_pos
        R = wp.identity(n=3, dtype=S)
        p = vec3()
        P = matN3()
        RX = matN3()
        RY = matN3()
        RZ = matN3()
        for i in range(wp.static(N)):
            if i < n:
                Lr = _local_rot(frame_rot[w, i], frame_qk[w, i], frame_qk2[w, i], q[i])
                if link_root[w, i] == 1:
                    p = root_pos[w, i]
                    R = Lr
                else:
                    if wp.static(i > 0):
                        p = p + R @ (length[w, i - 1] * direction[w, i - 1])
                    R = R @ Lr
                P[i] = p
                RX[i] = R[0]
                RY[i] = R[1]
                RZ[i] = R[2]
        return P, RX, RY, RZ

    # ------------------------------------------------------------------ constraints
    @wp.func
    def _states(
        a: vecN,
        n: int,
        ls: vecN,
        laref: vecN,
        fD: vecN,
        faref: vecN,
        floss: vecN,
    ) -> int:
        """Constraint states at qacc = a, 3 bits per DOF: limit active, friction at +/- bound."""
        cls = wp.int32(0)
        for i in range(n):
            if ls[i] != S(0.0):
                if ls[i] * a[i] - laref[i] < S(0.0):
                    cls = cls | (1 << (3 * i))
            if fD[i] > S(0.0):
                x = a[i] - faref[i]
                rf = floss[i] / fD[i]
                if x >= rf:
                    cls = cls | (2 << (3 * i))
                elif x <= -rf:
                    cls = cls | (4 << (3 * i))
        return cls

    @wp.func
    def _piece(
        M: matNN,
        fs: vecN,
        n: int,
        cls: int,
        ls: vecN,
        laref: vecN,
        lD: vecN,
        fD: vecN,
        faref: vecN,
        floss: vecN,
    ) -> vecN:
        """Minimiser of the constraint problem's quadratic piece selected by ``cls``."""
        dq = vecN()
        rhs = vecN()
        for i in range(wp.static(N)):
            if i < n:
                d = S(0.0)
                r = fs[i]
                c = (cls >> (3 * i)) & 7
                if (c & 1) != 0:
                    d = d + lD[i]
                    r = r + lD[i] * ls[i] * laref[i]
                if fD[i] > S(0.0):
                    if (c & 2) != 0:
                        r = r - floss[i]
                    elif (c & 4) != 0:
                        r = r + floss[i]
                    else:
                        d = d + fD[i]
                        r = r + fD[i] * faref[i]
                dq[i] = d
                rhs[i] = r
        return _spd_solve(M, dq, rhs, n)

    @wp.func
    def _solve_constraints(
        M: matNN,
        fs: vecN,
        n: int,
        guess: int,
        ls: vecN,
        laref: vecN,
        lD: vecN,
        fD: vecN,
        faref: vecN,
        floss: vecN,
    ):
        """MuJoCo's soft-constraint problem for joint limits and friction loss, solved exactly.

        Minimises, over qacc a, ``0.5 (a - a0)' M (a - a0) + sum of constraint costs`` with
        ``M a0 = fs`` (MuJoCo's primal problem; joint rows have unit Jacobians): a limit
        costs ``0.5 D x^2`` while ``x = s a - aref < 0``, a friction row is Huber-like
        (``0.5 D x^2`` for ``|D x| < floss``, linear beyond). The cost is convex and
        piecewise quadratic; the minimiser of the quadratic piece of an active set that lies
        inside that piece is the global optimum. The active-set ``guess`` (the previous
        stage's, as MuJoCo warm-starts from the previous qacc) usually passes that test at
        once (one factorisation); otherwise Newton's method with an exact line search
        (MuJoCo's algorithm) runs from there until it does.

        Returns:
            (active set, 3 bits per DOF (limit active, friction at +bound, at -bound);
            qacc, the minimiser).
        """
        cls = guess
        b = _piece(M, fs, n, cls, ls, laref, lD, fD, faref, floss)
        a = b
        for _it in range(_MAX_NEWTON):
            cb = _states(b, n, ls, laref, fD, faref, floss)
            if cb == cls:
                return cls, b
            if _it > 0:
                # Newton step from a (whose active set is cls) to b, the minimiser of its
                # piece, then the exact line search along it.
                d = b - a
                Md = _sym_mul(M, d, n)
                dMd = wp.dot(d, Md)
                # d' M (a - a0) = (M d)' a - d' fs since M a0 = fs.
                dMr = wp.dot(Md, a) - wp.dot(d, fs)
                if dMd <= S(0.0):
                    return cb, b
                alpha = _line_search(dMd, dMr, a, d, n, ls, laref, lD, fD, faref, floss)
                a = a + alpha * d
            else:
                # The guess failed: start Newton's method at its piece's minimiser.
                a = b
            cls = _states(a, n, ls, laref, fD, faref, floss)
            b = _piece(M, fs, n, cls, ls, laref, lD, fD, faref, floss)
        return cls, b

    @wp.func
    def _classify(
        M: matNN,
        fs: vecN,
        n: int,
        guess: int,
        ls: vecN,
        laref: vecN,
        lD: vecN,
        fD: vecN,
        faref: vecN,
        floss: vecN,
    ) -> int:
        """The active set of :func:`_solve_constraints` alone. Differentiable kernels
        recompute the solution from it by one differentiable solve (``_piece``), so their
        gradients are those of the exact solution and this function needs no adjoint."""
        cls, b = _solve_constraints(M, fs, n, guess, ls, laref, lD, fD, faref, floss)
        return cls

    @wp.func_grad(_classify)
    def _adj_classify(
        M: matNN,
        fs: vecN,
        n: int,
        guess: int,
        ls: vecN,
        laref: vecN,
        lD: vecN,
        fD: vecN,
        faref: vecN,
        floss: vecN,
        adj_ret: int,
    ):
        # The active set is piecewise constant: no gradient.
        pass

    @wp.func(inline=True)
    def _acc(m: Model, w: int, n: int, q: vecN, qd: vecN, tau: vecN, grav: vec3, h: S, guess: int):
        """qacc of one world (MuJoCo's forward dynamics for this model class) and the active
        set of its constraint problem (0 without constraints); ``guess``: a warm start."""
        damping = m.damping
        fr_b = m.fr_b
        frictionloss = m.frictionloss
        invweight0 = m.invweight0
        lim_b = m.lim_b
        lim_k = m.lim_k
        limited = m.limited
        planar = m.planar
        range_hi = m.range_hi
        range_lo = m.range_lo
        M = matNN()
        C = vecN()
        if planar[w] == 1:
            M, C = _terms_planar(
                w,
                n,
                q,
                qd,
                m.armature,
                m.body_mass,
                m.body_planar,
                m.length,
                m.link_limb,
                m.link_root,
                m.pl_dir,
                m.pl_grav,
                m.pl_root,
                m.pl_sign,
            )
        else:
            M, C = _terms(
                w,
                n,
                q,
                qd,
                grav,
                m.armature,
                m.body_com,
                m.body_inertia,
                m.body_mass,
                m.direction,
                m.frame_axis,
                m.frame_qk,
                m.frame_qk2,
                m.frame_rot,
                m.length,
                m.link_limb,
                m.link_root,
                m.root_pos,
            )
        fs = vecN()
        ls = vecN()
        laref = vecN()
        lD = vecN()
        fD = vecN()
        faref = vecN()
        floss = vecN()
        damp = vecN()
        has = wp.int32(0)
        lk = lim_k[w]
        lb = lim_b[w]
        fb = fr_b[w]
        for i in range(wp.static(N)):
            if i < n:
                dmp = damping[w, i]
                damp[i] = dmp
                fs[i] = tau[i] - dmp * qd[i] - C[i]
                rh, rs, rla, rlD, rfD, rfa, rfl = _joint_rows(
                    q[i], qd[i], invweight0[w, i], frictionloss[w, i], limited[w, i],
                    range_lo[w, i], range_hi[w, i], lk, lb, fb,
                )
                has = has | rh
                ls[i] = rs
                laref[i] = rla
                lD[i] = rlD
                fD[i] = rfD
                faref[i] = rfa
                floss[i] = rfl
        acc = vecN()
        cls = wp.int32(0)
        if has == 0:
            if wp.static(RK4):
                acc = _spd_solve(M, vecN(), fs, n)
            else:
                # MuJoCo's Euler integrates damping implicitly: (M + h D) qacc = qfrc_smooth.
                acc = _spd_solve(M, h * damp, fs, n)
        else:
            if wp.static(backward):
                cls = _classify(M, fs, n, guess, ls, laref, lD, fD, faref, floss)
                acc = _piece(M, fs, n, cls, ls, laref, lD, fD, faref, floss)
            else:
                # The same computation as the differentiable branch (the same _piece call).
                cls, acc = _solve_constraints(M, fs, n, guess, ls, laref, lD, fD, faref, floss)
            if wp.static(not RK4):
                # The constraint force comes from the problem with M, the velocity update
                # from (M + h D) qacc = qfrc_smooth + qfrc_constraint = M qacc_constrained.
                acc = _spd_solve(M, h * damp, _sym_mul(M, acc, n), n)
        return acc, cls

    @wp.func(inline=True)
    def _physics_step(
        m: Model, w: int, n: int, q: vecN, qd: vecN, tau: vecN, grav: vec3, h: S, guess: int
    ):
        """One MuJoCo RK4 or Euler step; returns (qpos, qvel, last active set)."""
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

    @wp.func
    def _healthy(q: vecN, qd: vecN, n: int, vmax: S) -> int:
        ok = wp.int32(1)
        for i in range(wp.static(N)):
            if i < n:
                if not (wp.isfinite(q[i]) and wp.isfinite(qd[i])):
                    ok = 0
                elif wp.abs(qd[i]) > vmax:
                    ok = 0
        return ok

    @wp.func
    def _write_sites(
        m: Model,
        w: int,
        n: int,
        q: vecN,
        site_out: wp.array2d(dtype=vec3),
        xpos_out: wp.array2d(dtype=vec3),
    ):
        direction = m.direction
        length = m.length
        site_link = m.site_link
        site_offset = m.site_offset
        P, RX, RY, RZ = _frames(m, w, n, q)
        for i in range(wp.static(N)):
            if i < n:
                xpos_out[w, i] = P[i]
        for s in range(wp.static(N)):
            k = -1
            if s < site_out.shape[1]:
                k = site_link[w, s]
            if k >= 0:
                off = (length[w, k] + site_offset[w, s]) * direction[w, k]
                R = wp.matrix_from_rows(RX[k], RY[k], RZ[k])
                site_out[w, s] = P[k] + R @ off

    @wp.kernel(enable_backward=backward, module=MODULE)
    def step(
        m: Model,
        vmax: S,
        nsub: int,
        qpos_in: wp.array2d(dtype=S),
        qvel_in: wp.array2d(dtype=S),
        ctrl_in: wp.array2d(dtype=S),
        bad_in: wp.array(dtype=int),
        cls_in: wp.array(dtype=int),
        sites: int,
        qpos_out: wp.array2d(dtype=S),
        qvel_out: wp.array2d(dtype=S),
        ctrl_out: wp.array2d(dtype=S),
        bad_out: wp.array(dtype=int),
        cls_out: wp.array(dtype=int),
        site_out: wp.array2d(dtype=vec3),
        xpos_out: wp.array2d(dtype=vec3),
    ):
        """``nsub`` physics steps of world tid (one environment step: ``nsub = frame_skip``)
        holding the control; padded entries of qpos/qvel/ctrl are ignored and not written
        (``ctrl_out`` gets the clamped controls). ``cls``: the constraint active set, a
        warm start carried between steps (no effect on the result). Tip sites and link
        frames are written if ``sites == 1``."""
        w = wp.tid()
        act_index = m.act_index
        ctrl_hi = m.ctrl_hi
        ctrl_lo = m.ctrl_lo
        gear = m.gear
        gravity = m.gravity
        ndof = m.ndof
        timestep = m.timestep
        fp_mode = _ftz_on()
        n = ndof[w]
        q = vecN()
        qd = vecN()
        tau = vecN()
        for i in range(wp.static(N)):
            if i < n:
                q[i] = qpos_in[w, i]
                qd[i] = qvel_in[w, i]
                k = act_index[w, i]
                if k >= 0:
                    u = wp.clamp(ctrl_in[w, k], ctrl_lo[w, i], ctrl_hi[w, i])
                    ctrl_out[w, k] = u
                    tau[i] = gear[w, i] * u
        bad = bad_in[w]
        h = timestep[w]
        grav = gravity[w]
        cls = cls_in[w]
        if wp.static(backward):
            # One physics step: Warp does not differentiate loop-carried runtime loops.
            if bad == 0:
                qn, vn, c = _physics_step(m, w, n, q, qd, tau, grav, h, cls)
                if _healthy(qn, vn, n, vmax) == 1:
                    q = qn
                    qd = vn
                    cls = c
                else:
                    bad = 1
        else:
            for _s in range(nsub):
                if bad == 0:
                    qn, vn, c = _physics_step(m, w, n, q, qd, tau, grav, h, cls)
                    if _healthy(qn, vn, n, vmax) == 1:
                        q = qn
                        qd = vn
                        cls = c
                    else:
                        bad = 1
        for i in range(wp.static(N)):
            if i < n:
                qpos_out[w, i] = q[i]
                qvel_out[w, i] = qd[i]
        bad_out[w] = bad
        cls_out[w] = cls
        if sites == 1:
            _write_sites(m, w, n, q, site_out, xpos_out)
        _fp_restore(fp_mode)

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
        q = vecN()
        for i in range(wp.static(N)):
            if i < n:
                q[i] = qpos[w, i]
        _write_sites(m, w, n, q, site_out, xpos_out)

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
        M, C = _terms(
            w,
            n,
            vecN(),
            vecN(),
            vec3(),
            m.armature,
            m.body_com,
            m.body_inertia,
            m.body_mass,
            m.direction,
            m.frame_axis,
            m.frame_qk,
            m.frame_qk2,
            m.frame_rot,
            m.length,
            m.link_limb,
            m.link_root,
            m.root_pos,
        )
        L, invd = _chol(M, vecN(), n)
        for i in range(wp.static(N)):
            if i < n:
                e = vecN()
                e[i] = S(1.0)
                x = _chol_solve(L, invd, e, n)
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
        planar = m.planar
        timestep = m.timestep
        n = ndof[w]
        q = vecN()
        qd = vecN()
        for i in range(wp.static(N)):
            if i < n:
                q[i] = qpos[w, i]
                qd[i] = qvel[w, i]
        grav = gravity[w]
        M = matNN()
        C = vecN()
        if planar[w] == 1:
            M, C = _terms_planar(
                w,
                n,
                q,
                qd,
                m.armature,
                m.body_mass,
                m.body_planar,
                m.length,
                m.link_limb,
                m.link_root,
                m.pl_dir,
                m.pl_grav,
                m.pl_root,
                m.pl_sign,
            )
        else:
            M, C = _terms(
                w,
                n,
                q,
                qd,
                grav,
                m.armature,
                m.body_com,
                m.body_inertia,
                m.body_mass,
                m.direction,
                m.frame_axis,
                m.frame_qk,
                m.frame_qk2,
                m.frame_rot,
                m.length,
                m.link_limb,
                m.link_root,
                m.root_pos,
            )
        acc, cls = _acc(m, w, n, q, qd, vecN(), grav, timestep[w], 0)
        for i in range(wp.static(N)):
            if i < n:
                C_out[w, i] = C[i]
                acc_out[w, i] = acc[i]
                for j in range(wp.static(i + 1)):
                    M_out[w, i, j] = M[i, j]
                    M_out[w, j, i] = M[i, j]

    funcs = types.SimpleNamespace(
        chol=_chol,
        chol_solve=_chol_solve,
        spd_solve=_spd_solve,
        classify=_classify,
        solve_constraints=_solve_constraints,
        piece=_piece,
        states=_states,
        impedance=_impedance,
        terms=_terms,
        terms_planar=_terms_planar,
        acc=_acc,
    )
    return types.SimpleNamespace(
        funcs=funcs,
        Model=Model,
        step=step,
        kinematics=kinematics,
        inertia=inertia,
        invweight=invweight,
        terms=terms,
        scalar=S,
        vec2=vec2,
        vec3=vec3,
        vec6=vec6,
        mat33=mat33,
        nlink=N,
    )
