"""How long a recorded cut had run before its record is not in the campaign: every simulated cut
also gives the record after a fraction of its warm-up (EARLY_WARMUP), read from the same
simulation, and the campaign's likelihood is profiled over the warm-up, one for all its cuts,
under every model compared."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from solver import spec
from solver.diagnose import simulated
from solver.diagnose.features import CutFeatures
from solver.diagnose.hypotheses import Context
from solver.diagnose.simulated import (
    EARLY_WARMUP,
    WARMUP_S,
    WARMUP_TEETH,
    Case,
    Scatter,
    State,
    Task,
    best_window,
    features_from_json,
    features_to_json,
    window,
    window_logliks,
)

FS = 50_000.0
SAMPLES = 10_000


def _clock_simulation(monkeypatch):
    """A fake simulator whose x force is the time since the cut began [s] (plus a tooth-frequency
    swing): a record's mean x force is the time at its middle."""
    def fake(system, omega, depth, revolutions, sample_rate, **kw):
        rpm = omega * 60.0 / (2 * math.pi)
        n = int(round(revolutions * 60.0 / rpm * sample_rate))
        t = np.arange(n) / sample_rate
        swing = 0.01 * np.sin(2 * math.pi * rpm / 60.0 * 2 * t)
        return SimpleNamespace(force_true=np.column_stack([t + swing, swing, 0 * t]))

    monkeypatch.setattr(simulated, "simulate_cut", fake)
    monkeypatch.setattr(simulated, "assemble_system", lambda s: s)
    monkeypatch.setattr(simulated.spec, "system_to_si", lambda s, o: s)
    monkeypatch.setattr(simulated.spec.System, "model_validate", classmethod(lambda cls, d: d))
    monkeypatch.setattr(simulated.spec.Operation, "model_validate", classmethod(lambda cls, d: d))


def _task(rpm: float, flutes: int) -> Task:
    return Task({}, {}, None, rpm, 1e-3, FS, SAMPLES, (0.0, 0.0), 0, flutes, 10, False)


@pytest.mark.parametrize("rpm, flutes", [(1070.0, 2), (840.0, 2), (1400.0, 4), (18_000.0, 3), (24_000.0, 2)])
def test_the_earlier_record_is_read_after_a_fraction_of_the_warm_up(monkeypatch, rpm, flutes):
    _clock_simulation(monkeypatch)
    f = simulated.simulate_task(_task(rpm, flutes))
    record = SAMPLES / FS
    tooth = 60.0 / (rpm * flutes)
    warmup = max(WARMUP_S, WARMUP_TEETH * tooth)  # at high speeds the 0.15 s floor
    assert len(f.earlier) == len(EARLY_WARMUP) == 1
    early = f.earlier[0]
    # a whole number of revolutions at the end of each record: its middle within one revolution
    rev = 60.0 / rpm
    assert abs(early.mean_force[0] - (EARLY_WARMUP[0] * warmup + record / 2)) < rev
    last_start = f.mean_force[0] - record / 2
    assert warmup - rev <= last_start < warmup + 2 * rev  # the last record after the whole warm-up
    assert early.earlier == ()
    assert window(f, 0) is early and window(f, len(EARLY_WARMUP)) is f and window(None, 0) is None


def _features(ratio: float, earlier=()) -> CutFeatures:
    return CutFeatures(ratio=ratio, chatter=ratio > 0.1, chatter_freq=800.0 if ratio > 0.1 else math.nan,
                       peak_freq=800.0, mean_force=np.array([-10.0, -20.0]), harmonics=np.zeros((2, 8)),
                       noise=np.array([0.1, 0.1]), revolutions=10, earlier=earlier)


def test_the_earlier_records_travel_as_json():
    f = _features(0.5, earlier=(_features(0.02),))
    back = features_from_json(features_to_json(f))
    assert back.ratio == 0.5 and len(back.earlier) == 1 and back.earlier[0].ratio == 0.02
    assert features_from_json({k: v for k, v in features_to_json(_features(0.3)).items() if k != "earlier"}).earlier == ()


def _case(i: int, label_ratio: float) -> Case:
    op = spec.Operation(radial_depth_mm=3.0, feed_per_tooth_mm=0.1, milling="down", workpiece_temperature_degc=25.0)
    return Case(f"c{i}", i, 900.0, 1e-3, op, "block", 25.0, FS, SAMPLES, _features(label_ratio), None, math.nan)


class _Sims:
    """A simulator stub: the features of each cut per model state (by name)."""

    def __init__(self, table):
        self.table = table

    def run(self, state, idx):
        return {i: self.table[state.system["name"]][i] for i in idx}


def test_the_campaign_likelihood_is_profiled_over_one_warm_up_for_all_cuts():
    # four stable recordings; the baseline's slowly growing cuts 0 and 1 chatter only when read late
    cases = [_case(i, 0.01) for i in range(4)]
    base = {0: _features(0.5, (_features(0.02),)), 1: _features(0.4, (_features(0.03),)),
            2: _features(0.01), 3: _features(0.01)}
    scatter = Scatter(force=1.0, force_rel=0.02)
    ll0w = window_logliks(cases, base, scatter, 4, range(4))
    assert ll0w.shape == (2, 4) and best_window(ll0w) == 0  # the baseline is read early
    # a candidate that damps cuts 0 and 1 and makes cut 2 chatter when read early only
    cand = {0: _features(0.01), 1: _features(0.01), 2: _features(0.01, (_features(0.6),))}
    ctx = Context(cases, _Sims({"base": base, "cand": cand}), State({"name": "base"}), ll0w[0], base, scatter, 4,
                  25.0, None, np.zeros(4))
    np.testing.assert_array_equal(ctx.ll0_windows, ll0w)  # the baseline's windows, from its simulations
    assert ctx.window == 0 and ctx.labels(base) == {i: "stable" for i in range(4)}
    ll = ctx.evaluate(State({"name": "cand"}), [0, 1, 2])
    rows = window_logliks(cases, cand, scatter, 4, [0, 1, 2])
    early, late = ll0w[0].copy(), ll0w[1].copy()
    early[[0, 1, 2]], late[[0, 1, 2]] = rows[0], rows[1]
    assert late.sum() > early.sum() + 1.0  # read late, the candidate explains every cut
    # the candidate is read late, every cut alike, the untouched cut 3 at the baseline's late reading
    np.testing.assert_array_equal(ll, late)
    assert ctx.window == 1 and ctx.labels(cand) == {0: "stable", 1: "stable", 2: "stable"}
    # a candidate that changes nothing is read where the baseline is
    ll_same = ctx.evaluate(State({"name": "base"}), [0, 1, 2, 3])
    np.testing.assert_array_equal(ll_same, ll0w[0])


def test_a_tie_keeps_the_longest_warm_up():
    assert best_window(np.array([[-1.0, -2.0], [-2.0, -1.0]])) == 1
    assert best_window(np.array([[-1.0, -1.0], [-2.0, -1.0]])) == 0
