"""The hand-written dense kernels of :mod:`solver.kernels.linalg` against numba's ``np.linalg``.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/kernel_linalg.py`` (the script sets it too).

Every operation is timed (process CPU time, so that other load on a shared machine counts
less) inside a compiled loop, as the stability kernels call it (from other
kernels, never from Python), on the sizes they use: the state of one to twenty modes (4 x 4 to
40 x 40) for the solve and the exponential, the Arnoldi Hessenberg matrix (8 to 48) for the
eigenvalues. Per call, best of 5 repeats:

- solve: ``lu_factor`` + ``lu_solve`` (n right-hand sides, as in the full-discretization step)
  against ``np.linalg.solve`` (LAPACK ``dgesv``); both start from a copy of the inputs.
- matmul: ``matmul_loops`` (the products of the exponentials and of the SDM assembly) against
  ``np.dot`` into the output (BLAS ``dgemm``); ``matmul`` takes the faster of the two by size.
- expm: ``expm`` against the same Pade scaling and squaring written with ``@`` (BLAS ``dgemm``)
  and ``np.linalg.solve``: numba has no ``expm``, so this is what using LAPACK would mean.
- eigvals: ``hessenberg_eigvals`` against ``np.linalg.eigvals`` (LAPACK ``zgeev``) of the
  complex copy: numba's ``eigvals`` of a real matrix raises when an eigenvalue is complex (the
  Hessenberg matrices of a lightly damped map always have complex pairs), so the real ``dgeev``
  is not available.

The ratio is the hand-written time over the ``np.linalg`` time (below 1: the hand-written kernel
is faster). The results of both agree to the printed relative difference.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import time  # noqa: E402

import numpy as np  # noqa: E402

from solver.kernels import linalg  # noqa: E402
from solver.kernels._jit import jit  # noqa: E402

REPEATS = 5


@jit
def _expm_lapack(a):
    """Higham (2005) alg. 2.3, degrees 3-9 as in ``linalg.expm``, with BLAS and LAPACK."""
    n = a.shape[0]
    nrm = np.max(np.sum(np.abs(a), axis=0))
    sq = 0
    if nrm <= linalg._THETA3:
        c = np.array([120.0, 60.0, 12.0, 1.0])
    elif nrm <= linalg._THETA5:
        c = np.array([30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0])
    elif nrm <= linalg._THETA7:
        c = np.array([17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0])
    else:
        c = np.array([17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0,
                      2162160.0, 110880.0, 3960.0, 90.0, 1.0])
        if nrm > linalg._THETA9:
            sq = int(np.ceil(np.log2(nrm / linalg._THETA9)))
    x = a * 0.5**sq
    x2 = x @ x
    deg = c.size - 1
    uo = np.zeros((n, n))
    v = np.zeros((n, n))
    pw = np.eye(n)
    for k in range(0, deg // 2 + 1):
        if 2 * k + 1 <= deg:
            uo += c[2 * k + 1] * pw
        v += c[2 * k] * pw
        if k < deg // 2:
            pw = pw @ x2
    u = x @ uo
    r = np.ascontiguousarray(np.linalg.solve(v - u, v + u))
    for _ in range(sq):
        r = r @ r
    return r


@jit
def _loop_solve_hand(a, b, count, out):
    n = a.shape[0]
    lu = np.empty_like(a)
    piv = np.empty(n, dtype=np.int64)
    for _ in range(count):
        lu[:, :] = a
        out[:, :] = b
        linalg.lu_factor(lu, piv, 0.0)
        linalg.lu_solve(lu, piv, out)


@jit
def _loop_solve_lapack(a, b, count, out):
    for _ in range(count):
        out[:, :] = np.linalg.solve(a, b)


@jit
def _loop_matmul_hand(a, b, count, out):
    for _ in range(count):
        linalg.matmul_loops(a, b, out)


@jit
def _loop_matmul_blas(a, b, count, out):
    for _ in range(count):
        np.dot(a, b, out)


@jit
def _loop_expm_hand(a, count, out):
    for _ in range(count):
        linalg.expm(a, out)


@jit
def _loop_expm_lapack(a, count, out):
    for _ in range(count):
        out[:, :] = _expm_lapack(a)


@jit
def _loop_eig_hand(h, count, wr, wi):
    k = h.shape[0]
    hc = np.empty_like(h)
    for _ in range(count):
        hc[:, :] = h
        linalg.hessenberg_eigvals(hc, k, wr, wi)


@jit
def _loop_eig_lapack(h, count, w):
    for _ in range(count):
        w[:] = np.linalg.eigvals(h.astype(np.complex128))


def _time(func, args, count):
    """Best per-call time [s] of ``func(*args_before_count, count, *args_after)``."""
    before, after = args
    func(*before, 1, *after)  # compile
    best = np.inf
    for _ in range(REPEATS):
        t0 = time.process_time()
        func(*before, count, *after)
        best = min(best, time.process_time() - t0)
    return best / count


def _modal_state(n2: int, rng) -> np.ndarray:
    """A0 dt of n2 / 2 modes (600 Hz to 4 kHz, 2 % damping) over one SDM step of 40 per tooth
    period at 10 000 rpm, 2 flutes."""
    n = n2 // 2
    wn = 2 * np.pi * np.geomspace(600.0, 4000.0, n)
    zeta = np.full(n, 0.02)
    a = np.zeros((n2, n2))
    a[:n, n:] = np.eye(n)
    a[n:, :n] = -np.diag(wn**2)
    a[n:, n:] = -np.diag(2 * zeta * wn)
    # mass-normalised coupling of the modes through the cutting force
    a[n:, :n] += 0.05 * wn[:, None] * wn[None, :] * rng.standard_normal((n, n))
    dt = 60.0 / 10000.0 / 2 / 40
    return a * dt


def main() -> None:
    rng = np.random.default_rng(3)
    rows = []
    for n in (4, 8, 16, 24, 40):
        count = max(200, 200000 // n**2)
        a = np.eye(n) + 0.3 * rng.standard_normal((n, n))
        b = rng.standard_normal((n, n))
        xh = np.empty((n, n))
        xl = np.empty((n, n))
        th = _time(_loop_solve_hand, ((a, b), (xh,)), count)
        tl = _time(_loop_solve_lapack, ((a, b), (xl,)), count)
        rows.append(("solve", n, th, tl, np.max(np.abs(xh - xl)) / np.max(np.abs(xl))))
        th = _time(_loop_matmul_hand, ((a, b), (xh,)), count)
        tl = _time(_loop_matmul_blas, ((a, b), (xl,)), count)
        rows.append(("matmul", n, th, tl, np.max(np.abs(xh - xl)) / np.max(np.abs(xl))))
        e = _modal_state(n, rng)
        eh = np.empty((n, n))
        el = np.empty((n, n))
        th = _time(_loop_expm_hand, ((e,), (eh,)), count)
        tl = _time(_loop_expm_lapack, ((e,), (el,)), count)
        rows.append(("expm", n, th, tl, np.max(np.abs(eh - el)) / np.max(np.abs(el))))
    for k in (8, 16, 24, 48):
        count = max(100, 100000 // k**2)
        h = np.triu(rng.standard_normal((k, k)), -1)
        wr = np.empty(k)
        wi = np.empty(k)
        w = np.empty(k, dtype=np.complex128)
        th = _time(_loop_eig_hand, ((h,), (wr, wi)), count)
        tl = _time(_loop_eig_lapack, ((h,), (w,)), count)
        # each eigenvalue of one against the nearest of the other (the orders differ)
        hand = wr + 1j * wi
        gap = np.max(np.min(np.abs(hand[:, None] - w[None, :]), axis=1))
        rows.append(("eigvals", k, th, tl, gap / np.max(np.abs(w))))
    print(f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}; per call, best of {REPEATS}")
    print(f"{'operation':10s} {'n':>4s} {'hand [us]':>10s} {'np.linalg [us]':>15s} {'ratio':>7s} {'rel. diff':>10s}")
    order = ("solve", "matmul", "expm", "eigvals")
    rows.sort(key=lambda r: (order.index(r[0]), r[1]))
    for name, n, th, tl, diff in rows:
        print(f"{name:10s} {n:4d} {th * 1e6:10.2f} {tl * 1e6:15.2f} {th / tl:7.2f} {diff:10.1e}")


if __name__ == "__main__":
    main()
