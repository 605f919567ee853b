"""Zero-order approximation (Altintas & Budak 1995) against closed forms and against itself.

Closed forms used below. For full-immersion slotting (entry 0, exit pi) the average directional
factors are (Altintas & Budak 1995, with Kr = K_r / K_t)

    alpha_xx = alpha_yy = -pi Kr,   alpha_xy = -pi,   alpha_yx = +pi.

The ZOA limit for an eigenvalue lam of [alpha][G] is a = 2 pi / (N K_t Re lam).

- One mode in x: lam = -pi Kr G, so a(omega) = -2 / (N K_r Re G(omega)) with K_r absolute, and
  its minimum, at Re G = -1 / (4 k zeta (1 + zeta)), is a_min = 8 k zeta (1 + zeta) / (N K_r).
- Equal modes in x and y: lam = pi (-Kr +- i) G, so a(omega) = 2 / (N K_t (-Kr Re G -+ Im G)).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from solver import spec
from solver.errors import InvalidInputError
from solver.kernels import frequency as kern
from solver.model import Frf, ModalSet
from solver.stability import build_problem
from solver.stability.frf import directional_matrix
from solver.stability.zoa import lobes_zoa, oriented_receptance

FN, ZETA, K = 922.0, 0.011, 1340049.6
KT, KR = 600e6, 200e6


def _problem(radial_mm=10.0, directions=("x",), flutes=2, pitch=None, extra_modes=(), frf=None):
    modes = [
        {"frequency_hz": FN, "damping_ratio": ZETA, "stiffness_n_per_m": K, "direction": d}
        for d in directions
    ] + list(extra_modes)
    machine = {"modes": modes} if frf is None else {"modes": [], "frf": frf}
    s = spec.System.model_validate({
        "tool": {"diameter_mm": 10.0, "flutes": flutes, "pitch_angles_deg": pitch},
        "cutting": {"kt_n_per_mm2": KT / 1e6, "kr_n_per_mm2": KR / 1e6},
        "machine": machine,
    })
    o = spec.Operation(radial_depth_mm=radial_mm, feed_per_tooth_mm=0.1, milling="down")
    return build_problem(spec.system_to_si(s, o))


def _g(omega):
    r = omega / (2 * np.pi * FN)
    return 1.0 / (K * (1 - r**2 + 2j * ZETA * r))


def _rad(rpm):
    return np.asarray(rpm, dtype=float) * 2 * np.pi / 60


def test_slot_directional_factors_are_the_closed_form():
    kr = KR / KT
    a = directional_matrix(0.0, np.pi, kr)
    np.testing.assert_allclose(a, [[-np.pi * kr, -np.pi], [np.pi, -np.pi * kr]], atol=1e-12)


def test_single_x_mode_slot_every_lobe_point_is_the_closed_form():
    res = lobes_zoa(_problem(), _rad(np.linspace(4000, 25000, 300)), 0.01)
    assert res.lobes
    for lobe in res.lobes:
        omega_c = 2 * np.pi * lobe.chatter_freq
        expected = -2.0 / (2 * KR * _g(omega_c).real)
        np.testing.assert_allclose(lobe.depth, expected, rtol=1e-10)


def test_single_x_mode_slot_minimum_is_the_closed_form():
    a_min = 8 * K * ZETA * (1 + ZETA) / (2 * KR)
    # a dense speed grid over the lobe k = 1 bottom: the envelope minimum is the lobe minimum up
    # to the speed step and the 2000-point frequency grid (relative error well below 1e-4)
    res = lobes_zoa(_problem(), _rad(np.linspace(14500, 17500, 3001)), 0.01)
    assert np.nanmin(res.depth_limit) == pytest.approx(a_min, rel=2e-4)
    assert np.nanmin(res.depth_limit) >= a_min * (1 - 1e-9)


def test_equal_xy_modes_slot_matches_the_closed_form():
    kr = KR / KT
    res = lobes_zoa(_problem(directions=("x", "y")), _rad(np.linspace(4000, 25000, 400)), 0.01)
    for lobe in res.lobes:
        g = _g(2 * np.pi * lobe.chatter_freq)
        plus = 2.0 / (2 * KT * (-kr * g.real - g.imag))
        minus = 2.0 / (2 * KT * (-kr * g.real + g.imag))
        err = np.minimum(np.abs(lobe.depth / plus - 1), np.abs(lobe.depth / minus - 1))
        assert err.max() < 1e-9
    # smallest limit over all frequencies: maximise -Kr Re G - Im G (Im G < 0 above 0 Hz)
    w_n = 2 * np.pi * FN
    best = minimize_scalar(lambda w: kr * _g(w).real + _g(w).imag, bounds=(0.9 * w_n, 1.1 * w_n),
                           method="bounded", options={"xatol": 1e-6})
    a_min = 2.0 / (2 * KT * -best.fun)
    dense = lobes_zoa(_problem(directions=("x", "y")), _rad(np.linspace(12000, 20000, 4001)), 0.01)
    assert np.nanmin(dense.depth_limit) == pytest.approx(a_min, rel=2e-4)


def test_lobe_speeds_follow_the_phase_relation():
    problem = _problem(radial_mm=0.5)
    res = lobes_zoa(problem, _rad(np.linspace(5000, 25000, 201)), 0.01)
    lam = oriented_receptance(problem)
    for lobe in res.lobes:
        w = 2 * np.pi * lobe.chatter_freq
        lam_i = np.array([np.interp(w, lam.omega, lam.lam[b].real) + 1j * np.interp(w, lam.omega, lam.lam[b].imag)
                          for b in range(2)])
        # one of the branches gives omega_c T = pi + 2 arg(lam) + 2 k pi (Altintas & Budak 1995)
        t = 2 * np.pi / (2 * lobe.omega_spindle)
        phase = w * t - 2 * np.pi * lobe.lobe_number
        err = np.min(np.abs(phase[None] - (np.pi + 2 * np.angle(lam_i))), axis=0)
        assert np.median(err) < 1e-6


def test_variable_pitch_scan_agrees_with_the_lobe_envelope_for_uniform_pitch():
    # two independent evaluations of the same zero-order equation: per lobe number along the
    # frequency axis, and per speed by root bracketing of Im q (Altintas, Engin & Budak 1999)
    problem = _problem(radial_mm=0.5)
    speeds = _rad(np.linspace(5000, 25000, 401))
    env = lobes_zoa(problem, speeds, 0.02)
    orr = oriented_receptance(problem)
    depth = np.full(speeds.size, np.inf)
    freq = np.zeros(speeds.size)
    kern.zoa_pitch_scan(orr.omega, orr.lam, np.full(2, np.pi), KT, speeds, depth, freq)
    rel = np.abs(depth / env.depth_limit - 1)
    # both interpolate linearly on the same frequency grid, one along lobes, one along speeds:
    # they agree to interpolation error, largest on the near-vertical flanks
    assert np.median(rel) < 1e-4
    assert np.percentile(rel, 99) < 1e-2
    assert np.median(np.abs(freq / (2 * np.pi) - env.chatter_freq)) < 0.01


def test_variable_pitch_close_to_uniform_tends_to_uniform():
    speeds = _rad(np.linspace(5000, 25000, 101))
    uni = lobes_zoa(_problem(radial_mm=0.5), speeds, 0.02)
    var = lobes_zoa(_problem(radial_mm=0.5, pitch=[180.00001, 179.99999]), speeds, 0.02)
    assert var.lobes is None and uni.lobes
    rel = np.abs(var.depth_limit / uni.depth_limit - 1)
    assert np.median(rel) < 1e-4 and np.percentile(rel, 95) < 5e-3


def test_variable_pitch_raises_the_lobe_bottom_it_is_tuned_against():
    # unequal delays break the phase lock of the regeneration: at the bottom of the uniform
    # cutter's lobe near 10000 rpm (4 flutes, 922 Hz) the 70/110 deg cutter doubles the limit,
    # while far below it (many waves per tooth) the pitch hardly matters (Altintas, Engin & Budak
    # 1999)
    tuned = _rad(np.linspace(9000, 11000, 300))
    uni = lobes_zoa(_problem(flutes=4, directions=("x", "y")), tuned, 0.05)
    var = lobes_zoa(_problem(flutes=4, directions=("x", "y"), pitch=[70.0, 110.0, 70.0, 110.0]), tuned, 0.05)
    assert np.nanmin(var.depth_limit) > 1.8 * np.nanmin(uni.depth_limit)
    slow = _rad(np.linspace(3000, 6000, 300))
    uni = lobes_zoa(_problem(flutes=4, directions=("x", "y")), slow, 0.05)
    var = lobes_zoa(_problem(flutes=4, directions=("x", "y"), pitch=[70.0, 110.0, 70.0, 110.0]), slow, 0.05)
    assert np.nanmin(var.depth_limit) == pytest.approx(np.nanmin(uni.depth_limit), rel=0.02)


def _synthetic_frf(modes: ModalSet, pairs, f_hz):
    g = modes.receptance(2 * np.pi * f_hz)
    idx = {"x": 0, "y": 1}
    return [
        {"excitation": e, "response": r, "frequency_hz": f_hz.tolist(),
         "real_m_per_n": g[:, idx[r], idx[e]].real.tolist(), "imag_m_per_n": g[:, idx[r], idx[e]].imag.tolist()}
        for r, e in pairs
    ]


def test_zoa_from_a_measured_frf_equals_zoa_from_its_modes():
    oblique = {"frequency_hz": 1400.0, "damping_ratio": 0.02, "stiffness_n_per_m": 4e6, "direction": [0.6, 0.8, 0.0]}
    y_mode = {"frequency_hz": 1100.0, "damping_ratio": 0.015, "stiffness_n_per_m": 2.5e6, "direction": "y"}
    modal = _problem(radial_mm=3.0, extra_modes=[y_mode, oblique])
    f_hz = np.arange(100.0, 3500.0, 0.1)
    # only xy of the cross terms: yx must come from reciprocity
    frf = _synthetic_frf(modal.modes, [("x", "x"), ("y", "y"), ("x", "y")], f_hz)
    measured = _problem(radial_mm=3.0, frf=frf)
    speeds = _rad(np.linspace(5000, 25000, 401))
    a = lobes_zoa(modal, speeds, 0.02)
    b = lobes_zoa(measured, speeds, 0.02)
    both = np.isfinite(a.depth_limit)
    assert both.sum() > 300 and np.array_equal(both, np.isfinite(b.depth_limit))
    rel = np.abs(b.depth_limit[both] / a.depth_limit[both] - 1)
    # different frequency grids (0.1 Hz measured vs the modal asinh grid), both linear: the
    # boundaries agree to interpolation error
    assert np.median(rel) < 1e-4
    assert np.percentile(rel, 99) < 5e-3
    assert np.median(np.abs(b.chatter_freq[both] - a.chatter_freq[both])) < 0.05


def test_cross_terms_matter():
    # dropping the measured cross receptance of an oblique mode changes the lobes: the FRF path
    # really uses xy/yx
    oblique = {"frequency_hz": 1000.0, "damping_ratio": 0.02, "stiffness_n_per_m": 2e6, "direction": [0.6, 0.8, 0.0]}
    modal = _problem(radial_mm=3.0, directions=(), extra_modes=[oblique])
    f_hz = np.arange(100.0, 3000.0, 0.1)
    full = _problem(radial_mm=3.0, frf=_synthetic_frf(modal.modes, [("x", "x"), ("y", "y"), ("x", "y")], f_hz))
    diag = _problem(radial_mm=3.0, frf=_synthetic_frf(modal.modes, [("x", "x"), ("y", "y")], f_hz))
    speeds = _rad(np.linspace(5000, 20000, 101))
    a = lobes_zoa(full, speeds, 0.05).depth_limit
    b = lobes_zoa(diag, speeds, 0.05).depth_limit
    assert np.nanmedian(np.abs(b / a - 1)) > 0.05


def test_invalid_inputs_name_the_field():
    problem = _problem()
    with pytest.raises(InvalidInputError, match="omega_spindle"):
        lobes_zoa(problem, np.array([1000.0, -5.0]), 0.01)
    with pytest.raises(InvalidInputError, match="max_depth"):
        lobes_zoa(problem, _rad([10000.0]), float("nan"))
    f = np.linspace(100, 2000, 50)
    only_cross = Frf("y", "x", f, np.full(50, 1e-7 + 0j))
    bad = build_problem(spec.system_to_si(
        spec.System.model_validate({
            "tool": {"diameter_mm": 10.0, "flutes": 2},
            "cutting": {"kt_n_per_mm2": 600.0, "kr_n_per_mm2": 200.0},
            "machine": {"modes": [{"frequency_hz": 900.0, "damping_ratio": 0.02, "stiffness_n_per_m": 1e7, "direction": "x"}]},
        }),
        spec.Operation(radial_depth_mm=5.0, feed_per_tooth_mm=0.1, milling="down"),
    ))
    bad = type(bad)(**{**bad.__dict__, "frf": (only_cross,)})
    with pytest.raises(InvalidInputError, match="system.machine.frf"):
        lobes_zoa(bad, _rad([10000.0]), 0.01)


def test_result_is_nan_above_the_depth_searched_and_hopf_below():
    res = lobes_zoa(_problem(radial_mm=0.5), _rad(np.linspace(5000, 25000, 201)), 0.003)
    above = np.isnan(res.depth_limit)
    assert above.any() and (~above).any()
    assert all(b == "" for b, a in zip(res.bifurcation, above) if a)
    assert all(b == "hopf" for b, a in zip(res.bifurcation, above) if not a)
    assert np.all(res.depth_limit[~above] <= 0.003)
    assert np.all(np.isnan(res.chatter_freq[above]))


def test_lobes_crowd_onto_the_absolute_limit_at_low_speed():
    # below about 100 rpm thousands of lobes overlap: the envelope tends to the absolute minimum
    # of the single x-mode, here a/D = 1: 8 k zeta (1 + zeta) / (N K_r)
    a_min = 8 * K * ZETA * (1 + ZETA) / (2 * KR)
    problem = _problem()
    slow = lobes_zoa(problem, _rad(np.linspace(30, 60, 7)), 0.02)
    assert slow.lobes is None  # thousands of lobes: too many to draw
    assert np.all(np.abs(slow.depth_limit / a_min - 1) < 5e-3)
    # far below (0.5 rpm: 1e5 lobes) the envelope is not traced; the boundary is that limit
    crawl = lobes_zoa(problem, _rad([0.5, 0.7]), 0.02)
    assert crawl.lobes is None
    np.testing.assert_allclose(crawl.depth_limit, a_min, rtol=1e-4)
    assert np.all(np.abs(crawl.chatter_freq / FN - 1) < 0.02)
