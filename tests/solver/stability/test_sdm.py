"""Semi-discretization: step matrices, spectral radius, analytic limits, convergence, features.

Benchmark system throughout: the classic single mode of Insperger & Stepan (fn = 922 Hz,
zeta = 0.011, k = 1.34e6 N/m), K_t = 600 N/mm^2, K_r = 200 N/mm^2, D = 10 mm.
"""

import math

import numpy as np
import pytest
import scipy.linalg

from solver import spec
from solver.errors import Cancelled, InvalidInputError
from solver.stability import LobeOptions, build_problem, compute_lobes
from solver.stability.dde import build_dde
from solver.stability.sdm import SdmEngine, lobes_sdm

from _slot_exact import analytic_slot_boundary

MODE = {"frequency_hz": 922.0, "damping_ratio": 0.011, "stiffness_n_per_m": 1340049.6}
WN = 2 * np.pi * 922.0
MASS = 1340049.6 / WN**2


def system(aD=0.05, directions=("x",), flutes=2, milling="down", helix=0.0, pitch=None,
           process_damping=None):
    cutting = {"kt_n_per_mm2": 600.0, "kr_n_per_mm2": 200.0}
    if process_damping is not None:
        cutting["process_damping"] = {"coefficient_n_per_m": process_damping}
    s = spec.System.model_validate({
        "tool": {"diameter_mm": 10.0, "flutes": flutes, "helix_angle_deg": helix,
                 "pitch_angles_deg": pitch},
        "cutting": cutting,
        "machine": {"modes": [{**MODE, "direction": d} for d in directions]},
    })
    o = spec.Operation(radial_depth_mm=10.0 * aD, feed_per_tooth_mm=0.1, milling=milling)
    return spec.system_to_si(s, o)


def rad(rpm):
    return np.asarray(rpm, dtype=float) * 2 * np.pi / 60


def engine_at(sys_, rpm, m=40, depth=0.002):
    dde = build_dde(build_problem(sys_), m, max_depth=0.01)
    eng = SdmEngine(dde)
    eng.set_speed(float(rad(rpm)))
    eng.assemble(depth)
    return eng


def h_of_phi(phi, entry, exit_, K_t=6e8, K_r=2e8):
    """Specific cutting force variation of the 1-DOF benchmark: g sin(phi)(K_t cos + K_r sin)."""
    ph = np.mod(phi, 2 * np.pi)
    g = (ph >= entry) & (ph <= exit_)
    return g * np.sin(ph) * (K_t * np.cos(ph) + K_r * np.sin(ph))


def test_step_matrices_match_an_independent_construction():
    # 1-DOF, one cutting step: x' = A_k x + B_k x(t - tau) with the step means of h(t) computed
    # by dense quadrature, exponential and integrals by scipy on the plain (unscaled) state
    sys_ = system(aD=0.5)
    eng = engine_at(sys_, 12000, m=40, depth=0.003)
    prob = build_problem(sys_)
    tau = 2 * np.pi / (2 * rad(12000))
    dt = tau / 40
    k = next(i for i in range(40) if eng.maps.cut[i] and 0 < i < 39 and eng.maps.cut[i + 1])
    s = np.linspace(k * dt, (k + 1) * dt, 20001)
    h = np.trapezoid(h_of_phi(rad(12000) * s, prob.entry, prob.exit), s) / dt
    b = 0.003
    A = np.array([[0, 1], [-WN**2 - b * h / MASS, -2 * 0.011 * WN]])
    Bm = np.array([[0.0], [b * h / MASS]])
    aug = np.zeros((4, 4))
    aug[:2, :2] = A * dt
    aug[:2, 2:3] = Bm * dt
    aug[2, 3] = 1.0
    ex = scipy.linalg.expm(aug)
    P, W0, W1 = ex[:2, :2], ex[:2, 2:3], ex[:2, 3:4]
    # scaled state x_s = [wn x, x'], delayed coordinate w = w_ref x = wn x (one mode)
    S = np.diag([WN, 1.0])
    P_s = S @ P @ np.linalg.inv(S)
    np.testing.assert_allclose(eng.maps.P[k], P_s, rtol=1e-9, atol=1e-12)
    R0 = S @ (W0 - W1) / WN  # coefficient of w_{k-m} = wn x_{k-m}
    R1 = S @ W1 / WN
    # tolerance: the step mean of h from 20001-point trapezoid quadrature vs the closed form
    np.testing.assert_allclose(eng.maps.R0[k, 0], R0, rtol=1e-6, atol=1e-14)
    np.testing.assert_allclose(eng.maps.R1[k, 0], R1, rtol=1e-6, atol=1e-14)


@pytest.mark.parametrize(
    "kwargs, rpm, depth",
    [
        (dict(aD=0.05), 18000, 0.0013),
        (dict(aD=1.0, directions=("x", "y")), 9000, 0.0003),
        (dict(aD=0.3, flutes=3, pitch=[100.0, 120.0, 140.0], directions=("x", "y")), 8000, 0.001),
        (dict(aD=0.5, helix=30.0, process_damping=2e4, directions=("x", "y")), 6000, 0.001),
    ],
)
def test_arnoldi_radius_equals_dense_eigenvalues(kwargs, rpm, depth):
    eng = engine_at(system(**kwargs), rpm, m=30, depth=depth)
    mult = eng.multiplier(depth)
    mono = eng.maps.dense()
    eig = np.linalg.eigvals(mono)
    top = eig[np.argmax(np.abs(eig))]
    # Arnoldi stops at a relative residual of 1e-9; the dominant multiplier of this non-normal
    # map is well separated, so its modulus agrees to ~1e-8
    assert mult.rho == pytest.approx(np.abs(top), rel=1e-7)
    assert abs(mult.mu - (top if top.imag >= 0 else np.conj(top))) < 1e-6 * abs(top)


def test_zero_depth_radius_is_the_free_vibration_decay():
    # b = 0: the map is exp(A0 T) and its spectral radius is exp(-zeta wn T) exactly
    eng = engine_at(system(aD=0.3, directions=("x", "y")), 10000, m=40, depth=0.0)
    T = 2 * np.pi / (2 * rad(10000))
    assert eng.multiplier(0.0).rho == pytest.approx(math.exp(-0.011 * WN * T), rel=1e-9)


def test_constant_coefficient_slot_matches_the_analytic_boundary_and_converges():
    # 4-flute slot, 1 mode: the directional factor is constant (sum of sin^2 over the two flutes
    # in the cut is 1, of sin cos is 0), so the exact boundary is known in closed form. SDM's
    # only error is the linear interpolation of the delayed state: O(dt^2).
    sys_ = system(aD=1.0, flutes=4)
    rpm = np.array([4200.0, 5300.0, 6100.0, 7700.0, 9500.0, 11800.0])
    exact = analytic_slot_boundary(rpm)
    errors = []
    for m in (10, 20, 40):
        r = compute_lobes(sys_, rad(rpm), 0.02, "sdm", LobeOptions(discretization=m))
        errors.append(np.max(np.abs(r.depth_limit / exact - 1)))
        assert all(b == "hopf" for b in r.bifurcation)
    # m = 40 is within 2 % of the exact boundary: the second-order error scales like
    # (wn dt)^2 / 12, which is 0.022 at the slowest speed here (wn dt = 0.52)
    assert errors[-1] < 0.02
    rates = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    # observed order of accuracy: 2 for the first-order SDM (Insperger & Stepan 2004, sec. 5)
    assert np.all(rates > 1.7), rates


def test_boundary_converges_at_low_immersion():
    # a/D = 0.05 (flip and hopf lobes, h(t) jumps at the entry angle): the error against m = 320
    # falls at second order on the whole, though not monotonically at every speed (where the
    # entry angle falls inside its step changes with m, the caveat of the published reference)
    sys_ = system(aD=0.05)
    rpm = np.array([6000.0, 12000.0, 16000.0, 18000.0, 22000.0])
    fine = compute_lobes(sys_, rad(rpm), 0.01, "sdm", LobeOptions(discretization=320)).depth_limit
    err = {m: np.abs(compute_lobes(sys_, rad(rpm), 0.01, "sdm", LobeOptions(discretization=m))
                     .depth_limit / fine - 1) for m in (30, 120)}
    order = np.log(err[30] / err[120]) / np.log(4.0)
    assert np.median(order) > 1.7, order
    assert np.all(order > 1.0), order
    assert np.all(err[120] < 2e-3)


def test_flip_lobes_are_reported_as_flip_with_half_tooth_frequency():
    sys_ = system(aD=0.05)
    rpm = np.array([16000.0, 17000.0, 18000.0])
    r = compute_lobes(sys_, rad(rpm), 0.01, "sdm", LobeOptions(discretization=40))
    assert r.bifurcation == ("flip", "flip", "flip")
    # a period-doubling vibration sits at an odd multiple of half the tooth passing frequency
    ftooth = rpm / 60 * 2
    k = r.chatter_freq / (ftooth / 2)
    np.testing.assert_allclose(k, np.round(k), atol=1e-6)
    assert np.all(np.round(k) % 2 == 1)
    assert np.all(np.abs(r.chatter_freq - 922.0) < ftooth / 2)


def test_hopf_chatter_frequency_is_near_the_mode():
    r = compute_lobes(system(aD=0.05), rad([21000.0, 22000.0]), 0.01, "sdm", LobeOptions())
    assert r.bifurcation == ("hopf", "hopf")
    # the secondary Hopf chatter lies above the natural frequency, within a tooth frequency
    assert np.all((r.chatter_freq > 900) & (r.chatter_freq < 960))


def test_chatter_frequency_is_the_dominant_harmonic_of_the_floquet_solution():
    # two modes a factor 2 apart in frequency and 7x in stiffness, 3 flutes: at 6000 rpm the
    # aliases (arg mu + 2 pi k) / (2 pi T) nearest the flexible 1500 Hz mode lie 136 Hz below and
    # 164 Hz above it; the regenerative chatter of the Floquet solution is the one above, as the
    # zero-order solution (exact phase condition, Re G < 0 above the mode) also finds
    s = spec.System.model_validate({
        "tool": {"diameter_mm": 10.0, "flutes": 3},
        "cutting": {"kt_n_per_mm2": 600.0, "kr_n_per_mm2": 200.0},
        "machine": {"modes": [
            {"frequency_hz": 700.0, "damping_ratio": 0.03, "stiffness_n_per_m": 2e7, "direction": "x"},
            {"frequency_hz": 1500.0, "damping_ratio": 0.015, "stiffness_n_per_m": 3e6, "direction": "y"},
        ]},
    })
    sys_ = spec.system_to_si(s, spec.Operation(radial_depth_mm=5, feed_per_tooth_mm=0.1, milling="down"))
    omega = rad([6000.0, 10000.0, 12000.0, 20000.0])
    sdm = compute_lobes(sys_, omega, 0.02, "sdm", LobeOptions())
    zoa = compute_lobes(sys_, omega, 0.02, "zoa", LobeOptions())
    # same vibration: within the ZOA's frequency resolution and its neglect of harmonics (~1 %)
    np.testing.assert_allclose(sdm.chatter_freq, zoa.chatter_freq, rtol=0.01)
    assert np.all(sdm.chatter_freq > 1500.0)


def test_variable_pitch_with_equal_angles_equals_uniform_pitch():
    # pitch given explicitly as four equal angles is analysed over a whole revolution with four
    # delay groups: the same boundary as the one-tooth-period uniform analysis (identical steps)
    rpm = np.linspace(6000, 14000, 9)
    uni = compute_lobes(system(aD=0.5, flutes=4), rad(rpm), 0.01, "sdm", LobeOptions(discretization=24))
    prob = build_problem(system(aD=0.5, flutes=4))
    varp = prob.__class__(**{**prob.__dict__, "pitch": prob.pitch + np.array([1e-6, -1e-6, 1e-6, -1e-6])})
    assert not varp.uniform_pitch
    r = lobes_sdm(varp, rad(rpm), 0.01, LobeOptions(discretization=24))
    # the 1e-6 rad pitch perturbation moves the delays by 1e-5 steps: agreement to 1e-4
    np.testing.assert_allclose(r.depth_limit, uni.depth_limit, rtol=1e-4)


def test_variable_pitch_raises_the_limit_where_designed():
    # a variable-pitch cutter (Altintas, Engin, Budak 1999) disrupts regeneration near the speed
    # its pitch difference is tuned to, Omega = w_c (110 - 70 deg) / pi ~ 12700 rpm and its
    # neighbourhood; there it is far more stable than the uniform cutter near its lobe minimum
    rpm = np.linspace(14000, 16000, 5)
    uni = compute_lobes(system(aD=1.0, flutes=4), rad(rpm), 0.01, "sdm", LobeOptions(discretization=20))
    var = compute_lobes(system(aD=1.0, flutes=4, pitch=[70.0, 110.0, 70.0, 110.0]), rad(rpm), 0.01,
                        "sdm", LobeOptions(discretization=20))
    assert np.nanmin(var.depth_limit) > 1.5 * np.nanmin(uni.depth_limit)


def test_zero_helix_limit_and_slice_convergence():
    rpm = np.array([8000.0, 12000.0, 16000.0, 20000.0])
    straight = compute_lobes(system(aD=0.2), rad(rpm), 0.01, "sdm", LobeOptions())
    tiny = compute_lobes(system(aD=0.2, helix=1e-4), rad(rpm), 0.01, "sdm", LobeOptions(axial_slices=8))
    # a helix of 1e-4 deg lags the flute by < 1e-7 rad over the depth: same boundary
    np.testing.assert_allclose(tiny.depth_limit, straight.depth_limit, rtol=1e-5)
    res = [compute_lobes(system(aD=0.2, helix=30.0), rad(rpm), 0.01, "sdm",
                         LobeOptions(axial_slices=s)).depth_limit for s in (4, 8, 16, 32)]
    diff = [np.max(np.abs(res[i] / res[-1] - 1)) for i in range(3)]
    # midpoint slicing: the error falls by about 4 per doubling (at least 2.5 here)
    assert diff[1] < diff[0] / 2.5 and diff[2] < diff[1] / 2.5, diff
    # and the helix does change the boundary (it smooths the cutting force variation), by far
    # more than the slicing error at 32 slices
    assert np.max(np.abs(res[-1] / straight.depth_limit - 1)) > 10 * diff[2]


def test_process_damping_raises_the_limit_at_low_speed_only():
    rpm = np.array([2000.0, 3000.0, 20000.0])
    plain = compute_lobes(system(aD=0.5), rad(rpm), 0.02, "sdm", LobeOptions())
    damped = compute_lobes(system(aD=0.5, process_damping=4e4), rad(rpm), 0.02, "sdm", LobeOptions())
    ratio = damped.depth_limit / plain.depth_limit
    # the damping force C b v / V grows as the cutting speed V falls: strong effect at 2000 rpm,
    # weaker at 3000 rpm, small at 20000 rpm (there C b / V ~ 0.1 of the structural damping)
    assert ratio[0] > 1.5
    assert ratio[0] > ratio[1] > ratio[2] > 1.0
    assert ratio[0] - 1 > 3 * (ratio[2] - 1)


def test_progress_and_cancel():
    seen = []

    def progress(f):  # cancels half way
        seen.append(f)
        if f >= 0.5:
            raise Cancelled()

    with pytest.raises(Cancelled):
        compute_lobes(system(), rad(np.linspace(10000, 20000, 10)), 0.01, "sdm", LobeOptions(),
                      progress)
    assert seen == [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]
    # with a spectral map, the boundary and the map share the range and both report
    seen.clear()
    compute_lobes(system(), rad([15000.0, 17000.0]), 0.01, "sdm",
                  LobeOptions(spectral_map_depths=3), seen.append)
    assert seen == [0.0, 0.25, 0.5, 0.5, 0.75, 1.0]


def test_invalid_input():
    with pytest.raises(InvalidInputError):
        compute_lobes(system(), rad([-1000.0]), 0.01, "sdm", LobeOptions())
    with pytest.raises(InvalidInputError):
        compute_lobes(system(), rad([10000.0]), float("nan"), "sdm", LobeOptions())
    with pytest.raises(InvalidInputError):
        compute_lobes(system(), rad([10000.0]), 0.01, "sdm", LobeOptions(discretization=2))


def test_spectral_map_is_consistent_with_the_boundary():
    rpm = np.linspace(15000, 19000, 5)
    r = compute_lobes(system(), rad(rpm), 0.01, "sdm", LobeOptions(spectral_map_depths=41))
    smap = r.spectral_map
    assert smap.spectral_radius.shape == (5, 41)
    for i in range(5):
        first = np.argmax(smap.spectral_radius[i] >= 1.0)
        # the traced limit lies between the last stable and the first unstable grid depth
        assert smap.depth[first - 1] <= r.depth_limit[i] <= smap.depth[first]


def test_temperature_law_scales_the_limit_exactly():
    # without process damping the depth enters only as b K_t and b K_r, so softening both by the
    # factor (c T)^-b of the temperature law raises the limit by exactly its inverse
    def hot(temperature):
        s = spec.System.model_validate({
            "tool": {"diameter_mm": 10.0, "flutes": 2},
            "cutting": {"kt_n_per_mm2": 600.0, "kr_n_per_mm2": 200.0,
                        "temperature_law": {"scale_c_per_degc": 0.04, "exponent_b": 0.3}},
            "machine": {"modes": [{**MODE, "direction": d} for d in ("x", "y")]},
        })
        o = spec.Operation(radial_depth_mm=3.0, feed_per_tooth_mm=0.1, milling="down",
                           workpiece_temperature_degc=temperature)
        return spec.system_to_si(s, o)

    omega = rad([9000.0, 14000.0, 21000.0])
    cold = compute_lobes(hot(25.0), omega, 0.02, "sdm", LobeOptions())
    warm = compute_lobes(hot(400.0), omega, 0.02, "sdm", LobeOptions())
    ratio = (0.04 * 400.0) ** -0.3 / (0.04 * 25.0) ** -0.3
    # tracer accuracy 1e-4 on each boundary
    np.testing.assert_allclose(warm.depth_limit * ratio, cold.depth_limit, rtol=3e-4)
    np.testing.assert_allclose(warm.chatter_freq, cold.chatter_freq, rtol=1e-3)


#: four flutes whose reversed order is not a rotation of the original: a mirrored convention for
#: the flute positions (flute j ahead of flute 1 instead of behind it) gives another cutter
ASYMMETRIC_PITCH = [60.0, 80.0, 100.0, 120.0]
PITCH_RPM = np.array([6000.0, 9000.0, 12000.0, 15000.0])


def test_asymmetric_pitch_agrees_with_multifrequency():
    # the multi-frequency solution (Merdol & Altintas 2004) is an independent method (harmonic
    # balance of the same periodic DDE, converged to < 0.1 % here); it puts flute j at
    # phi = Omega t - flute_angles[j] with delay pitch[j-1] / Omega, as the SDM must. (Flute j
    # placed ahead of flute 1 with the delay of the pitch before it, an inconsistent pairing,
    # was 25-150 % off at a/D = 0.05.)
    for aD, m, tol in ((0.05, 80, 0.015), (1.0, 40, 0.025)):
        sys_ = system(aD=aD, flutes=4, pitch=ASYMMETRIC_PITCH)
        ref = compute_lobes(sys_, rad(PITCH_RPM), 0.02, "multifrequency", LobeOptions()).depth_limit
        got = compute_lobes(sys_, rad(PITCH_RPM), 0.02, "sdm",
                            LobeOptions(discretization=m)).depth_limit
        # a/D = 0.05, m = 80: 0.8 % at 6000 rpm (two vibration periods per tooth pass), 0.2-0.3 %
        # above; the slot at m = 40: < 1.8 %
        np.testing.assert_allclose(got, ref, rtol=tol)
    # the check can fail: in the slot the mirrored cutter (flutes in reverse order, i.e. flute j
    # ahead of flute 1) has limits 11-49 % away from these
    slot = system(aD=1.0, flutes=4, pitch=ASYMMETRIC_PITCH)
    mirror = system(aD=1.0, flutes=4, pitch=ASYMMETRIC_PITCH[::-1])
    a, b = (compute_lobes(x, rad(PITCH_RPM), 0.02, "multifrequency", LobeOptions()).depth_limit
            for x in (slot, mirror))
    assert np.min(np.abs(b / a - 1)) > 0.08


@pytest.mark.parametrize("rpm, expected_mm", [(6000.0, 3.179), (12000.0, 5.339)])
def test_alternating_pitch_limit_of_the_cross_check(rpm, expected_mm):
    # 70/110/70/110 deg at a/D = 0.05: the multi-frequency limits (test_multifrequency also
    # brackets them with an independent zeroth-order SDM written there); m = 160 is converged
    # to ~0.2 %
    got = lobes_sdm(build_problem(system(flutes=4, pitch=[70.0, 110.0, 70.0, 110.0])),
                    rad([rpm]), 0.02, LobeOptions(discretization=160)).depth_limit[0]
    assert got * 1e3 == pytest.approx(expected_mm, rel=0.005)


def test_asymmetric_pitch_converges_to_multifrequency_at_second_order():
    # at 6000 rpm a tooth pass holds ~2 vibration periods: the discretization error dominates.
    # SDM's errors against the converged multi-frequency limit: about 13, 3, 0.8, 0.2 % for
    # m = 20, 40, 80, 160 (the linear interpolation of the delayed state is O(dt^2))
    sys_ = system(flutes=4, pitch=ASYMMETRIC_PITCH)
    ref = compute_lobes(sys_, rad([6000.0]), 0.02, "multifrequency", LobeOptions()).depth_limit[0]
    err = [abs(compute_lobes(sys_, rad([6000.0]), 0.02, "sdm", LobeOptions(discretization=m))
               .depth_limit[0] / ref - 1) for m in (20, 40, 80, 160)]
    assert all(b < a / 3.0 for a, b in zip(err, err[1:])), err
    assert err[-1] < 0.003


def test_spectral_map_of_an_overflowing_map_is_capped_and_survives_json():
    # 300 rpm and 1 m of depth: the monodromy matrix of the slow speed overflows to infinity
    from solver.spec.results import LobeResult, lobe_result_from
    from solver.stability.tracer import LOG_RHO_CAP

    r = compute_lobes(system(), rad([15000.0, 300.0]), 1.0, "sdm", LobeOptions(spectral_map_depths=4))
    rho = r.spectral_map.spectral_radius
    assert np.all(np.isfinite(rho))
    assert rho[1, -1] == pytest.approx(math.exp(LOG_RHO_CAP))
    assert rho[0, 0] < 1.0  # the finite radii are kept as they are
    text = lobe_result_from(r).model_dump_json()
    again = LobeResult.model_validate_json(text)
    assert np.allclose(again.spectral_map.spectral_radius, rho)
