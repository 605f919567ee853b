"""The dense kernels of solver.kernels.linalg against numpy and scipy, on both sides of the sizes
where they switch from loops to BLAS and LAPACK."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from solver.kernels import linalg

SIZES = (4, linalg.BLAS_MIN_SIZE - 1, linalg.BLAS_MIN_SIZE, linalg.LAPACK_MIN_SIZE - 1,
         linalg.LAPACK_MIN_SIZE, 40)


@pytest.mark.parametrize("n", SIZES)
def test_solve_and_product_agree_with_numpy(n):
    rng = np.random.default_rng(n)
    a = np.eye(n) + 0.3 * rng.standard_normal((n, n))
    b = rng.standard_normal((n, n + 3))
    x = b.copy()
    assert linalg.solve(a.copy(), np.empty(n, dtype=np.int64), x) == 0
    # backward-stable solves of a well-conditioned system: a few ulps times the condition number
    np.testing.assert_allclose(x, np.linalg.solve(a, b), rtol=0, atol=1e-12 * np.abs(x).max())
    out = np.empty((n, n + 3))
    linalg.matmul(a, b, out)
    np.testing.assert_allclose(out, a @ b, rtol=0, atol=1e-14 * np.abs(a).max() * np.abs(b).max() * n)


@pytest.mark.parametrize("n", (4, linalg.LAPACK_MIN_SIZE, 40))
def test_a_singular_system_is_reported_on_both_paths(n):
    a = np.eye(n)
    a[:, -1] = 0.0  # an exactly zero pivot column
    assert linalg.solve(a, np.empty(n, dtype=np.int64), np.ones((n, 2))) == 1


@pytest.mark.parametrize("n", SIZES)
def test_expm_agrees_with_scipy(n):
    rng = np.random.default_rng(10 + n)
    a = rng.standard_normal((n, n)) * 3.0 / np.sqrt(n)  # ||a||_1 beyond theta_9: squarings
    out = np.empty((n, n))
    linalg.expm(a, out)
    ref = scipy.linalg.expm(a)
    # both are Pade approximants with backward error below the unit roundoff (Higham 2005)
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-11 * np.abs(ref).max())


@pytest.mark.parametrize("k", (8, 24, 48))
def test_hessenberg_eigenvalues_agree_with_numpy(k):
    rng = np.random.default_rng(k)
    h = np.triu(rng.standard_normal((k, k)), -1)
    wr, wi = np.empty(k), np.empty(k)
    assert linalg.hessenberg_eigvals(h.copy(), k, wr, wi) == 0
    mine = wr + 1j * wi
    ref = np.linalg.eigvals(h)
    gap = np.abs(mine[:, None] - ref[None, :]).min(axis=1)
    assert gap.max() < 1e-10 * np.abs(ref).max()
    assert np.abs(ref[:, None] - mine[None, :]).min(axis=1).max() < 1e-10 * np.abs(ref).max()
