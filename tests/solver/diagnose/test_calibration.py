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
