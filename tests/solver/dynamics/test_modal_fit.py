"""Synthetic truth for the modal fit: FRFs made from known modes plus noise give the modes back
(frequency within 0.5 %, damping within 10 %, stiffness within 5 %, the acceptance tolerances)."""

from __future__ import annotations

import numpy as np
import pytest

from solver.dynamics.modal_fit import fit_modes, lscf_poles, synthesize_frf
from solver.errors import InvalidInputError
from solver.model import Frf, ModalSet

F = np.arange(0.0, 5000.0 + 1, 2.5)


def _frfs(truth, pairs, noise, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for e, r in pairs:
        g = synthesize_frf(truth, F, e, r)
        s = noise * np.abs(g).max() / np.sqrt(2)
        out.append(Frf(e, r, F, g + s * (rng.standard_normal(F.size) + 1j * rng.standard_normal(F.size))))
    return out


def _match(fit, truth):
    """Index of the fitted mode nearest in frequency to each true mode."""
    return [int(np.argmin(np.abs(fit.modes.omega_n - w))) for w in truth.omega_n]


def _assert_recovered(fit, truth, k_eff=None):
    idx = _match(fit, truth)
    assert fit.modes.count == truth.count  # automatic order: no spurious or missing mode
    k_true = truth.stiffness if k_eff is None else k_eff
    for j, i in enumerate(idx):
        assert fit.modes.omega_n[i] == pytest.approx(truth.omega_n[j], rel=0.005)
        assert fit.modes.zeta[i] == pytest.approx(truth.zeta[j], rel=0.10)
        assert fit.modes.stiffness[i] == pytest.approx(k_true[j], rel=0.05)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_two_modes_in_x_automatic_order(seed):
    truth = ModalSet(2 * np.pi * np.array([1250.0, 2834.0]), np.array([0.05, 0.03]),
                     np.array([3e7, 1e7]), np.array([[1.0, 0, 0], [1.0, 0, 0]]))
    # 2 % of the peak as complex noise: a poor hammer test, still well above what the tolerances need
    fit = fit_modes(_frfs(truth, [("x", "x")], 0.02, seed))
    _assert_recovered(fit, truth)
    assert np.all(fit.modes.direction[:, 0] == 1.0)
    assert fit.overall_error < 0.1 and np.all(fit.mode_error < 0.15)


def test_oblique_modes_from_xx_yy_and_cross_term():
    d2 = np.array([0.8, 0.6, 0.0])
    truth = ModalSet(2 * np.pi * np.array([1250.0, 2834.0, 3300.0]), np.array([0.05, 0.03, 0.02]),
                     np.array([3e7, 1e7, 2e7]), np.array([[1.0, 0, 0], d2, [0, 1.0, 0]]))
    fit = fit_modes(_frfs(truth, [("x", "x"), ("y", "y"), ("x", "y")], 0.01))
    _assert_recovered(fit, truth)
    i = _match(fit, truth)[1]
    # the oblique direction comes back from the cross term (sign fixed by convention)
    np.testing.assert_allclose(fit.modes.direction[i], d2, atol=0.01)


def test_driving_point_only_sees_the_projected_stiffness():
    # an oblique mode seen in xx alone acts like k / dx^2: that is what a fit must report
    d = np.array([0.8, 0.6, 0.0])
    truth = ModalSet(np.array([2 * np.pi * 2834.0]), np.array([0.03]), np.array([1e7]), d[None, :])
    fit = fit_modes(_frfs(truth, [("x", "x")], 0.01))
    _assert_recovered(fit, truth, k_eff=np.array([1e7 / 0.64]))


def test_separate_directions_without_cross_term():
    truth = ModalSet(2 * np.pi * np.array([2834.0, 2900.0]), np.array([0.03, 0.025]),
                     np.array([1e7, 1.4e7]), np.array([[1.0, 0, 0], [0, 1.0, 0]]))
    fit = fit_modes(_frfs(truth, [("x", "x"), ("y", "y")], 0.01))
    _assert_recovered(fit, truth)
    assert len(fit.diagrams) == 2 and {d.group for d in fit.diagrams} == {"x", "y"}


def test_fixed_number_of_modes():
    truth = ModalSet(2 * np.pi * np.array([1250.0, 2834.0]), np.array([0.05, 0.03]),
                     np.array([3e7, 1e7]), np.array([[1.0, 0, 0], [1.0, 0, 0]]))
    fit = fit_modes(_frfs(truth, [("x", "x")], 0.01), n_modes=1)
    # asked for one mode, the fit keeps the dominant (most flexible) one
    assert fit.modes.count == 1
    assert fit.modes.omega_n[0] == pytest.approx(2 * np.pi * 2834.0, rel=0.005)


def test_lscf_converges_with_order_on_noise_free_data():
    # the z-domain rational model only approximates a continuous-time mode; on noise-free data
    # the pole error must fall as the order grows (convergence), to ~1e-6 by order 8
    truth = ModalSet(np.array([2 * np.pi * 2000.0]), np.array([0.02]), np.array([1e7]), np.eye(3)[:1])
    g = synthesize_frf(truth, F[1:], "x", "x")
    errs = []
    for order in (2, 4, 6, 8):
        s = lscf_poles([F[1:]], [g], order, F[-1])
        p = s[np.argmin(np.abs(np.abs(s) - truth.omega_n[0]))]
        errs.append(abs(-p.real / abs(p) - 0.02) / 0.02 + abs(abs(p) - truth.omega_n[0]) / truth.omega_n[0])
    assert all(b < a for a, b in zip(errs, errs[1:]))
    assert errs[-1] < 1e-5


def test_invalid_input():
    with pytest.raises(InvalidInputError):
        fit_modes([])
    bad = Frf("x", "x", F, np.full(F.size, np.nan + 0j))
    with pytest.raises(InvalidInputError, match="non-finite"):
        fit_modes([bad])
