"""Calibration of the time-domain diagnosis: modes from FRFs, coefficients from stable cuts."""

import math

import numpy as np
import pytest

from solver.diagnose.simulated import _merge_pairs
from solver.dynamics.modal_fit import fit_modes
from solver.model import Frf


def _mode(f, k, d, z=0.03):
    return {"frequency_hz": f, "stiffness_n_per_m": k, "damping_ratio": z, "direction": d}


def test_a_turned_mode_seen_in_both_direct_frfs_is_one_mode_and_its_angle():
    k, a = 1.2e7, math.radians(27.0)
    modes = [_mode(1450.0, k / math.cos(a) ** 2, "x"), _mode(1451.0, k / math.sin(a) ** 2, "y"),
             _mode(1650.0, 8e6, "y")]
    merged, angles = _merge_pairs(modes)
    assert [m["frequency_hz"] for m in merged] == [1450.0, 1650.0]
    assert merged[0]["direction"] == "x"  # the dominant axis
    assert angles == [(1450.0, pytest.approx(27.0, abs=1e-9))]


def test_two_equal_modes_on_the_axes_stay_two_modes():
    # a symmetric spindle: xx and yy alone cannot tell this from one mode at 45 deg
    modes = [_mode(2000.0, 1.0e7, "x"), _mode(2005.0, 1.1e7, "y")]
    merged, angles = _merge_pairs(modes)
    assert merged == modes and angles == []


def test_a_turned_mode_from_synthetic_frfs():
    # receptances of one mode along (cos a, sin a): xx ~ cos^2 a / k, yy ~ sin^2 a / k
    k, fn, z, a = 1.0e7, 1500.0, 0.02, math.radians(20.0)
    f = np.linspace(500.0, 3000.0, 1500)
    w, wn = 2 * np.pi * f, 2 * np.pi * fn
    h = 1.0 / (k * (1 - (w / wn) ** 2 + 2j * z * w / wn))
    frfs = [Frf("x", "x", f, h * math.cos(a) ** 2),
            Frf("y", "y", f, h * math.sin(a) ** 2)]
    fit = fit_modes(frfs)
    m = fit.modes
    modes = [{"frequency_hz": float(m.omega_n[j] / (2 * np.pi)), "stiffness_n_per_m": float(m.stiffness[j]),
              "damping_ratio": float(m.zeta[j]), "direction": "xyz"[int(np.argmax(np.abs(m.direction[j])))]}
             for j in range(m.count)]
    merged, angles = _merge_pairs(modes)
    assert len(merged) == 1 and merged[0]["direction"] == "x"
    assert angles[0][1] == pytest.approx(20.0, abs=1.0)
    # the kept copy is the xx one: turned back by the angle, k cos^2 a is the mode's own stiffness
    assert merged[0]["stiffness_n_per_m"] * math.cos(math.radians(angles[0][1])) ** 2 == pytest.approx(k, rel=0.03)


def _force_case(i, depth_mm, feed_mm, mean):
    from solver import spec
    from solver.diagnose.features import CutFeatures
    from solver.diagnose.simulated import Case

    op = spec.Operation(radial_depth_mm=3.0, feed_per_tooth_mm=feed_mm, milling="down", workpiece_temperature_degc=25.0)
    f = CutFeatures(ratio=0.01, chatter=False, chatter_freq=float("nan"), peak_freq=float("nan"),
                    mean_force=np.asarray(mean, float), harmonics=np.zeros((2, 8)), noise=np.array([0.1, 0.1]),
                    revolutions=10)
    return Case(f"c{i}", i, 3000.0, depth_mm * 1e-3, op, "block", 25.0, 50_000.0, 10_000, f, None, float("nan"))


def test_the_force_fit_recovers_exact_coefficients_and_never_returns_a_negative_one():
    from solver import spec
    from solver.diagnose.simulated import _design, fit_forces

    tool = spec.Tool(diameter_mm=12.0, flutes=3)
    plan = [(d, fz) for d in (0.5, 1.0, 1.5) for fz in (0.05, 0.1, 0.15)]
    K = np.array([800e6, 240e6, 20e3, 12e3])

    def cases(K, noise=0.0, seed=0):
        rng = np.random.default_rng(seed)
        out = []
        for i, (d, fz) in enumerate(plan):
            c = _force_case(i, d, fz, [0.0, 0.0])
            mean = _design(c, tool)[:2][:, [0, 1, 3, 4]] @ K + noise * rng.normal(size=2)
            out.append(_force_case(i, d, fz, mean))
        return out

    fit = fit_forces(cases(K), list(range(len(plan))), tool, edges=True)
    np.testing.assert_allclose(fit.K, K, rtol=1e-6)
    # no edge forces and Kr near zero: noise would drive an unbounded fit below zero
    K0 = np.array([800e6, 5e6, 0.0, 0.0])
    for seed in range(5):
        f = fit_forces(cases(K0, noise=3.0, seed=seed), list(range(len(plan))), tool, edges=True)
        assert np.all(f.K >= 0.0)
        assert f.K[0] == pytest.approx(800e6, rel=0.3)


def test_recordings_that_keep_their_offset_weigh_by_their_own_scatter():
    # half the recordings had their zero read off (0.05 N left), half keep an offset of a few newtons
    import dataclasses

    from solver import spec
    from solver.diagnose.simulated import _design, fit_forces

    tool = spec.Tool(diameter_mm=12.0, flutes=3)
    plan = [(d, fz) for d in (0.5, 1.0, 1.5) for fz in (0.05, 0.1, 0.15)] * 2
    K = np.array([800e6, 240e6, 0.0, 0.0])
    errors = []
    for seed in range(5):
        rng = np.random.default_rng(seed)
        cases = []
        for i, (d, fz) in enumerate(plan):
            c = _force_case(i, d, fz, [0.0, 0.0])
            zeroed = i % 2 == 0
            mean = _design(c, tool)[:2][:, [0, 1, 3, 4]] @ K + rng.normal(size=2) * (0.05 if zeroed else 4.0)
            cases.append(dataclasses.replace(_force_case(i, d, fz, mean), zero_offsets=(0.0, 0.0) if zeroed else None))
        fit = fit_forces(cases, list(range(len(plan))), tool, edges=False)
        sd = np.sqrt(np.diag(fit.cov)[:2])
        errors.append(np.abs(fit.K[:2] - K[:2]) / K[:2])
        assert np.all(np.abs(fit.K[:2] - K[:2]) < 3.0 * sd)  # the interval holds the truth
        assert sd[0] < 0.005 * K[0]  # as narrow as the zeroed recordings allow
    assert np.max(errors) < 0.005
