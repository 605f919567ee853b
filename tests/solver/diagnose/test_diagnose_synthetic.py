"""A diagnosis finds the one effect a synthetic campaign conceals, recovers its parameter, and
improves the label accuracy; with nothing concealed it selects "none".

The labels are drawn from the truth's zero-order boundary with a logistic margin of 5 % of the
depth (so cuts near the limit are noisy), chatter frequencies with 1 % scatter, mean forces with
1 N noise on the framed recordings (offset, drift): the diagnosis fits with the same stability
method, so the model class contains the truth and what is tested is the estimator and the
selection, not ZOA's accuracy (tests/solver/diagnose/test_diagnose_signals.py takes the
time-domain route).
"""

from __future__ import annotations

import numpy as np
import pytest

from solver import spec
from solver.api import solve_diagnosis, solve_lobes
from solver.diagnose import DiagnosisReport, diagnose
from solver.diagnose.select import BIC_EVIDENCE

from _diagnose_kit import B_TRUE, WP_MODE, null_campaign, temperature_campaign, workpiece_campaign


@pytest.fixture(scope="module")
def wp_report():
    return diagnose(workpiece_campaign())


@pytest.fixture(scope="module")
def temp_report():
    return diagnose(temperature_campaign())


def _selected(report, effect):
    return [h for h in report.hypotheses if h.selected and h.effect == effect]


def test_workpiece_mode_is_located_on_the_t_bar_cuts(wp_report):
    freq = [w for w in wp_report.where if w.kind == "frequency" and w.significant]
    assert len(freq) == 1
    assert freq[0].cuts and all(c.startswith("t") for c in freq[0].cuts)  # T-bar cuts only
    assert "not near any machine mode" in freq[0].what and "T_bar" in freq[0].what
    labels = [w for w in wp_report.where if w.kind == "label" and w.significant]
    assert labels and "chatter below the predicted limit" in labels[0].what and "T_bar" in labels[0].what
    assert wp_report.mismatch_found


def test_workpiece_mode_is_selected_and_recovered(wp_report):
    assert wp_report.selected == ["workpiece_mode"]
    (h,) = _selected(wp_report, "workpiece_mode")
    p = h.parameters
    assert p["workpieces"] == ["T_bar"]
    # the chatter frequencies (1 % scatter, 26 cuts) pin the natural frequency through the
    # boundary's chatter frequency: 3 % is several standard errors
    assert p["frequency_hz"] == pytest.approx(WP_MODE["frequency_hz"], rel=0.03)
    # the labels fix the dynamic stiffness 2 k zeta (the limit's scale); 66 labels with a 5 %
    # margin on a 0.25 mm depth grid: 20 % (the zeta of the fit equals the truth's, so k compares)
    truth_dyn = 2 * WP_MODE["stiffness_n_per_m"] * WP_MODE["damping_ratio"]
    assert p["dynamic_stiffness_n_per_m"] == pytest.approx(truth_dyn, rel=0.2)
    assert h.delta_bic < -BIC_EVIDENCE and h.cross_validated_gain > 0
    before, after = wp_report.fit.before.label_accuracy, wp_report.fit.after.label_accuracy
    assert after >= before + 0.08


def test_workpiece_mode_model_applies_to_its_variant_only(wp_report):
    rows = {c.id: c for c in wp_report.cuts}
    # block cuts keep the nominal limit, T-bar cuts get the workpiece mode's lower limit
    assert all(rows[i].limit_after_mm == rows[i].limit_before_mm for i in rows if i.startswith("b"))
    assert all(rows[i].limit_after_mm < rows[i].limit_before_mm for i in rows if i.startswith("t"))
    assert [m.workpiece for m in wp_report.models] == ["T_bar"]
    modes = wp_report.model.system.workpiece.modes
    assert len(modes) == 1 and modes[0].frequency_hz == pytest.approx(400.0, rel=0.03)


def test_corrected_model_feeds_back_into_lobes(wp_report):
    """The report's model runs as a lobe request and predicts the T-bar cuts it was fitted to."""
    req = spec.LobeRequest.model_validate({
        "system": wp_report.model.system.model_dump(mode="json"),
        "operation": wp_report.model.operation.model_dump(mode="json"),
        "spindle_speed_rpm": {"start": 15800, "stop": 19800, "count": 11},
        "max_axial_depth_mm": 10.0, "method": "zoa",
    })
    res = solve_lobes(req)
    rows = {round(c.spindle_speed_rpm): c.limit_after_mm for c in wp_report.cuts if c.workpiece == "T_bar"}
    for p in res.boundary:
        assert p.axial_depth_limit_mm == pytest.approx(rows[round(p.spindle_speed_rpm)], rel=1e-6)


def test_temperature_softening_is_selected_and_recovered(temp_report):
    # the force cuts go through the time-domain route; the campaign's labels were drawn from the
    # truth's zero-order limits, which the time domain puts up to ~15 % elsewhere, and b absorbs
    # part of that: within 25 % here (the concealed-effect benchmark holds b to its target)
    assert temp_report.selected == ["temperature_softening"]
    (h,) = _selected(temp_report, "temperature_softening")
    assert h.parameters["exponent_b"] == pytest.approx(B_TRUE, rel=0.25)
    assert h.parameters["scale_c_per_degc"] == pytest.approx(1 / 25.0)
    assert h.delta_bic < -BIC_EVIDENCE and h.cross_validated_gain > 0
    fb, fa = temp_report.fit.before, temp_report.fit.after
    assert fa.force_nrmse < fb.force_nrmse and fa.label_accuracy > fb.label_accuracy
    law = temp_report.model.system.cutting.temperature_law
    assert law.exponent_b == pytest.approx(h.parameters["exponent_b"])


def test_temperature_softening_from_labels_alone():
    report = diagnose(temperature_campaign(seed=5, forces=False))
    assert report.selected == ["temperature_softening"]
    (h,) = _selected(report, "temperature_softening")
    # 154 labels, 0.5 mm depth steps, 5 % label margin: the 95 % profile interval is about
    # +-0.06, so 20 % of b = 0.25 is that width
    assert h.parameters["exponent_b"] == pytest.approx(B_TRUE, rel=0.20)
    lo, hi = h.parameters["interval_95"]
    assert lo < B_TRUE < hi


def test_nothing_concealed_selects_none():
    # labels only (drawn from zero-order limits): the zero-order route; the time-domain route's
    # "none" is held by tests/solver/diagnose/test_diagnose_sensor.py and the benchmark
    report = solve_diagnosis(null_campaign(forces=False))
    assert report.selected == ["none"]
    effects = {h.effect for h in report.hypotheses}
    # every effect the campaign can identify was tried, and none passed the evidence bar
    assert {"temperature_softening", "cross_coupling"} <= effects
    assert all(not h.selected for h in report.hypotheses)
    assert all(h.delta_bic > -BIC_EVIDENCE or h.cross_validated_gain <= 0 for h in report.hypotheses)
    assert report.fit.after == report.fit.before
    assert not report.mismatch_found
    assert report.model.system == null_campaign(forces=False).campaign.model.system


def test_report_round_trips_as_wire_json(temp_report):
    again = DiagnosisReport.model_validate_json(temp_report.model_dump_json())
    assert again == temp_report
    doc = temp_report.model_dump(mode="json")
    assert doc["format"] == "millstab.diagnosis/1"
    for key in ("mismatch_found", "where", "hypotheses", "selected", "fit", "model"):
        assert key in doc
    assert set(doc["fit"]["before"]) >= {"label_accuracy", "force_nrmse"}
    assert all(np.isfinite(h["delta_bic"]) for h in doc["hypotheses"])
