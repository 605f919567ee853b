"""Identification and diagnosis reports carry their provenance: a rerun of the same request gives
the same numbers and the same request SHA-256, in the service and in the CLI."""

from __future__ import annotations

import hashlib
import json

import pytest
from typer.testing import CliRunner

from app.cli.main import cli
from solver.diagnose.report import DiagnosisReport
from solver.identify.report import IdentificationReport
from test_campaigns_simulations_api import ZIP, seed_zip, wait_done, without_elapsed
from worker.execute import campaign_request, canonical_sha256

pytestmark = pytest.mark.anyio


@pytest.mark.parametrize(("kind", "path", "model", "method_settings"), [
    ("identify", "/v1/identifications", IdentificationReport, {"lobe_method": "zoa"}),
    ("diagnose", "/v1/diagnoses", DiagnosisReport, {"method": "zoa", "margin": 0.1}),
])
async def test_a_rerun_gives_the_same_numbers_and_request_sha256(client, tmp_path, kind, path, model, method_settings):
    blob = seed_zip()
    cid = (await client.post("/v1/campaigns", content=blob, headers=ZIP)).json()["id"]
    results, jobs = [], []
    for _ in range(2):
        r = await client.post(path, json={"campaign_id": cid})
        assert r.status_code == 202, r.text
        job = await wait_done(client, r.headers["location"])
        assert job["state"] == "succeeded" and job["kind"] == kind, job
        jobs.append(job)
        results.append((await client.get(f"{r.headers['location']}/result")).json())
    provs = [model.model_validate(res).provenance for res in results]
    assert jobs[0]["id"] != jobs[1]["id"] and [p.job_id for p in provs] == [j["id"] for j in jobs]
    assert without_elapsed(results[0]) == without_elapsed(results[1])
    # the campaign by content, with the method settings the report records
    want = canonical_sha256(campaign_request(hashlib.sha256(blob).hexdigest(), method_settings))
    assert provs[0].request_sha256 == provs[1].request_sha256 == want
    assert {k: provs[0].settings[k] for k in method_settings} == method_settings
    assert provs[0].settings["campaign_id"] == cid
    assert all(p.millstab_version and p.elapsed_s > 0 and len(p.workers) == 1 for p in provs)
    assert all(p.workers[0].startswith("embedded:") for p in provs)

    # the CLI on the same zip: the same request SHA-256 and the same numbers
    zpath = tmp_path / "seed.zip"
    zpath.write_bytes(blob)
    out = tmp_path / "report.json"
    res = CliRunner().invoke(cli, [kind, str(zpath), "--out", str(out)])
    assert res.exit_code == 0, res.output
    local = json.loads(out.read_text())
    prov = model.model_validate(local).provenance
    assert prov.request_sha256 == want and prov.job_id is None and prov.workers[0].startswith("cli@")
    assert without_elapsed(local) == without_elapsed(results[0])


def test_provenance_settings_of_another_margin_change_the_digest(tmp_path):
    zpath = tmp_path / "seed.zip"
    zpath.write_bytes(seed_zip())
    digests = []
    for margin in ("0.1", "0.2"):
        out = tmp_path / f"d{margin}.json"
        res = CliRunner().invoke(cli, ["diagnose", str(zpath), "--margin", margin, "--out", str(out)])
        assert res.exit_code == 0, res.output
        prov = DiagnosisReport.model_validate_json(out.read_text()).provenance
        assert prov.settings["margin"] == float(margin)
        digests.append(prov.request_sha256)
    assert digests[0] != digests[1]
