"""Step matrices of the time-domain stability methods: SDM, FDM and the low-rank FDM.

All of them discretize the periodic delay-differential equation of
:mod:`solver.stability.dde`,

    x'(t) = A0 x + b E [W(t) (L x(t) - L x(t - tau_d)) + P(t) Lv x(t)],

on M steps of one period. Each discrete step is

    x_{k+1} = P_k x_k + sum_d (R0_{k,d} X0_{k,d} + R1_{k,d} X1_{k,d}) + Rp_k w_{k-1},

with ``w = L x`` the few delayed coordinates and ``X0, X1`` their delayed values at the ends of
the step (:mod:`.floquet` applies the map). The semi-discretization (Insperger & Stepan 2004,
eqs. 17-24) and the full-discretization (Ding et al. 2010a eqs. 9-20; Ding et al. 2010b for the
second order) only differ in how ``P_k, R0, R1, Rp`` are assembled; the low-rank form of the
first-order full-discretization keeps only p x p matrices (many modes).

The directional factors (Altintas 2012, eq. 3.79) of the cutting force come first: they are the
periodic coefficients W(t), P(t) sampled on the steps.
"""

from __future__ import annotations

import numpy as np

from ._jit import jit
from .linalg import BLAS_MIN_SIZE, lu_factor, lu_solve, matmul, solve
from .status import OK, SINGULAR


# ------------------------------------------------------------------------ directional factors
@jit
def _window_integrals(pa, pb, entry, exit_, out):
    """Integrals of sin^2, sin cos, cos^2 over [pa, pb] intersected with the cutting windows
    [entry + 2 pi k, exit + 2 pi k]; out = (Iss, Isc, Icc)."""
    two_pi = 2.0 * np.pi
    out[0] = 0.0
    out[1] = 0.0
    out[2] = 0.0
    k0 = int(np.floor((pa - exit_) / two_pi))
    k1 = int(np.floor((pb - entry) / two_pi)) + 1
    for k in range(k0, k1 + 1):
        lo = max(pa, entry + two_pi * k)
        hi = min(pb, exit_ + two_pi * k)
        if hi > lo:
            s2h, s2l = np.sin(2 * hi), np.sin(2 * lo)
            out[0] += 0.5 * (hi - lo) - 0.25 * (s2h - s2l)
            out[1] += 0.5 * (np.sin(hi) ** 2 - np.sin(lo) ** 2)
            out[2] += 0.5 * (hi - lo) + 0.25 * (s2h - s2l)


@jit
def directional_factors(theta0, dtheta, steps, averaged, flute_angles, group, lags, weights,
                        entry, exit_, kr, Wd, Pn):
    """Directional matrices of the regenerative and the process-damping force per unit depth.

    Altintas (Manufacturing Automation, 2nd ed., eq. 3.79) with the tooth pass function g: for
    each step k (rotation angle theta0 + k dtheta [rad] of flute 1) and delay group d, ``Wd[k, d]``
    is the sum over the group's flutes (flute f at phi = theta - flute_angles[f]: it lags flute 1)
    and the axial slices (angular lag ``lags`` [rad], weight
    ``weights`` [-]) of g u v^T / K_t with u = (-cos - kr sin, sin - kr cos), v = (sin, cos), and
    ``Pn[k]`` the sum of g n n^T, n = (sin, cos). ``averaged``: mean over the step (SDM);
    otherwise the value at the step's start (FDM point sampling, mean of the one-sided limits).
    """
    nf = flute_angles.size
    ns = lags.size
    I = np.zeros(3)
    for k in range(steps):
        for d in range(Wd.shape[1]):
            for i in range(2):
                for j in range(2):
                    Wd[k, d, i, j] = 0.0
        for i in range(2):
            for j in range(2):
                Pn[k, i, j] = 0.0
        th = theta0 + k * dtheta
        for f in range(nf):
            d = group[f]
            for s in range(ns):
                # flute f lags flute 1 by flute_angles[f] (it cuts pitch / Omega after the
                # flute before it, whose surface it removes), and a slice higher up the
                # helix lags its tip by lags[s]
                phi = th - flute_angles[f] - lags[s]
                if averaged:
                    _window_integrals(phi, phi + dtheta, entry, exit_, I)
                    iss = I[0] / dtheta
                    isc = I[1] / dtheta
                    icc = I[2] / dtheta
                else:
                    # the mean of the left and right limits, so that a flute leaving the cut at
                    # the instant the next one enters is counted once, and a jump of the
                    # coefficient on a grid point is sampled at its mid value
                    iss = 0.0
                    isc = 0.0
                    icc = 0.0
                    for side in (-1.0, 1.0):
                        ph = (phi + side * 1e-9) % (2.0 * np.pi)
                        if ph < entry or ph > exit_:
                            continue
                        sn, cs = np.sin(ph), np.cos(ph)
                        iss += 0.5 * sn * sn
                        isc += 0.5 * sn * cs
                        icc += 0.5 * cs * cs
                wt = weights[s]
                Wd[k, d, 0, 0] += wt * (-isc - kr * iss)
                Wd[k, d, 0, 1] += wt * (-icc - kr * isc)
                Wd[k, d, 1, 0] += wt * (iss - kr * isc)
                Wd[k, d, 1, 1] += wt * (isc - kr * icc)
                Pn[k, 0, 0] += wt * iss
                Pn[k, 0, 1] += wt * isc
                Pn[k, 1, 0] += wt * isc
                Pn[k, 1, 1] += wt * icc


# ------------------------------------------------------------------------ SDM and FDM assembly
@jit
def _horner_step(A, h, X, c, out):
    """out = c I + h A X: one Horner step of a series in powers of A h (``out`` is not ``X``)."""
    n = A.shape[0]
    if n >= BLAS_MIN_SIZE:
        np.dot(A, X, out)
        for i in range(n):
            for j in range(n):
                out[i, j] *= h
            out[i, i] += c
        return
    for i in range(n):
        for j in range(n):
            s = 0.0
            for l in range(n):
                s += A[i, l] * X[l, j]
            out[i, j] = h * s
        out[i, i] += c


@jit
def step_exponential(A, E, dt, P, W0, W1, T2, T1, tmp, tq, tr):
    """exp(A dt), int_0^dt exp(A(dt-s)) E ds and int_0^dt exp(A(dt-s)) E (s/dt) ds.

    These are the blocks of exp(M), M = [[A dt, E dt, 0], [0, 0, I], [0, 0, 0]]; M is block
    upper triangular with a nilpotent part, so its Taylor series needs only the phi-functions of
    A: exp(M) = [[T0, T1 E dt, T2 E dt]] with T_j = sum_k (A dt)^k / (k + j)!, evaluated by
    Horner's rule after scaling by 2^-s (||A dt|| 2^-s <= 1/4, degree 10 in T0: truncation below
    1e-13), then s squarings of the block matrix (Higham, Functions of Matrices, 2008, sec. 10.7).
    Work arrays: T2, T1, tmp (2n, 2n); tq, tr (2n, p).
    """
    n = A.shape[0]
    p = E.shape[1]
    nrm = 0.0
    for j in range(n):
        c = 0.0
        for i in range(n):
            c += abs(A[i, j])
        nrm = max(nrm, c)
    nrm *= dt
    sq = 0
    if nrm > 0.25:
        sq = int(np.ceil(np.log2(nrm / 0.25)))
    h = dt * 0.5**sq
    # T2 = sum_{k=0}^{8} (A h)^k / (k + 2)!  by Horner: T2 = I/2! + Ah (I/3! + Ah (...))
    deg = 8
    fact = 1.0
    for k in range(1, deg + 3):
        fact *= k  # (deg + 2)!
    for i in range(n):
        for j in range(n):
            T2[i, j] = 0.0
        T2[i, i] = 1.0 / fact
    for k in range(deg - 1, -1, -1):
        fact /= (k + 3)  # now (k + 2)!
        _horner_step(A, h, T2, 1.0 / fact, tmp)
        T2[:, :] = tmp
    # T1 = I + A h T2, T0 = I + A h T1
    _horner_step(A, h, T2, 1.0, T1)
    _horner_step(A, h, T1, 1.0, P)
    for i in range(n):
        for j in range(p):
            s1 = 0.0
            s2 = 0.0
            for l in range(n):
                s1 += T1[i, l] * E[l, j]
                s2 += T2[i, l] * E[l, j]
            W0[i, j] = h * s1
            W1[i, j] = h * s2 * 0.5**sq  # the (2,3) block of the scaled M is I 2^-s
    # squaring: [[P, Q, R], [0, I, K], [0, 0, I]]^2 = [[P^2, PQ + Q, PR + QK + R], [.., 2K], ..]
    K = 0.5**sq
    for _ in range(sq):
        for i in range(n):
            for j in range(p):
                sq_ = 0.0
                sr = 0.0
                for l in range(n):
                    sq_ += P[i, l] * W0[l, j]
                    sr += P[i, l] * W1[l, j]
                tq[i, j] = sq_ + W0[i, j]
                tr[i, j] = sr + W0[i, j] * K + W1[i, j]
        matmul(P, P, tmp)
        for i in range(n):
            for j in range(n):
                P[i, j] = tmp[i, j]
            for j in range(p):
                W0[i, j] = tq[i, j]
                W1[i, j] = tr[i, j]
        K *= 2.0


@jit
def sdm_assemble(b, A0, E, L, Lv, Wc, Pc, Wd, cut, dt, P0, P, R0, R1):
    """Step matrices of the first-order (updated) semi-discretization at depth ``b`` [m].

    Insperger & Stepan (2004), eqs. (17)-(24): on step k, A(t) and B(t) are replaced by their
    means, x(t - tau) by the linear interpolation of its samples, and the step map is integrated
    exactly (:func:`step_exponential`): x_{k+1} = P x_k - b [(W0 - W1) Wd X0 + W1 Wd X1].
    ``Wc, Pc``: regenerative and damping reduced directional matrices per unit depth; ``Wd`` by
    delay group.
    """
    n2 = A0.shape[0]
    p = E.shape[1]
    nd = Wd.shape[1]
    K = np.empty((p, n2))
    Ai = np.empty((n2, n2))
    W0 = np.empty((n2, p))
    W1 = np.empty((n2, p))
    Q0 = np.empty((n2, p))
    Q1 = np.empty((n2, p))
    T2 = np.empty((n2, n2))
    T1 = np.empty((n2, n2))
    tmp = np.empty((n2, n2))
    tq = np.empty((n2, p))
    tr = np.empty((n2, p))
    Pk = np.empty((n2, n2))
    for k in range(P.shape[0]):
        if not cut[k]:
            P[k] = P0
            continue
        # A_k = A0 + b E (Wc L + Pc Lv)
        for i in range(p):
            for j in range(n2):
                s = 0.0
                for l in range(p):
                    s += Wc[k, i, l] * L[l, j] + Pc[k, i, l] * Lv[l, j]
                K[i, j] = b * s
        matmul(E, K, Ai)
        for i in range(n2):
            for j in range(n2):
                Ai[i, j] += A0[i, j]
        step_exponential(Ai, E, dt, Pk, W0, W1, T2, T1, tmp, tq, tr)
        P[k] = Pk
        for i in range(n2):
            for j in range(p):
                Q0[i, j] = -b * (W0[i, j] - W1[i, j])
                Q1[i, j] = -b * W1[i, j]
        for d in range(nd):
            matmul(Q0, Wd[k, d], R0[k, d])
            matmul(Q1, Wd[k, d], R1[k, d])
    return OK


@jit
def _poly_coef(Psi, a, K, dK, out, accumulate):
    """out (+)= sum_j Psi_j (a_j K + a_{j-1} dK), j = 0..3 (polynomial in s/dt, see fdm_assemble)."""
    n2 = Psi.shape[1]
    p = Psi.shape[2]
    c = K.shape[1]
    if not accumulate:
        out[:, :] = 0.0
    for j in range(4):
        aj = a[j] if j < a.size else 0.0
        am = a[j - 1] if 0 < j <= a.size else 0.0
        if aj == 0.0 and am == 0.0:
            continue
        for i in range(n2):
            for l in range(p):
                f = Psi[j, i, l]
                if f != 0.0:
                    for col in range(c):
                        out[i, col] += f * (aj * K[l, col] + am * dK[l, col])


@jit
def fdm_assemble(b, Phi0, Psi, L, Lv, Wc, Pc, Wd, order, P, R0, R1, Rp, cut):
    """Step matrices of the full-discretization at depth ``b`` [m].

    Ding, Zhu, Zhang, Ding (2010a), IJMTM 50:502, eqs. (9)-(20): on step k the transition matrix
    of the constant part A0 is exact (``Phi0``, and ``Psi[j] = int_0^dt exp(A0(dt-s)) E (s/dt)^j
    ds``), the periodic coefficients are interpolated linearly between their samples at t_k and
    t_{k+1}, and so are the state and the delayed state; the implicit x_{k+1} term is solved.
    ``order == 2`` (Ding et al. 2010b, IJMTM 50:926) interpolates the state by the second-order
    Lagrange polynomial through x_{k-1}, x_k, x_{k+1} (its regenerative part, which needs only
    the stored w_{k-1}; the process-damping part stays linear).
    """
    n2 = Phi0.shape[0]
    p = Psi.shape[2]
    nd = Wd.shape[1]
    M = P.shape[0]
    Kw = np.empty((p, n2))
    Kw1 = np.empty((p, n2))
    Kv = np.empty((p, n2))
    Kv1 = np.empty((p, n2))
    dKw = np.empty((p, n2))
    dKv = np.empty((p, n2))
    Fn = np.empty((n2, n2))
    Fc = np.empty((n2, n2))
    S = np.empty((n2, p))
    dW = np.empty((p, p))
    piv = np.empty(n2, dtype=np.int64)
    rhs = np.empty((n2, n2 + 2 * nd * p + p))
    if order == 2:
        lm = np.array([0.0, -0.5, 0.5])
        l0 = np.array([1.0, 0.0, -1.0])
        l1 = np.array([0.0, 0.5, 0.5])
    else:
        lm = np.zeros(1)
        l0 = np.array([1.0, -1.0])
        l1 = np.array([0.0, 1.0])
    lin0 = np.array([1.0, -1.0])
    lin1 = np.array([0.0, 1.0])
    for k in range(M):
        k1 = (k + 1) % M
        if not (cut[k] or cut[k1]):
            P[k] = Phi0
            continue
        for i in range(p):
            for j in range(n2):
                sw = 0.0
                sw1 = 0.0
                sv = 0.0
                sv1 = 0.0
                for l in range(p):
                    sw += Wc[k, i, l] * L[l, j]
                    sw1 += Wc[k1, i, l] * L[l, j]
                    sv += Pc[k, i, l] * Lv[l, j]
                    sv1 += Pc[k1, i, l] * Lv[l, j]
                Kw[i, j] = b * sw
                Kw1[i, j] = b * sw1
                Kv[i, j] = b * sv
                Kv1[i, j] = b * sv1
                dKw[i, j] = Kw1[i, j] - Kw[i, j]
                dKv[i, j] = Kv1[i, j] - Kv[i, j]
        _poly_coef(Psi, l1, Kw, dKw, Fn, False)
        _poly_coef(Psi, lin1, Kv, dKv, Fn, True)
        _poly_coef(Psi, l0, Kw, dKw, Fc, False)
        _poly_coef(Psi, lin0, Kv, dKv, Fc, True)
        # (I - Fn) x_{k+1} = (Phi0 + Fc) x_k + sum_d (S0 X0 + S1 X1) + Sp w_{k-1}
        for i in range(n2):
            for j in range(n2):
                Fn[i, j] = -Fn[i, j]
            Fn[i, i] += 1.0
            for j in range(n2):
                rhs[i, j] = Phi0[i, j] + Fc[i, j]
        col = n2
        for d in range(nd):
            for i in range(p):
                for j in range(p):
                    dW[i, j] = -b * (Wd[k1, d, i, j] - Wd[k, d, i, j])
            Wk = -b * Wd[k, d]
            _poly_coef(Psi, lin0, Wk, dW, S, False)
            rhs[:, col:col + p] = S
            _poly_coef(Psi, lin1, Wk, dW, S, False)
            rhs[:, col + p:col + 2 * p] = S
            col += 2 * p
        if order == 2:
            # the x_{k-1} term enters only through the regenerative coefficient times L x_{k-1}
            Wk = b * Wc[k]
            for i in range(p):
                for j in range(p):
                    dW[i, j] = b * (Wc[k1, i, j] - Wc[k, i, j])
            _poly_coef(Psi, lm, Wk, dW, S, False)
            rhs[:, col:col + p] = S
        else:
            rhs[:, col:col + p] = 0.0
        if solve(Fn, piv, rhs) != 0:
            return SINGULAR
        P[k] = rhs[:, :n2]
        col = n2
        for d in range(nd):
            R0[k, d] = rhs[:, col:col + p]
            R1[k, d] = rhs[:, col + p:col + 2 * p]
            col += 2 * p
        Rp[k] = rhs[:, col:col + p]
    return OK


# ------------------------------------------------------------------- low-rank FDM (many modes)
@jit(inline="always")  # called per step: no call overhead
def _gain_poly(G0, dG, poly, q, out, col):
    """out[:, col:col + p] = poly[q] G0 + poly[q - 1] dG: the coefficient of (s/dt)^q of the
    product of the gain G0 + (s/dt) dG, linear over the step, with an interpolation polynomial
    ``poly`` (coefficients of (s/dt)^0..2)."""
    a = poly[q] if q < poly.size else 0.0
    c = poly[q - 1] if 0 < q <= poly.size else 0.0
    for i in range(G0.shape[0]):
        for j in range(G0.shape[1]):
            out[i, col + j] = a * G0[i, j] + c * dG[i, j]


@jit
def lowrank_assemble(b, Wc, Pc, Wd, LLPsi, cut, order, Ex, Em, D0, D1, G, Z):
    """Per-step p x p gains of the full-discretization of ``order`` 1 or 2 in low-rank form.

    Ding et al. (2010a, eqs. 9-20; 2010b for the second order): over step k the cutting input
    is a polynomial in s/dt, sum_q f_q (s/dt)^q, and the step is x_{k+1} = Phi0 x_k +
    sum_q Psi_q f_q (``Psi_q = int_0^dt exp(A0 (dt - s)) E (s/dt)^q ds``). The gains are linear
    between the step ends (regenerative Kw = b Wc, process damping Kv = b Pc, delayed
    -b Wd); the reduced state [a; c] = [L x; Lv x] linearly (first order) or, for the
    regenerative part, by the Lagrange polynomial through a_{k-1}, a_k, a_{k+1} (second order;
    the process-damping part stays linear, as in :func:`fdm_assemble`); the delayed
    coordinates linearly. So f_q = Ex_q [a_k; c_k] + Em_q a_{k-1} + sum_d (D0_q X0 + D1_q X1)
    + G_q [a_{k+1}; c_{k+1}], and the implicit end values solve the 2p x 2p system
    (I - sum_q [L; Lv] Psi_q G_q) [a; c]_{k+1} = [L; Lv] (Phi0 x_k + sum_q Psi_q f_q^explicit):
    ``Z`` is its inverse (the Sherman-Morrison-Woodbury form of the implicit step), from
    ``LLPsi[q] = [L; Lv] Psi_q`` (2p x p). Shapes: Ex, G (M, Q, p, 2p); Em (M, Q, p, p);
    D0, D1 (M, groups, Q, p, p); Z (M, 2p, 2p); Q = 3 (first order) or 4.
    """
    M = Wc.shape[0]
    p = Wc.shape[1]
    nd = Wd.shape[1]
    nq = Ex.shape[1]
    if order == 2:
        l0 = np.array([1.0, 0.0, -1.0])
        l1 = np.array([0.0, 0.5, 0.5])
        lm = np.array([0.0, -0.5, 0.5])
    else:
        l0 = np.array([1.0, -1.0, 0.0])
        l1 = np.array([0.0, 1.0, 0.0])
        lm = np.zeros(3)
    lin0 = np.array([1.0, -1.0, 0.0])
    lin1 = np.array([0.0, 1.0, 0.0])
    K0 = np.empty((p, p))
    dK = np.empty((p, p))
    V0 = np.empty((p, p))
    dV = np.empty((p, p))
    A = np.empty((2 * p, 2 * p))
    piv = np.empty(2 * p, dtype=np.int64)
    for k in range(M):
        if not cut[k]:
            continue
        k1 = (k + 1) % M
        for i in range(p):
            for j in range(p):
                K0[i, j] = b * Wc[k, i, j]
                dK[i, j] = b * (Wc[k1, i, j] - Wc[k, i, j])
                V0[i, j] = b * Pc[k, i, j]
                dV[i, j] = b * (Pc[k1, i, j] - Pc[k, i, j])
        for q in range(nq):
            _gain_poly(K0, dK, l0, q, Ex[k, q], 0)
            _gain_poly(V0, dV, lin0, q, Ex[k, q], p)
            _gain_poly(K0, dK, l1, q, G[k, q], 0)
            _gain_poly(V0, dV, lin1, q, G[k, q], p)
            _gain_poly(K0, dK, lm, q, Em[k, q], 0)
        for d in range(nd):
            for i in range(p):
                for j in range(p):
                    K0[i, j] = -b * Wd[k, d, i, j]
                    dK[i, j] = -b * (Wd[k1, d, i, j] - Wd[k, d, i, j])
            for q in range(nq):
                _gain_poly(K0, dK, lin0, q, D0[k, d, q], 0)
                _gain_poly(K0, dK, lin1, q, D1[k, d, q], 0)
        for i in range(2 * p):
            for j in range(2 * p):
                s = 0.0
                for q in range(nq):
                    for l in range(p):
                        s += LLPsi[q, i, l] * G[k, q, l, j]
                A[i, j] = -s
            A[i, i] += 1.0
        inv = np.eye(2 * p)
        if lu_factor(A, piv, 0.0) != 0:
            return SINGULAR
        lu_solve(A, piv, inv)
        Z[k] = inv
    return OK


def warm() -> None:
    """Compile every kernel of this module on tiny inputs."""
    n2, p, M, nd = 2, 1, 4, 1
    A0 = np.array([[0.0, 1.0], [-1.0, -0.1]])
    E = np.array([[0.0], [1.0]])
    L = np.array([[1.0, 0.0]])
    Lv = np.array([[0.0, 1.0]])
    Wd = np.zeros((M, nd, 2, 2))
    Pn = np.zeros((M, 2, 2))
    for averaged in (True, False):
        directional_factors(0.0, 0.5, M, averaged, np.array([0.0]), np.array([0]), np.array([0.0]),
                            np.array([1.0]), 0.0, np.pi, 0.3, Wd, Pn)
    Wc = np.full((M, p, p), 0.1)
    Pc = np.zeros((M, p, p))
    Wdr = np.full((M, nd, p, p), 0.1)
    cut = np.ones(M, dtype=np.bool_)
    P0 = np.eye(n2)
    step_exponential(A0, E, 0.1, P0.copy(), np.empty((n2, p)), np.empty((n2, p)), np.empty((n2, n2)),
                     np.empty((n2, n2)), np.empty((n2, n2)), np.empty((n2, p)), np.empty((n2, p)))
    P = np.empty((M, n2, n2))
    R0 = np.zeros((M, nd, n2, p))
    R1 = np.zeros((M, nd, n2, p))
    Rp = np.zeros((M, n2, p))
    sdm_assemble(0.5, A0, E, L, Lv, Wc, Pc, Wdr, cut, 0.1, P0, P, R0, R1)
    Psi = np.zeros((4, n2, p))
    Psi[0, 1, 0] = 0.1
    fdm_assemble(0.5, P0, Psi, L, Lv, Wc, Pc, Wdr, 2, P, R0, R1, Rp, cut)
    for order, nq in ((1, 3), (2, 4)):
        LLPsi = np.full((nq, 2 * p, p), 0.01)
        lowrank_assemble(0.5, Wc, Pc, Wdr, LLPsi, cut, order, np.zeros((M, nq, p, 2 * p)),
                         np.zeros((M, nq, p, p)), np.zeros((M, nd, nq, p, p)), np.zeros((M, nd, nq, p, p)),
                         np.zeros((M, nq, p, 2 * p)), np.zeros((M, 2 * p, 2 * p)))
