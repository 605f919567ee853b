"""The per-cut likelihood of the time-domain diagnosis: one bounded vote per cut."""

import dataclasses
import math

import numpy as np
import pytest

from solver import spec
from solver.diagnose.features import CutFeatures
from solver.diagnose.simulated import CAP, LABEL_FLOOR, Case, Scatter, cut_loglik, force_scatter

FLUTES = 4
SCATTER = Scatter(force=1.0, force_rel=0.02)


def _features(ratio, mean=(-10.0, -20.0), harmonics=None, peak=float("nan"), noise=0.1):
    h = np.zeros((2, 40)) if harmonics is None else harmonics
    return CutFeatures(ratio=ratio, chatter=ratio > 0.1, chatter_freq=peak if ratio > 0.1 else float("nan"),
                       peak_freq=peak, mean_force=np.array(mean), harmonics=h, noise=np.array([noise, noise]),
                       revolutions=10, )


def _case(features):
    op = spec.Operation(radial_depth_mm=3.0, feed_per_tooth_mm=0.1, milling="down", workpiece_temperature_degc=25.0)
    return Case("c1", 0, 3000.0, 1e-3, op, "block", 25.0, 50_000.0, 10_000, features, None, float("nan"))


def test_a_matching_stable_cut_costs_little_and_a_mislabelled_one_at_most_the_floor():
    rec = _features(0.01)
    assert cut_loglik(_case(rec), _features(0.01), SCATTER, FLUTES) > -0.1
    # the simulation chatters hard where the recording is stable: the label costs ln(floor)
    worst = cut_loglik(_case(rec), _features(5.0, peak=1500.0), SCATTER, FLUTES)
    assert worst == pytest.approx(math.log(LABEL_FLOOR))


def test_the_label_is_soft_near_the_threshold():
    rec = _features(0.01)
    near = cut_loglik(_case(rec), _features(0.09), SCATTER, FLUTES)
    far = cut_loglik(_case(rec), _features(0.3, peak=1500.0), SCATTER, FLUTES)
    assert math.log(LABEL_FLOOR) < far < near < -0.1


def test_harmonics_give_one_capped_vote_however_many_there_are():
    h_rec = np.zeros((2, 40))
    h_rec[:, FLUTES - 1:: FLUTES] = 10.0
    rec = _features(0.01, harmonics=h_rec)
    ll_one = cut_loglik(_case(rec), _features(0.01, harmonics=h_rec * np.where(np.arange(40) == 3, 2.0, 1.0)),
                        SCATTER, FLUTES)
    ll_all = cut_loglik(_case(rec), _features(0.01, harmonics=h_rec * 3.0), SCATTER, FLUTES)
    # every harmonic off by a factor 3 costs no more than the cap (plus nothing else)
    assert ll_all == pytest.approx(-0.5 * CAP**2 + math.log(1 - LABEL_FLOOR), abs=1e-6)
    assert ll_all <= ll_one < 0


def test_mean_force_residual_is_capped():
    rec = _features(0.01, mean=(-10.0, -20.0))
    small = cut_loglik(_case(rec), _features(0.01, mean=(-10.5, -20.5)), SCATTER, FLUTES)
    huge = cut_loglik(_case(rec), _features(0.01, mean=(-1000.0, -2000.0)), SCATTER, FLUTES)
    assert huge == pytest.approx(-0.5 * CAP**2 + math.log(1 - LABEL_FLOOR))
    assert huge < small


def test_a_recorded_chatter_frequency_is_compared_with_the_simulated_peak_even_below_threshold():
    rec = _features(0.4, peak=672.0)
    same = cut_loglik(_case(rec), _features(0.08, peak=675.0), SCATTER, FLUTES)
    other = cut_loglik(_case(rec), _features(0.08, peak=4700.0), SCATTER, FLUTES)
    assert other == pytest.approx(same - 0.5 * CAP**2 + 0.5 * ((672.0 - 675.0) / (0.02 * 672.0)) ** 2)


def test_a_neighbouring_member_of_the_chatter_comb_is_the_same_chatter():
    # 3000 rpm, 4 flutes: the tooth frequency is 200 Hz; chatter shows as f_c + k 200 Hz and the
    # largest member is the one read, which hops between recordings of one cut
    rec = _features(0.4, peak=4400.0)
    same = cut_loglik(_case(rec), _features(0.4, peak=4400.0), SCATTER, FLUTES)
    for k in (-3, -2, -1, 1, 2, 3):  # three teeth: 15 % of 4400 Hz
        hop = cut_loglik(_case(rec), _features(0.4, peak=4400.0 + k * 200.0), SCATTER, FLUTES)
        assert hop == pytest.approx(same)
    # four teeth away is measured from the comb's last member; half a tooth off the comb is off it
    far = cut_loglik(_case(rec), _features(0.4, peak=4400.0 + 4 * 200.0), SCATTER, FLUTES)
    off = cut_loglik(_case(rec), _features(0.4, peak=4500.0), SCATTER, FLUTES)
    assert far == pytest.approx(same - 0.5 * ((200.0 / 4400.0) / 0.02) ** 2)
    assert off == pytest.approx(same - 0.5 * ((100.0 / 4400.0) / 0.02) ** 2)
    # another mode, far from every member, costs the cap
    other = cut_loglik(_case(rec), _features(0.4, peak=1500.0), SCATTER, FLUTES)
    assert other == pytest.approx(same - 0.5 * CAP**2)


def test_the_frequency_residual_is_the_distance_to_the_nearest_comb_member():
    from solver.diagnose.simulated import frequency_residual

    assert frequency_residual(1000.0, 1000.0, 100.0) == 0.0
    assert frequency_residual(1000.0, 810.0, 100.0) == pytest.approx(10.0 / 1000.0)
    assert frequency_residual(1000.0, 600.0, 100.0) == pytest.approx(200.0 / 1000.0)  # |k| <= 2
    # a dense comb (low speed): members within 15 % of the frequency count, not one beyond
    assert frequency_residual(5000.0, 4300.0, 35.0) == pytest.approx(0.0, abs=1e-12)  # 20 teeth, 14 %
    assert frequency_residual(5000.0, 4000.0, 35.0) == pytest.approx((1000.0 - 21 * 35.0) / 5000.0)
    assert frequency_residual(1000.0, float("nan"), 100.0) == math.inf


def _zeroed(case, offsets):
    return dataclasses.replace(case, zero_offsets=offsets)


def test_recordings_that_keep_their_offset_scatter_by_the_offsets_removed_from_the_others():
    # six stable reference cuts whose zero was read off the recording (residuals of 0.1 N) and
    # two that keep their amplifier's offset (2 N and 3 N off); the others' offsets were about 2.5 N
    rng = np.random.default_rng(0)
    sim = _features(0.01, mean=(-10.0, -20.0))
    cases, sims = [], {}
    for i in range(8):
        kept = i >= 6
        off = np.array([2.0, -3.0]) if kept else 0.1 * rng.standard_normal(2)
        rec = _features(0.01, mean=tuple(np.array([-10.0, -20.0]) + off))
        c = dataclasses.replace(_case(rec), id=f"c{i}", index=i)
        cases.append(c if kept else _zeroed(c, (2.5, -2.5)))
        sims[i] = sim
    scatter, n = force_scatter(cases, sims, 25.0)
    assert n == 8
    assert scatter.force < 0.3  # the zeroed cuts' own scatter, not the offsets'
    assert scatter.force_unzeroed == pytest.approx(math.sqrt(scatter.force**2 + 2.5**2), rel=1e-9)
    # the cut 3 N off costs about a standard deviation where it kept its offset, the cap where zeroed
    kept = cut_loglik(cases[7], sim, scatter, FLUTES)
    zeroed = cut_loglik(_zeroed(cases[7], (0.0, 0.0)), sim, scatter, FLUTES)
    assert kept > -1.0 and zeroed == pytest.approx(-0.5 * CAP**2 + math.log(1 - LABEL_FLOOR))


def test_one_kind_of_recording_has_one_scatter():
    sim = _features(0.01)
    cases = [dataclasses.replace(_case(_features(0.01, mean=(-10.0 + 0.2 * i, -20.0))), id=f"c{i}", index=i)
             for i in range(5)]
    scatter, _ = force_scatter(cases, {i: sim for i in range(5)}, 25.0)
    assert scatter.force_unzeroed is None
    zeroed = [_zeroed(c, (1.0, 1.0)) for c in cases]
    scatter, _ = force_scatter(zeroed, {i: sim for i in range(5)}, 25.0)
    assert scatter.force_unzeroed is None
