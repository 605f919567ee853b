"""Diagnosis jobs (``POST /v1/diagnoses``) through the ASGI transport, run by real embedded
workers on the real solver, on the seed paper's campaign."""

from __future__ import annotations

import json

import pytest

from solver.api import solve_diagnosis

from test_campaigns_simulations_api import SEED, ZIP, cut_markers, seed_zip, wait_done, without_elapsed

pytestmark = pytest.mark.anyio


async def test_diagnosis_job_matches_the_direct_solver_and_charts_before_and_after(client):
    cid = (await client.post("/v1/campaigns", content=seed_zip(), headers=ZIP)).json()["id"]
    r = await client.post("/v1/diagnoses", json={"campaign_id": cid})
    assert r.status_code == 202, r.text
    loc = r.headers["location"]
    assert loc == f"/v1/jobs/{r.json()['id']}" and r.json()["kind"] == "diagnose"
    job = await wait_done(client, loc)
    assert job["state"] == "succeeded" and job["kind"] == "diagnose", job
    assert job["progress"] == 1.0
    result = (await client.get(f"{loc}/result")).json()
    want = solve_diagnosis(seed_zip())
    assert result["format"] == "millstab.diagnosis/1"
    # the selected effect is the one the solver selects when called directly on the same zip ...
    assert result["selected"] == want.selected and want.selected != []
    # ... and, the same deterministic code on the same input, the whole report but for the timings
    assert without_elapsed(result) == without_elapsed(json.loads(want.model_dump_json()))

    doc = json.loads((SEED / "campaign.json").read_text())
    chart = await client.get(f"{loc}/chart")
    assert chart.status_code == 200
    names = chart.headers["x-chart-figures"].split(",")
    n_boundaries = len(want.boundaries)
    assert n_boundaries >= 1  # the seed campaign has a nominal model: every condition gets its lobes
    assert names == ["stability"] + [f"stability_{i + 2}" for i in range(n_boundaries - 1)] + ["hypotheses"]
    changed = []
    from app.charts.diagnose import ordered_boundaries

    for name, boundary in zip(names, ordered_boundaries(want)):  # the conditions coolest first
        fig = await client.get(f"{loc}/chart", params={"figure": name})
        assert fig.status_code == 200 and "bdata" not in fig.text
        traces = {t.get("name"): t["y"] for t in fig.json()["data"]}
        before, after = traces["nominal boundary (before)"], traces[f"boundary ({boundary.after.method})"]
        # the dashed nominal boundary is the report's "before" lobes, the solid one its "after"
        assert before == [p.axial_depth_limit_mm for p in boundary.before.boundary]
        assert after == [p.axial_depth_limit_mm for p in boundary.after.boundary]
        changed.append(before != after)
        # with its recorded label (the report's depths went mm -> m -> mm: equal to the recorded
        # ones to round-off, hence the rounding)
        assert {(x, round(y, 9), label) for x, y, label in cut_markers(fig.json())} == {
            (c["spindle_speed_rpm"], c["axial_depth_mm"], c["label"]) for c in doc["cuts"] if c["id"] in boundary.cuts}
    # the selected effect moves the boundary of at least one condition (temperature softening: not
    # at its reference temperature, the hotter cuts' one)
    assert any(changed), changed
    # each labelled cut is on the chart of its operating condition, every cut on one chart
    ids = [i for b in want.boundaries for i in b.cuts]
    assert sorted(ids) == sorted(c["id"] for c in doc["cuts"])
    hyp = (await client.get(f"{loc}/chart", params={"figure": "hypotheses"})).json()
    bars = hyp["data"][0]
    assert bars["type"] == "bar" and bars["y"] == [h.delta_bic for h in want.hypotheses]
    assert [x.split(": ", 1)[1] for x in bars["x"]] == [h.effect for h in want.hypotheses]

    # the charts need the report alone: they outlive the campaign
    assert (await client.delete(f"/v1/campaigns/{cid}")).status_code == 204
    assert (await client.get(f"{loc}/chart", params={"figure": "hypotheses"})).status_code == 200
    # a deleted or unknown campaign, a body without the id: refused
    assert (await client.post("/v1/diagnoses", json={"campaign_id": cid})).status_code == 404
    assert (await client.post("/v1/diagnoses", json={"campaign": cid})).status_code == 422
