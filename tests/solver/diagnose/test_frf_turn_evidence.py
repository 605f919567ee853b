"""A turn of the machine modes that the FRFs show (a mode in both direct FRFs) is evidence for
cross_coupling beside the cuts: its size from the FRFs, its sign from the cuts."""

import numpy as np
import pytest

from solver.diagnose.hypotheses import CAP, FRF_TURN_SD, frf_evidence, frf_turn_gain, grid_search
from solver.diagnose.simulated import State


def test_the_gain_peaks_at_the_turn_the_frfs_show_either_sign_and_is_capped():
    turns = [37.3, 37.4]
    assert np.all(frf_turn_gain(0.0, turns) == 0.0)
    best = frf_turn_gain(37.35, turns)
    assert np.allclose(frf_turn_gain(-37.35, turns), best)
    assert np.all(best > frf_turn_gain(30.0, turns))
    # the untouched machine misses each weak copy by 18 sd: capped at CAP
    assert best == pytest.approx(np.full(2, 0.5 * CAP**2), abs=1e-3)
    # a turn 1 sd off keeps all but half a unit of it
    assert frf_turn_gain(37.3 + FRF_TURN_SD, [37.3])[0] == pytest.approx(0.5 * CAP**2 - 0.5)


def _mode(f, direction):
    return {"frequency_hz": f, "stiffness_n_per_m": 1e7, "damping_ratio": 0.03, "direction": direction}


def test_a_turn_the_nominal_model_has_already_is_no_evidence():
    notes = []
    nominal = [_mode(2400.0, "x"), _mode(2950.0, [0.8, 0.6, 0.0])]
    assert frf_evidence([(2398.0, 37.3), (2940.0, 36.9), (4476.0, 37.4)], nominal, notes) == [37.3, 37.4]
    assert len(notes) == 1 and "2940.0 Hz" in notes[0] and "nominal model too" in notes[0]


class _FlatCuts:
    """A Context whose cuts cannot tell the candidates apart but by ``prefer`` (params -> gain per
    steering cut): what the grid search then picks comes from the extra observations."""

    def __init__(self, n, prefer):
        self.ll0 = np.zeros(n)
        self.sims0 = {}
        self.prefer = prefer
        self.sim = self

    def evaluate(self, st, idx):
        ll = self.ll0.copy()
        ll[list(idx)] = self.prefer(st.system["theta"])
        return ll

    def run(self, st, idx):
        return {}

    @staticmethod
    def labels(sims):
        return {}


def _states(thetas):
    return [(State({"theta": t}), {"rotation_deg": t}) for t in thetas]


def test_the_frfs_choose_the_size_and_are_held_out_mode_by_mode():
    turns = [37.3, 37.3, 37.4]
    ctx = _FlatCuts(10, lambda t: 0.0)
    o = grid_search(ctx, "cross_coupling", _states([-37.3, 37.3, -20.0, 20.0]), [0, 1, 2], list(range(10)), 1,
                    "test", extra=lambda p: frf_turn_gain(p["rotation_deg"], turns))
    assert abs(o.parameters["rotation_deg"]) == pytest.approx(37.3)
    assert o.n_extra == 3
    assert o.extra_gain == pytest.approx(3 * 0.5 * CAP**2, abs=0.01)
    # each mode predicted by the turn the others (and the cuts) choose
    assert o.extra_cv_gain == pytest.approx(o.extra_gain, abs=0.01)


def test_the_cuts_choose_the_sign():
    turns = [25.0]
    ctx = _FlatCuts(10, lambda t: 0.2 if t < 0 else 0.0)
    o = grid_search(ctx, "cross_coupling", _states([-25.0, 25.0]), [0, 1, 2], list(range(10)), 1, "test",
                    extra=lambda p: frf_turn_gain(p["rotation_deg"], turns))
    assert o.parameters["rotation_deg"] == -25.0
    assert np.all(o.cv_ll[[0, 1, 2]] == pytest.approx(0.2))


def test_without_extra_observations_the_search_is_the_cuts_alone():
    ctx = _FlatCuts(6, lambda t: -abs(t - 10.0) * 0.01)
    o = grid_search(ctx, "cross_coupling", _states([0.0, 10.0, 20.0]), [0, 1], list(range(6)), 1, "test")
    assert o.parameters["rotation_deg"] == 10.0
    assert o.n_extra == 0 and o.extra_gain == 0.0 and o.extra_cv_gain == 0.0
