"""The cross_coupling hypothesis's turned machine: every direct FRF keeps the peak it was fitted to."""

import math

import numpy as np
import pytest

from solver.diagnose.hypotheses import overlapping_pairs, turned_modes


def _mode(f, k, direction, zeta=0.03):
    return {"frequency_hz": f, "stiffness_n_per_m": k, "damping_ratio": zeta, "direction": direction}


def _direct_compliances(modes, freq):
    """Static direct compliances xx, yy [m/N] of the modes at ``freq`` [Hz] (within 1 Hz)."""
    xx = yy = 0.0
    for m in modes:
        if abs(m["frequency_hz"] - freq) <= 1.0:
            d = np.asarray(m["direction"], dtype=float) if not isinstance(m["direction"], str) else \
                np.eye(3)["xyz".index(m["direction"])]
            xx += d[0] ** 2 / m["stiffness_n_per_m"]
            yy += d[1] ** 2 / m["stiffness_n_per_m"]
    return xx, yy


@pytest.mark.parametrize("theta", [-36.65, 10.0, 25.0])
def test_two_turned_modes_read_as_one_per_axis_are_recovered(theta):
    """Two orthogonal modes of a turned machine at nearly one frequency: a modal fit of each direct
    FRF sees one peak, kx = 1 / (c^2/kA + s^2/kB) and ky = 1 / (s^2/kA + c^2/kB); turning those two
    back by theta gives kA along theta and kB across it."""
    kA, kB = 2.53e6, 1.57e6
    c2, s2 = math.cos(math.radians(theta)) ** 2, math.sin(math.radians(theta)) ** 2
    kx, ky = 1 / (c2 / kA + s2 / kB), 1 / (s2 / kA + c2 / kB)
    modes = [_mode(2755.0, kx, "x"), _mode(2776.0, ky, "y"), _mode(4880.0, 1.2e7, "y")]
    assert overlapping_pairs(modes) == [(0, 1)]
    out = turned_modes(modes, theta)
    t = math.radians(theta)
    assert out[0]["stiffness_n_per_m"] == pytest.approx(kA, rel=1e-9)
    assert out[1]["stiffness_n_per_m"] == pytest.approx(kB, rel=1e-9)
    assert out[0]["direction"] == pytest.approx([math.cos(t), math.sin(t), 0.0], abs=1e-12)
    assert out[1]["direction"] == pytest.approx([-math.sin(t), math.cos(t), 0.0], abs=1e-12)
    # the lone mode keeps its peak on its own axis
    assert out[2]["stiffness_n_per_m"] == pytest.approx(1.2e7 * math.cos(t) ** 2, rel=1e-12)
    assert _direct_compliances(out, 4880.0)[1] == pytest.approx(1 / 1.2e7, rel=1e-12)


def test_modes_apart_by_more_than_their_bandwidths_turn_one_by_one():
    modes = [_mode(1443.0, 1.1e7, "x", 0.016), _mode(1647.0, 7.3e6, "y", 0.023)]
    assert overlapping_pairs(modes) == []
    out = turned_modes(modes, 27.5)
    c2 = math.cos(math.radians(27.5)) ** 2
    assert [m["stiffness_n_per_m"] for m in out] == pytest.approx([1.1e7 * c2, 7.3e6 * c2], rel=1e-12)


def test_near_45_degrees_a_pair_is_not_solved():
    modes = [_mode(2000.0, 2e6, "x"), _mode(2010.0, 1.8e6, "y")]
    out = turned_modes(modes, 44.0)
    c2 = math.cos(math.radians(44.0)) ** 2
    assert [m["stiffness_n_per_m"] for m in out] == pytest.approx([2e6 * c2, 1.8e6 * c2], rel=1e-12)


def test_pairs_are_the_nearest_and_each_mode_is_used_once():
    modes = [_mode(2000.0, 2e6, "x"), _mode(2030.0, 2e6, "y"), _mode(2010.0, 2e6, "y"), _mode(3000.0, 2e6, "x")]
    assert overlapping_pairs(modes) == [(0, 2)]
    assert overlapping_pairs([_mode(2000.0, 2e6, [0.8, 0.6, 0.0]), _mode(2000.0, 2e6, "y")]) == []
