"""Kinematics and dynamics terms of the simulator's kernels (world coordinates, spatial
vectors in Plücker form about the world origin, ``(angular, linear)``).

* :func:`rotations`: a link's frame relative to its parent (Rodrigues' formula on
  precomputed matrices) and a quaternion's rotation matrix;
* :func:`spatial`: one body's spatial algebra (inertia about the origin, inertia times a
  motion, a hinge's velocity propagation, the Newton-Euler body force), shared by the
  fixed-base and floating-base recursions;
* :func:`tree`: fixed-base trees: mass matrix (composite rigid bodies, armature on the
  diagonal) and bias forces ``C(q, qd)`` (recursive Newton-Euler with the base accelerating
  at ``-g``), the 3-D path and the exact planar path, and the link frames;
* :func:`floating`: a torso on MuJoCo's free joint with legs of up to ``K`` hinges: the
  blocks of the arrow-shaped mass matrix, the smooth forces (bias, damping, contact) and
  MuJoCo's position integration.

Why the dynamics terms take arrays, not the model struct: a Warp struct argument is passed
by value, so every call of a non-inlined function taking the model copied the whole struct
(2.6 KB of array descriptors for the fixed-base model) per call, four RK4 stages per step.
The heavy, non-inlined functions (``terms``, ``terms_planar``) therefore take the arrays they
read; the functions that take the struct are inlined (``inline=True``), so the compiler
passes it without a copy, or are called once per step. Functions also bind each struct
field they read to a local once (``damping = m.damping``): the adjoint then stores one
adjoint struct field per array instead of one per access.

The planar path (``terms_planar``) repeats the 3-D recursion's structure on scalars (an
angle and in-plane components instead of rotation matrices and 3-vectors); sharing the code
would make it run the 3-D algebra it exists to avoid, so the two stay separate.
"""

import functools
import types

import warp as wp

from casnet_warp.sim.kernels import contact as _contact_mod
from casnet_warp.sim.kernels.types import K, fixed_model, legged_model, scalar


@functools.cache
def rotations(dtype: str):
    """``local_rot(Q, QK, QK2, angle)`` and ``quat_mat(qw, qx, qy, qz)`` (cached per dtype)."""
    S = scalar(dtype)
    mat33 = wp.types.matrix((3, 3), S)

    @wp.func
    def _local_rot(Q: mat33, QK: mat33, QK2: mat33, angle: S) -> mat33:
        """Link frame relative to its parent: ``Q Rot(axis, angle)`` by Rodrigues' formula,
        ``Q + sin(angle) Q K + (1 - cos(angle)) Q K^2`` with K = skew(axis), from the
        precomputed Q, Q K and Q K^2 (``frame_rot``, ``frame_qk``, ``frame_qk2``)."""
        return Q + wp.sin(angle) * QK + (S(1.0) - wp.cos(angle)) * QK2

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

    return types.SimpleNamespace(local_rot=_local_rot, quat_mat=_quat_mat)


@functools.cache
def spatial(dtype: str):
    """Spatial algebra of one rigid body about the world origin, shared by the fixed-base
    and floating-base recursions (cached per dtype).

    Returns:
        A namespace with ``inertia_mul(I, h, mass, w, v)`` (a spatial inertia, rotational
        inertia ``I`` and first moment ``h`` about the origin, times the motion ``(w, v)``),
        ``body(R, p, mass, com, inertia)`` (``(h, Io)``: a body's first moment and
        rotational inertia about the origin), ``joint_motion(vw, vv, aw, av, ua,
        ul)`` (velocity and velocity-product acceleration past a hinge moving by ``(ua,
        ul)``, qdd = 0) and ``rnea_force(Io, h, mass, vw, vv, aw, av)`` (the body force
        ``I a + v x* (I v)``).
    """
    S = scalar(dtype)
    vec3 = wp.types.vector(3, S)
    mat33 = wp.types.matrix((3, 3), S)

    @wp.func
    def _inertia_mul(I: mat33, h: vec3, mass: S, w: vec3, v: vec3):
        """(angular, linear) parts of the spatial inertia (I, h, mass) times (w, v)."""
        return I @ w + wp.cross(h, v), mass * v - wp.cross(h, w)

    @wp.func
    def _body(R: mat33, p: vec3, mass: S, com: vec3, inertia: mat33):
        """First moment and rotational inertia about the origin of a body at (R, p) with its
        local centre of mass ``com`` and its inertia ``inertia`` about it."""
        c = p + R @ com
        h = mass * c
        Io = R @ inertia @ wp.transpose(R) + mass * (
            wp.dot(c, c) * wp.identity(n=3, dtype=S) - wp.outer(c, c)
        )
        return h, Io

    @wp.func
    def _joint_motion(vw: vec3, vv: vec3, aw: vec3, av: vec3, ua: vec3, ul: vec3):
        """Velocity and velocity-product acceleration (qdd = 0) past a hinge whose motion is
        ``(ua, ul)`` (its world axis and ``p x axis``, times its rate)."""
        vw1 = vw + ua
        vv1 = vv + ul
        aw1 = aw + wp.cross(vw1, ua)
        av1 = av + wp.cross(vw1, ul) + wp.cross(vv1, ua)
        return vw1, vv1, aw1, av1

    @wp.func
    def _rnea_force(Io: mat33, h: vec3, mass: S, vw: vec3, vv: vec3, aw: vec3, av: vec3):
        """Body force ``f = I a + v x* (I v)`` (angular, linear) of a body moving with
        velocity (vw, vv) and acceleration (aw, av)."""
        iva, ivl = _inertia_mul(Io, h, mass, vw, vv)
        iaa, ial = _inertia_mul(Io, h, mass, aw, av)
        return iaa + wp.cross(vw, iva) + wp.cross(vv, ivl), ial + wp.cross(vw, ivl)

    return types.SimpleNamespace(
        inertia_mul=_inertia_mul, body=_body, joint_motion=_joint_motion, rnea_force=_rnea_force
    )


@functools.cache
def tree(dtype: str, nlink: int):
    """Dynamics terms of fixed-base trees of up to ``nlink`` links (cached per (dtype, nlink)).

    Returns:
        A namespace with ``terms`` (3-D path) and ``terms_planar`` (all joint axes parallel),
        each ``(M lower triangle, C)`` from the arrays they read; ``mass_bias(m, w, n, q, qd,
        grav)`` (the world's path: planar if ``m.planar[w]``) and ``terms_3d(m, ...)`` (the
        3-D path for every world), both inlined; ``frames(m, w, n, q)`` (link frame
        origins and orientations) and ``write_sites(m, w, n, q, site_out, xpos_out)`` (link
        frame origins and tip sites, written).
    """
    S = scalar(dtype)
    N = int(nlink)
    vec2 = wp.types.vector(2, S)
    vec3 = wp.types.vector(3, S)
    mat33 = wp.types.matrix((3, 3), S)
    vecN = wp.types.vector(N, S)
    matNN = wp.types.matrix((N, N), S)
    matN3 = wp.types.matrix((N, 3), S)
    Model = fixed_model(dtype, N)
    _rot = rotations(dtype)
    _sp = spatial(dtype)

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
                Lr = _rot.local_rot(frame_rot[w, i], frame_qk[w, i], frame_qk2[w, i], q[i])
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
                vw, vv, aw, av = _sp.joint_motion(vw, vv, aw, av, ax * qd[i], sl * qd[i])
                mass = body_mass[w, i]
                h, Io = _sp.body(R, p, mass, body_com[w, i], body_inertia[w, i])
                fa, fl = _sp.rnea_force(Io, h, mass, vw, vv, aw, av)
                FA[i] = fa
                FL[i] = fl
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
                fa, fl = _sp.inertia_mul(ci_i, ch_i, cm_i, sa, sl)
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
                Lr = _rot.local_rot(frame_rot[w, i], frame_qk[w, i], frame_qk2[w, i], q[i])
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

    @wp.func(inline=True)
    def _terms_3d(m: Model, w: int, n: int, q: vecN, qd: vecN, grav: vec3):
        """:func:`_terms` of world w with the model's arrays."""
        return _terms(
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

    @wp.func(inline=True)
    def _mass_bias(m: Model, w: int, n: int, q: vecN, qd: vecN, grav: vec3):
        """(M lower triangle, C) of world w by its own path (planar or 3-D)."""
        M = matNN()
        C = vecN()
        if m.planar[w] == 1:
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
            M, C = _terms_3d(m, w, n, q, qd, grav)
        return M, C

    @wp.func
    def _write_sites(
        m: Model,
        w: int,
        n: int,
        q: vecN,
        site_out: wp.array2d(dtype=vec3),
        xpos_out: wp.array2d(dtype=vec3),
    ):
        """World w's link frame origins and tip sites at q (the step kernel's
        ``write_sites``)."""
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

    return types.SimpleNamespace(
        terms=_terms,
        terms_planar=_terms_planar,
        terms_3d=_terms_3d,
        mass_bias=_mass_bias,
        frames=_frames,
        write_sites=_write_sites,
    )


@functools.cache
def floating(dtype: str, nleg: int):
    """Dynamics of a floating base with ``nleg`` legs of ``K`` slots (cached per (dtype,
    nleg)); state vectors in slot order: ``x`` (7 + NS) ``[p, quat, hinges]``, ``v`` (6 + NS)
    ``[linear (world), angular (torso frame), hinge rates]``.

    Returns:
        A namespace with ``root_t`` (the free joint's generalised force of a wrench),
        ``leg`` (recursive Newton-Euler and composite inertias of one leg), ``dyn`` (the
        arrow mass matrix blocks and smooth forces of a world), ``integrate`` (MuJoCo's
        mj_integratePos), ``vel`` (joins the torso and hinge parts of a velocity) and
        ``write_sites(m, w, n, x, site_out, xpos_out)`` (the legs' tip sites, written).
    """
    S = scalar(dtype)
    NL = int(nleg)
    NS = NL * K
    NQ = 7 + NS
    NV = 6 + NS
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
    Model = legged_model(dtype, NL)
    _rot = rotations(dtype)
    _ground = _contact_mod.ground(dtype)
    _sp = spatial(dtype)

    @wp.func
    def _root_t(R0: mat33, p0: vec3, fa: vec3, fl: vec3) -> vec6:
        """S_root' f: the free joint's generalised force of a wrench about the origin
        (force in the world, torque about the torso origin in the torso frame)."""
        t = wp.transpose(R0) @ (fa - wp.cross(p0, fl))
        return vec6(fl[0], fl[1], fl[2], t[0], t[1], t[2])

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
                Lr = _rot.local_rot(frame_rot[w, s], frame_qk[w, s], frame_qk2[w, s], x[7 + s])
                p = p + R @ frame_pos[w, s]
                ax = R @ frame_axis[w, s]
                R = R @ Lr
                sl = wp.cross(p, ax)
                LA[k] = ax
                LL[k] = sl
                qd = v[6 + s]
                vw, vv, aw, av = _sp.joint_motion(vw, vv, aw, av, ax * qd, sl * qd)
                mass = body_mass[w, s]
                h, Io = _sp.body(R, p, mass, body_com[w, s], body_inertia[w, s])
                fa, fl = _sp.rnea_force(Io, h, mass, vw, vv, aw, av)
                if contact == 1:
                    r = radius[w, s]
                    mc = c_mass[w, s]
                    ta, tl, d00, dr, dl, dg0, dgl = _ground.contact_terms(
                        p, r, vw, vv, mc, kc, bc, mu, soft, R0, p0, LA, LL
                    )
                    tb, tbl, e00, er, el, eg0, egl = _ground.contact_terms(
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
                fa, fl = _sp.inertia_mul(tI, th, tm, sa, sl)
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

        p0 = vec3(x[0], x[1], x[2])
        R0 = _rot.quat_mat(x[3], x[4], x[5], x[6])
        vp = vec3(v[0], v[1], v[2])
        om = R0 @ vec3(v[3], v[4], v[5])
        V0w = om
        V0v = vp + wp.cross(p0, om)
        A0w = vec3()
        A0v = wp.cross(vp, om) - grav
        m0 = m.torso_mass[w]
        h0, I0 = _sp.body(R0, p0, m0, m.torso_com[w], m.torso_inertia[w])
        F0a, F0l = _sp.rnea_force(I0, h0, m0, V0w, V0v, A0w, A0v)
        C00 = mat66()
        g0 = vec6()
        if contact == 1:
            hb = m.torso_box[w]
            if hb[0] > S(0.0):
                # A box touches the plane first at its corners: one point contact each,
                # sharing the weight like four feet (docs/sim.md).
                cm = m.torso_c_mass[w] * S(0.25)
                for c in range(wp.static(8)):
                    sx = S(1.0) if (c & 1) == 0 else S(-1.0)
                    sy = S(1.0) if (c & 2) == 0 else S(-1.0)
                    sz = S(1.0) if (c & 4) == 0 else S(-1.0)
                    corner = p0 + R0 @ vec3(sx * hb[0], sy * hb[1], sz * hb[2])
                    ta, tl, cc, dr, dl, gc, dgl = _ground.contact_terms(
                        corner, S(0.0), V0w, V0v, cm, kc, bc, mu, soft, R0, p0,
                        mat33(), mat33(),
                    )
                    F0a = F0a - ta
                    F0l = F0l - tl
                    C00 = C00 + cc
                    g0 = g0 + gc
            else:
                ta, tl, C00, dr, dl, g0, dgl = _ground.contact_terms(
                    p0, m.torso_radius[w], V0w, V0v, m.torso_c_mass[w], kc, bc, mu, soft, R0,
                    p0, mat33(), mat33(),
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
        # The free joint's damping and armature (one value on its 6 dofs, as MuJoCo's); no
        # in-place updates of f0 / M00, which the adjoint would not replay.
        d0 = m.torso_damping[w]
        a0 = m.torso_armature[w]
        f0 = f0 - d0 * vec6(v[0], v[1], v[2], v[3], v[4], v[5])
        M00 = mat66()
        for j in range(wp.static(6)):
            mw = vec3()
            mv = vec3()
            if wp.static(j < 3):
                mv[j] = S(1.0)
            else:
                mw = vec3(R0[0, j - 3], R0[1, j - 3], R0[2, j - 3])
                mv = wp.cross(p0, mw)
            fa, fl = _sp.inertia_mul(CI0, CH0, CM0, mw, mv)
            col = _root_t(R0, p0, fa, fl)
            for i in range(wp.static(6)):
                if wp.static(i == j):
                    M00[i, j] = col[i] + C00[i, j] + a0
                else:
                    M00[i, j] = col[i] + C00[i, j]
        return M00, M0h, Mhh, f0, fh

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
    def _write_sites(
        m: Model,
        w: int,
        n: int,
        x: vecQ,
        site_out: wp.array2d(dtype=vec3),
        xpos_out: wp.array2d(dtype=vec3),
    ):
        """Tip sites (one per leg, leg order) from the torso pose and the hinge angles (the
        step kernel's ``write_sites``; no link frames: ``xpos_out`` is not written)."""
        frame_pos = m.frame_pos
        frame_qk = m.frame_qk
        frame_qk2 = m.frame_qk2
        frame_rot = m.frame_rot
        leg_n = m.leg_n
        site_offset = m.site_offset
        p0 = vec3(x[0], x[1], x[2])
        R0 = _rot.quat_mat(x[3], x[4], x[5], x[6])
        for l in range(wp.static(NL)):
            nl = leg_n[w, l]
            if nl > 0:
                R = R0
                p = p0
                for k in range(wp.static(K)):
                    s = wp.static(l * K + k)
                    if k < nl:
                        p = p + R @ frame_pos[w, s]
                        R = R @ _rot.local_rot(
                            frame_rot[w, s], frame_qk[w, s], frame_qk2[w, s], x[7 + s]
                        )
                site_out[w, l] = p + R @ site_offset[w, l]

    return types.SimpleNamespace(
        root_t=_root_t, leg=_leg, dyn=_dyn, integrate=_integrate, vel=_vel,
        write_sites=_write_sites,
    )
