"""Cutting coefficients: the closed-form mean forces against numerical averaging of the
instantaneous force model (second method), coverage of the 95 % intervals, the full pipeline from
recorded signals, and the temperature law."""

from __future__ import annotations

import numpy as np
import pytest

from solver.errors import InvalidInputError
from solver.identify.coefficients import (
    MeanForceSample,
    fit_cutting_coefficients,
    fit_temperature_law,
    mean_force_design,
    rigid_cut_forces,
)
from solver.identify.report import solve_identification
from solver.identify.synthetic import SyntheticCut, SyntheticTruth, make_campaign
from solver.model import ModalSet

K = np.array([796e6, 168e6, 60e6, 20e3, 15e3, 4e3])


@pytest.mark.parametrize("flutes, entry, exit_", [(1, 0.0, np.pi), (3, np.arccos(-0.4), np.pi), (2, 0.0, np.arccos(0.0))])
def test_closed_form_mean_equals_numerical_average(flutes, entry, exit_):
    # 200 000 samples over one revolution: the rectangle rule on the force, discontinuous at entry
    # and exit, is exact to ~1e-5 relative
    t = np.arange(200_000) / 200_000 / 100.0
    F = rigid_cut_forces(t, 100.0, flutes, 1.5e-3, 0.2e-3, entry, exit_, K)
    np.testing.assert_allclose(F.mean(axis=1), mean_force_design(flutes, 1.5e-3, 0.2e-3, entry, exit_) @ K,
                               rtol=5e-5, atol=1e-4)


def _samples(rng, noise, temps=(25.0,), b=0.0):
    out = []
    for T in temps:
        for feed in (0.05e-3, 0.1e-3, 0.15e-3, 0.2e-3):
            for depth, ae in ((1e-3, 1.0), (1.5e-3, 0.5)):
                entry = np.arccos(2 * ae - 1)
                f = mean_force_design(2, depth, feed, entry, np.pi) @ K * (T / 25.0) ** (-b)
                out.append(MeanForceSample("c", 2, depth, feed, entry, np.pi, T, f + noise * rng.standard_normal(3)))
    return out


def test_intervals_cover_the_truth_at_their_level():
    # 60 repetitions x 6 coefficients: if the intervals are right, about 95 % contain the truth;
    # the binomial 99.9 % band for 360 trials at p = 0.95 is above 0.90
    rng = np.random.default_rng(7)
    hits = []
    for _ in range(60):
        fit = fit_cutting_coefficients(_samples(rng, noise=0.5))
        hits += list((fit.intervals[:, 0] <= K) & (K <= fit.intervals[:, 1]))
    assert np.mean(hits) > 0.90


def test_noise_free_mean_forces_give_exact_coefficients():
    fit = fit_cutting_coefficients(_samples(np.random.default_rng(0), noise=0.0))
    np.testing.assert_allclose(fit.values, K, rtol=1e-9)


def test_one_feed_is_refused():
    s = [x for x in _samples(np.random.default_rng(0), 0.1) if x.feed_per_tooth == 0.1e-3]
    with pytest.raises(InvalidInputError, match="two or more feeds"):
        fit_cutting_coefficients(s)


def test_temperature_law_recovered():
    rng = np.random.default_rng(3)
    law = fit_temperature_law(_samples(rng, noise=0.2, temps=(25.0, 60.0, 100.0), b=0.3))
    assert law.b_interval[0] <= 0.3 <= law.b_interval[1]
    assert law.b_interval[1] - law.b_interval[0] < 0.05
    assert law.reference_temperature == 25.0 and law.scale_c == pytest.approx(1 / 25.0)
    ok = (law.coefficients.intervals[:, 0] <= K) & (K <= law.coefficients.intervals[:, 1])
    assert ok.sum() >= 5  # 6 intervals at 95 %: at most one miss is expected


def test_pipeline_from_recorded_signals_with_drift_and_transients():
    # recordings with offset, linear drift, entry/exit ramps and idle time: the steady window and
    # the baseline removal must leave the mean forces unbiased, so the truth lies within
    # twice the 95 % half-width (the 99.99 % level for a t statistic with these degrees of freedom)
    modes = ModalSet(2 * np.pi * np.array([2834.0]), np.array([0.03]), np.array([1e7]), np.eye(3)[:1])
    cuts = tuple(
        SyntheticCut(f"s{i}", 16200, depth, feed, file_format="csv")
        for i, (depth, feed) in enumerate([(1.0, 0.05), (1.0, 0.1), (1.0, 0.15), (1.0, 0.2), (1.5, 0.1), (1.5, 0.2)])
    )
    truth = SyntheticTruth(modes=modes, coefficients=K, cuts=cuts, frf_pairs=(("x", "x"),), force_noise_n=2.0,
                           drift_n_per_s=40.0, offset_n=10.0, revolutions=40)
    rep = solve_identification(make_campaign(truth))
    c = rep.cutting
    assert c is not None and len(c.cuts_used) == 6
    wire = {"kt_n_per_mm2": 796, "kr_n_per_mm2": 168, "ka_n_per_mm2": 60, "kte_n_per_mm": 20,
            "kre_n_per_mm": 15, "kae_n_per_mm": 4}
    for name, true in wire.items():
        lo, hi = c.intervals_95[name]
        mid, half = (lo + hi) / 2, (hi - lo) / 2
        assert abs(getattr(c, name) - mid) < 1e-9 * max(1.0, abs(mid))
        assert abs(mid - true) < 2 * half, name
    assert rep.temperature_law is None


def test_the_mean_force_rows_name_each_cut_as_the_campaign_does():
    # through SI and back, 0.12 mm reads 0.12000000000000001 and 1.3 mm 1.3000000000000003
    modes = ModalSet(2 * np.pi * np.array([2834.0]), np.array([0.03]), np.array([1e7]), np.eye(3)[:1])
    plan = [(1.3, 0.12), (1.3, 0.05), (0.9, 0.12), (0.9, 0.2)]
    cuts = tuple(SyntheticCut(f"s{i}", 16200, depth, feed) for i, (depth, feed) in enumerate(plan))
    truth = SyntheticTruth(modes=modes, coefficients=K, cuts=cuts, frf_pairs=(("x", "x"),), revolutions=20)
    rep = solve_identification(make_campaign(truth))
    rows = {m.cut: (m.axial_depth_mm, m.feed_per_tooth_mm) for m in rep.cutting.mean_forces}
    assert rows == {f"s{i}": p for i, p in enumerate(plan)}


@pytest.mark.parametrize("temps", [(25.0,), (25.0, 100.0)])
def test_recordings_that_keep_their_offset_have_their_own_scale(temps):
    # every other cut had its zero read off (0.05 N left), the rest keep an offset of a few newtons:
    # each kind weighs by its own scatter, in the fit at one temperature and in the law over two
    import dataclasses

    from solver.identify.coefficients import fit_cutting_coefficients_tested

    widths = []
    for seed in range(4):
        rng = np.random.default_rng(seed)
        samples = [dataclasses.replace(s, force=s.force + rng.standard_normal(3) * (0.05 if k % 2 else 4.0),
                                       zeroed=bool(k % 2))
                   for k, s in enumerate(_samples(rng, 0.0, temps, b=0.2) * 2)]
        if len(temps) == 1:
            coef = fit_cutting_coefficients_tested(samples, edges=True)
        else:
            coef = fit_temperature_law(samples, reference_temperature=25.0).coefficients
        for j in (0, 1):  # K_t, K_r: the intervals hold the truth and are as narrow as the zeroed cuts allow
            lo, hi = coef.intervals[j]
            assert lo <= K[j] <= hi
            widths.append((hi - lo) / 2 / K[j])
    assert max(widths) < 0.05  # 5-40 % when every recording weighs alike
