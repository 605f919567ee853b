"""Dense linear algebra of the stability kernels: LU and linear solves, products, the matrix
exponential, Hessenberg eigenvalues.

The matrices are small (the state of one to twenty modes, 4 x 4 to 40 x 40; the Arnoldi
Hessenberg matrix, up to 48 x 48) and these kernels are called thousands of times per lobe
diagram from other kernels, in loops over the time steps of one period.

- :func:`lu_factor`, :func:`lu_solve`: Gaussian elimination with partial pivoting, real or
  complex, with an optional tiny pivot for inverse iteration; :func:`solve` picks them or LAPACK
  by size.
- :func:`matmul`: loops (skipping zeros) or BLAS by size.
- :func:`expm`: Pade scaling and squaring (Higham 2005, SIAM J. Matrix Anal. Appl. 26:1179,
  alg. 2.3 with m <= 9).
- :func:`hessenberg_eigvals`: Francis double-shift QR without accumulation (Press et al.,
  Numerical Recipes, 2nd ed., sec. 11.6, ``hqr``).

Hand-written loops or numba's ``np.linalg`` (LAPACK and BLAS through scipy)
---------------------------------------------------------------------------
``benchmarks/kernel_linalg.py`` times both inside compiled loops, as the kernels call them
(``OPENBLAS_NUM_THREADS=1``, CPU time per call, best of 5; hand / LAPACK on a shared two-core
machine, Dec 2026):

=========  ==============================  ==============================  =================
size       solve (LU vs ``dgesv``)         product (loops vs ``dgemm``)    eigenvalues
=========  ==============================  ==============================  =================
4          0.26 vs 0.68 us (0.38)          0.04 vs 0.11 us (0.38)          --
8          1.40 vs 1.45 us (0.97)          0.20 vs 0.16 us (1.31)          5.6 vs 27 us (0.21)
16         6.8 vs 4.6 us (1.48)            0.89 vs 0.47 us (1.89)          29 vs 133 us (0.21)
24         18.9 vs 12.5 us (1.52)          2.4 vs 1.3 us (1.88)            57 vs 435 us (0.13)
40 (48)    83 vs 28 us (2.94)              11.8 vs 4.5 us (2.64)           434 vs 1179 us (0.37)
=========  ==============================  ==============================  =================

So neither wins everywhere, and the kernels take each where it is faster:

- Below 8 x 8 (one or two modes, the common case of SDM and FDM) the call overhead of LAPACK
  and BLAS (argument checks, copies to Fortran order, the allocation of the result) costs more
  than the arithmetic: the loops are 2.6 times faster. From :data:`BLAS_MIN_SIZE` on
  :func:`matmul` calls BLAS, from :data:`LAPACK_MIN_SIZE` on :func:`solve` calls LAPACK (1.5 to
  3 times faster at 16 to 40). This took the SDM lobes of 12 modes (20 speeds, 40 steps) from
  0.59 s to 0.33 s of CPU time and the FDM ones from 0.47 s to 0.39 s, results equal to
  4e-9 relative (the boundary tracer's tolerance is 1e-4), and left 2 and 4 modes unchanged
  (measured against the same kernels with both thresholds set above 40).
- The eigenvalues stay hand-written at every size: numba's ``np.linalg.eigvals`` of a real
  matrix raises when an eigenvalue is complex (the Hessenberg matrix of a lightly damped map
  always has complex pairs), so LAPACK means ``zgeev`` of a complex copy, 3 to 8 times slower
  than the real double-shift QR.
- The complex LU of the Ritz vector (inverse iteration, a tiny pivot where LAPACK would fail)
  stays hand-written; it runs once per convergence check.
"""

from __future__ import annotations

import numpy as np

from ._jit import jit
from .status import OK, QR_FAILED

#: products whose every dimension is at least this go to BLAS ``dgemm`` (``np.dot``), faster
#: from there on; smaller ones stay in :func:`matmul_loops` (benchmarks/kernel_linalg.py)
BLAS_MIN_SIZE = 8
#: systems of at least this order go to LAPACK ``dgesv`` (``np.linalg.solve``), faster from
#: there on; smaller ones to :func:`lu_factor` and :func:`lu_solve`
LAPACK_MIN_SIZE = 16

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
def solve(a, piv, b):
    """Solve a x = b for the real ``a`` (n, n), destroyed, and ``b`` (n, r), overwritten by x;
    ``piv`` (n,) is work space. Returns 1 if ``a`` is singular, 0 otherwise.

    LAPACK from :data:`LAPACK_MIN_SIZE` on, which also refuses a matrix that is not finite
    (returned as singular: no step map can be built from it either).
    """
    if a.shape[0] >= LAPACK_MIN_SIZE:
        try:
            b[:, :] = np.linalg.solve(a, b)
        except Exception:  # numba raises LinAlgError for a singular or non-finite matrix
            return 1
        return 0
    if lu_factor(a, piv, 0.0) != 0:
        return 1
    lu_solve(a, piv, b)
    return 0


@jit(inline="always")  # the small products of the assembly: no call overhead
def matmul_loops(a, b, out):
    """out = a b by loops (``out`` is neither ``a`` nor ``b``); skips zero entries of ``a``,
    which the step matrices have many of."""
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
def matmul(a, b, out):
    """out = a b for small dense matrices (``out`` is neither ``a`` nor ``b``): BLAS from
    :data:`BLAS_MIN_SIZE` on, :func:`matmul_loops` below."""
    if min(a.shape[0], a.shape[1], b.shape[1]) >= BLAS_MIN_SIZE:
        np.dot(a, b, out)
    else:
        matmul_loops(a, b, out)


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
    solve(q, piv, r)  # V - U is far from singular for ||x||_1 <= theta_m (Higham, sec. 2)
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
    solve(a.copy(), piv, np.eye(2))
    matmul(a, a, out)
    hessenberg_eigvals(a.copy(), 2, np.empty(2), np.empty(2))
