"""Joint limits and friction loss: MuJoCo's soft-constraint rows (default ``solref`` and
``solimp``) and the exact solve of the constrained acceleration (``docs/sim.md``).

MuJoCo's primal problem for joint rows (unit Jacobians) minimises, over qacc ``a``,
``0.5 (a - a0)' M (a - a0)`` plus a cost per row: a limit costs ``0.5 D x^2`` while ``x = s a -
aref < 0``, a friction row is Huber-like (``0.5 D x^2`` for ``|D x| < floss``, linear beyond).
The cost is convex and piecewise quadratic; the minimiser of the quadratic piece of an active
set that lies inside that piece is the global optimum. An *active set* is a ``wp.vec3i`` of
bit masks over the rows (bit ``i``: row ``i``): limit active, friction at its ``+floss``
bound, at its ``-floss`` bound.

* :func:`constraint_funcs`: the rows (``impedance``, ``joint_rows``) and the exact line
  search along a Newton step;
* :func:`active_set`: the active set at a given qacc (``states``) and the diagonal and
  right-hand side of its quadratic piece (``piece_terms``);
* :func:`dense_solver` (fixed-base mass matrix) and :func:`arrow_solver` (the legged
  block-arrow matrix): the active set of the exact minimiser, from a warm start.

Differentiable kernels find the active set without a gradient (it is piecewise constant)
and recompute the solution of that set by one differentiable solve, so their gradients are
those of the exact solution.

The six row vectors travel as separate arguments (a Warp function's signature is written out
in its source, and a ``wp.func_grad`` repeats its function's); the two Newton loops
(``dense_solver``, ``arrow_solver``) stay separate because one carries a qacc vector and the
other the block-arrow pair ``(torso, hinges)`` with its own products.
"""

import functools
import types

import warp as wp

from casnet_warp.sim.kernels import linalg
from casnet_warp.sim.kernels.types import K, scalar
from casnet_warp.sim.model_arrays import SOLIMP

# MuJoCo's mjMINVAL, mjMINIMP and mjMAXIMP.
MINVAL = 1.0e-15
MINIMP = 0.0001
MAXIMP = 0.9999

#: Safety cap on the Newton iterations of the constraint solve (MuJoCo's default is 100); the
#: loop ends as soon as the optimality certificate holds.
MAX_NEWTON = 30

# MuJoCo's solimp as getimpedance clamps it, and the friction-loss row's R / invweight0
# (``R = (1 - dmin) / dmin * invweight0``). Constants as Python floats wrapped in S(...) keep
# full float64 precision.
IMP_DMIN = float(min(max(SOLIMP[0], MINIMP), MAXIMP))
IMP_DMAX = float(min(max(SOLIMP[1], MINIMP), MAXIMP))
FR_RSCALE = (1.0 - IMP_DMIN) / IMP_DMIN


@functools.cache
def constraint_funcs(dtype: str, n: int):
    """The joint-constraint rows and line search shared by both builders, for
    constraint vectors of ``n`` slots (cached per (dtype, n)).

    Returns:
        A namespace with ``impedance(dist)`` (MuJoCo's getimpedance for the default solimp),
        ``joint_rows`` (one hinge's limit and friction-loss rows), ``rows(w, nh, q, qd,
        invweight0, frictionloss, limited, range_lo, range_hi, lk, lb, fb)`` (the rows of a
        world's hinges, as both builders assemble them) and ``line_search(dMd, dMr, a, d,
        n, ls, laref, lD, fD, faref, floss)`` (the exact line search of the Newton step
        ``d`` from ``a`` on the piecewise-quadratic cost; vectors of length ``n``, loops
        over the runtime count ``n``).

    The limit rows are ``ls`` (sign; 0: inactive slot), ``laref``, ``lD``; the friction rows
    ``fD`` (0: none), ``faref``, ``floss``. The line search runs only inside the active-set
    search, which has no gradient, so its loops over ``n`` may stay dynamic (the
    differentiable ``impedance`` and ``joint_rows`` have no loops; ``rows`` unrolls its).
    """
    S = scalar(dtype)
    N = int(n)
    vecN = wp.types.vector(N, S)
    IMP_WIDTH = float(SOLIMP[2])
    IMP_MID = float(SOLIMP[3])
    IMP_POW = float(SOLIMP[4])
    IMP_FLAT = SOLIMP[0] == SOLIMP[1] or SOLIMP[2] <= MINVAL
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
            fD = S(1.0) / wp.max(S(MINVAL), S(FR_RSCALE) * iw)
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
                lD = S(1.0) / wp.max(S(MINVAL), (S(1.0) - imp) / imp * iw)
                laref = -lb * s * qd - lk * imp * dist
        return has, ls, laref, lD, fD, faref, floss

    @wp.func
    def _rows(
        w: int,
        nh: int,
        q: vecN,
        qd: vecN,
        invweight0: wp.array2d(dtype=S),
        frictionloss: wp.array2d(dtype=S),
        limited: wp.array2d(dtype=int),
        range_lo: wp.array2d(dtype=S),
        range_hi: wp.array2d(dtype=S),
        lk: S,
        lb: S,
        fb: S,
    ):
        """The rows of world w's leading ``nh`` hinges (:func:`_joint_rows` of each; a hinge
        whose ``dof_invweight0`` is 0, an empty slot, has none), unrolled.

        Returns:
            (1 if any row is present else 0, ls, laref, lD, fD, faref, floss).
        """
        ls = vecN()
        laref = vecN()
        lD = vecN()
        fD = vecN()
        faref = vecN()
        floss = vecN()
        has = wp.int32(0)
        for i in range(wp.static(N)):
            if i < nh:
                iw = invweight0[w, i]
                if iw > S(0.0):
                    rh, rs, rla, rlD, rfD, rfa, rfl = _joint_rows(
                        q[i], qd[i], iw, frictionloss[w, i], limited[w, i],
                        range_lo[w, i], range_hi[w, i], lk, lb, fb,
                    )
                    has = has | rh
                    ls[i] = rs
                    laref[i] = rla
                    lD[i] = rlD
                    fD[i] = rfD
                    faref[i] = rfa
                    floss[i] = rfl
        return has, ls, laref, lD, fD, faref, floss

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
            # The smallest breakpoint of the cost along d beyond alpha (or -1).
            nb = S(-1.0)
            for i in range(n):
                if ls[i] != S(0.0):
                    dl = ls[i] * d[i]
                    if dl != S(0.0):
                        t = -(ls[i] * a[i] - laref[i]) / dl
                        if t > alpha and (nb < S(0.0) or t < nb):
                            nb = t
                if fD[i] > S(0.0) and d[i] != S(0.0):
                    x0 = a[i] - faref[i]
                    rf = floss[i] / fD[i]
                    t1 = (rf - x0) / d[i]
                    t2 = (-rf - x0) / d[i]
                    if t1 > alpha and (nb < S(0.0) or t1 < nb):
                        nb = t1
                    if t2 > alpha and (nb < S(0.0) or t2 < nb):
                        nb = t2
            mid = alpha + S(1.0)
            if nb > S(0.0):
                mid = alpha + S(0.5) * (nb - alpha)
            # The cost's derivative g along d at mid and its slope k (piecewise linear).
            g = dMr + mid * dMd
            k = dMd
            for i in range(n):
                if ls[i] != S(0.0):
                    dl = ls[i] * d[i]
                    x = ls[i] * a[i] - laref[i] + mid * dl
                    if x < S(0.0):
                        g = g + dl * lD[i] * x
                        k = k + dl * dl * lD[i]
                if fD[i] > S(0.0):
                    x = a[i] - faref[i] + mid * d[i]
                    f = fD[i] * x
                    if f >= floss[i]:
                        g = g + d[i] * floss[i]
                    elif f <= -floss[i]:
                        g = g - d[i] * floss[i]
                    else:
                        g = g + d[i] * f
                        k = k + d[i] * d[i] * fD[i]
            root = mid - g / k
            if nb < S(0.0) or root <= nb:
                alpha = wp.max(root, alpha)
                break
            alpha = nb
        return alpha

    return types.SimpleNamespace(
        impedance=_impedance, joint_rows=_joint_rows, rows=_rows, line_search=_line_search
    )


@functools.cache
def active_set(dtype: str, n: int):
    """Active sets of constraint vectors of ``n`` slots (cached per (dtype, n)).

    Returns:
        A namespace with ``states(a, n, ls, laref, fD, faref, floss)`` (the active set at
        qacc ``a``; a runtime loop, no gradient) and ``piece_terms(cls, fs, n, ls, laref, lD,
        fD, faref, floss)`` (``(dq, rhs)``: the piece's minimiser solves ``(M + diag(dq)) a
        = rhs``; unrolled, differentiable).
    """
    S = scalar(dtype)
    N = int(n)
    vecN = wp.types.vector(N, S)

    @wp.func
    def _states(
        a: vecN,
        n: int,
        ls: vecN,
        laref: vecN,
        fD: vecN,
        faref: vecN,
        floss: vecN,
    ) -> wp.vec3i:
        """The active set at qacc = a (limit active, friction at +/- bound)."""
        cl = wp.int32(0)
        cp = wp.int32(0)
        cm = wp.int32(0)
        for i in range(n):
            bit = 1 << i
            if ls[i] != S(0.0):
                if ls[i] * a[i] - laref[i] < S(0.0):
                    cl = cl | bit
            if fD[i] > S(0.0):
                x = a[i] - faref[i]
                rf = floss[i] / fD[i]
                if x >= rf:
                    cp = cp | bit
                elif x <= -rf:
                    cm = cm | bit
        return wp.vec3i(cl, cp, cm)

    @wp.func
    def _piece_terms(
        cls: wp.vec3i,
        fs: vecN,
        n: int,
        ls: vecN,
        laref: vecN,
        lD: vecN,
        fD: vecN,
        faref: vecN,
        floss: vecN,
    ):
        """Diagonal and right-hand side of the quadratic piece of active set ``cls``."""
        cl = cls[0]
        cp = cls[1]
        cm = cls[2]
        dq = vecN()
        rhs = vecN()
        for i in range(wp.static(N)):
            if i < n:
                bit = wp.static(1 << i)
                d = S(0.0)
                r = fs[i]
                if (cl & bit) != 0:
                    d = d + lD[i]
                    r = r + lD[i] * ls[i] * laref[i]
                if fD[i] > S(0.0):
                    if (cp & bit) != 0:
                        r = r - floss[i]
                    elif (cm & bit) != 0:
                        r = r + floss[i]
                    else:
                        d = d + fD[i]
                        r = r + fD[i] * faref[i]
                dq[i] = d
                rhs[i] = r
        return dq, rhs

    return types.SimpleNamespace(states=_states, piece_terms=_piece_terms)


@functools.cache
def dense_solver(dtype: str, n: int):
    """The constraint solve with a dense mass matrix of ``n x n`` slots (cached per (dtype,
    n)).

    Returns:
        A namespace with ``piece(M, fs, n, cls, ...)`` (the minimiser of the piece ``cls``,
        differentiable), ``solve_constraints(M, fs, n, guess, ...)`` (``(active set,
        qacc)``) and ``classify`` (its active set alone, without gradient).
    """
    S = scalar(dtype)
    N = int(n)
    vecN = wp.types.vector(N, S)
    matNN = wp.types.matrix((N, N), S)
    _la = linalg.dense(dtype, N)
    _as = active_set(dtype, N)
    _cf = constraint_funcs(dtype, N)

    @wp.func
    def _piece(
        M: matNN,
        fs: vecN,
        n: int,
        cls: wp.vec3i,
        ls: vecN,
        laref: vecN,
        lD: vecN,
        fD: vecN,
        faref: vecN,
        floss: vecN,
    ) -> vecN:
        """Minimiser of the constraint problem's quadratic piece selected by ``cls``."""
        dq, rhs = _as.piece_terms(cls, fs, n, ls, laref, lD, fD, faref, floss)
        return _la.spd_solve(M, dq, rhs, n)

    @wp.func
    def _solve_constraints(
        M: matNN,
        fs: vecN,
        n: int,
        guess: wp.vec3i,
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
            (active set, qacc: the minimiser).
        """
        cls = guess
        b = _piece(M, fs, n, cls, ls, laref, lD, fD, faref, floss)
        a = b
        for _it in range(MAX_NEWTON):
            cb = _as.states(b, n, ls, laref, fD, faref, floss)
            if cb[0] == cls[0] and cb[1] == cls[1] and cb[2] == cls[2]:
                return cls, b
            if _it > 0:
                # Newton step from a (whose active set is cls) to b, the minimiser of its
                # piece, then the exact line search along it.
                d = b - a
                Md = _la.sym_mul(M, d, n)
                dMd = wp.dot(d, Md)
                # d' M (a - a0) = (M d)' a - d' fs since M a0 = fs.
                dMr = wp.dot(Md, a) - wp.dot(d, fs)
                if dMd <= S(0.0):
                    return cb, b
                alpha = _cf.line_search(dMd, dMr, a, d, n, ls, laref, lD, fD, faref, floss)
                a = a + alpha * d
            else:
                # The guess failed: start Newton's method at its piece's minimiser.
                a = b
            cls = _as.states(a, n, ls, laref, fD, faref, floss)
            b = _piece(M, fs, n, cls, ls, laref, lD, fD, faref, floss)
        return cls, b

    @wp.func
    def _classify(
        M: matNN,
        fs: vecN,
        n: int,
        guess: wp.vec3i,
        ls: vecN,
        laref: vecN,
        lD: vecN,
        fD: vecN,
        faref: vecN,
        floss: vecN,
    ) -> wp.vec3i:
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
        guess: wp.vec3i,
        ls: vecN,
        laref: vecN,
        lD: vecN,
        fD: vecN,
        faref: vecN,
        floss: vecN,
        adj_ret: wp.vec3i,
    ):
        # The active set is piecewise constant: no gradient.
        pass

    return types.SimpleNamespace(
        piece=_piece, solve_constraints=_solve_constraints, classify=_classify
    )


@functools.cache
def arrow_solver(dtype: str, nleg: int):
    """The constraint solve with the block-arrow mass matrix of ``nleg`` legs of ``K`` slots
    (:func:`casnet_warp.sim.kernels.linalg.arrow`; cached per (dtype, nleg)).

    Returns:
        A namespace with ``active(leg_n, w, M00, M0h, Mhh, f0, fh, guess, ...)``: the active
        set of the exact minimiser, without gradient.
    """
    S = scalar(dtype)
    NS = int(nleg) * K
    vec6 = wp.types.vector(6, S)
    mat66 = wp.types.matrix((6, 6), S)
    vecS = wp.types.vector(NS, S)
    matS3 = wp.types.matrix((NS, 3), S)
    matS6 = wp.types.matrix((NS, 6), S)
    _arrow = linalg.arrow(dtype, nleg)
    _as = active_set(dtype, NS)
    _cf = constraint_funcs(dtype, NS)

    @wp.func
    def _active(
        leg_n: wp.array2d(dtype=int), w: int, M00: mat66, M0h: matS6, Mhh: matS3, f0: vec6,
        fh: vecS, g: wp.vec3i, ls: vecS, laref: vecS, lD: vecS, fD: vecS, faref: vecS,
        floss: vecS,
    ) -> wp.vec3i:
        """The active set of the joint-constraint problem, solved exactly as
        ``dense_solver``'s ``solve_constraints`` does (the guess's piece minimiser if it is
        certified, else Newton's method with an exact line search along the
        piecewise-quadratic cost until the certificate holds)."""
        cls = g
        dq, rhs = _as.piece_terms(cls, fh, NS, ls, laref, lD, fD, faref, floss)
        b0, bh = _arrow.solve(leg_n, w, M00, M0h, Mhh, f0, rhs, dq)
        a0 = b0
        ah = bh
        for _it in range(MAX_NEWTON):
            cb = _as.states(bh, NS, ls, laref, fD, faref, floss)
            if cb[0] == cls[0] and cb[1] == cls[1] and cb[2] == cls[2]:
                break
            if _it > 0:
                d0 = b0 - a0
                dh = bh - ah
                m0, mh = _arrow.mmul(M00, M0h, Mhh, d0, dh)
                dMd = wp.dot(d0, m0) + wp.dot(dh, mh)
                dMr = wp.dot(m0, a0) + wp.dot(mh, ah) - wp.dot(d0, f0) - wp.dot(dh, fh)
                if dMd <= S(0.0):
                    cls = cb
                    break
                alpha = _cf.line_search(dMd, dMr, ah, dh, NS, ls, laref, lD, fD, faref, floss)
                a0 = a0 + alpha * d0
                ah = ah + alpha * dh
            else:
                a0 = b0
                ah = bh
            cls = _as.states(ah, NS, ls, laref, fD, faref, floss)
            dq, rhs = _as.piece_terms(cls, fh, NS, ls, laref, lD, fD, faref, floss)
            b0, bh = _arrow.solve(leg_n, w, M00, M0h, Mhh, f0, rhs, dq)
        return cls

    @wp.func_grad(_active)
    def _adj_active(
        leg_n: wp.array2d(dtype=int), w: int, M00: mat66, M0h: matS6, Mhh: matS3, f0: vec6,
        fh: vecS, g: wp.vec3i, ls: vecS, laref: vecS, lD: vecS, fD: vecS, faref: vecS,
        floss: vecS, adj_ret: wp.vec3i,
    ):
        # The active set is piecewise constant: no gradient.
        pass

    return types.SimpleNamespace(active=_active)
