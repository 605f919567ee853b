"""Boundary tracer: root finding on synthetic spectral radii with known roots, frequency folding,
bifurcation kind, and the cost compared with a depth scan."""

import math

import numpy as np
import pytest

from solver.stability.tracer import (
    RTOL,
    Multiplier,
    chatter_frequency,
    classify,
    find_critical_depth,
    trace_boundary,
)


def radius_from(logrho, mu_arg=1.0):
    calls = []

    def radius(b):
        calls.append(b)
        r = math.exp(logrho(b))
        return Multiplier(r, complex(r * math.cos(mu_arg), r * math.sin(mu_arg)), np.zeros(2))

    return radius, calls


def test_root_is_found_to_the_requested_accuracy_from_a_guess():
    root = 3.21e-3
    radius, calls = radius_from(lambda b: 2.0 * math.log(b / root) + 0.3 * (b / root - 1))
    for guess in (None, 2.5e-3, 3.3e-3, 8e-3, 1e-4):
        pt = find_critical_depth(radius, 0.01, guess)
        assert pt.depth == pytest.approx(root, rel=RTOL)
    # from a close guess (continuation) the root costs only a handful of evaluations
    calls.clear()
    pt = find_critical_depth(radius, 0.01, 3.15e-3)
    assert pt.evaluations == len(set(calls)) <= 7


def test_smallest_unstable_depth_wins_over_islands_above():
    # unstable on [2, 3] mm, stable island on (3, 5) mm, unstable above 5 mm
    def logrho(b):
        mm = b * 1e3
        if mm < 2.0:
            return (mm - 2.0) * 0.1
        if mm <= 3.0:
            return min(mm - 2.0, 3.0 - mm) * 0.1
        if mm < 5.0:
            return -min(mm - 3.0, 5.0 - mm) * 0.1
        return (mm - 5.0) * 0.1

    radius, _ = radius_from(logrho)
    # from below, and from guesses inside the island and above it: the first root is 2 mm
    for guess in (None, 1.5e-3, 4.0e-3, 7.0e-3):
        assert find_critical_depth(radius, 0.01, guess).depth == pytest.approx(2e-3, rel=RTOL)


def test_a_narrow_band_stepped_over_is_found_on_its_hump():
    # log(rho) rises to a thin unstable band [2.25, 2.35] mm (4 % wide), falls into a stable
    # island and rises again to cross at 3.65 mm: the situation of the benchmark at 7700 rpm,
    # a/D = 0.05, where a lobe flank crosses a flip lobe. Growing bracketing steps from a low
    # guess jump over the band; the hump in log(rho) below zero makes the tracer search it.
    def logrho(b):
        mm = b * 1e3
        if mm < 2.3:
            return 0.05 - 0.4 * (2.3 - mm)  # crosses zero at 2.175 mm
        if mm < 2.6:
            return 0.05 - 0.4 * (mm - 2.3)
        return -0.07 + 0.07 * (mm - 2.6) / (3.65 - 2.6)

    radius, _ = radius_from(logrho)
    for guess in (1.0e-3, 1.83e-3, None):
        pt = find_critical_depth(radius, 0.01, guess)
        assert pt.depth == pytest.approx(2.175e-3, rel=RTOL), guess


def test_a_stable_guess_above_an_unstable_band_is_not_taken_for_stability():
    # unstable only on [3, 4.5] mm: from a guess at 6 mm (stable up to the limit above it) the
    # probe below the guess finds the band and the search restarts from the bottom
    def logrho(b):
        mm = b * 1e3
        return 0.1 * min(mm - 3.0, 4.5 - mm)

    radius, _ = radius_from(logrho)
    assert find_critical_depth(radius, 0.01, 6e-3).depth == pytest.approx(3e-3, rel=RTOL)


def test_stable_up_to_the_limit_gives_nan():
    radius, _ = radius_from(lambda b: -0.1 - b)
    for guess in (None, 5e-3):
        pt = find_critical_depth(radius, 0.01, guess)
        assert math.isnan(pt.depth) and pt.multiplier is None


def test_trace_boundary_follows_a_moving_root_with_few_evaluations():
    speeds = np.linspace(1000.0, 2000.0, 50)
    roots = 2e-3 + 1e-3 * np.sin(speeds / 200.0)

    def radius_at(i):
        return radius_from(lambda b: math.log(b / roots[i]), mu_arg=2.0)[0]

    b = trace_boundary(radius_at, speeds, 0.01, lambda depth, mult: 900.0)
    np.testing.assert_allclose(b.depth, roots, rtol=2 * RTOL)
    # continuation: after the first speed, a few evaluations per speed (a scan of the same
    # accuracy would need ~ log(0.01 / 1e-4 / RTOL) / log(2) bisections after its bracket)
    assert np.mean(b.evaluations[1:]) < 7
    assert b.bifurcation == ("hopf",) * 50


def test_chatter_frequency_folding():
    T = 1.0 / 300.0  # tooth period of 300 Hz
    # mu = exp(i 2 pi f T) for f = 950 Hz: arg folds to 50 Hz; the band nearest 922 Hz is 950
    f = 950.0
    mu = complex(math.cos(2 * math.pi * f * T), math.sin(2 * math.pi * f * T))
    assert chatter_frequency(mu, T, 922.0) == pytest.approx(950.0)
    # the conjugate family: 850 Hz = 900 - 50 is the image of -arg; nearest to 860 Hz
    assert chatter_frequency(mu, T, 860.0) == pytest.approx(850.0)
    # flip: mu = -1, odd multiples of half the tooth frequency
    assert chatter_frequency(complex(-1.0, 0.0), T, 922.0) == pytest.approx(1050.0) or \
        chatter_frequency(complex(-1.0, 0.0), T, 922.0) == pytest.approx(750.0)
    assert chatter_frequency(complex(-1.0, 0.0), T, 1000.0) == pytest.approx(1050.0)


def test_classify():
    assert classify(complex(-1.0, 0.0)) == "flip"
    assert classify(complex(-0.99, 0.05)) == "hopf"
    assert classify(complex(0.3, 0.95)) == "hopf"
