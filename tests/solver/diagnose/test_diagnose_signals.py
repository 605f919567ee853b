"""The time-domain route: cuts simulated with the seed paper's section-3 model (a 400 Hz mode on
the T-bar the nominal model lacks), recorded as a dynamometer would, labelled by the ratio
criterion from their spectra. The diagnosis must locate the chatter the nominal model cannot
produce on the T-bar cuts and select a workpiece mode for that variant only, in the low band.

The fit predicts with ZOA, which for a one-flute full slot (an intermittent cut) puts the limit
of a low mode up to ~40 % off the time domain's, so the mode's parameters are checked only
against the band (below 700 Hz, far from the 2834 Hz tool mode); their recovery is proven on
ZOA-consistent labels in test_diagnose_synthetic.py.
"""

from __future__ import annotations

import copy

import pytest

from solver.diagnose import diagnose
from solver.diagnose.likelihood import ModelState
from solver.diagnose.synthetic import grid_cuts, nominal_model, simulated_campaign

from _diagnose_kit import WP_MODE, seed_model


@pytest.fixture(scope="module")
def report():
    m = seed_model()
    nominal = nominal_model(m["system"], m["operation"])
    truth = ModelState(copy.deepcopy(m["system"]), {"T_bar": [dict(WP_MODE)]})
    speeds = [16200.0, 17800.0, 19400.0]
    cuts = grid_cuts(speeds, [0.5, 1.0, 2.0], "block", prefix="b") + grid_cuts(
        speeds, [0.25, 0.5, 1.0, 1.5], "T_bar", prefix="t")
    data = simulated_campaign(nominal, truth, cuts, {"block": {}, "T_bar": {}}, revolutions=60)
    return diagnose(data)


def test_signals_are_classified_and_located(report):
    labelled = [c for c in report.cuts if c.label is not None]
    assert len(labelled) == len(report.cuts)  # every cut labelled from its spectrum
    # the mismatches of the calibrated simulation lie on the T-bar only
    located = [w for w in report.where if w.significant]
    assert located and all(c.startswith("t") for w in located for c in w.cuts)


def test_signals_select_a_low_workpiece_mode_on_the_t_bar(report):
    assert report.selected == ["workpiece_mode"]
    (h,) = [h for h in report.hypotheses if h.selected]
    assert h.parameters["workpiece"] == "T_bar"
    assert 200.0 < h.parameters["frequency_hz"] < 700.0
    assert report.fit.after.label_accuracy >= report.fit.before.label_accuracy
