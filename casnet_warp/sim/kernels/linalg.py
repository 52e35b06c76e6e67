"""Linear algebra of the simulator's kernels: small dense SPD solves, unrolled.

* :func:`dense`: the fixed-base mass matrix (``n x n``, leading block of a world's DOF):
  Cholesky with a diagonal shift, a solve whose adjoint is that of a linear solve, and the
  product with a symmetric matrix stored as its lower triangle;
* :func:`chol6`: the 6 x 6 Cholesky solve of a floating base's Schur complement;
* :func:`arrow`: the block-arrow mass matrix of a legged robot (the legs couple only through
  the torso): its solve by block elimination and its product with a vector.
"""

import functools
import types

import warp as wp

from casnet_warp.sim.kernels.types import K, scalar


@functools.cache
def dense(dtype: str, n: int):
    """Dense solves for matrices of ``n x n`` slots (cached per (dtype, n)); every function
    takes the runtime size (the leading block it works on) as its last argument.

    Returns:
        A namespace with ``chol(A, dq, n)``, ``chol_solve(L, invd, b, n)``,
        ``spd_solve(A, dq, b, n)`` (``(A + diag(dq))^-1 b``, its adjoint that of the linear
        solve) and ``sym_mul(A, x, n)``.
    """
    S = scalar(dtype)
    N = int(n)
    vecN = wp.types.vector(N, S)
    matNN = wp.types.matrix((N, N), S)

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

    return types.SimpleNamespace(
        chol=_chol, chol_solve=_chol_solve, spd_solve=_spd_solve, sym_mul=_sym_mul
    )


@functools.cache
def chol6(dtype: str):
    """``chol6_solve(A, b)``: ``A^-1 b`` for a symmetric positive-definite 6 x 6 ``A`` (lower
    triangle read), differentiated operation by operation (cached per dtype)."""
    S = scalar(dtype)
    vec6 = wp.types.vector(6, S)
    mat66 = wp.types.matrix((6, 6), S)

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

    return types.SimpleNamespace(chol6_solve=_chol6_solve)


@functools.cache
def arrow(dtype: str, nleg: int):
    """The block-arrow mass matrix of a floating base with ``nleg`` legs of ``K`` slots
    (cached per (dtype, nleg)): ``M00`` (6, 6) the torso block, ``M0h`` (NS, 6) the
    torso-hinge rows, ``Mhh`` (NS, 3) row ``s`` holding ``M[s, l K + j]`` for ``j <= k``.

    Returns:
        A namespace with ``solve(leg_n, w, M00, M0h, Mhh, f0, fh, dq)`` (``(M + diag(0,
        dq))^-1 f`` by block elimination of the legs) and ``mmul(M00, M0h, Mhh, d0, dh)``.
    """
    S = scalar(dtype)
    NL = int(nleg)
    NS = NL * K
    vec3 = wp.types.vector(3, S)
    vec6 = wp.types.vector(6, S)
    mat33 = wp.types.matrix((3, 3), S)
    mat36 = wp.types.matrix((3, 6), S)
    mat66 = wp.types.matrix((6, 6), S)
    vecS = wp.types.vector(NS, S)
    matS3 = wp.types.matrix((NS, 3), S)
    matS6 = wp.types.matrix((NS, 6), S)
    _chol6_solve = chol6(dtype).chol6_solve

    @wp.func
    def _solve(
        leg_n: wp.array2d(dtype=int),
        w: int,
        M00: mat66,
        M0h: matS6,
        Mhh: matS3,
        f0: vec6,
        fh: vecS,
        dq: vecS,
    ):
        """qacc = (M + diag(0, dq))^-1 f by block elimination of the legs; (a0 (6,), ah)."""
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

    return types.SimpleNamespace(solve=_solve, mmul=_mmul)
