"""Cutting coefficients with edge terms only where the cuts identify them (nested-model F-test).

The mean forces are the time averages of the closed-form rigid-cut force over one revolution
(:func:`rigid_cut_forces`, 4000 points), not the integral of :func:`mean_force_design` the fit
uses, plus a per-cut offset of 2 N on each channel as an amplifier without idle time leaves it.
The campaign is the kind the shop records: most cuts at one feed, the feed varied on a few.
"""

from __future__ import annotations

import numpy as np
import pytest

from solver.errors import InvalidInputError
from solver.identify.coefficients import (
    EDGE_TEST_ALPHA,
    MeanForceSample,
    fit_cutting_coefficients_tested,
    rigid_cut_forces,
)

ENTRY, EXIT = np.pi / 2, np.pi
FLUTES = 4
#: (depth mm, feed mm): a depth ladder at 0.1 mm and the feed varied on six shallow cuts
PLAN = [(0.5, 0.05), (0.5, 0.1), (0.5, 0.15)] * 2 + [(d, 0.1) for d in (0.5, 1.0, 1.5, 2.0, 2.5)] * 6


def _mean(depth, feed, K):
    t = np.arange(4000) / 4000 / 100.0  # one revolution at 6000 rpm
    return rigid_cut_forces(t + 0.37e-6, 100.0, FLUTES, depth, feed, ENTRY, EXIT, K).mean(axis=1)


_CLEAN: dict = {}


def _samples(K, sigma=2.0, seed=0, plan=PLAN):
    rng = np.random.default_rng(seed)
    out = []
    for i, (d, f) in enumerate(plan):
        key = (d, f, tuple(K))
        if key not in _CLEAN:
            _CLEAN[key] = _mean(d * 1e-3, f * 1e-3, K)
        force = _CLEAN[key] + sigma * rng.standard_normal(3)
        force[2] = np.nan  # no Fz channel
        out.append(MeanForceSample(f"c{i}", FLUTES, d * 1e-3, f * 1e-3, ENTRY, EXIT, 25.0, force))
    return out


NO_EDGE = np.array([870e6, 287e6, 0.0, 0.0, 0.0, 0.0])
EDGE = np.array([806e6, 250e6, 0.0, 32.5e3, 16.6e3, 0.0])


def test_edge_terms_held_at_zero_where_the_cuts_do_not_identify_them():
    c = fit_cutting_coefficients_tested(_samples(NO_EDGE))
    assert not c.edge_test.identified and c.edge_test.p_value >= EDGE_TEST_ALPHA
    assert c.values[3] == 0.0 and c.values[4] == 0.0 and c.covariance[3, 3] == 0.0
    for k in (0, 1):
        lo, hi = c.intervals[k]
        assert lo <= NO_EDGE[k] <= hi
        assert (hi - lo) / 2 < 0.1 * NO_EDGE[k]  # within +-10 %
    # the noise read from the residuals is the offset's 2 N (robust scale, 36 cuts: within 25 %)
    assert c.noise[0] == pytest.approx(2.0, rel=0.25) and c.noise[1] == pytest.approx(2.0, rel=0.25)
    assert np.isnan(c.noise[2])


def test_fitting_edges_regardless_costs_the_accuracy_the_test_keeps():
    # the same cuts with edge terms forced on: intervals several times wider
    tested = fit_cutting_coefficients_tested(_samples(NO_EDGE))
    forced = fit_cutting_coefficients_tested(_samples(NO_EDGE), edges=True)
    w = lambda c: c.intervals[0, 1] - c.intervals[0, 0]  # noqa: E731
    assert w(forced) > 3 * w(tested)
    assert "on request" in forced.edge_test.note


def test_edge_terms_fitted_where_the_cuts_identify_them():
    c = fit_cutting_coefficients_tested(_samples(EDGE, sigma=1.0))
    assert c.edge_test.identified and c.edge_test.p_value < 1e-6
    for k in (0, 1, 3, 4):
        lo, hi = c.intervals[k]
        assert lo <= EDGE[k] <= hi


def test_intervals_hold_the_truth_at_their_level_and_the_test_its_false_alarm_rate():
    # 200 campaigns of the same plan and noise: the 95 % intervals of K_t and K_r hold the truth
    # in 95 % of them (binomial 3-sigma band 90-99.5 %), and the 1 % test fits edges on at most
    # 4 % (binomial 3-sigma) though they are zero
    held = np.zeros(2)
    alarms = 0
    n = 200
    for seed in range(n):
        c = fit_cutting_coefficients_tested(_samples(NO_EDGE, seed=100 + seed))
        alarms += int(c.edge_test.identified)
        for k in (0, 1):
            held[k] += c.intervals[k, 0] <= NO_EDGE[k] <= c.intervals[k, 1]
    assert np.all(held / n >= 0.90) and np.all(held / n <= 0.995)
    assert alarms / n <= 0.04


def test_robust_to_an_outlying_cut():
    s = _samples(NO_EDGE)
    bad = s[10]
    s[10] = MeanForceSample(bad.cut_id, bad.flutes, bad.axial_depth, bad.feed_per_tooth, bad.entry, bad.exit,
                            bad.temperature, bad.force + np.array([40.0, -40.0, 0.0]))
    c = fit_cutting_coefficients_tested(s)
    assert c.values[0] == pytest.approx(NO_EDGE[0], rel=0.02)
    assert c.values[1] == pytest.approx(NO_EDGE[1], rel=0.05)


def test_single_feed_holds_edges_at_zero_and_still_fits():
    plan = [(d, 0.1) for d in (0.5, 1.0, 1.5, 2.0)] * 3
    c = fit_cutting_coefficients_tested(_samples(NO_EDGE, plan=plan))
    assert not c.edge_test.identified and np.isnan(c.edge_test.p_value)
    assert "single feed" in c.edge_test.note
    assert c.values[0] == pytest.approx(NO_EDGE[0], rel=0.05)
    with pytest.raises(InvalidInputError) as err:
        fit_cutting_coefficients_tested(_samples(NO_EDGE, plan=plan), edges=True)
    assert err.value.field == "cuts.feed_per_tooth_mm"


def test_bad_input_names_the_field():
    with pytest.raises(InvalidInputError) as err:
        fit_cutting_coefficients_tested(_samples(NO_EDGE)[:1])
    assert err.value.field == "cuts"
    with pytest.raises(InvalidInputError) as err:
        fit_cutting_coefficients_tested(_samples(NO_EDGE), alpha=1.5)
    assert err.value.field == "alpha"
