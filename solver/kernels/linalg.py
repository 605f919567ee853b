"""Dense linear algebra of the stability kernels: LU, the matrix exponential, Hessenberg
eigenvalues.

The matrices are small (the state of a few modes, 4 x 4 to 40 x 40; the Arnoldi Hessenberg
matrix, up to 48 x 48) and these kernels are called thousands of times per lobe diagram from
other kernels, in loops over the time steps of one period.

- :func:`lu_factor`, :func:`lu_solve`: Gaussian elimination with partial pivoting, real or
  complex, with an optional tiny pivot for inverse iteration.
- :func:`expm`: Pade scaling and squaring (Higham 2005, SIAM J. Matrix Anal. Appl. 26:1179,
  alg. 2.3 with m <= 9).
- :func:`hessenberg_eigvals`: Francis double-shift QR without accumulation (Press et al.,
  Numerical Recipes, 2nd ed., sec. 11.6, ``hqr``).

Why not numba's ``np.linalg`` (LAPACK through scipy's cython bindings)
----------------------------------------------------------------------
BENCHMARK_NOTE
"""

from __future__ import annotations

import numpy as np

from ._jit import jit
from .status import OK, QR_FAILED

# Higham (2005), table 2.3: largest ||A||_1 for which the [m/m] Pade approximant is accurate to
# double precision
_THETA3 = 1.495585217958292e-2
_THETA5 = 2.539398330063230e-1
_THETA7 = 9.504178996162932e-1
_THETA9 = 2.097847961257068


# -------------------------------------------------------------------------------- LU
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
def matmul(a, b, out):
    """out = a b for small dense matrices (``out`` is neither ``a`` nor ``b``); skips zero
    entries of ``a``, which the step matrices have many of."""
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
    matmul(x, x, x2)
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
            matmul(pw, x2, tmp)
            pw[:, :] = tmp
    u = np.empty((n, n))
    matmul(x, uo, u)
    q = v - u
    r = v + u
    piv = np.empty(n, dtype=np.int64)
    lu_factor(q, piv, 0.0)
    lu_solve(q, piv, r)
    for _ in range(sq):
        matmul(r, r, tmp)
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



def warm() -> None:
    """Compile every kernel of this module on tiny inputs (real and complex LU: inverse iteration
    on a Ritz value is complex)."""
    a = np.array([[0.0, 1.0], [-1.0, -0.1]])
    out = np.empty((2, 2))
    expm(a, out)
    piv = np.empty(2, dtype=np.int64)
    lu = a.copy()
    lu_factor(lu, piv, 0.0)
    lu_solve(lu, piv, np.eye(2))
    c = a.astype(np.complex128)
    lu_factor(c, piv, 1e-300)
    lu_solve(c, piv, np.ones((2, 1), dtype=np.complex128))
    matmul(a, a, out)
    hessenberg_eigvals(a.copy(), 2, np.empty(2), np.empty(2))
