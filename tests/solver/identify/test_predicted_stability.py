"""The stability boundary an identification predicts: synthetic truth (a campaign whose nominal
model is wrong; the identified model's boundary must be the true one, the nominal boundary the
nominal one) and the wiring against a lobe request run the ordinary way (``solve_lobes``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from app.charts.identify import identification_page, predicted_stability_charts
from solver import spec
from solver.api import solve_lobes
from solver.identify.report import solve_identification
from solver.identify.synthetic import SyntheticCut, SyntheticTruth, make_campaign
from solver.io import read_campaign
from solver.io.campaign import CampaignData
from solver.io.models import NominalModel
from solver.model import ModalSet
from solver.stability import compute_lobes

SEED_CAMPAIGN = Path(__file__).resolve().parents[2] / "data" / "seed-paper-stability"
K_TRUE = np.array([700e6, 200e6, 0.0, 15e3, 10e3, 0.0])


def _wrong_nominal(c) -> NominalModel:
    """The seed paper's nominal model: 2834 Hz, 1e7 N/m in x and y, Kt = 796, Kr = 168 N/mm^2."""
    doc = c.model.model_dump()
    doc["system"]["machine"] = {"modes": [
        {"frequency_hz": 2834.0, "damping_ratio": 0.03, "stiffness_n_per_m": 1e7, "direction": d} for d in "xy"]}
    doc["system"]["cutting"].update(kt_n_per_mm2=796.0, kr_n_per_mm2=168.0, kte_n_per_mm=0.0, kre_n_per_mm=0.0)
    return NominalModel.model_validate(doc)


@pytest.fixture(scope="module")
def mismatched():
    truth_modes = ModalSet(
        omega_n=2 * np.pi * np.array([2600.0, 2950.0]), zeta=np.array([0.025, 0.035]),
        stiffness=np.array([8e6, 1.2e7]), direction=np.eye(3)[:2],
    )
    cuts = tuple(SyntheticCut(f"s{i}", rpm, 0.5, feed) for i, (rpm, feed) in enumerate(
        [(15000, 0.05), (16000, 0.1), (17000, 0.15), (18000, 0.2), (19000, 0.1), (15500, 0.2)]))
    truth = SyntheticTruth(modes=truth_modes, coefficients=K_TRUE, cuts=cuts, revolutions=30, seed=4)
    data = make_campaign(truth)
    truth_model = data.campaign.model  # make_campaign writes the truth as the model
    wrong = data.campaign.model_copy(update={"model": _wrong_nominal(data.campaign)})
    data = CampaignData(campaign=wrong, frfs=data.frfs, recordings=data.recordings)
    return data, truth_model, solve_identification(data)


def _limits(system: spec.System, operation: spec.Operation, rpm: np.ndarray, max_depth_mm: float) -> np.ndarray:
    si = spec.system_to_si(system, operation)
    return compute_lobes(si, rpm * 2 * np.pi / 60, max_depth_mm * 1e-3, "zoa").depth_limit * 1e3


def test_identified_model_predicts_the_true_boundary(mismatched):
    data, truth_model, rep = mismatched
    ps, nom = rep.predicted_stability, rep.nominal_stability
    assert ps.model == "identified" and ps.identified == ["machine.modes", "cutting"]
    assert nom is not None and nom.model == "nominal" and nom.identified == []
    b = ps.boundaries[0]
    rpm = np.array([p.spindle_speed_rpm for p in b.lobes.boundary])
    assert rpm[0] == 15000 and rpm[-1] == 19000
    got = np.array([np.nan if p.axial_depth_limit_mm is None else p.axial_depth_limit_mm for p in b.lobes.boundary])
    op = data.campaign.model.operation
    true = _limits(truth_model.system, op, rpm, ps.max_axial_depth_mm)
    wrong = _limits(data.campaign.model.system, op, rpm, ps.max_axial_depth_mm)
    # from 1 %-noise FRFs the modal fit gives fn to ~0.01 %, k and zeta to ~0.1 %, and the mean
    # forces Kt to ~0.5 % (this campaign: 0.36 % median, 0.47 % worst boundary error); the limit
    # scales with k zeta / Kt, so 2 % median and 5 % at the 90th percentile leave room for the noise
    # draw while a lobe-flank shift from a wrong fn (the nominal model: ~40 %) could not pass
    both = np.isfinite(got) & np.isfinite(true)
    assert both.mean() > 0.95
    rel = np.abs(got[both] - true[both]) / true[both]
    assert np.median(rel) < 0.02 and np.percentile(rel, 90) < 0.05, (np.median(rel), rel.max())
    # ...while the wrong nominal model is far off, so the test can tell them apart
    rel_wrong = np.abs(wrong[both] - true[both]) / true[both]
    assert np.median(rel_wrong) > 4 * np.median(rel)
    # the nominal boundary in the report is exactly the nominal model's
    nb = np.array([np.nan if p.axial_depth_limit_mm is None else p.axial_depth_limit_mm
                   for p in nom.boundaries[0].lobes.boundary])
    np.testing.assert_allclose(nb, wrong, rtol=1e-9)


def test_each_cut_is_predicted_from_the_boundary_at_its_speed(mismatched):
    data, _, rep = mismatched
    ps = rep.predicted_stability
    b = ps.boundaries[0]
    speeds = np.array([q.spindle_speed_rpm for q in b.lobes.boundary])
    assert {p.id for p in ps.cuts} == {c.id for c in data.campaign.cuts}
    for p in ps.cuts:
        k = int(np.argmin(np.abs(speeds - p.spindle_speed_rpm)))
        assert abs(speeds[k] - p.spindle_speed_rpm) < 1e-6  # the cut's own speed is on the boundary
        lim = b.lobes.boundary[k].axial_depth_limit_mm
        assert p.axial_depth_limit_mm == lim
        assert p.predicted_label == ("chatter" if lim is not None and p.axial_depth_mm >= lim else "stable")
        assert p.observed_label == "stable"  # the synthetic cuts are chatter-free and classified so
    # 0.5 mm slots are below every boundary of the truth: all predicted stable, all agree
    assert ps.agreement.agree == ps.agreement.labelled == 6


def test_chart_overlays_cuts_on_the_predicted_and_nominal_boundaries(mismatched):
    data, _, rep = mismatched
    figs = predicted_stability_charts(rep, data)
    assert len(figs) == 1
    names = {t.name: t for t in figs[0].data}
    b = rep.predicted_stability.boundaries[0].lobes.boundary
    bound = names["boundary (zoa)"]
    assert list(bound.x) == [p.spindle_speed_rpm for p in b]
    assert list(bound.y) == [p.axial_depth_limit_mm for p in b]
    cuts = names["cuts: stable"]
    assert sorted(zip(cuts.x, cuts.y)) == sorted((c.spindle_speed_rpm, c.axial_depth_mm) for c in data.campaign.cuts)
    assert "nominal model boundary (zoa)" in names
    page = identification_page(rep, data)
    assert page.count("plotly.js v") <= 1 and "boundary (zoa)" in page


def test_label_only_campaign_is_predicted_with_the_nominal_model_as_a_lobe_request_would():
    data = read_campaign(SEED_CAMPAIGN)
    rep = solve_identification(data)
    ps = rep.predicted_stability
    assert ps.model == "nominal" and rep.nominal_stability is None
    # two workpiece temperatures: one boundary each, every cut in exactly one
    temps = sorted(b.workpiece_temperature_degc for b in ps.boundaries)
    assert temps == [25.0, 100.0]
    assert sorted(i for b in ps.boundaries for i in b.cuts) == sorted(c.id for c in data.campaign.cuts)
    b = next(b for b in ps.boundaries if b.workpiece_temperature_degc == 25.0)
    rpm = [p.spindle_speed_rpm for p in b.lobes.boundary]
    req = spec.LobeRequest(
        system=data.campaign.model.system, operation=data.campaign.model.operation,
        spindle_speed_rpm={"start": rpm[0], "stop": rpm[-1], "count": 201},
        max_axial_depth_mm=ps.max_axial_depth_mm, method="zoa",
    )
    ref = {round(p.spindle_speed_rpm, 6): p.axial_depth_limit_mm for p in solve_lobes(req).boundary}
    common = [p for p in b.lobes.boundary if round(p.spindle_speed_rpm, 6) in ref]
    assert len(common) >= 150  # the even grid; the cut speeds are added to it
    for p in common:
        assert p.axial_depth_limit_mm == pytest.approx(ref[round(p.spindle_speed_rpm, 6)], rel=1e-9)
    assert ps.agreement.labelled == len(data.campaign.cuts)


def test_no_prediction_when_asked_for_none():
    rep = solve_identification(read_campaign(SEED_CAMPAIGN), lobe_method=None)
    assert rep.predicted_stability is None and rep.nominal_stability is None


def test_identified_temperature_law_raises_the_hot_boundary_by_its_factor():
    # every coefficient scales by (T / T_ref)^(-b) (seed paper eq. 9) and the ZOA limit is inversely
    # proportional to Kt at a fixed Kr/Kt: the 100 degC boundary is (100/25)^b = 1.516 times the
    # 25 degC one at every speed, up to the fitted b (interval ~ +-0.01 here: ~1.5 %)
    modes = ModalSet(2 * np.pi * np.array([2834.0, 2834.0]), np.array([0.03, 0.03]), np.array([1e7, 1e7]),
                     np.eye(3)[:2])
    cuts = tuple(SyntheticCut(f"t{T:.0f}_{i}", 15000 + 1000 * i, 0.5, feed, temperature_degc=T)
                 for T in (25.0, 100.0) for i, feed in enumerate((0.05, 0.1, 0.15, 0.2)))
    truth = SyntheticTruth(modes=modes, coefficients=K_TRUE, exponent_b=0.3, cuts=cuts, revolutions=30, seed=5)
    rep = solve_identification(make_campaign(truth))
    ps = rep.predicted_stability
    assert ps.identified == ["machine.modes", "cutting", "temperature_law"]
    by_t = {b.workpiece_temperature_degc: b for b in ps.boundaries}
    assert sorted(by_t) == [25.0, 100.0]
    cold = np.array([p.axial_depth_limit_mm for p in by_t[25.0].lobes.boundary], dtype=float)
    hot = np.array([p.axial_depth_limit_mm if p.axial_depth_limit_mm is not None else np.nan
                    for p in by_t[100.0].lobes.boundary], dtype=float)
    ok = np.isfinite(hot)
    assert ok.mean() > 0.9
    factor = (100.0 / 25.0) ** rep.temperature_law.exponent_b
    np.testing.assert_allclose(hot[ok] / cold[ok], factor, rtol=1e-6)
    assert factor == pytest.approx(4.0 ** 0.3, rel=0.03)
