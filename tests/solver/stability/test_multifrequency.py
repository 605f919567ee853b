"""Multi-frequency solution (Merdol & Altintas 2004): limits, convergence, flip lobes.

Benchmark of Insperger & Stepan (2 flutes, down milling, one 922 Hz mode in x, a/D = 0.05), where
the zero-order solution misses the period-doubling lobes.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from solver import spec
from solver.stability import LobeOptions, build_problem
from solver.stability import multifrequency as mf
from solver.stability.multifrequency import lobes_multifrequency
from solver.stability.zoa import lobes_zoa

REFERENCE = Path(__file__).resolve().parents[2] / "reference" / "data"
MODE = {"frequency_hz": 922.0, "damping_ratio": 0.011, "stiffness_n_per_m": 1340049.6}


def _problem(radial_mm=0.5, pitch=None, flutes=2, directions=("x",), frf=None):
    machine = {"modes": [{**MODE, "direction": d} for d in directions]} if frf is None else {"frf": frf}
    s = spec.System.model_validate({
        "tool": {"diameter_mm": 10.0, "flutes": flutes, "pitch_angles_deg": pitch},
        "cutting": {"kt_n_per_mm2": 600.0, "kr_n_per_mm2": 200.0},
        "machine": machine,
    })
    o = spec.Operation(radial_depth_mm=radial_mm, feed_per_tooth_mm=0.1, milling="down")
    return build_problem(spec.system_to_si(s, o))


def _rad(rpm):
    return np.asarray(rpm, dtype=float) * 2 * np.pi / 60


def test_zero_harmonics_is_the_zero_order_solution():
    # with only the average directional matrix the harmonic matrix is block diagonal and each
    # block is the ZOA equation at omega_c + k omega_T: the same limits (both interpolate on
    # fine grids; ZOA along lobes, multifrequency refines each root)
    speeds = _rad(np.linspace(5000, 25000, 81))
    z = lobes_zoa(_problem(), speeds, 0.01)
    m = lobes_multifrequency(_problem(), speeds, 0.01, LobeOptions(harmonics=0))
    assert np.array_equal(np.isfinite(z.depth_limit), np.isfinite(m.depth_limit))
    rel = np.abs(m.depth_limit / z.depth_limit - 1)
    assert np.nanmedian(rel) < 1e-4 and np.nanmax(rel) < 5e-3
    both = np.isfinite(z.depth_limit)
    assert np.median(np.abs(m.chatter_freq[both] - z.chatter_freq[both])) < 0.05
    assert set(m.bifurcation) <= {"hopf", ""}


def test_converges_as_harmonics_are_added():
    # a Hopf speed, two flip speeds and a Hopf speed near a lobe bottom
    speeds = _rad([21000.0, 17800.0, 16000.0, 12200.0])
    full = lobes_multifrequency(_problem(), speeds, 0.01).depth_limit
    errors = []
    for h in (3, 4, 6, 8, 12):
        d = lobes_multifrequency(_problem(), speeds, 0.01, LobeOptions(harmonics=h)).depth_limit
        errors.append(np.max(np.abs(d / full - 1)))
    # the Fourier series of the pulse-like directional matrix of a/D = 0.05 decays slowly, but
    # the boundary converges: 13 %, 3 %, 0.2 %, 0.04 %, 0.0005 %
    assert all(b < a for a, b in zip(errors, errors[1:-1]))
    assert errors[-2] < 1e-3 and errors[-1] < 1e-4


def test_flip_lobe_appears_once_the_mirror_harmonic_is_coupled():
    # at 17800 rpm the flip chatter is at omega_T/2 + omega_T (~890 Hz); its mirror image
    # -890 Hz = omega_T/2 - 2 omega_T is 3 tooth harmonics away: the directional matrix must keep
    # order 3 to couple them
    speed = _rad([17800.0])
    kinds = [lobes_multifrequency(_problem(), speed, 0.01, LobeOptions(harmonics=h)).bifurcation[0]
             for h in (0, 1, 2, 3, 4)]
    assert kinds == ["hopf", "hopf", "hopf", "flip", "flip"]


def test_frequency_window_converges():
    speeds = _rad([21000.0, 17800.0, 12200.0, 6000.0])
    results = {}
    original = mf.WINDOW
    try:
        for w in (2.0, 4.0, 8.0):
            mf.WINDOW = w
            results[w] = lobes_multifrequency(_problem(), speeds, 0.01).depth_limit
    finally:
        mf.WINDOW = original
    e2 = np.max(np.abs(results[2.0] / results[8.0] - 1))
    e4 = np.max(np.abs(results[4.0] / results[8.0] - 1))
    # truncating the vibration harmonics at WINDOW x the natural frequency: about 2 % at 2,
    # 0.2 % at the default 4
    assert e4 < 0.25 * e2 and e4 < 3e-3


def _sdm_reference():
    with open(REFERENCE / "ref_sdm_1dof_aD0.05.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    rpm = np.array([float(r["rpm"]) for r in rows])
    depth = np.array([float(r["critical_depth_mm"]) if r["critical_depth_mm"] else np.nan for r in rows])
    slope = np.array([float(r["slope_mm_per_krpm"]) if r["slope_mm_per_krpm"] else np.nan for r in rows])
    islands = np.array([int(r["n_transitions"]) for r in rows])
    return rpm, depth, slope, islands


def test_flip_lobes_match_the_published_semi_discretization():
    rpm, depth, slope, transitions = _sdm_reference()
    sel = slice(0, None, 2)  # every 200 rpm keeps the test quick
    rpm, depth, slope, transitions = rpm[sel], depth[sel], slope[sel], transitions[sel]
    res = lobes_multifrequency(_problem(), _rad(rpm), 0.01)
    got = res.depth_limit * 1e3
    # away from steep flanks (the reference steps 100 rpm) and from stability islands
    calm = np.isfinite(depth) & (np.abs(slope) < 3.0) & (transitions == 1) & np.isfinite(got)
    assert calm.sum() > 60
    rel = got / depth - 1
    # The reference is SDM with m = 40 intervals per tooth period, interpolated between 0.05 mm
    # depth steps: not converged, and worst at low speed, where a tooth period holds several
    # vibration periods. Refining the same SDM (m = 40 -> 160 -> 320) moves it onto the
    # multi-frequency limits: 1.802 -> 1.661 -> 1.651 mm at 5200 rpm (here 1.649), 1.681 -> 1.673
    # at 17800 rpm (here 1.669), 1.843 -> 1.845 at 21000 rpm (here 1.841). Hence:
    # - where a tooth period holds < 2.5 vibration periods (>= 11000 rpm) they agree within 3 %;
    # - everywhere the multi-frequency limit lies below the m = 40 reference (its bias), by < 10 %.
    fast = calm & (rpm >= 11000)
    assert fast.sum() > 30
    assert np.max(np.abs(rel[fast])) < 0.03 and np.median(np.abs(rel[fast])) < 0.015
    assert np.max(rel[calm]) < 0.015 and np.min(rel[calm]) > -0.10
    # the flip lobes: period doubling between about 14000 and 18000 rpm, where ZOA is far above
    kinds = np.array(res.bifurcation)
    flip = kinds == "flip"
    assert (flip & (rpm >= 14000) & (rpm <= 18000)).sum() >= 10
    # and none on the Hopf lobes 11000-13500 and 19000-25000 rpm
    assert not np.any(flip & (((rpm >= 11000) & (rpm <= 13500)) | (rpm >= 19000)))
    zoa = lobes_zoa(_problem(), _rad(rpm), 0.01).depth_limit * 1e3
    flip_calm = flip & calm & np.isfinite(zoa)
    assert flip_calm.sum() >= 3
    assert np.min(zoa[flip_calm] / depth[flip_calm]) > 1.3


def test_flip_chatter_is_at_odd_multiples_of_half_the_tooth_frequency():
    speeds = np.linspace(14000, 18000, 9)
    res = lobes_multifrequency(_problem(), _rad(speeds), 0.01)
    flips = [i for i, b in enumerate(res.bifurcation) if b == "flip"]
    assert len(flips) >= 5
    for i in flips:
        half_tooth = speeds[i] / 60 * 2 / 2
        ratio = res.chatter_freq[i] / half_tooth
        assert abs(ratio - round(ratio)) < 1e-9 and round(ratio) % 2 == 1


def test_variable_pitch_formulation_reduces_to_uniform_pitch():
    # the spindle-period formulation (per-flute delays, flute phases) of a cutter with pitch
    # 180 +- 1e-7 deg must reproduce the tooth-period formulation. The uniform cutter's flips
    # become real multipliers +1 of the revolution map, the cutter's own period now: "hopf".
    speeds = _rad([21000.0, 17800.0, 16000.0, 12200.0, 8000.0])
    uni = lobes_multifrequency(_problem(), speeds, 0.01)
    var = lobes_multifrequency(_problem(pitch=[180.0000001, 179.9999999]), speeds, 0.01)
    np.testing.assert_allclose(var.depth_limit, uni.depth_limit, rtol=2e-3)
    np.testing.assert_allclose(var.chatter_freq, uni.chatter_freq, atol=0.5)
    assert uni.bifurcation[1:3] == ("flip", "flip") and var.bifurcation[1:3] == ("hopf", "hopf")


def _sdm_spectral_radius(depth, rpm, pitch_deg, a_over_d=0.05, steps=720):
    """Zeroth-order semi-discretization (Insperger & Stepan 2002) of the 1-DOF benchmark with one
    delay per flute, written here independently of the package: spectral radius of the
    revolution map."""
    from scipy.linalg import expm

    k, zeta, wn = MODE["stiffness_n_per_m"], MODE["damping_ratio"], 2 * np.pi * MODE["frequency_hz"]
    mass = k / wn**2
    kt, kr = 600e6, 200e6
    pitch = np.radians(pitch_deg)
    theta = np.concatenate([[0.0], np.cumsum(pitch)[:-1]])
    entry = np.arccos(2 * a_over_d - 1)
    omega = rpm * 2 * np.pi / 60
    dt = 2 * np.pi / omega / steps
    delay_steps = [int(round(p / (2 * np.pi) * steps)) for p in np.roll(pitch, 1)]
    n = 2 + max(delay_steps) + 1
    y = np.eye(n)
    sub = (np.arange(8) + 0.5) / 8
    for i in range(steps):
        phi = np.mod(omega * (i + sub)[None, :] * dt - theta[:, None], 2 * np.pi)
        cutting = (phi >= entry) & (phi <= np.pi)
        h = (cutting * np.sin(phi) * (kt * np.cos(phi) + kr * np.sin(phi))).mean(axis=1)
        a_mat = np.array([[0.0, 1.0], [-(k + depth * h.sum()) / mass, -2 * zeta * wn]])
        p_mat = expm(a_mat * dt)
        r_col = ((p_mat - np.eye(2)) @ np.linalg.inv(a_mat))[:, 1]
        delayed = sum(depth * h[j] / mass * 0.5 * (y[delay_steps[j]] + y[delay_steps[j] + 1])
                      for j in range(pitch.size) if h[j] != 0.0)
        x, v = y[0].copy(), y[1].copy()
        y[3:] = y[2:-1].copy()
        y[2] = x
        y[0] = p_mat[0, 0] * x + p_mat[0, 1] * v + r_col[0] * delayed
        y[1] = p_mat[1, 0] * x + p_mat[1, 1] * v + r_col[1] * delayed
    return float(np.max(np.abs(np.linalg.eigvals(y))))


@pytest.mark.parametrize("rpm", [6000.0, 12000.0])
def test_variable_pitch_limit_agrees_with_an_independent_semi_discretization(rpm):
    pitch = [70.0, 110.0, 70.0, 110.0]
    res = lobes_multifrequency(_problem(flutes=4, pitch=pitch), _rad([rpm]), 0.02)
    a = res.depth_limit[0]
    assert np.isfinite(a)
    # the SDM with 720 steps per revolution converges to within ~0.3 % of its limit (360 -> 720
    # steps moves it 0.3 %): stable 2 % below the multi-frequency limit, unstable 2 % above
    assert _sdm_spectral_radius(0.98 * a, rpm, pitch) < 1.0
    assert _sdm_spectral_radius(1.02 * a, rpm, pitch) > 1.0


def test_measured_frf_gives_the_modal_result():
    f_hz = np.arange(5.0, 4000.0, 0.1)
    p = _problem()
    g = p.modes.receptance(2 * np.pi * f_hz)[:, 0, 0]
    frf = [{"excitation": "x", "response": "x", "frequency_hz": f_hz.tolist(),
            "real_m_per_n": g.real.tolist(), "imag_m_per_n": g.imag.tolist()}]
    speeds = _rad([21000.0, 17800.0, 12200.0])
    modal = lobes_multifrequency(p, speeds, 0.01)
    measured = lobes_multifrequency(_problem(frf=frf), speeds, 0.01)
    # the measured band (to 4000 Hz, about 4.3 x the mode) sets the harmonic window, like WINDOW
    np.testing.assert_allclose(measured.depth_limit, modal.depth_limit, rtol=3e-3)
    assert measured.bifurcation == modal.bifurcation


def test_invalid_harmonics_are_rejected():
    from solver.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="harmonics"):
        lobes_multifrequency(_problem(), _rad([10000.0]), 0.01, LobeOptions(harmonics=-1))


def test_speeds_too_low_for_the_harmonic_window_are_refused():
    from solver.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="spindle_speed_rpm.start.*use zoa or sdm"):
        lobes_multifrequency(_problem(), _rad([100.0, 10000.0]), 0.01)
