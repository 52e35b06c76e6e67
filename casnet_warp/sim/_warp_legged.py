"""Warp kernels for floating-base legged robots with smooth ground contact (private; see
``warp_legged.py`` and the "Floating base and ground contact" section of ``docs/sim.md``).

One thread per world. A world is a torso on MuJoCo's free joint plus up to ``nleg`` legs of
up to ``K = 3`` hinge links each; internally every hinge lives in a *slot* ``l * K + k``
(leg ``l``, link ``k``) and the model maps slots to MuJoCo's dof order (``slot_dof``). Every
loop over legs and links is unrolled at code generation (``wp.static``) and guarded by the
world's own leg sizes, as in ``_warp_kernels.py`` (Warp does not differentiate loop-carried
variables of runtime loops).

Dynamics (world coordinates, spatial vectors ``(angular, linear)`` about the world origin):

* free joint in MuJoCo's convention: qpos ``(x, y, z, qw, qx, qy, qz)`` of the torso frame,
  qvel ``(v, w)`` with ``v`` the linear velocity of the torso origin in the world frame and
  ``w`` the angular velocity in the torso frame; its motion subspace columns are
  ``(0, e_j)`` and ``(R e_j, p x R e_j)``, and its velocity-product acceleration
  ``(0, v x R w)``;
* bias forces by recursive Newton-Euler with the world accelerating at ``-g``, the contact
  wrenches entering as external forces; mass matrix by composite rigid bodies; armature on
  the hinge diagonal;
* ``qacc`` by block elimination of the arrow-shaped mass matrix (legs couple only through
  the torso): a 3x3 inverse per leg, then a 6x6 Cholesky on the torso's Schur complement;
* joint limits and friction loss: MuJoCo's soft-constraint rows (as ``_warp_kernels``),
  minimised exactly over the active set (a primal active-set iteration, see
  :func:`build`); the contact forces are smooth forces inside ``qfrc_smooth``;
* ground contact: each capsule end sphere and the torso sphere against the plane ``z = 0``,
  a smooth spring-damper normal force and smooth Coulomb friction (docs/sim.md);
* MuJoCo's RK4 (``mj_RungeKutta``, quaternions integrated with ``mju_quatIntegrate``).
"""

import functools
import types

import warp as wp

from casnet_warp.sim._warp_kernels import (
    _IMP_DMAX,
    _MAX_NEWTON,
    _fp_restore,
    _ftz_on,
    _scalar,
    constraint_funcs,
)

#: Links per leg the kernels are built for (coxa, femur, tibia).
K = 3


@functools.cache
def model_struct(dtype: str, nleg: int):
    """The Warp struct of per-world legged model arrays (cached)."""
    S = _scalar(dtype)
    vec3 = wp.types.vector(3, S)
    mat33 = wp.types.matrix((3, 3), S)

    @wp.struct
    class LeggedModel:
        nh: wp.array(dtype=int)
        leg_n: wp.array2d(dtype=int)
        slot_dof: wp.array2d(dtype=int)
        frame_pos: wp.array2d(dtype=vec3)
        frame_rot: wp.array2d(dtype=mat33)
        frame_qk: wp.array2d(dtype=mat33)
        frame_qk2: wp.array2d(dtype=mat33)
        frame_axis: wp.array2d(dtype=vec3)
        seg: wp.array2d(dtype=vec3)
        radius: wp.array2d(dtype=S)
        body_mass: wp.array2d(dtype=S)
        body_com: wp.array2d(dtype=vec3)
        body_inertia: wp.array2d(dtype=mat33)
        armature: wp.array2d(dtype=S)
        frictionloss: wp.array2d(dtype=S)
        limited: wp.array2d(dtype=int)
        range_lo: wp.array2d(dtype=S)
        range_hi: wp.array2d(dtype=S)
        act_index: wp.array2d(dtype=int)
        ctrl_lo: wp.array2d(dtype=S)
        ctrl_hi: wp.array2d(dtype=S)
        invweight0: wp.array2d(dtype=S)
        c_mass: wp.array2d(dtype=S)
        damping: wp.array2d(dtype=S)
        gear: wp.array2d(dtype=S)
        torso_mass: wp.array(dtype=S)
        torso_com: wp.array(dtype=vec3)
        torso_inertia: wp.array(dtype=mat33)
        torso_radius: wp.array(dtype=S)
        torso_c_mass: wp.array(dtype=S)
        site_slot: wp.array2d(dtype=int)
        site_offset: wp.array2d(dtype=vec3)
        timestep: wp.array(dtype=S)
        gravity: wp.array(dtype=vec3)
        lim_k: wp.array(dtype=S)
        lim_b: wp.array(dtype=S)
        fr_b: wp.array(dtype=S)
        c_k: wp.array(dtype=S)
        c_b: wp.array(dtype=S)
        c_mu: wp.array(dtype=S)
        c_soft: wp.array(dtype=S)
        c_enable: wp.array(dtype=int)

    return LeggedModel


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
    exactly as in ``_warp_kernels`` (warm-started active set, certificate, Newton with an
    exact line search). Differentiable kernels recompute the solution of the final active
    set by one differentiable solve (the set itself has no gradient).
    """
    S = _scalar(dtype)
    NL = int(nleg)
    NS = NL * K
    NQ = 7 + NS
    NV = 6 + NS
    MODULE = f"casnet_warp_legged_{dtype}_l{NL}_{'bwd' if backward else 'fwd'}"

    vec3 = wp.types.vector(3, S)
    vec6 = wp.types.vector(6, S)
    mat33 = wp.types.matrix((3, 3), S)
    mat66 = wp.types.matrix((6, 6), S)
    mat36 = wp.types.matrix((3, 6), S)
    mat63 = wp.types.matrix((6, 3), S)
    vecS = wp.types.vector(NS, S)
    vecQ = wp.types.vector(NQ, S)
    vecV = wp.types.vector(NV, S)
    matS3 = wp.types.matrix((NS, 3), S)
    matS6 = wp.types.matrix((NS, 6), S)

    # MuJoCo's D / m of a deep contact row: imp / (1 - imp) at imp = dmax.
    FR_STIFF = _IMP_DMAX / (1.0 - _IMP_DMAX)

    Model = model_struct(dtype, NL)
    # The impedance and the exact line search of the constraint solve, as the fixed-base
    # kernels use them (their loops run over NS at run time: the solve has no gradient).
    _cf = constraint_funcs(dtype, NS)
    _joint_rows = _cf.joint_rows
    _line_search = _cf.line_search
    # Loops over the slots (18 for hexapods) and the state (25) must be unrolled like the
    # others: Warp's default limit (16) would leave them dynamic, and the adjoint of a dynamic
    # loop does not replay its loop-carried variables (the gradients would be wrong).
    # (The solver's iteration loops and the shared line search's loops over the slots,
    # runtime counts, stay dynamic: the active set has no gradient.)
    wp.set_module_options({"max_unroll": NQ + 1}, module=MODULE)

    # ------------------------------------------------------------------ small helpers
    @wp.func
    def _quat_mat(qw: S, qx: S, qy: S, qz: S) -> mat33:
        n = wp.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        w = qw / n
        x = qx / n
        y = qy / n
        z = qz / n
        one = S(1.0)
        two = S(2.0)
        return mat33(
            one - two * (y * y + z * z), two * (x * y - w * z), two * (x * z + w * y),
            two * (x * y + w * z), one - two * (x * x + z * z), two * (y * z - w * x),
            two * (x * z - w * y), two * (y * z + w * x), one - two * (x * x + y * y),
        )

    @wp.func
    def _local_rot(Q: mat33, QK: mat33, QK2: mat33, angle: S) -> mat33:
        return Q + wp.sin(angle) * QK + (S(1.0) - wp.cos(angle)) * QK2

    @wp.func
    def _softplus(x: S, s: S) -> S:
        """s log(1 + exp(x / s)), evaluated without overflow."""
        return wp.max(x, S(0.0)) + s * wp.log(S(1.0) + wp.exp(-wp.abs(x) / s))

    @wp.func
    def _sigmoid(x: S) -> S:
        e = wp.exp(-wp.abs(x))
        out = S(1.0) / (S(1.0) + e)
        if x < S(0.0):
            out = e / (S(1.0) + e)
        return out

    @wp.func
    def _root_t(R0: mat33, p0: vec3, fa: vec3, fl: vec3) -> vec6:
        """S_root' f: the free joint's generalised force of a wrench about the origin
        (force in the world, torque about the torso origin in the torso frame)."""
        t = wp.transpose(R0) @ (fa - wp.cross(p0, fl))
        return vec6(fl[0], fl[1], fl[2], t[0], t[1], t[2])

    @wp.func
    def _contact(c: vec3, r: S, vw: vec3, vv: vec3, mc: S, kc: S, bc: S, mu: S, soft: S):
        """Smooth contact of a sphere (centre c, radius r) on the body moving with the
        spatial velocity (vw, vv) against the plane z = 0.

        Returns:
            (pos, normal force fn, friction weight W, tangential velocity (vx, vy)): the
            contact point, the explicit normal force and the weight of the implicit friction
            force ``f_t = -W (b v_t + J_t qacc)`` (docs/sim.md).
        """
        dist = c[2] - r
        pos = vec3(c[0], c[1], S(0.5) * dist)
        vel = vv + wp.cross(vw, pos)
        pen = _softplus(-dist, soft)
        gate = _sigmoid(-dist / soft)
        acc = _softplus(kc * pen - bc * vel[2], kc * soft)
        fn = mc * gate * acc
        w0 = mc * S(FR_STIFF)
        vx = vel[0]
        vy = vel[1]
        mf = mu * fn
        tiny = w0 * bc * S(1.0e-6)
        u = w0 * bc
        sat = mf / wp.sqrt(mf * mf + u * u * (vx * vx + vy * vy) + tiny * tiny)
        return pos, fn, w0 * sat, vx, vy

    @wp.func
    def _root_rows(R0: mat33, p0: vec3, pos: vec3):
        """x and y rows of the free joint's Jacobian of the point pos (velocity of the point
        per unit qvel): ``e_j`` for the linear, ``R e_j x (pos - p0)`` for the angular dofs."""
        d = pos - p0
        jx = vec6()
        jy = vec6()
        jx[0] = S(1.0)
        jy[1] = S(1.0)
        for j in range(wp.static(3)):
            u = wp.cross(vec3(R0[0, j], R0[1, j], R0[2, j]), d)
            jx[3 + j] = u[0]
            jy[3 + j] = u[1]
        return jx, jy

    @wp.func
    def _contact_terms(
        ctr: vec3, r: S, vw: vec3, vv: vec3, mc: S, kc: S, bc: S, mu: S, soft: S, R0: mat33,
        p0: vec3, LA: mat33, LL: mat33,
    ):
        """One contact sphere on a body whose chain has the hinge columns (LA, LL) (rows:
        angular and linear parts, zero rows for the dofs not in the chain): the normal
        force's wrench (torque about the origin, force), and the implicit friction's
        additions to the mass matrix (root-root, root-hinge, hinge-hinge) and to the force
        (root, hinges), ``J' W J`` and ``-W b J' v_t``."""
        pos, fn, W, vx, vy = _contact(ctr, r, vw, vv, mc, kc, bc, mu, soft)
        fz = vec3(S(0.0), S(0.0), fn)
        jrx, jry = _root_rows(R0, p0, pos)
        jx = vec3()
        jy = vec3()
        for j in range(wp.static(K)):
            uj = LL[j] + wp.cross(LA[j], pos)
            jx[j] = uj[0]
            jy[j] = uj[1]
        wb = W * bc
        return (
            wp.cross(pos, fz),
            fz,
            W * (wp.outer(jrx, jrx) + wp.outer(jry, jry)),
            W * (wp.outer(jrx, jx) + wp.outer(jry, jy)),
            W * (wp.outer(jx, jx) + wp.outer(jy, jy)),
            -wb * (jrx * vx + jry * vy),
            -wb * (jx * vx + jy * vy),
        )

    @wp.func
    def _leg(
        m: Model, w: int, l: int, nl: int, x: vecQ, v: vecV, tau: vecS, R0: mat33, p0: vec3,
        V0w: vec3, V0v: vec3, A0w: vec3, A0v: vec3, contact: int,
    ):
        """Recursive Newton-Euler and composite inertias of leg l (nl links) on the torso.

        Returns:
            (subtree wrench (angular, linear) about the origin, composite mass, first moment
            and rotational inertia about the origin of the whole leg; the leg's hinge block
            (rows k: M[k, j] for j <= k, armature and implicit friction included), its
            torso coupling rows ``S_root' Ic_k S_k`` (3, 6), its smooth forces (3,), and the
            implicit friction's additions to the torso block (6, 6) and force (6,)).
        """
        armature = m.armature
        body_com = m.body_com
        body_inertia = m.body_inertia
        body_mass = m.body_mass
        c_mass = m.c_mass
        damping = m.damping
        frame_axis = m.frame_axis
        frame_pos = m.frame_pos
        frame_qk = m.frame_qk
        frame_qk2 = m.frame_qk2
        frame_rot = m.frame_rot
        radius = m.radius
        seg = m.seg
        slot_dof = m.slot_dof
        kc = m.c_k[w]
        bc = m.c_b[w]
        mu = m.c_mu[w]
        soft = m.c_soft[w]
        eye = wp.identity(n=3, dtype=S)
        R = R0
        p = p0
        vw = V0w
        vv = V0v
        aw = A0w
        av = A0v
        LA = mat33()
        LL = mat33()
        FA = mat33()
        FL = mat33()
        CM = vec3()
        CH = mat33()
        CX = mat33()
        CY = mat33()
        CZ = mat33()
        Cl = mat33()
        Cr = mat63()
        C00 = mat66()
        g0 = vec6()
        gl = vec3()
        base = l * K
        for k in range(wp.static(K)):
            if k < nl:
                s = base + k
                Lr = _local_rot(frame_rot[w, s], frame_qk[w, s], frame_qk2[w, s], x[7 + s])
                p = p + R @ frame_pos[w, s]
                ax = R @ frame_axis[w, s]
                R = R @ Lr
                sl = wp.cross(p, ax)
                LA[k] = ax
                LL[k] = sl
                qd = v[6 + s]
                ua = ax * qd
                ul = sl * qd
                vw = vw + ua
                vv = vv + ul
                aw = aw + wp.cross(vw, ua)
                av = av + wp.cross(vw, ul) + wp.cross(vv, ua)
                mass = body_mass[w, s]
                c = p + R @ body_com[w, s]
                h = mass * c
                Io = R @ body_inertia[w, s] @ wp.transpose(R) + mass * (
                    wp.dot(c, c) * eye - wp.outer(c, c)
                )
                iva = Io @ vw + wp.cross(h, vv)
                ivl = mass * vv - wp.cross(h, vw)
                fa = Io @ aw + wp.cross(h, av) + wp.cross(vw, iva) + wp.cross(vv, ivl)
                fl = mass * av - wp.cross(h, aw) + wp.cross(vw, ivl)
                if contact == 1:
                    r = radius[w, s]
                    mc = c_mass[w, s]
                    ta, tl, d00, dr, dl, dg0, dgl = _contact_terms(
                        p, r, vw, vv, mc, kc, bc, mu, soft, R0, p0, LA, LL
                    )
                    tb, tbl, e00, er, el, eg0, egl = _contact_terms(
                        p + R @ seg[w, s], r, vw, vv, mc, kc, bc, mu, soft, R0, p0, LA, LL
                    )
                    fa = fa - ta - tb
                    fl = fl - tl - tbl
                    C00 = C00 + d00 + e00
                    Cr = Cr + dr + er
                    Cl = Cl + dl + el
                    g0 = g0 + dg0 + eg0
                    gl = gl + dgl + egl
                FA[k] = fa
                FL[k] = fl
                CM[k] = mass
                CH[k] = h
                CX[k] = Io[0]
                CY[k] = Io[1]
                CZ[k] = Io[2]
        tfa = vec3()
        tfl = vec3()
        tm = S(0.0)
        th = vec3()
        tI = mat33()
        MH = mat33()
        U = mat36()
        f3 = vec3()
        for kk in range(wp.static(K)):
            k = wp.static(K - 1 - kk)
            if k < nl:
                s = base + k
                tfa = tfa + FA[k]
                tfl = tfl + FL[k]
                tm = tm + CM[k]
                th = th + CH[k]
                tI = tI + wp.matrix_from_rows(CX[k], CY[k], CZ[k])
                sa = LA[k]
                sl = LL[k]
                d = slot_dof[w, s]
                f3[k] = gl[k] + tau[s] - damping[w, d] * v[6 + s] - (
                    wp.dot(sa, tfa) + wp.dot(sl, tfl)
                )
                fa = tI @ sa + wp.cross(th, sl)
                fl = tm * sl - wp.cross(th, sa)
                row = vec3()
                for j in range(wp.static(K)):
                    if wp.static(j < k):
                        row[j] = wp.dot(LA[j], fa) + wp.dot(LL[j], fl) + Cl[k, j]
                    elif wp.static(j == k):
                        row[j] = wp.dot(sa, fa) + wp.dot(sl, fl) + armature[w, s] + Cl[k, k]
                MH[k] = row
                crk = vec6()
                for i in range(wp.static(6)):
                    crk[i] = Cr[i, k]
                U[k] = _root_t(R0, p0, fa, fl) + crk
        return tfa, tfl, tm, th, tI, MH, U, f3, C00, g0

    @wp.func
    def _dyn(m: Model, w: int, x: vecQ, v: vecV, tau: vecS, contact: int):
        """Mass matrix blocks and smooth forces of world w at (x, v) (slot order).

        Returns:
            (M00 (6, 6), M0h (NS, 6) rows ``S_root' Ic_s S_s``, Mhh (NS, 3) row s holds
            ``M[s, l K + j]`` for j <= k (armature included), f0 (6,) and fh (NS,):
            ``qfrc_smooth = tau - damping qd - C + J' f_contact``).
        """
        kc = m.c_k[w]
        bc = m.c_b[w]
        mu = m.c_mu[w]
        soft = m.c_soft[w]
        grav = m.gravity[w]
        eye = wp.identity(n=3, dtype=S)

        p0 = vec3(x[0], x[1], x[2])
        R0 = _quat_mat(x[3], x[4], x[5], x[6])
        vp = vec3(v[0], v[1], v[2])
        om = R0 @ vec3(v[3], v[4], v[5])
        V0w = om
        V0v = vp + wp.cross(p0, om)
        A0w = vec3()
        A0v = wp.cross(vp, om) - grav
        m0 = m.torso_mass[w]
        c0 = p0 + R0 @ m.torso_com[w]
        h0 = m0 * c0
        I0 = R0 @ m.torso_inertia[w] @ wp.transpose(R0) + m0 * (
            wp.dot(c0, c0) * eye - wp.outer(c0, c0)
        )
        iva = I0 @ V0w + wp.cross(h0, V0v)
        ivl = m0 * V0v - wp.cross(h0, V0w)
        F0a = I0 @ A0w + wp.cross(h0, A0v) + wp.cross(V0w, iva) + wp.cross(V0v, ivl)
        F0l = m0 * A0v - wp.cross(h0, A0w) + wp.cross(V0w, ivl)
        C00 = mat66()
        g0 = vec6()
        if contact == 1:
            ta, tl, C00, dr, dl, g0, dgl = _contact_terms(
                p0, m.torso_radius[w], V0w, V0v, m.torso_c_mass[w], kc, bc, mu, soft, R0, p0,
                mat33(), mat33(),
            )
            F0a = F0a - ta
            F0l = F0l - tl
        CM0 = m0
        CH0 = h0
        CI0 = I0

        M0h = matS6()
        Mhh = matS3()
        fh = vecS()
        for l in range(wp.static(NL)):
            nl = m.leg_n[w, l]
            if nl > 0:
                tfa, tfl, tm, th, tI, MH, U, f3, d00, dg0 = _leg(
                    m, w, l, nl, x, v, tau, R0, p0, V0w, V0v, A0w, A0v, contact
                )
                for k in range(wp.static(K)):
                    s = wp.static(l * K + k)
                    Mhh[s] = MH[k]
                    M0h[s] = U[k]
                    fh[s] = f3[k]
                F0a = F0a + tfa
                F0l = F0l + tfl
                CM0 = CM0 + tm
                CH0 = CH0 + th
                CI0 = CI0 + tI
                C00 = C00 + d00
                g0 = g0 + dg0
        f0 = g0 - _root_t(R0, p0, F0a, F0l)
        M00 = mat66()
        for j in range(wp.static(6)):
            mw = vec3()
            mv = vec3()
            if wp.static(j < 3):
                mv[j] = S(1.0)
            else:
                mw = vec3(R0[0, j - 3], R0[1, j - 3], R0[2, j - 3])
                mv = wp.cross(p0, mw)
            fa = CI0 @ mw + wp.cross(CH0, mv)
            fl = CM0 * mv - wp.cross(CH0, mw)
            col = _root_t(R0, p0, fa, fl)
            for i in range(wp.static(6)):
                M00[i, j] = col[i] + C00[i, j]
        return M00, M0h, Mhh, f0, fh

    @wp.func
    def _chol6_solve(A: mat66, b: vec6) -> vec6:
        L = mat66()
        invd = vec6()
        for i in range(wp.static(6)):
            for j in range(wp.static(i + 1)):
                s = A[i, j]
                for k in range(wp.static(j)):
                    s = s - L[i, k] * L[j, k]
                if wp.static(i == j):
                    invd[i] = S(1.0) / wp.sqrt(s)
                else:
                    L[i, j] = s * invd[j]
        y = vec6()
        for i in range(wp.static(6)):
            s = b[i]
            for k in range(wp.static(i)):
                s = s - L[i, k] * y[k]
            y[i] = s * invd[i]
        out = vec6()
        for ii in range(wp.static(6)):
            i = wp.static(5 - ii)
            s = y[i]
            for k in range(wp.static(i + 1), 6):
                s = s - L[k, i] * out[k]
            out[i] = s * invd[i]
        return out

    @wp.func
    def _solve(
        m: Model, w: int, M00: mat66, M0h: matS6, Mhh: matS3, f0: vec6, fh: vecS, dq: vecS
    ):
        """qacc = (M + diag(0, dq))^-1 f by block elimination of the legs; (a0 (6,), ah)."""
        leg_n = m.leg_n
        Z = matS6()
        y = vecS()
        Sc = M00
        r0 = f0
        for l in range(wp.static(NL)):
            nl = leg_n[w, l]
            if nl > 0:
                s0 = wp.static(l * K)
                A = mat33()
                U = mat36()
                b = vec3()
                for k in range(wp.static(K)):
                    s = wp.static(l * K + k)
                    if k < nl:
                        row = Mhh[s]
                        for j in range(wp.static(k)):
                            A[k, j] = row[j]
                            A[j, k] = row[j]
                        A[k, k] = row[k] + dq[s]
                        U[k] = M0h[s]
                        b[k] = fh[s]
                    else:
                        A[k, k] = S(1.0)
                Ai = wp.inverse(A)
                Zl = Ai @ U
                yl = Ai @ b
                Sc = Sc - wp.transpose(U) @ Zl
                r0 = r0 - wp.transpose(U) @ yl
                for k in range(wp.static(K)):
                    Z[wp.static(s0 + k)] = Zl[k]
                    y[wp.static(s0 + k)] = yl[k]
        a0 = _chol6_solve(Sc, r0)
        ah = vecS()
        for s in range(wp.static(NS)):
            ah[s] = y[s] - wp.dot(Z[s], a0)
        return a0, ah

    @wp.func
    def _piece_terms(
        cl: int, cp: int, cm: int, fh: vecS, ls: vecS, laref: vecS, lD: vecS, fD: vecS,
        faref: vecS, floss: vecS,
    ):
        """Diagonal and right-hand side of the quadratic piece of active set (cl, cp, cm)."""
        dq = vecS()
        rhs = vecS()
        for s in range(wp.static(NS)):
            d = S(0.0)
            r = fh[s]
            bit = 1 << s
            if (cl & bit) != 0:
                d = d + lD[s]
                r = r + lD[s] * ls[s] * laref[s]
            if fD[s] > S(0.0):
                if (cp & bit) != 0:
                    r = r - floss[s]
                elif (cm & bit) != 0:
                    r = r + floss[s]
                else:
                    d = d + fD[s]
                    r = r + fD[s] * faref[s]
            dq[s] = d
            rhs[s] = r
        return dq, rhs

    @wp.func
    def _states(a: vecS, ls: vecS, laref: vecS, fD: vecS, faref: vecS, floss: vecS):
        cl = wp.int32(0)
        cp = wp.int32(0)
        cm = wp.int32(0)
        for s in range(wp.static(NS)):
            bit = 1 << s
            if ls[s] != S(0.0):
                if ls[s] * a[s] - laref[s] < S(0.0):
                    cl = cl | bit
            if fD[s] > S(0.0):
                xx = a[s] - faref[s]
                rf = floss[s] / fD[s]
                if xx >= rf:
                    cp = cp | bit
                elif xx <= -rf:
                    cm = cm | bit
        return cl, cp, cm

    @wp.func
    def _mmul(M00: mat66, M0h: matS6, Mhh: matS3, d0: vec6, dh: vecS):
        """M d for the block-arrow mass matrix (its torso and hinge parts)."""
        r0 = M00 @ d0
        rh = vecS()
        for s in range(wp.static(NS)):
            r0 = r0 + M0h[s] * dh[s]
            k = wp.static(s % K)
            acc = wp.dot(M0h[s], d0)
            for j in range(wp.static(K)):
                sj = wp.static(s - k + j)
                if wp.static(j <= k):
                    acc = acc + Mhh[s][j] * dh[sj]
                else:
                    acc = acc + Mhh[sj][k] * dh[sj]
            rh[s] = acc
        return r0, rh

    @wp.func
    def _active(
        m: Model, w: int, M00: mat66, M0h: matS6, Mhh: matS3, f0: vec6, fh: vecS,
        g: wp.vec3i, ls: vecS, laref: vecS, lD: vecS, fD: vecS, faref: vecS, floss: vecS,
    ) -> wp.vec3i:
        """The active set of the joint-constraint problem, solved exactly as
        ``_warp_kernels._solve_constraints`` does (the guess's piece minimiser if it is
        certified, else Newton's method with an exact line search along the
        piecewise-quadratic cost until the certificate holds)."""
        cl = g[0]
        cp = g[1]
        cm = g[2]
        dq, rhs = _piece_terms(cl, cp, cm, fh, ls, laref, lD, fD, faref, floss)
        b0, bh = _solve(m, w, M00, M0h, Mhh, f0, rhs, dq)
        a0 = b0
        ah = bh
        for _it in range(_MAX_NEWTON):
            nl, np_, nm = _states(bh, ls, laref, fD, faref, floss)
            if nl == cl and np_ == cp and nm == cm:
                break
            if _it > 0:
                d0 = b0 - a0
                dh = bh - ah
                m0, mh = _mmul(M00, M0h, Mhh, d0, dh)
                dMd = wp.dot(d0, m0) + wp.dot(dh, mh)
                dMr = wp.dot(m0, a0) + wp.dot(mh, ah) - wp.dot(d0, f0) - wp.dot(dh, fh)
                if dMd <= S(0.0):
                    cl = nl
                    cp = np_
                    cm = nm
                    break
                alpha = _line_search(dMd, dMr, ah, dh, NS, ls, laref, lD, fD, faref, floss)
                a0 = a0 + alpha * d0
                ah = ah + alpha * dh
            else:
                a0 = b0
                ah = bh
            cl, cp, cm = _states(ah, ls, laref, fD, faref, floss)
            dq, rhs = _piece_terms(cl, cp, cm, fh, ls, laref, lD, fD, faref, floss)
            b0, bh = _solve(m, w, M00, M0h, Mhh, f0, rhs, dq)
        return wp.vec3i(cl, cp, cm)

    @wp.func_grad(_active)
    def _adj_active(
        m: Model, w: int, M00: mat66, M0h: matS6, Mhh: matS3, f0: vec6, fh: vecS,
        g: wp.vec3i, ls: vecS, laref: vecS, lD: vecS, fD: vecS, faref: vecS, floss: vecS,
        adj_ret: wp.vec3i,
    ):
        # The active set is piecewise constant: no gradient.
        pass

    @wp.func
    def _acc(m: Model, w: int, x: vecQ, v: vecV, tau: vecS, guess: wp.vec3i):
        """qacc (a0 (6,), ah (NS,)) and the active set of the joint constraints."""
        M00, M0h, Mhh, f0, fh = _dyn(m, w, x, v, tau, m.c_enable[w])
        frictionloss = m.frictionloss
        invweight0 = m.invweight0
        limited = m.limited
        range_hi = m.range_hi
        range_lo = m.range_lo
        lk = m.lim_k[w]
        lb = m.lim_b[w]
        fb = m.fr_b[w]
        ls = vecS()
        laref = vecS()
        lD = vecS()
        fD = vecS()
        faref = vecS()
        floss = vecS()
        has = wp.int32(0)
        for s in range(wp.static(NS)):
            iw = invweight0[w, s]
            if iw > S(0.0):
                rh, rs, rla, rlD, rfD, rfa, rfl = _joint_rows(
                    x[7 + s], v[6 + s], iw, frictionloss[w, s], limited[w, s],
                    range_lo[w, s], range_hi[w, s], lk, lb, fb,
                )
                has = has | rh
                ls[s] = rs
                laref[s] = rla
                lD[s] = rlD
                fD[s] = rfD
                faref[s] = rfa
                floss[s] = rfl
        cls = wp.vec3i(0, 0, 0)
        if has == 1:
            cls = _active(m, w, M00, M0h, Mhh, f0, fh, guess, ls, laref, lD, fD, faref, floss)
        dq, rhs = _piece_terms(cls[0], cls[1], cls[2], fh, ls, laref, lD, fD, faref, floss)
        a0, ah = _solve(m, w, M00, M0h, Mhh, f0, rhs, dq)
        return a0, ah, cls

    @wp.func
    def _integrate(x: vecQ, v: vecV, h: S):
        """MuJoCo's mj_integratePos of (x, v) over h (position, quaternion, hinges)."""
        out = vecQ()
        out[0] = x[0] + h * v[0]
        out[1] = x[1] + h * v[1]
        out[2] = x[2] + h * v[2]
        wx = v[3]
        wy = v[4]
        wz = v[5]
        # Rotation by the half angle |w| h / 2. Near |w| = 0 a Taylor series replaces sin/cos
        # and the norm: the derivative of sqrt at 0 is infinite, and its product with the zero
        # derivative of sin(half) / |w| would put 0 * inf = NaN on the tape (a robot at rest).
        # Below the threshold the series' next term is < 1e-30 relative: the same numbers.
        nw2 = wx * wx + wy * wy + wz * wz
        half2 = S(0.25) * h * h * nw2
        sc = S(0.5) * h * (S(1.0) - half2 / S(6.0) + half2 * half2 / S(120.0))
        rw = S(1.0) - half2 / S(2.0) + half2 * half2 / S(24.0)
        if half2 > S(1.0e-10):
            nw = wp.sqrt(nw2)
            half = S(0.5) * h * nw
            sc = wp.sin(half) / nw
            rw = wp.cos(half)
        rx = wx * sc
        ry = wy * sc
        rz = wz * sc
        qn = wp.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5] + x[6] * x[6])
        aw = x[3] / qn
        ax = x[4] / qn
        ay = x[5] / qn
        az = x[6] / qn
        out[3] = aw * rw - ax * rx - ay * ry - az * rz
        out[4] = aw * rx + ax * rw + ay * rz - az * ry
        out[5] = aw * ry - ax * rz + ay * rw + az * rx
        out[6] = aw * rz + ax * ry - ay * rx + az * rw
        for s in range(wp.static(NS)):
            out[7 + s] = x[7 + s] + h * v[6 + s]
        return out

    @wp.func
    def _vel(a0: vec6, ah: vecS) -> vecV:
        out = vecV()
        for i in range(wp.static(6)):
            out[i] = a0[i]
        for s in range(wp.static(NS)):
            out[6 + s] = ah[s]
        return out

    @wp.func
    def _physics_step(m: Model, w: int, x: vecQ, v: vecV, tau: vecS, h: S, guess: wp.vec3i):
        """One MuJoCo RK4 step (mj_RungeKutta with A = diag(1/2, 1/2, 1), B = 1/6 (1 2 2 1))."""
        half = S(0.5) * h
        a1, b1, c = _acc(m, w, x, v, tau, guess)
        k1 = _vel(a1, b1)
        v2 = v + half * k1
        x2 = _integrate(x, v, half)
        a2, b2, c = _acc(m, w, x2, v2, tau, c)
        k2 = _vel(a2, b2)
        v3 = v + half * k2
        x3 = _integrate(x, v2, half)
        a3, b3, c = _acc(m, w, x3, v3, tau, c)
        k3 = _vel(a3, b3)
        v4 = v + h * k3
        x4 = _integrate(x, v3, h)
        a4, b4, c = _acc(m, w, x4, v4, tau, c)
        k4 = _vel(a4, b4)
        sixth = h / S(6.0)
        vbar = (v + S(2.0) * v2 + S(2.0) * v3 + v4) * S(1.0 / 6.0)
        xn = _integrate(x, vbar, h)
        vn = v + sixth * (k1 + S(2.0) * k2 + S(2.0) * k3 + k4)
        return xn, vn, c

    @wp.func
    def _healthy(x: vecQ, v: vecV, vmax: S) -> int:
        ok = wp.int32(1)
        for i in range(wp.static(NQ)):
            if not wp.isfinite(x[i]):
                ok = 0
        for i in range(wp.static(NV)):
            if not wp.isfinite(v[i]):
                ok = 0
            elif wp.abs(v[i]) > vmax:
                ok = 0
        return ok

    @wp.func
    def _write_sites(m: Model, w: int, x: vecQ, site_out: wp.array2d(dtype=vec3)):
        """Tip sites (one per leg, leg order) from the torso pose and the hinge angles."""
        frame_pos = m.frame_pos
        frame_qk = m.frame_qk
        frame_qk2 = m.frame_qk2
        frame_rot = m.frame_rot
        leg_n = m.leg_n
        site_offset = m.site_offset
        p0 = vec3(x[0], x[1], x[2])
        R0 = _quat_mat(x[3], x[4], x[5], x[6])
        for l in range(wp.static(NL)):
            nl = leg_n[w, l]
            if nl > 0:
                R = R0
                p = p0
                for k in range(wp.static(K)):
                    s = wp.static(l * K + k)
                    if k < nl:
                        p = p + R @ frame_pos[w, s]
                        R = R @ _local_rot(frame_rot[w, s], frame_qk[w, s], frame_qk2[w, s],
                                           x[7 + s])
                site_out[w, l] = p + R @ site_offset[w, l]

    @wp.func
    def _gather_q(m: Model, w: int, qpos: wp.array2d(dtype=S)) -> vecQ:
        """World w's qpos row (MuJoCo's dof order) in slot order."""
        x = vecQ()
        for i in range(wp.static(7)):
            x[i] = qpos[w, i]
        for s in range(wp.static(NS)):
            d = m.slot_dof[w, s]
            if d >= 0:
                x[7 + s] = qpos[w, 7 + d]
        return x

    @wp.func
    def _gather_v(m: Model, w: int, qvel: wp.array2d(dtype=S)) -> vecV:
        """World w's qvel row (MuJoCo's dof order) in slot order."""
        v = vecV()
        for i in range(wp.static(6)):
            v[i] = qvel[w, i]
        for s in range(wp.static(NS)):
            d = m.slot_dof[w, s]
            if d >= 0:
                v[6 + s] = qvel[w, 6 + d]
        return v

    @wp.func
    def _load(
        m: Model, w: int, qpos_in: wp.array2d(dtype=S), qvel_in: wp.array2d(dtype=S),
        ctrl_in: wp.array2d(dtype=S), ctrl_out: wp.array2d(dtype=S),
    ):
        act_index = m.act_index
        ctrl_hi = m.ctrl_hi
        ctrl_lo = m.ctrl_lo
        gear = m.gear
        slot_dof = m.slot_dof
        x = _gather_q(m, w, qpos_in)
        v = _gather_v(m, w, qvel_in)
        tau = vecS()
        for s in range(wp.static(NS)):
            d = slot_dof[w, s]
            if d >= 0:
                k = act_index[w, s]
                if k >= 0:
                    u = wp.clamp(ctrl_in[w, k], ctrl_lo[w, s], ctrl_hi[w, s])
                    ctrl_out[w, k] = u
                    tau[s] = gear[w, d] * u
        return x, v, tau

    @wp.kernel(enable_backward=backward, module=MODULE)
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
    ):
        """``nsub`` physics steps of world tid holding the control (as ``_warp_kernels.step``;
        the differentiable kernel needs ``nsub == 1``)."""
        w = wp.tid()
        fp_mode = _ftz_on()
        slot_dof = m.slot_dof
        x, v, tau = _load(m, w, qpos_in, qvel_in, ctrl_in, ctrl_out)
        bad = bad_in[w]
        h = m.timestep[w]
        cls = cls_in[w]
        if wp.static(backward):
            if bad == 0:
                xn, vn, c = _physics_step(m, w, x, v, tau, h, cls)
                if _healthy(xn, vn, vmax) == 1:
                    x = xn
                    v = vn
                    cls = c
                else:
                    bad = 1
        else:
            for _s in range(nsub):
                if bad == 0:
                    xn, vn, c = _physics_step(m, w, x, v, tau, h, cls)
                    if _healthy(xn, vn, vmax) == 1:
                        x = xn
                        v = vn
                        cls = c
                    else:
                        bad = 1
        for i in range(wp.static(7)):
            qpos_out[w, i] = x[i]
        for i in range(wp.static(6)):
            qvel_out[w, i] = v[i]
        for s in range(wp.static(NS)):
            d = slot_dof[w, s]
            if d >= 0:
                qpos_out[w, 7 + d] = x[7 + s]
                qvel_out[w, 6 + d] = v[6 + s]
        bad_out[w] = bad
        cls_out[w] = cls
        if sites == 1:
            _write_sites(m, w, x, site_out)
        _fp_restore(fp_mode)

    @wp.kernel(enable_backward=False, module=MODULE)
    def sites(m: Model, qpos: wp.array2d(dtype=S), site_out: wp.array2d(dtype=vec3)):
        w = wp.tid()
        _write_sites(m, w, _gather_q(m, w, qpos), site_out)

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
        x = _gather_q(m, w, qpos)
        v = _gather_v(m, w, qvel)
        M00, M0h, Mhh, f0, fh = _dyn(m, w, x, v, vecS(), contact)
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
        Model=Model, step=step, sites=sites, terms=terms, scalar=S, vec3=vec3, NS=NS
    )
