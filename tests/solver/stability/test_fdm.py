"""Full-discretization (first and second order): integrals, analytic limit, convergence, SDM."""

import math

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

from solver import spec
from solver.errors import InvalidInputError
from solver.stability import LobeOptions, build_problem, compute_lobes
from solver.stability.dde import build_dde
from solver.stability.fdm import FdmEngine

from _slot_exact import analytic_slot_boundary

MODE = {"frequency_hz": 922.0, "damping_ratio": 0.011, "stiffness_n_per_m": 1340049.6}
WN = 2 * np.pi * 922.0


def system(aD=0.05, directions=("x",), flutes=2, process_damping=None):
    cutting = {"kt_n_per_mm2": 600.0, "kr_n_per_mm2": 200.0}
    if process_damping is not None:
        cutting["process_damping"] = {"coefficient_n_per_m": process_damping}
    s = spec.System.model_validate({
        "tool": {"diameter_mm": 10.0, "flutes": flutes},
        "cutting": cutting,
        "machine": {"modes": [{**MODE, "direction": d} for d in directions]},
    })
    o = spec.Operation(radial_depth_mm=10.0 * aD, feed_per_tooth_mm=0.1, milling="down")
    return spec.system_to_si(s, o)


def rad(rpm):
    return np.asarray(rpm, dtype=float) * 2 * np.pi / 60


def test_step_integrals_match_quadrature():
    # Psi_j = int_0^dt exp(A0 (dt - s)) E (s/dt)^j ds by adaptive quadrature of scipy's expm
    dde = build_dde(build_problem(system(directions=("x", "y", [0.6, 0.8, 0.0]))), 40)
    dt = 4e-5
    Phi0, Psi = dde.step_integrals(dt)
    np.testing.assert_allclose(Phi0, scipy.linalg.expm(dde.A0 * dt), rtol=1e-12, atol=1e-14)
    for j in range(4):
        quad, _ = scipy.integrate.quad_vec(
            lambda s: scipy.linalg.expm(dde.A0 * (dt - s)) @ dde.E * (s / dt) ** j, 0.0, dt,
            epsabs=1e-16, epsrel=1e-12)
        # the quadrature itself is good to ~1e-11 relative
        np.testing.assert_allclose(Psi[j], quad, rtol=1e-9, atol=1e-12 * np.abs(quad).max())


def test_arnoldi_radius_equals_dense_eigenvalues_second_order_with_damping():
    dde = build_dde(build_problem(system(aD=0.5, directions=("x", "y"), process_damping=3e4)), 30)
    eng = FdmEngine(dde, order=2)
    eng.set_speed(float(rad(7000)))
    mult = eng.multiplier(0.0008)
    eig = np.linalg.eigvals(eng.maps.dense())
    # Arnoldi residual 1e-9 on a well separated dominant multiplier
    assert mult.rho == pytest.approx(np.abs(eig).max(), rel=1e-7)


@pytest.mark.parametrize("order", [1, 2])
def test_converges_to_the_analytic_constant_coefficient_boundary(order):
    sys_ = system(aD=1.0, flutes=4)
    rpm = np.array([4200.0, 5300.0, 6100.0, 7700.0, 9500.0, 11800.0])
    exact = analytic_slot_boundary(rpm)
    err = []
    for m in (10, 20, 40):
        r = compute_lobes(sys_, rad(rpm), 0.02, "fdm", LobeOptions(discretization=m, order=order))
        err.append(np.max(np.abs(r.depth_limit / exact - 1)))
    rates = np.log2(np.array(err[:-1]) / np.array(err[1:]))
    # both orders converge at second order here: the linear interpolation of the delayed state,
    # common to both, bounds the rate (Ding et al. 2010b, fig. 3); the observed local rates of
    # the second order scatter between 1.6 and 2.2 with where the lobes fall
    assert np.all(rates > (1.8 if order == 1 else 1.5)), rates
    # at m = 40 within 3 % (first order) / 1.5 % (second order) of the exact boundary
    assert err[-1] < (0.03 if order == 1 else 0.015)


def test_second_order_is_closer_to_exact_than_first_order_at_equal_m():
    sys_ = system(aD=1.0, flutes=4)
    rpm = np.array([4200.0, 5300.0, 6100.0, 7700.0, 9500.0, 11800.0])
    exact = analytic_slot_boundary(rpm)
    for m in (10, 20, 40):
        e1, e2 = (np.abs(compute_lobes(sys_, rad(rpm), 0.02, "fdm", LobeOptions(discretization=m, order=o))
                         .depth_limit / exact - 1) for o in (1, 2))
        # the second-order state interpolation removes most of the first order's error
        assert np.median(e2) < 0.6 * np.median(e1), (m, e1, e2)


def test_sdm_and_fdm_agree_on_the_flip_lobes_at_low_immersion():
    sys_ = system(aD=0.05)
    rpm = np.linspace(15000, 18000, 7)  # the big flip lobe of the benchmark
    sdm = compute_lobes(sys_, rad(rpm), 0.01, "sdm", LobeOptions(discretization=80))
    for order in (1, 2):
        fdm = compute_lobes(sys_, rad(rpm), 0.01, "fdm", LobeOptions(discretization=80, order=order))
        assert fdm.bifurcation == sdm.bifurcation == ("flip",) * 7
        # point sampling of h(t) (FDM) against step means (SDM) at m = 80: both are within
        # ~0.3 % of the converged flip lobe (error ~ m^-2 from ~1.5 % at m = 40)
        np.testing.assert_allclose(fdm.depth_limit, sdm.depth_limit, rtol=0.01)
        np.testing.assert_allclose(fdm.chatter_freq, sdm.chatter_freq, rtol=1e-9)


def test_order_must_be_one_or_two():
    with pytest.raises(InvalidInputError):
        compute_lobes(system(), rad([10000.0]), 0.01, "fdm", LobeOptions(order=3))


def test_zero_depth_radius_is_the_free_vibration_decay():
    eng = FdmEngine(build_dde(build_problem(system(aD=0.3)), 40), order=2)
    eng.set_speed(float(rad(10000)))
    T = 2 * np.pi / (2 * rad(10000))
    assert eng.multiplier(0.0).rho == pytest.approx(math.exp(-0.011 * WN * T), rel=1e-9)


def test_point_sampling_error_at_an_in_step_jump_falls_with_m():
    # a/D = 0.05 down, modes in x and y: the cross term of the directional matrix jumps at the
    # entry angle, inside a step. Point sampling smears the jump over one step, an O(dt) error of
    # the cutting impulse whose sign depends on where the jump falls in its step, so the error
    # is not monotone in m; it still falls several-fold from m = 40 to m = 320
    sys_ = system(aD=0.05, directions=("x", "y"))
    rpm = np.array([5000.0, 7000.0, 11000.0, 15000.0, 17000.0, 19000.0, 21000.0])
    fine = compute_lobes(sys_, rad(rpm), 0.01, "sdm", LobeOptions(discretization=480)).depth_limit
    err = {m: np.median(np.abs(compute_lobes(sys_, rad(rpm), 0.01, "fdm", LobeOptions(discretization=m))
                               .depth_limit / fine - 1)) for m in (40, 320)}
    assert err[320] < err[40] / 4, err


def test_mid_value_sampling_keeps_second_order_with_grid_point_jumps():
    # a/D = 0.5 down: h(t) jumps from 0 to K_r at the entry (90 deg, a grid point for even m),
    # and in the slot a flute leaves as the next enters; sampling the mean of the one-sided
    # limits there keeps the linear interpolant's integral exact, and the order at 2
    sys_ = system(aD=0.5, directions=("x", "y"))
    rpm = np.array([8000.0, 11000.0, 16000.0, 21000.0])
    fine = compute_lobes(sys_, rad(rpm), 0.01, "sdm", LobeOptions(discretization=320)).depth_limit
    err = [np.median(np.abs(compute_lobes(sys_, rad(rpm), 0.01, "fdm", LobeOptions(discretization=m))
                            .depth_limit / fine - 1)) for m in (40, 80, 160)]
    rates = np.log2(np.array(err[:-1]) / np.array(err[1:]))
    assert np.all(rates > 1.7), (err, rates)


@pytest.mark.parametrize("order", [1, 2])
def test_asymmetric_pitch_agrees_with_multifrequency(order):
    # 4 flutes 60/80/100/120 deg (not a rotation of its mirror image): flute j lags flute 1 by
    # flute_angles[j] and removes the surface of flute j-1. The multi-frequency limits are
    # converged to < 0.1 %. FDM samples the tooth-pass function at the grid points, so its
    # error does not fall smoothly with m (an entry angle between two points is seen late or
    # early); at m = 160 it stays within 1.2 % at a/D = 0.05 and 0.2 % in the slot
    rpm = np.array([6000.0, 9000.0, 12000.0, 15000.0])
    for aD, tol in ((0.05, 0.02), (1.0, 0.005)):
        s = spec.System.model_validate({
            "tool": {"diameter_mm": 10.0, "flutes": 4, "pitch_angles_deg": [60.0, 80.0, 100.0, 120.0]},
            "cutting": {"kt_n_per_mm2": 600.0, "kr_n_per_mm2": 200.0},
            "machine": {"modes": [{**MODE, "direction": "x"}]},
        })
        sys_ = spec.system_to_si(s, spec.Operation(radial_depth_mm=10.0 * aD, feed_per_tooth_mm=0.1,
                                                   milling="down"))
        ref = compute_lobes(sys_, rad(rpm), 0.02, "multifrequency", LobeOptions()).depth_limit
        got = compute_lobes(sys_, rad(rpm), 0.02, "fdm",
                            LobeOptions(discretization=160, order=order)).depth_limit
        np.testing.assert_allclose(got, ref, rtol=tol)
