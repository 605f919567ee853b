"""The note of a diagnosis that selects nothing but has an effect pointing a way."""

from types import SimpleNamespace

import numpy as np

from solver.diagnose.discover import undecided_note

CASES = [SimpleNamespace(id=f"c{i:03d}", rpm=1070.0, depth=1e-3 * (i + 1), variant="bar") for i in range(4)]
LL0 = np.array([-0.3, -8.0, -0.1, -0.2])


def _o(effect, dbic, cv, ll):
    return SimpleNamespace(effect=effect, seed="a seed", delta_bic=dbic, cv_gain=cv, ll=np.array(ll))


def test_short_of_the_bar_with_a_held_out_gain_is_too_thin_and_names_the_cut():
    note = undecided_note([_o("process_damping", -3.5, 0.02, [-0.3, -5.0, -0.1, -0.2])], LL0, CASES)
    assert note.startswith("evidence too thin: process_damping")
    assert "cut c001 (1070 rpm, 2 mm, bar)" in note


def test_past_the_bar_without_a_held_out_gain_is_not_confirmed():
    ranked = [_o("workpiece_mode", -7.9, -0.09, [-0.3, -1.0, -0.1, -0.2]), _o("runout", 3.9, None, LL0)]
    note = undecided_note(ranked, LL0, CASES)
    assert note.startswith("not confirmed: workpiece_mode") and "lowers the BIC by 7.9" in note
    assert "cut c001" in note


def test_a_thin_effect_is_named_before_an_unconfirmed_one_and_nothing_pointing_is_silent():
    ranked = [_o("workpiece_mode", -7.9, -0.09, LL0 + [0, 7, 0, 0]), _o("cross_coupling", -2.0, 0.01, LL0 + [1, 0, 0, 0])]
    assert undecided_note(ranked, LL0, CASES).startswith("evidence too thin: cross_coupling")
    assert undecided_note([_o("runout", 3.9, None, LL0), _o("edge_forces", -1.0, -0.2, LL0)], LL0, CASES) is None
