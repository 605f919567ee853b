"""Floquet analysis of the discrete one-period map: its action on a state vector, and its
dominant multiplier by restarted Arnoldi.

The map of :mod:`.discretization` acts on the state ``[x_k, w_{k-1}, ..., w_{k-H}]`` with
``w = L x`` the few delayed coordinates; it is never formed as a matrix. Its dominant eigenvalue
(the Floquet multiplier that decides stability) comes from Arnoldi iterations on its action
(Saad, Numerical Methods for Large Eigenvalue Problems, 2011, alg. 6.1), with the Hessenberg
eigenvalues from :func:`.linalg.hessenberg_eigvals`.

Two maps, each described by one tuple of arrays (numba takes tuples of arrays as arguments, and
the kernels unpack them at no cost):

- ``dense = (P, R0, R1, Rp, use_rp)``: the step matrices of the SDM or FDM,
  P (M, 2n, 2n), R0 and R1 (M, nd, 2n, p), Rp (M, 2n, p), ``use_rp``: whether Rp enters (the
  second-order FDM);
- ``lowrank = (ph, PsQ, PsV, R4, Lq, Lvv, LLPsi, Ex, Em, D0, D1, G, Z)``: the low-rank FDM of
  the first or the second order, laid out along the modes (:func:`lowrank_apply`; the gains
  from :func:`.discretization.lowrank_assemble`);

and one tuple for the delays both share:

- ``delays = (cut, kdel, fdel, L, hist_len)``: whether step k cuts (M,), each delay group's
  delay as ``kdel + fdel`` steps (nd,), the delayed coordinates ``L`` (p, 2n), the steps of
  history in the state.

Status codes: :mod:`.status`.
"""

from __future__ import annotations

import numpy as np

from ._jit import jit
from .linalg import hessenberg_eigvals, lu_factor, lu_solve
from .status import NOT_CONVERGED, OK, OVERFLOW, QR_FAILED

#: Krylov vectors before the first convergence check of the dominant Ritz pair
MIN_KRYLOV = 8


# ---------------------------------------------------------------------------- monodromy action
@jit(inline="always")  # called per step: no call overhead
def _load_history(vin, n2, H, buf):
    """State ``vin`` = [x (n2), w_{-1}, ..., w_{-H}]: the history into buf[0:H], oldest first;
    returns a copy of x."""
    p = buf.shape[1]
    for j in range(H):
        for l in range(p):
            buf[H - 1 - j, l] = vin[n2 + j * p + l]
    return vin[:n2].copy()


@jit(inline="always")  # called per step: no call overhead
def _store_history(x, buf, H, M, vout):
    """The state after M steps: x, then the H latest delayed coordinates of buf, newest first."""
    n2 = x.size
    p = buf.shape[1]
    vout[:n2] = x
    for j in range(H):
        for l in range(p):
            vout[n2 + j * p + l] = buf[H + M - 1 - j, l]


@jit(inline="always")  # called per step: no call overhead
def _delayed(buf, row, kd, f, X0, X1):
    """Delayed coordinates at the start (X0) and the end (X1) of the step whose current sample
    is buf[row], for a delay of kd + f steps (0 <= f < 1): linear interpolation between the
    stored samples (Insperger & Stepan 2004, eq. 12)."""
    p = X0.size
    for l in range(p):
        X0[l] = buf[row - kd, l]
        X1[l] = buf[row - kd + 1, l]
    if f > 0.0:
        for l in range(p):
            X1[l] = (1.0 - f) * X1[l] + f * X0[l]
            X0[l] = (1.0 - f) * X0[l] + f * buf[row - kd - 1, l]


@jit(inline="always")  # called per step: no call overhead
def _matvec(A, x, out):
    """out = A x for a small dense A."""
    for i in range(A.shape[0]):
        s = 0.0
        for j in range(A.shape[1]):
            s += A[i, j] * x[j]
        out[i] = s


@jit
def monodromy_apply(dense, delays, vin, vout, buf):
    """One period of the map of dense step matrices applied to the state ``vin`` -> ``vout``.

    State layout: x (2n), then w_{-1}, ..., w_{-H} (p each). ``buf`` (H + M, p) is work space.
    Cost: M small matrix-vector products, no matrix of the state's size is formed.
    """
    P, R0, R1, Rp, use_rp = dense
    cut, kdel, fdel, L, hist_len = delays
    M = P.shape[0]
    n2 = P.shape[1]
    p = L.shape[0]
    nd = kdel.size
    H = hist_len
    x = _load_history(vin, n2, H, buf)
    xn = np.empty(n2)
    X0 = np.empty(p)
    X1 = np.empty(p)
    for k in range(M):
        row = H + k
        _matvec(L, x, buf[row])
        _matvec(P[k], x, xn)
        if cut[k]:
            for d in range(nd):
                _delayed(buf, row, kdel[d], fdel[d], X0, X1)
                for i in range(n2):
                    s = 0.0
                    for l in range(p):
                        s += R0[k, d, i, l] * X0[l] + R1[k, d, i, l] * X1[l]
                    xn[i] += s
            if use_rp:
                for i in range(n2):
                    s = 0.0
                    for l in range(p):
                        s += Rp[k, i, l] * buf[row - 1, l]
                    xn[i] += s
        x[:] = xn
    _store_history(x, buf, H, M, vout)


# ------------------------------------------------------------------- low-rank (many modes)
@jit(fastmath={"reassoc", "contract"})  # lets the mode loops run in SIMD lanes (sums reordered)
def lowrank_apply(lowrank, delays, vin, vout, buf):
    """One period of the full-discretization map in low-rank form, cost O(n p) per step.

    State as in :func:`monodromy_apply`. Per mode j (entries j and n + j of x): ``ph[:, j]``
    the 2 x 2 block of exp(A0 dt) (row-major), ``PsQ[q p + l, j]``, ``PsV[q p + l, j]`` column l
    of Psi_q, ``R4[r, :, j]`` row r of [L; Lv] exp(A0 dt). ``Lq``, ``Lvv`` (p, n): the non-zero
    halves of L and Lv. Gains of :func:`lowrank_assemble`. Each step is one pass over the modes:
    the reduced coordinates of the new state come from the implicit solve, and the pass
    accumulates [L; Lv] exp(A0 dt) of the new state for the next step.
    """
    ph, PsQ, PsV, R4, Lq, Lvv, LLPsi, Ex, Em, D0, D1, G, Z = lowrank
    cut, kdel, fdel, _, hist_len = delays
    n = ph.shape[1]
    M = Ex.shape[0]
    nq = Ex.shape[1]
    p = Lq.shape[0]
    p2 = 2 * p
    nd = kdel.size
    H = hist_len
    x = _load_history(vin, 2 * n, H, buf)
    xn = np.empty(2 * n)
    ac = np.empty(p2)  # [L x_k; Lv x_k]
    g = np.empty(p2)  # [L; Lv] exp(A0 dt) x_k
    h = np.empty(p2)
    z = np.empty(p2)
    f = np.empty(nq * p)
    X0 = np.empty(p)
    X1 = np.empty(p)
    for r in range(p):
        s = 0.0
        sv = 0.0
        for j in range(n):
            s += Lq[r, j] * x[j]
            sv += Lvv[r, j] * x[n + j]
        ac[r] = s
        ac[p + r] = sv
    for r in range(p2):
        s = 0.0
        for j in range(n):
            s += R4[r, 0, j] * x[j] + R4[r, 1, j] * x[n + j]
        g[r] = s
    for k in range(M):
        row = H + k
        for l in range(p):
            buf[row, l] = ac[l]
        on = cut[k]
        if on:
            for q in range(nq):
                for i in range(p):
                    s = 0.0
                    for l in range(p2):
                        s += Ex[k, q, i, l] * ac[l]
                    for l in range(p):
                        s += Em[k, q, i, l] * buf[row - 1, l]
                    f[q * p + i] = s
            for d in range(nd):
                _delayed(buf, row, kdel[d], fdel[d], X0, X1)
                for q in range(nq):
                    for i in range(p):
                        s = 0.0
                        for l in range(p):
                            s += D0[k, d, q, i, l] * X0[l] + D1[k, d, q, i, l] * X1[l]
                        f[q * p + i] += s
            for i in range(p2):
                s = g[i]
                for q in range(nq):
                    for l in range(p):
                        s += LLPsi[q, i, l] * f[q * p + l]
                h[i] = s
            for i in range(p2):
                s = 0.0
                for l in range(p2):
                    s += Z[k, i, l] * h[l]
                z[i] = s
            for q in range(nq):
                for i in range(p):
                    s = 0.0
                    for l in range(p2):
                        s += G[k, q, i, l] * z[l]
                    f[q * p + i] += s
        for j in range(n):
            a = x[j]
            c = x[n + j]
            xn[j] = ph[0, j] * a + ph[1, j] * c
            xn[n + j] = ph[2, j] * a + ph[3, j] * c
        if on:
            for ql in range(nq * p):
                fq = f[ql]
                for j in range(n):
                    xn[j] += PsQ[ql, j] * fq
                    xn[n + j] += PsV[ql, j] * fq
            for i in range(p2):
                ac[i] = z[i]
        else:
            for i in range(p2):
                ac[i] = g[i]
        if k + 1 < M:
            for r in range(p2):
                s = 0.0
                for j in range(n):
                    s += R4[r, 0, j] * xn[j] + R4[r, 1, j] * xn[n + j]
                g[r] = s
        x, xn = xn, x
    _store_history(x, buf, H, M, vout)


@jit
def _ritz_vector(H, k, mr, mi):
    """Null vector of (H_k - mu I) by two steps of inverse iteration (complex LU)."""
    A = np.zeros((k, k), dtype=np.complex128)
    mu = mr + 1j * mi
    for i in range(k):
        for j in range(k):
            A[i, j] = H[i, j]
        A[i, i] -= mu * (1.0 + 1e-10) + 1e-14
    piv = np.empty(k, dtype=np.int64)
    lu_factor(A, piv, 1e-300)
    y = np.ones((k, 1), dtype=np.complex128)
    for _ in range(2):
        lu_solve(A, piv, y)
        nrm = np.sqrt(np.sum(np.abs(y) ** 2))
        y /= nrm
    return y[:, 0]


@jit
def arnoldi_dominant(dense, delays, v0, ncv, tol, max_restarts, out, xvec):
    """Dominant multiplier of the map of dense step matrices (:func:`monodromy_apply`); the
    arguments after ``delays`` as in :func:`_arnoldi`."""
    e2 = np.empty((0, 0))
    e3 = np.empty((0, 0, 0))
    e4 = np.empty((0, 0, 0, 0))
    e5 = np.empty((0, 0, 0, 0, 0))
    lowrank = (e2, e2, e2, e3, e2, e2, e3, e4, e4, e5, e5, e4, e3)
    return _arnoldi(0, dense, lowrank, delays, v0, ncv, tol, max_restarts, out, xvec)


@jit
def arnoldi_lowrank(lowrank, delays, v0, ncv, tol, max_restarts, out, xvec):
    """Dominant multiplier of the low-rank full-discretization map (:func:`lowrank_apply`); the
    arguments after ``delays`` as in :func:`_arnoldi`."""
    e3 = np.empty((0, 0, 0))
    e4 = np.empty((0, 0, 0, 0))
    return _arnoldi(1, (e3, e4, e4, e3, False), lowrank, delays, v0, ncv, tol, max_restarts, out,
                    xvec)


@jit
def _start_norm(v0):
    """Norm of the start vector ``v0``; a zero or non-finite one is replaced first by a fixed
    vector with every component non-zero (not orthogonal to any one eigenvector in practice)."""
    nrm = np.sqrt(np.sum(v0 * v0))
    if not nrm > 0.0 or not np.isfinite(nrm):
        for i in range(v0.size):
            v0[i] = 1.0 + 0.1 * np.sin(1.0 + i)
        nrm = np.sqrt(np.sum(v0 * v0))
    return nrm


@jit
def _arnoldi(kind, dense, lowrank, delays, v0, ncv, tol, max_restarts, out, xvec):
    """Dominant eigenvalue of the monodromy map by restarted Arnoldi on its action.

    ``kind`` 0: the map ``dense`` (:func:`monodromy_apply`), 1: the map ``lowrank``
    (:func:`lowrank_apply`); the other is an empty placeholder. ``v0`` (state size) is the start
    vector and receives the real form of the dominant Ritz vector (for warm starts); ``ncv`` the
    Krylov dimension, ``tol`` the relative residual of the dominant Ritz pair, ``max_restarts``.
    ``out`` = (|mu|, Re mu, Im mu, relative residual); ``xvec`` (complex, of any length up to
    the state size) receives the leading entries of the Ritz vector. A real map has its complex
    multipliers in conjugate pairs of equal modulus, which plain power iteration cannot
    separate; Arnoldi resolves them.
    """
    cut, kdel, fdel, L, hist_len = delays
    N = v0.size
    n2 = xvec.size
    M = cut.size
    k_max = min(ncv, N)
    V = np.empty((k_max + 1, N))
    H = np.zeros((k_max + 1, k_max))
    Hc = np.empty((k_max + 1, k_max))
    buf = np.empty((hist_len + M, L.shape[0]))
    wr = np.empty(k_max)
    wi = np.empty(k_max)
    w = np.empty(N)
    status = NOT_CONVERGED
    out[0] = 0.0
    out[1] = 0.0
    out[2] = 0.0
    out[3] = np.inf
    nrm0 = _start_norm(v0)
    for rs in range(max_restarts + 1):
        V[0] = v0 / nrm0
        H[:, :] = 0.0
        k = 0
        done = False
        for j in range(k_max):
            if kind == 0:
                monodromy_apply(dense, delays, V[j], w, buf)
            else:
                lowrank_apply(lowrank, delays, V[j], w, buf)
            # modified Gram-Schmidt, repeated once (Daniel-Gragg-Kaufman-Stewart) for orthogonality
            for rep in range(2):
                for i in range(j + 1):
                    s = 0.0
                    for l in range(N):
                        s += V[i, l] * w[l]
                    H[i, j] += s
                    for l in range(N):
                        w[l] -= s * V[i, l]
            hn = np.sqrt(np.sum(w * w))
            if not np.isfinite(hn):
                out[0] = np.inf
                out[1] = np.inf
                out[2] = 0.0
                out[3] = 0.0
                return OVERFLOW
            H[j + 1, j] = hn
            k = j + 1
            breakdown = hn <= 1e-14 * max(abs(H[j, j]), 1e-300)
            # check the dominant Ritz pair from MIN_KRYLOV vectors on, every 4 vectors
            if not (breakdown or k == k_max or (k >= MIN_KRYLOV and (k - MIN_KRYLOV) % 4 == 0)):
                V[j + 1] = w / hn
                continue
            Hc[:, :] = H
            st = hessenberg_eigvals(Hc, k, wr, wi)
            if st != OK:
                return QR_FAILED
            best = 0
            for i in range(k):
                if wr[i] ** 2 + wi[i] ** 2 > wr[best] ** 2 + wi[best] ** 2:
                    best = i
            mr = wr[best]
            mi = wi[best]
            if mi < 0.0:  # report the member of a pair with positive imaginary part
                mi = -mi
            rho = np.sqrt(mr * mr + mi * mi)
            y = _ritz_vector(H, k, mr, mi)
            res = 0.0 if breakdown or k == N else hn * abs(y[k - 1])
            out[0] = rho
            out[1] = mr
            out[2] = mi
            out[3] = res / max(rho, 1e-300)
            if out[3] <= tol or breakdown or k == k_max:
                done = out[3] <= tol or breakdown
                break
            V[j + 1] = w / hn
        # restart / warm start vector: real form of the Ritz vector (spans the pair's plane)
        for l in range(N):
            v0[l] = 0.0
        for i in range(k):
            yr = y[i].real + y[i].imag
            for l in range(N):
                v0[l] += yr * V[i, l]
        for l in range(n2):
            s = 0j
            for i in range(k):
                s += y[i] * V[i, l]
            xvec[l] = s
        nrm0 = _start_norm(v0)
        if done:
            status = OK
            break
    v0 /= nrm0
    return status


def warm() -> None:
    """Compile every kernel of this module on tiny inputs (the maps of one mode, four steps)."""
    n2, p, M, nd = 2, 1, 4, 1
    P0 = np.array([[0.9, 0.1], [-0.1, 0.9]])
    P = np.empty((M, n2, n2))
    P[:] = P0
    R = np.full((M, nd, n2, p), 0.01)
    Rp = np.zeros((M, n2, p))
    cut = np.ones(M, dtype=np.bool_)
    delays = (cut, np.array([M]), np.array([0.0]), np.array([[1.0, 0.0]]), M)
    v0 = np.ones(n2 + p * M)
    out = np.empty(4)
    xv = np.empty(n2, dtype=np.complex128)
    buf = np.empty((2 * M, p))
    dense = (P, R, R.copy(), Rp, True)
    monodromy_apply(dense, delays, v0.copy(), np.empty_like(v0), buf)
    arnoldi_dominant(dense, delays, v0, 4, 1e-8, 1, out, xv)
    ph = np.ascontiguousarray(P0.reshape(4, 1))
    R4 = np.full((2 * p, 2, 1), 0.5)
    for nq in (3, 4):  # the first- and the second-order map
        PsQ = np.full((nq * p, 1), 0.01)
        lowrank = (ph, PsQ, PsQ.copy(), R4, np.array([[1.0]]), np.array([[1.0]]), np.full((nq, 2 * p, p), 0.01),
                   np.full((M, nq, p, 2 * p), 0.05), np.zeros((M, nq, p, p)), np.full((M, nd, nq, p, p), -0.05),
                   np.zeros((M, nd, nq, p, p)), np.zeros((M, nq, p, 2 * p)), np.ones((M, 2 * p, 2 * p)))
        lowrank_apply(lowrank, delays, v0.copy(), np.empty_like(v0), buf)
        arnoldi_lowrank(lowrank, delays, v0, 4, 1e-8, 1, out, xv)
