"""Smooth ground contact of the legged kernels: spheres (capsule ends, the torso) against the
plane ``z = 0``, a smooth spring-damper normal force and smooth Coulomb friction integrated
implicitly (``docs/sim.md``, "Floating base and ground contact")."""

import functools
import types

import warp as wp

from casnet_warp.sim.kernels.constraints import IMP_DMAX
from casnet_warp.sim.kernels.types import K, scalar


@functools.cache
def ground(dtype: str):
    """Contact functions (cached per dtype).

    Returns:
        A namespace with ``softplus``, ``sigmoid``, ``contact`` (one sphere's normal force and
        friction weight), ``root_rows`` (the free joint's Jacobian rows of a point) and
        ``contact_terms`` (one sphere's wrench and implicit friction terms).
    """
    S = scalar(dtype)
    vec3 = wp.types.vector(3, S)
    vec6 = wp.types.vector(6, S)
    mat33 = wp.types.matrix((3, 3), S)

    # MuJoCo's D / m of a deep contact row: imp / (1 - imp) at imp = dmax.
    FR_STIFF = IMP_DMAX / (1.0 - IMP_DMAX)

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

    return types.SimpleNamespace(
        softplus=_softplus,
        sigmoid=_sigmoid,
        contact=_contact,
        root_rows=_root_rows,
        contact_terms=_contact_terms,
    )
