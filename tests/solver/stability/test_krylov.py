"""Matrix-free Floquet method: the low-rank map against the dense one, Arnoldi against dense
eigenvalues, and the boundary against the full-discretization for many modes."""

import numpy as np
import pytest

from solver import spec
from solver.errors import InvalidInputError
from solver.stability import LobeOptions, build_problem, compute_lobes
from solver.stability.dde import build_dde
from solver.stability.fdm import FdmEngine
from solver.stability.krylov import KrylovEngine


def many_modes(count, seed=3):
    rng = np.random.default_rng(seed)
    modes = []
    for i in range(count):
        ang = rng.uniform(0, np.pi)
        modes.append({
            "frequency_hz": float(rng.uniform(500, 4000)),
            "damping_ratio": float(rng.uniform(0.01, 0.04)),
            "stiffness_n_per_m": float(rng.uniform(2e6, 5e7)),
            "direction": [float(np.cos(ang)), float(np.sin(ang)), 0.0],
        })
    return modes


def system(count, aD=0.5, pitch=None, process_damping=None, flutes=3):
    cutting = {"kt_n_per_mm2": 700.0, "kr_n_per_mm2": 210.0}
    if process_damping is not None:
        cutting["process_damping"] = {"coefficient_n_per_m": process_damping}
    s = spec.System.model_validate({
        "tool": {"diameter_mm": 12.0, "flutes": flutes, "pitch_angles_deg": pitch},
        "cutting": cutting,
        "machine": {"modes": many_modes(count)},
    })
    o = spec.Operation(radial_depth_mm=12.0 * aD, feed_per_tooth_mm=0.1, milling="up")
    return spec.system_to_si(s, o)


def rad(rpm):
    return np.asarray(rpm, dtype=float) * 2 * np.pi / 60


@pytest.mark.parametrize("order", [1, 2])
@pytest.mark.parametrize("kwargs", [dict(), dict(pitch=[110.0, 120.0, 130.0], process_damping=2e4)])
def test_low_rank_map_equals_the_dense_full_discretization(kwargs, order):
    dde = build_dde(build_problem(system(8, **kwargs)), 20)
    kry, fdm = KrylovEngine(dde, order=order), FdmEngine(dde, order=order)
    for e in (kry, fdm):
        e.set_speed(float(rad(9000)))
        e.assemble(0.0015)
    v = np.random.default_rng(0).standard_normal(dde.state_size)
    a, b = kry.apply(v), fdm.maps.apply(v)
    # same map, Woodbury against LU: round-off only
    np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12 * np.abs(b).max())


def test_arnoldi_equals_dense_eigenvalues_for_twelve_modes():
    dde = build_dde(build_problem(system(12)), 20)
    kry = KrylovEngine(dde)
    kry.set_speed(float(rad(7000)))
    mult = kry.multiplier(0.002)
    N = dde.state_size
    dense = np.column_stack([kry.apply(np.eye(N)[:, j]) for j in range(N)])
    eig = np.linalg.eigvals(dense)
    # relative residual 1e-9 of the dominant Ritz pair: modulus to ~1e-8
    assert mult.rho == pytest.approx(np.abs(eig).max(), rel=1e-7)


def test_boundary_equals_full_discretization_for_twenty_modes():
    sys_ = system(20)
    omega = rad(np.linspace(6000, 14000, 12))
    kry = compute_lobes(sys_, omega, 0.01, "krylov", LobeOptions(discretization=30))
    fdm = compute_lobes(sys_, omega, 0.01, "fdm", LobeOptions(discretization=30))
    assert np.isfinite(kry.depth_limit).all()
    # the same map and tracer: agreement to the tracer's accuracy (1e-4)
    np.testing.assert_allclose(kry.depth_limit, fdm.depth_limit, rtol=3e-4)
    np.testing.assert_allclose(kry.chatter_freq, fdm.chatter_freq, rtol=1e-6)


def test_auto_picks_krylov_for_many_modes_and_matches_sdm():
    sys_ = system(30)
    omega = rad([8000.0, 11000.0])
    auto = compute_lobes(sys_, omega, 0.01, "auto", LobeOptions(discretization=40))
    assert auto.method == "krylov"
    sdm = compute_lobes(sys_, omega, 0.01, "sdm", LobeOptions(discretization=40))
    # an independent discretization: the modes reach 4 kHz, so at m = 40 and 8000 rpm the step is
    # wn dt ~ 1.6 for the highest ones, and FDM-1 and SDM each carry a discretization error of a
    # few percent (of opposite sign here): they agree within 5 %
    np.testing.assert_allclose(auto.depth_limit, sdm.depth_limit, rtol=0.05)


def test_second_order_boundary_equals_second_order_fdm_for_twenty_modes():
    sys_ = system(20)
    omega = rad(np.linspace(6000, 14000, 12))
    kry = compute_lobes(sys_, omega, 0.01, "krylov", LobeOptions(discretization=30, order=2))
    fdm = compute_lobes(sys_, omega, 0.01, "fdm", LobeOptions(discretization=30, order=2))
    assert np.isfinite(kry.depth_limit).all()
    np.testing.assert_allclose(kry.depth_limit, fdm.depth_limit, rtol=3e-4)
    np.testing.assert_allclose(kry.chatter_freq, fdm.chatter_freq, rtol=1e-6)


def test_second_order_converges_with_a_smaller_error_on_the_analytic_slot():
    # the benchmark mode in a 4-flute slot, whose boundary is known in closed form: at every m
    # the second-order map's largest error is under half the first order's (measured 0.32,
    # 0.32, 0.42 at m = 10, 20, 40), both falling about fourfold per doubling of m (the
    # delayed state is interpolated linearly in both, which bounds the rate; Ding et al. 2010b)
    from _slot_exact import analytic_slot_boundary

    s = spec.System.model_validate({
        "tool": {"diameter_mm": 10.0, "flutes": 4},
        "cutting": {"kt_n_per_mm2": 600.0, "kr_n_per_mm2": 200.0},
        "machine": {"modes": [{"frequency_hz": 922.0, "damping_ratio": 0.011,
                               "stiffness_n_per_m": 1340049.6, "direction": "x"}]},
    })
    sys_ = spec.system_to_si(s, spec.Operation(radial_depth_mm=10.0, feed_per_tooth_mm=0.1,
                                               milling="down"))
    rpm = np.array([4200.0, 5300.0, 6100.0, 7700.0, 9500.0, 11800.0])
    exact = analytic_slot_boundary(rpm)
    err = {}
    for order in (1, 2):
        err[order] = np.array([
            np.abs(compute_lobes(sys_, rad(rpm), 0.02, "krylov", LobeOptions(discretization=m, order=order))
                   .depth_limit / exact - 1).max() for m in (10, 20, 40)])
    assert np.all(err[2] < 0.5 * err[1]), err
    for order in (1, 2):
        assert np.all(np.log2(err[order][:-1] / err[order][1:]) > 1.5), err
    assert err[2][-1] < 0.015


def test_order_must_be_one_or_two():
    with pytest.raises(InvalidInputError, match="order"):
        compute_lobes(system(4), rad([9000.0]), 0.01, "krylov", LobeOptions(order=3))


def test_asymmetric_pitch_slot_agrees_with_multifrequency():
    # the benchmark mode (922 Hz, zeta 0.011, x) in a slot with 4 flutes 60/80/100/120 deg, whose
    # mirror image has limits 11-49 % away at these speeds; multi-frequency is converged to
    # < 0.1 %, the first-order FDM map at m = 160 to ~0.1 %
    s = spec.System.model_validate({
        "tool": {"diameter_mm": 10.0, "flutes": 4, "pitch_angles_deg": [60.0, 80.0, 100.0, 120.0]},
        "cutting": {"kt_n_per_mm2": 600.0, "kr_n_per_mm2": 200.0},
        "machine": {"modes": [{"frequency_hz": 922.0, "damping_ratio": 0.011,
                               "stiffness_n_per_m": 1340049.6, "direction": "x"}]},
    })
    sys_ = spec.system_to_si(s, spec.Operation(radial_depth_mm=10.0, feed_per_tooth_mm=0.1,
                                               milling="down"))
    omega = rad([6000.0, 9000.0, 12000.0, 15000.0])
    ref = compute_lobes(sys_, omega, 0.02, "multifrequency", LobeOptions()).depth_limit
    got = compute_lobes(sys_, omega, 0.02, "krylov", LobeOptions(discretization=160)).depth_limit
    np.testing.assert_allclose(got, ref, rtol=0.004)
