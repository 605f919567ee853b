"""The seed-paper campaign (label-only, 25 and 100 degC, a nominal model without any temperature
law): the diagnosis must find the temperature softening and estimate b.

The campaign is not a recording: its labels were read from the paper's text and its machine model
is made up (tests/data/seed-paper-stability/README.md), so this checks that the diagnosis explains
the paper's stated limits, not that it reproduces a measurement.

The paper withholds its measured softening (section 2.5.3); what it states is the limits: 1.5 mm
(2 mm at 17000 and 19400 rpm) at 25 degC, at least 0.5 mm more at 100 degC except between 17800
and 18400 rpm, 2 mm more at 19400 rpm. The limit scales as 1/K, and K(100)/K(25) = 4^-b, so a
rise from 1.5-2 mm to 2-2.5 mm over most speeds is 4^b = 1.25-1.5, b = 0.16-0.29.
"""

from __future__ import annotations

import dataclasses

import pytest

from solver.diagnose import diagnose
from solver.io import read_campaign

from _diagnose_kit import SEED_CAMPAIGN


@pytest.fixture(scope="module")
def report():
    return diagnose(SEED_CAMPAIGN)


def test_seed_campaign_selects_temperature_softening(report):
    assert report.selected[0] == "temperature_softening"
    (h,) = [h for h in report.hypotheses if h.selected and h.effect == "temperature_softening"]
    b = h.parameters["exponent_b"]
    assert 0.16 <= b <= 0.29
    lo, hi = h.parameters["interval_95"]
    assert 0.0 < lo < b < hi < 0.5
    assert h.parameters["reference_temperature_degc"] == pytest.approx(25.0)
    assert h.delta_bic < -10 and h.cross_validated_gain > 0


def test_seed_campaign_locates_the_hot_cuts(report):
    (w,) = [w for w in report.where if w.significant]
    assert w.kind == "label" and "stable above the predicted limit" in w.what and "100 degC" in w.what
    assert all(c.startswith("T100_") for c in w.cuts)


def test_seed_campaign_hot_cuts_predicted_better(report):
    hot = [c for c in report.cuts if c.workpiece_temperature_degc == 100.0]
    right_before = sum(c.predicted_before == c.label for c in hot)
    right_after = sum(c.predicted_after == c.label for c in hot)
    assert right_after > right_before
    # the correction must not spoil the 25 degC cuts (the law is 1 at T_ref)
    cold = [c for c in report.cuts if c.workpiece_temperature_degc == 25.0]
    assert all(c.limit_after_mm == pytest.approx(c.limit_before_mm) for c in cold)
    assert report.fit.after.label_accuracy > report.fit.before.label_accuracy
    assert report.fit.before.force_nrmse is None  # label-only campaign


def test_the_report_names_every_cut_as_the_campaign_does():
    # 0.9 and 1.3 mm read 0.9000000000000001 and 1.3000000000000003 through SI and back
    data = read_campaign(SEED_CAMPAIGN)
    cuts = list(data.campaign.cuts)
    cuts[0] = cuts[0].model_copy(update={"axial_depth_mm": 0.9})
    cuts[1] = cuts[1].model_copy(update={"axial_depth_mm": 1.3})
    data = dataclasses.replace(data, campaign=data.campaign.model_copy(update={"cuts": cuts}))
    rep = diagnose(data)
    assert ({c.id: (c.spindle_speed_rpm, c.axial_depth_mm) for c in rep.cuts}
            == {c.id: (c.spindle_speed_rpm, c.axial_depth_mm) for c in cuts})
