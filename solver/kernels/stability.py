"""numba kernels of the time-domain stability methods (SDM, FDM, matrix-free Floquet).

All of them work on the discretized periodic delay-differential equation of
:mod:`solver.stability.dde`,

    x'(t) = A0 x + b E [W(t) (L x(t) - L x(t - tau_d)) + P(t) Lv x(t)],

whose one-period map (the monodromy matrix) acts on the state ``[x_k, w_{k-1}, ..., w_{k-H}]``
with ``w = L x`` the few delayed coordinates. Each discrete step is

    x_{k+1} = P_k x_k + sum_d (R0_{k,d} X0_{k,d} + R1_{k,d} X1_{k,d}) + Rp_k w_{k-1},

with ``X0, X1`` the delayed coordinates at the ends of the step (linear interpolation between
history samples for delays that are not a whole number of steps). The semi-discretization
(Insperger & Stepan 2004, eqs. 17-24) and the full-discretization (Ding et al. 2010a eqs. 9-20;
Ding et al. 2010b for the second order) only differ in how ``P_k, R0, R1, Rp`` are assembled.

The spectral radius comes from Arnoldi iterations on the action of the monodromy map on a vector
(Saad, Numerical Methods for Large Eigenvalue Problems, 2011, alg. 6.1), with the Hessenberg
eigenvalues from the Francis double-shift QR (Press et al., Numerical Recipes, 2nd ed., sec. 11.6)
and the matrix exponentials from Pade scaling and squaring (Higham 2005, SIAM J. Matrix Anal.
Appl. 26:1179, alg. 2.3 with m <= 9).

Status codes: 0 ok, 1 Arnoldi did not reach its tolerance (best estimate returned), 2 QR failed,
3 the map overflows double precision (violently unstable: the spectral radius is reported as inf),
4 the implicit step of the full-discretization is singular (time step far too large).
"""

from __future__ import annotations

import numpy as np

from ._jit import jit

OK = 0
NOT_CONVERGED = 1
QR_FAILED = 2
OVERFLOW = 3
SINGULAR = 4

#: Krylov vectors before the first convergence check of the dominant Ritz pair
MIN_KRYLOV = 8

# Higham (2005), table 2.3: largest ||A||_1 for which the [m/m] Pade approximant is accurate to
# double precision
_THETA3 = 1.495585217958292e-2
_THETA5 = 2.539398330063230e-1
_THETA7 = 9.504178996162932e-1
_THETA9 = 2.097847961257068


# ------------------------------------------------------------------------------------ dense LA
@jit
def lu_factor(a, piv, tiny):
    """LU factorization with partial pivoting in place (real or complex ``a``).

    Returns 1 if a pivot column is exactly zero, 0 otherwise; with ``tiny`` > 0 such a pivot is
    replaced by ``tiny`` instead (inverse iteration wants a huge, not a failed, solve).
    """
    n = a.shape[0]
    for k in range(n):
        p = k
        big = abs(a[k, k])
        for i in range(k + 1, n):
            if abs(a[i, k]) > big:
                big = abs(a[i, k])
                p = i
        piv[k] = p
        if big == 0.0:
            if tiny <= 0.0:
                return 1
            a[k, k] = tiny
        if p != k:
            for j in range(n):
                t = a[k, j]
                a[k, j] = a[p, j]
                a[p, j] = t
        inv = 1.0 / a[k, k]
        for i in range(k + 1, n):
            a[i, k] *= inv
            f = a[i, k]
            if f != 0.0:
                for j in range(k + 1, n):
                    a[i, j] -= f * a[k, j]
    return 0


@jit
def lu_solve(lu, piv, b):
    """Solve with the factors of :func:`lu_factor`; ``b`` (n, r) is overwritten by the solution."""
    n = lu.shape[0]
    r = b.shape[1]
    for k in range(n):
        p = piv[k]
        if p != k:
            for j in range(r):
                t = b[k, j]
                b[k, j] = b[p, j]
                b[p, j] = t
    for j in range(r):
        for i in range(n):
            s = b[i, j]
            for k in range(i):
                s -= lu[i, k] * b[k, j]
            b[i, j] = s
        for i in range(n - 1, -1, -1):
            s = b[i, j]
            for k in range(i + 1, n):
                s -= lu[i, k] * b[k, j]
            b[i, j] = s / lu[i, i]


@jit
def _matmul(a, b, out):
    n, m = a.shape
    r = b.shape[1]
    for i in range(n):
        for j in range(r):
            out[i, j] = 0.0
        for k in range(m):
            f = a[i, k]
            if f != 0.0:
                for j in range(r):
                    out[i, j] += f * b[k, j]


@jit
def expm(a, out):
    """Matrix exponential of a small dense matrix by Pade scaling and squaring.

    Higham (2005), algorithm 2.3 restricted to degrees 3, 5, 7, 9 (degree 9 with scaling beyond
    theta_9, which keeps the same backward-error bound at one extra squaring at most).
    """
    n = a.shape[0]
    nrm = 0.0
    for j in range(n):
        s = 0.0
        for i in range(n):
            s += abs(a[i, j])
        nrm = max(nrm, s)
    sq = 0
    if nrm <= _THETA3:
        c = np.array([120.0, 60.0, 12.0, 1.0])
    elif nrm <= _THETA5:
        c = np.array([30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0])
    elif nrm <= _THETA7:
        c = np.array([17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0])
    else:
        c = np.array([17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0,
                      2162160.0, 110880.0, 3960.0, 90.0, 1.0])
        if nrm > _THETA9:
            sq = int(np.ceil(np.log2(nrm / _THETA9)))
    scale = 0.5**sq
    x = a * scale
    x2 = np.empty((n, n))
    _matmul(x, x, x2)
    deg = c.size - 1
    # U = x * (sum of odd terms), V = sum of even terms, with powers of x2
    uo = np.zeros((n, n))
    v = np.zeros((n, n))
    pw = np.eye(n)
    tmp = np.empty((n, n))
    for k in range(0, deg // 2 + 1):
        if 2 * k + 1 <= deg:
            uo += c[2 * k + 1] * pw
        v += c[2 * k] * pw
        if k < deg // 2:
            _matmul(pw, x2, tmp)
            pw[:, :] = tmp
    u = np.empty((n, n))
    _matmul(x, uo, u)
    q = v - u
    r = v + u
    piv = np.empty(n, dtype=np.int64)
    lu_factor(q, piv, 0.0)
    lu_solve(q, piv, r)
    for _ in range(sq):
        _matmul(r, r, tmp)
        r[:, :] = tmp
    out[:, :] = r


# ---------------------------------------------------------------------- Hessenberg eigenvalues
@jit
def hessenberg_eigvals(h, n, wr, wi):
    """Eigenvalues of the leading n x n block of the upper Hessenberg ``h`` (destroyed).

    Francis double-shift QR without accumulation (Numerical Recipes 2nd ed., ``hqr``). Returns 0,
    or 2 if an eigenvalue needed more than 60 iterations.
    """
    a = np.zeros((n + 1, n + 1))  # 1-based copy, as in the reference algorithm
    for i in range(n):
        for j in range(n):
            a[i + 1, j + 1] = h[i, j]
    anorm = 0.0
    for i in range(1, n + 1):
        for j in range(max(i - 1, 1), n + 1):
            anorm += abs(a[i, j])
    nn = n
    t = 0.0
    p = q = r = s = w = x = y = z = 0.0
    while nn >= 1:
        its = 0
        while True:
            l = 1
            for ll in range(nn, 1, -1):
                s = abs(a[ll - 1, ll - 1]) + abs(a[ll, ll])
                if s == 0.0:
                    s = anorm
                if abs(a[ll, ll - 1]) + s == s:
                    a[ll, ll - 1] = 0.0
                    l = ll
                    break
            x = a[nn, nn]
            if l == nn:
                wr[nn - 1] = x + t
                wi[nn - 1] = 0.0
                nn -= 1
                break
            y = a[nn - 1, nn - 1]
            w = a[nn, nn - 1] * a[nn - 1, nn]
            if l == nn - 1:
                p = 0.5 * (y - x)
                q = p * p + w
                z = np.sqrt(abs(q))
                x += t
                if q >= 0.0:
                    z = p + (z if p >= 0.0 else -z)
                    wr[nn - 2] = x + z
                    wr[nn - 1] = x + z
                    if z != 0.0:
                        wr[nn - 1] = x - w / z
                    wi[nn - 2] = 0.0
                    wi[nn - 1] = 0.0
                else:
                    wr[nn - 2] = x + p
                    wr[nn - 1] = x + p
                    wi[nn - 2] = -z
                    wi[nn - 1] = z
                nn -= 2
                break
            if its == 60:
                return QR_FAILED
            if its == 10 or its == 20 or its == 40:
                t += x
                for i in range(1, nn + 1):
                    a[i, i] -= x
                s = abs(a[nn, nn - 1]) + abs(a[nn - 1, nn - 2])
                x = 0.75 * s
                y = x
                w = -0.4375 * s * s
            its += 1
            m = nn - 2
            while m >= l:
                z = a[m, m]
                r = x - z
                s = y - z
                p = (r * s - w) / a[m + 1, m] + a[m, m + 1]
                q = a[m + 1, m + 1] - z - r - s
                r = a[m + 2, m + 1]
                s = abs(p) + abs(q) + abs(r)
                p /= s
                q /= s
                r /= s
                if m == l:
                    break
                u = abs(a[m, m - 1]) * (abs(q) + abs(r))
                v = abs(p) * (abs(a[m - 1, m - 1]) + abs(z) + abs(a[m + 1, m + 1]))
                if u + v == v:
                    break
                m -= 1
            for i in range(m + 2, nn + 1):
                a[i, i - 2] = 0.0
                if i != m + 2:
                    a[i, i - 3] = 0.0
            for k in range(m, nn):
                if k != m:
                    p = a[k, k - 1]
                    q = a[k + 1, k - 1]
                    r = 0.0
                    if k != nn - 1:
                        r = a[k + 2, k - 1]
                    x = abs(p) + abs(q) + abs(r)
                    if x != 0.0:
                        p /= x
                        q /= x
                        r /= x
                s = np.sqrt(p * p + q * q + r * r)
                if p < 0.0:
                    s = -s
                if s != 0.0:
                    if k == m:
                        if l != m:
                            a[k, k - 1] = -a[k, k - 1]
                    else:
                        a[k, k - 1] = -s * x
                    p += s
                    x = p / s
                    y = q / s
                    z = r / s
                    q /= p
                    r /= p
                    for j in range(k, nn + 1):
                        p = a[k, j] + q * a[k + 1, j]
                        if k != nn - 1:
                            p += r * a[k + 2, j]
                            a[k + 2, j] -= p * z
                        a[k + 1, j] -= p * y
                        a[k, j] -= p * x
                    mmin = nn if nn < k + 3 else k + 3
                    for i in range(l, mmin + 1):
                        p = x * a[i, k] + y * a[i, k + 1]
                        if k != nn - 1:
                            p += z * a[i, k + 2]
                            a[i, k + 2] -= p * r
                        a[i, k + 1] -= p * q
                        a[i, k] -= p
            if l >= nn - 1:
                break
    return OK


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


# --------------------------------------------------------------------------------- assembly
@jit
def _horner_step(A, h, X, c, out):
    """out = c I + h A X: one Horner step of a series in powers of A h (``out`` is not ``X``)."""
    n = A.shape[0]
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
        _matmul(P, P, tmp)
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
        _matmul(E, K, Ai)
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
            _matmul(Q0, Wd[k, d], R0[k, d])
            _matmul(Q1, Wd[k, d], R1[k, d])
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
        if lu_factor(Fn, piv, 0.0) != 0:
            return SINGULAR
        lu_solve(Fn, piv, rhs)
        P[k] = rhs[:, :n2]
        col = n2
        for d in range(nd):
            R0[k, d] = rhs[:, col:col + p]
            R1[k, d] = rhs[:, col + p:col + 2 * p]
            col += 2 * p
        Rp[k] = rhs[:, col:col + p]
    return OK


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
def monodromy_apply(P, R0, R1, Rp, cut, use_rp, kdel, fdel, L, hist_len, vin, vout, buf):
    """One period of the discrete map applied to the state ``vin`` -> ``vout``.

    State layout: x (2n), then w_{-1}, ..., w_{-H} (p each). ``buf`` (H + M, p) is work space.
    Cost: M small matrix-vector products, no matrix of the state's size is formed.
    """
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


@jit(fastmath={"reassoc", "contract"})  # lets the mode loops run in SIMD lanes (sums reordered)
def lowrank_apply(ph, PsQ, PsV, R4, Lq, Lvv, LLPsi, Ex, Em, D0, D1, G, Z, cut, kdel, fdel,
                  hist_len, vin, vout, buf):
    """One period of the full-discretization map in low-rank form, cost O(n p) per step.

    State as in :func:`monodromy_apply`. Per mode j (entries j and n + j of x): ``ph[:, j]``
    the 2 x 2 block of exp(A0 dt) (row-major), ``PsQ[q p + l, j]``, ``PsV[q p + l, j]`` column l
    of Psi_q, ``R4[r, :, j]`` row r of [L; Lv] exp(A0 dt). ``Lq``, ``Lvv`` (p, n): the non-zero
    halves of L and Lv. Gains of :func:`lowrank_assemble`. Each step is one pass over the modes:
    the reduced coordinates of the new state come from the implicit solve, and the pass
    accumulates [L; Lv] exp(A0 dt) of the new state for the next step.
    """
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


# ------------------------------------------------------------------------------------ Arnoldi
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
def arnoldi_dominant(P, R0, R1, Rp, cut, use_rp, kdel, fdel, L, hist_len, v0, ncv, tol,
                     max_restarts, out, xvec):
    """Dominant multiplier of the map of dense step matrices (:func:`monodromy_apply`)."""
    e2 = np.empty((0, 0))
    e3 = np.empty((0, 0, 0))
    e4 = np.empty((0, 0, 0, 0))
    e5 = np.empty((0, 0, 0, 0, 0))
    return _arnoldi(0, P, R0, R1, Rp, use_rp, e2, e2, e2, e3, e2, e2, e3, e4, e4, e5, e5, e4, e3,
                    cut, kdel, fdel, L, hist_len, v0, ncv, tol, max_restarts, out, xvec)


@jit
def arnoldi_lowrank(ph, PsQ, PsV, R4, Lq, Lvv, LLPsi, Ex, Em, D0, D1, G, Z, cut, kdel, fdel,
                    hist_len, v0, ncv, tol, max_restarts, out, xvec):
    """Dominant multiplier of the low-rank full-discretization map (:func:`lowrank_apply`)."""
    e2 = np.empty((0, 0))
    e3 = np.empty((0, 0, 0))
    e4 = np.empty((0, 0, 0, 0))
    return _arnoldi(1, e3, e4, e4, e3, False, ph, PsQ, PsV, R4, Lq, Lvv, LLPsi, Ex, Em, D0, D1,
                    G, Z, cut, kdel, fdel, Lq, hist_len, v0, ncv, tol, max_restarts, out, xvec)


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
def _arnoldi(kind, P, R0, R1, Rp, use_rp, ph, PsQ, PsV, R4, Lq, Lvv, LLPsi, Ex, Em, D0, D1, G,
             Z, cut, kdel, fdel, L, hist_len, v0, ncv, tol, max_restarts, out, xvec):
    """Dominant eigenvalue of the monodromy map by restarted Arnoldi on its action.

    ``v0`` (state size) is the start vector and receives the real form of the dominant Ritz vector
    (for warm starts). ``out`` = (|mu|, Re mu, Im mu, relative residual); ``xvec`` (complex, of
    any length up to the state size) receives the leading entries of the Ritz vector. A real map has its complex multipliers in conjugate
    pairs of equal modulus, which plain power iteration cannot separate; Arnoldi resolves them.
    """
    N = v0.size
    n2 = xvec.size
    M = P.shape[0] if kind == 0 else Ex.shape[0]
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
                monodromy_apply(P, R0, R1, Rp, cut, use_rp, kdel, fdel, L, hist_len, V[j], w, buf)
            else:
                lowrank_apply(ph, PsQ, PsV, R4, Lq, Lvv, LLPsi, Ex, Em, D0, D1, G, Z, cut, kdel,
                              fdel, hist_len, V[j], w, buf)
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
    """Compile every kernel of this module on tiny inputs."""
    n2, p, M, nd = 2, 1, 4, 1
    A0 = np.array([[0.0, 1.0], [-1.0, -0.1]])
    E = np.array([[0.0], [1.0]])
    L = np.array([[1.0, 0.0]])
    Lv = np.array([[0.0, 1.0]])
    Wd = np.zeros((M, nd, 2, 2))
    Pn = np.zeros((M, 2, 2))
    directional_factors(0.0, 0.5, M, True, np.array([0.0]), np.array([0]), np.array([0.0]),
                        np.array([1.0]), 0.0, np.pi, 0.3, Wd, Pn)
    directional_factors(0.0, 0.5, M, False, np.array([0.0]), np.array([0]), np.array([0.0]),
                        np.array([1.0]), 0.0, np.pi, 0.3, Wd, Pn)
    Wc = np.full((M, p, p), 0.1)
    Pc = np.zeros((M, p, p))
    Wdr = np.full((M, nd, p, p), 0.1)
    cut = np.ones(M, dtype=np.bool_)
    P0 = np.empty((n2, n2))
    expm(A0 * 0.1, P0)
    w0 = np.empty((n2, p))
    w1 = np.empty((n2, p))
    step_exponential(A0, E, 0.1, P0.copy(), w0, w1, np.empty((n2, n2)), np.empty((n2, n2)),
                     np.empty((n2, n2)), np.empty((n2, p)), np.empty((n2, p)))
    P = np.empty((M, n2, n2))
    R0 = np.zeros((M, nd, n2, p))
    R1 = np.zeros((M, nd, n2, p))
    Rp = np.zeros((M, n2, p))
    sdm_assemble(0.5, A0, E, L, Lv, Wc, Pc, Wdr, cut, 0.1, P0, P, R0, R1)
    Psi = np.zeros((4, n2, p))
    Psi[0, 1, 0] = 0.1
    fdm_assemble(0.5, P0, Psi, L, Lv, Wc, Pc, Wdr, 2, P, R0, R1, Rp, cut)
    v0 = np.ones(n2 + p * M)
    out = np.empty(4)
    xv = np.empty(n2, dtype=np.complex128)
    arnoldi_dominant(P, R0, R1, Rp, cut, True, np.array([M]), np.array([0.0]), L, M, v0, 4,
                     1e-8, 1, out, xv)
    for order, nq in ((1, 3), (2, 4)):
        LLPsi = np.full((nq, 2 * p, p), 0.01)
        Ex = np.zeros((M, nq, p, 2 * p))
        G = np.zeros((M, nq, p, 2 * p))
        Em = np.zeros((M, nq, p, p))
        D0 = np.zeros((M, nd, nq, p, p))
        D1 = np.zeros((M, nd, nq, p, p))
        Z = np.zeros((M, 2 * p, 2 * p))
        lowrank_assemble(0.5, Wc, Pc, Wdr, LLPsi, cut, order, Ex, Em, D0, D1, G, Z)
        ph = np.ascontiguousarray(P0.reshape(4, 1))
        PsQ = np.full((nq * p, 1), 0.01)
        R4 = np.full((2 * p, 2, 1), 0.5)
        arnoldi_lowrank(ph, PsQ, PsQ, R4, L[:, :1].copy(), Lv[:, 1:].copy(), LLPsi, Ex, Em, D0,
                        D1, G, Z, cut, np.array([M]), np.array([0.0]), M, v0, 4, 1e-8, 1, out, xv)
