"""A campaign that lacks FRFs, temperatures or feeds is diagnosed from what it has: the report
says which effects it could not test and why, and the calibration says where its model came from."""

from __future__ import annotations

import dataclasses

import pytest

from solver.diagnose import diagnose
from solver.diagnose.report import DiagnosisReport
from solver.diagnose.synthetic import BAR, draw_campaign, simulate_shop_campaign

SEED = 5


@pytest.fixture(scope="module")
def bare_report():
    # one fixture's depth ladders at two speeds, 25 degC, the plan's one feed; no FRF
    d = draw_campaign("none", SEED)
    # 1.3 mm: through SI and back it reads 1.3000000000000003
    d = dataclasses.replace(d, cuts=[dataclasses.replace(c, axial_depth_mm=1.3) if c.axial_depth_mm == 1.5 else c
                                     for c in d.cuts])
    speeds = (d.plan["H_mid"], d.plan["L1"])
    ids = [c.id for c in d.cuts if c.workpiece == BAR and c.spindle_speed_rpm in speeds
           and c.temperature_degc == 25.0 and c.role != "feed"]
    data = simulate_shop_campaign(d, cut_ids=ids).data
    bare = dataclasses.replace(data, frfs={}, campaign=data.campaign.model_copy(update={"frfs": []}))
    return ids, diagnose(bare), bare


def test_a_campaign_without_frfs_temperatures_or_feeds_is_diagnosed(bare_report):
    ids, rep, data = bare_report
    assert isinstance(rep, DiagnosisReport) and rep.method == "time-domain"
    assert [c.id for c in rep.cuts] == ids
    # every cut named with the campaign's own speed and depth
    planned = {c.id: (c.spindle_speed_rpm, c.axial_depth_mm) for c in data.campaign.cuts}
    assert {c.id: (c.spindle_speed_rpm, c.axial_depth_mm) for c in rep.cuts} == {i: planned[i] for i in ids}
    assert 1.3 in {c.axial_depth_mm for c in rep.cuts}
    assert all(c.predicted_before in ("stable", "chatter") for c in rep.cuts)
    DiagnosisReport.model_validate_json(rep.model_dump_json())  # whole and readable


def test_the_effects_it_cannot_test_are_listed_with_their_reason(bare_report):
    _, rep, _ = bare_report
    why = {u.effect: u.reason for u in rep.untested}
    assert "one temperature" in why["temperature_softening"]
    assert "one feed" in why["edge_forces"]
    assert any("no tool-point FRF" in n for n in rep.notes)
    assert any(n.startswith("workpiece_mode: not tested against a second fixture") for n in rep.notes)
    # what was tested is not said to be untested
    assert "runout" not in why and "cross_coupling" not in why
