"""Campaign uploads, identification jobs and simulation jobs through the ASGI transport, run by
real embedded workers on the real solvers."""

from __future__ import annotations

import asyncio
import hashlib
import io
import json
import time
import zipfile
from pathlib import Path

import pytest

from solver import spec
from solver.api import solve_identification, solve_simulation

pytestmark = pytest.mark.anyio

PROBLEM = "application/problem+json"
SEED = Path(__file__).resolve().parents[2] / "data" / "seed-paper-stability"
EXAMPLES = Path(__file__).resolve().parents[3] / "app" / "examples"
ZIP = {"content-type": "application/zip"}


def zip_of(files: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, blob in files.items():
            zf.writestr(name, blob)
    return buf.getvalue()


def seed_zip() -> bytes:
    return zip_of({"seed/campaign.json": (SEED / "campaign.json").read_bytes()})


async def wait_done(client, location: str, timeout: float = 90.0) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        job = (await client.get(location)).json()
        if job["state"] in ("succeeded", "failed", "cancelled"):
            return job
        assert time.monotonic() < deadline, f"job still {job['state']} after {timeout} s"
        await asyncio.sleep(0.05)


async def test_seed_campaign_upload_summary_and_atomic_storage(app, client, settings):
    blob = seed_zip()
    r = await client.post("/v1/campaigns", content=blob, headers=ZIP)
    assert r.status_code == 201, r.text
    s = r.json()
    assert r.headers["location"] == f"/v1/campaigns/{s['id']}"
    doc = json.loads((SEED / "campaign.json").read_text())
    labels = [c["label"] for c in doc["cuts"]]
    # the summary counts what campaign.json holds
    assert s["cuts"] == len(doc["cuts"]) and s["cuts_with_signals"] == 0
    assert s["labels"] == {"stable": labels.count("stable"), "chatter": labels.count("chatter"), "unknown": 0}
    assert s["temperatures_degc"] == [25.0, 100.0] and s["workpieces"] == ["block"]
    assert s["spindle_speed_rpm"] == [min(c["spindle_speed_rpm"] for c in doc["cuts"]),
                                      max(c["spindle_speed_rpm"] for c in doc["cuts"])]
    assert s["model"]["system"]["tool"]["flutes"] == 1
    assert (await client.get(f"/v1/campaigns/{s['id']}")).json() == s
    assert [c["id"] for c in (await client.get("/v1/campaigns")).json()["items"]] == [s["id"]]
    # stored whole in the job store: the metadata, and the zip under its SHA-256
    store = app.state.service.store
    assert s["sha256"] == hashlib.sha256(blob).hexdigest()
    assert store.get_campaign(s["id"])["owner"] == "local" and store.get_blob(s["sha256"]) == blob
    assert not (settings.data_dir / "campaigns").exists()


async def test_invalid_campaign_lists_every_problem_with_file_and_path(app, client):
    async def problems(files: dict) -> list[dict]:
        r = await client.post("/v1/campaigns", content=zip_of(files), headers=ZIP)
        assert r.status_code == 422 and r.headers["content-type"] == PROBLEM
        assert r.json()["type"] == "/problems/invalid-campaign"
        return r.json()["errors"]

    def seed() -> dict:
        return json.loads((SEED / "campaign.json").read_text())

    # schema errors: every one, by JSON path
    doc = seed()
    doc["cuts"][3]["axial_depth_mm"] = -1.0
    doc["cuts"][7]["spindle_speed_rpm"] = "fast"
    where = {(e["file"], e["where"]) for e in await problems({"campaign.json": json.dumps(doc)})}
    assert {("campaign.json", "cuts[3].axial_depth_mm"), ("campaign.json", "cuts[7].spindle_speed_rpm")} <= where
    # consistency and missing files: every one
    doc = seed()
    doc["cuts"][5]["workpiece"] = "nowhere"
    doc["frfs"] = [{"id": "tcp_xx", "location": "tool", "excitation": "x", "response": "x",
                    "file": "frf/missing.csv", "quantity": "receptance"}]
    errs = await problems({"campaign.json": json.dumps(doc)})
    assert any(e["where"] == "frfs[0].file" and "not found" in e["message"] for e in errs), errs
    assert any(e["where"].startswith("cuts[5]") and "nowhere" in e["message"] for e in errs), errs
    # a CSV with a bad cell is named by its file and line
    frf = b"frequency_hz,real_m_per_n,imag_m_per_n\n100,1e-7,-1e-7\n200,oops,-1e-7\n"
    doc = seed()
    doc["frfs"] = [{"id": "tcp_xx", "location": "tool", "excitation": "x", "response": "x",
                    "file": "frf/tcp_xx.csv", "quantity": "receptance"}]
    errs = await problems({"campaign.json": json.dumps(doc), "frf/tcp_xx.csv": frf})
    assert any(e["file"] == "frf/tcp_xx.csv" and e["where"] == "line 3" for e in errs), errs
    # not a zip, wrong media type: refused, nothing stored
    r = await client.post("/v1/campaigns", content=b"not a zip", headers=ZIP)
    assert r.status_code == 422 and r.json()["errors"][0]["file"] == "(zip)"
    r = await client.post("/v1/campaigns", content=seed_zip(), headers={"content-type": "application/json"})
    assert r.status_code == 415 and r.headers["content-type"] == PROBLEM
    assert (await client.get("/v1/campaigns")).json()["items"] == []
    assert app.state.service.store._conn().execute("SELECT COUNT(*) FROM blobs").fetchone()[0] == 0


async def test_campaign_size_limit_is_413(app, client, settings):
    limit = settings.max_campaign_bytes
    r = await client.post("/v1/campaigns", content=b"\0" * (limit + 1), headers=ZIP)
    assert r.status_code == 413 and str(limit) in r.json()["detail"]
    # the campaign limit applies to that path only; other bodies keep theirs
    assert limit != settings.max_body_bytes


async def test_campaigns_belong_to_their_key(app, remote_client):
    store = app.state.service.store
    _, ka = store.create_key("a")
    _, kb = store.create_key("b")
    a, b = remote_client({"X-API-Key": ka}), remote_client({"X-API-Key": kb})
    r = await a.post("/v1/campaigns", content=seed_zip(), headers=ZIP)
    assert r.status_code == 201
    cid = r.json()["id"]
    assert (await b.get(f"/v1/campaigns/{cid}")).status_code == 404
    assert (await b.get("/v1/campaigns")).json()["items"] == []
    assert (await b.post("/v1/identifications", json={"campaign_id": cid})).status_code == 404
    assert (await b.delete(f"/v1/campaigns/{cid}")).status_code == 404
    assert (await remote_client().post("/v1/campaigns", content=seed_zip(), headers=ZIP)).status_code == 401
    assert (await a.get("/v1/campaigns/../../etc")).status_code == 404
    assert (await a.delete(f"/v1/campaigns/{cid}")).status_code == 204
    assert (await a.get(f"/v1/campaigns/{cid}")).status_code == 404


async def test_identification_job_matches_the_direct_solver_and_charts_the_labelled_cuts(client):
    cid = (await client.post("/v1/campaigns", content=seed_zip(), headers=ZIP)).json()["id"]
    r = await client.post("/v1/identifications", json={"campaign_id": cid})
    assert r.status_code == 202, r.text
    job = await wait_done(client, r.headers["location"])
    assert job["state"] == "succeeded" and job["kind"] == "identify", job
    result = (await client.get(f"{r.headers['location']}/result")).json()
    want = json.loads(solve_identification(seed_zip()).model_dump_json())
    assert result["format"] == "millstab.identification/1"
    # the same code on the same campaign: the same report, but for the computing times
    assert without_elapsed(result) == without_elapsed(want)
    chart = await client.get(f"{r.headers['location']}/chart")
    assert chart.status_code == 200
    names = chart.headers["x-chart-figures"].split(",")
    assert names[0] == "stability"
    plotted = set()
    for name in [n for n in names if n.startswith("stability")]:
        fig = await client.get(f"{r.headers['location']}/chart", params={"figure": name})
        assert "bdata" not in fig.text
        plotted |= cut_markers(fig.json())
    doc = json.loads((SEED / "campaign.json").read_text())
    # every labelled cut of the campaign is on the chart(s) with its recorded label
    assert plotted == {(c["spindle_speed_rpm"], c["axial_depth_mm"], c["label"]) for c in doc["cuts"]}
    assert (await client.post("/v1/identifications", json={"campaign_id": "0" * 32})).status_code == 404
    assert (await client.post("/v1/identifications", json={"campaign": cid})).status_code == 422


def without_elapsed(obj):
    """``obj`` without its computing times and its provenance (set by the service only)."""
    if isinstance(obj, dict):
        return {k: without_elapsed(v) for k, v in obj.items() if k not in ("elapsed_s", "provenance")}
    if isinstance(obj, list):
        return [without_elapsed(v) for v in obj]
    return obj


def cut_markers(fig: dict) -> set:
    """(speed, depth, label) of every marker drawn for a cut (traces named by their label)."""
    out = set()
    for t in fig["data"]:
        if t.get("mode") != "markers":
            continue
        label = t.get("name", "").removeprefix("cuts: ").split(" ")[0]
        if label in ("stable", "chatter", "unknown") and t.get("yaxis", "y") == "y":  # not the frequency row
            out |= {(x, y, label) for x, y in zip(t["x"], t["y"])}
    return out


def short_simulation() -> dict:
    body = json.loads((EXAMPLES / "simulate_seed_stable_16400rpm.json").read_text())
    body["revolutions"] = 12  # a few revolutions: a short job with every output
    body["ramp_revolutions"] = None
    return body


async def test_simulation_job_matches_the_direct_solver_and_serves_its_figures(client):
    body = short_simulation()
    r = await client.post("/v1/simulations", json=body)
    assert r.status_code == 202, r.text
    loc = r.headers["location"]
    job = await wait_done(client, loc)
    assert job["state"] == "succeeded" and job["kind"] == "simulate", job
    result = (await client.get(f"{loc}/result")).json()
    want = json.loads(solve_simulation(spec.SimulationRequest.model_validate(body)).model_dump_json())
    assert result["format"] == "millstab.simulation-result/1"
    # same code, same input, deterministic integrator: the same signals and verdict
    assert result["signals"] == want["signals"] and result["stable"] == want["stable"]
    chart = await client.get(f"{loc}/chart")
    names = chart.headers["x-chart-figures"].split(",")
    assert names[0] == "force" and {"spectrum", "chip_thickness"} <= set(names)
    traces = {t["name"]: t for t in chart.json()["data"]}
    n = len(result["signals"]["Fx_N"])
    k = max(1, -(-n // 20000))  # the force chart strides long recordings
    assert traces["Fx"]["y"] == result["signals"]["Fx_N"][::k]
    for name in names[1:]:
        other = await client.get(f"{loc}/chart", params={"figure": name})
        assert other.status_code == 200 and other.json()["data"], name
        assert "bdata" not in other.text
    assert (await client.get(f"{loc}/chart", params={"figure": "nope"})).status_code == 404


def multibody_zip(free: list[str]) -> bytes:
    import numpy as np

    from solver.dynamics.multibody import TOOL_TIP, seed_machine
    from solver.identify.synthetic import multibody_campaign
    from solver.io.campaign import campaign_zip_bytes

    nominal = seed_machine()
    data = multibody_campaign(nominal.with_parameters({"shrink_fit.k3": 1.8e4}), nominal, *TOOL_TIP,
                              [{"x": -100.0, "y": 0.0}, {"x": 100.0, "y": 200.0}], np.linspace(1500, 4000, 40),
                              pairs=(("y", "y"),), noise=0.02, free=free)
    return campaign_zip_bytes(data)


async def test_an_identification_fits_the_joints_of_an_uploaded_multibody_campaign(client):
    r = await client.post("/v1/campaigns", content=multibody_zip(["shrink_fit.k3"]), headers=ZIP)
    assert r.status_code == 201, r.text
    r = await client.post("/v1/identifications", json={"campaign_id": r.json()["id"]})
    assert r.status_code == 202, r.text
    job = await wait_done(client, r.headers["location"])
    assert job["state"] == "succeeded", job
    joints = (await client.get(f"{r.headers['location']}/result")).json()["joints"]
    assert [p["name"] for p in joints["parameters"]] == ["shrink_fit.k3"]
    assert joints["parameters"][0]["identified"] == pytest.approx(1.8e4, rel=0.05)
    bad = await client.post("/v1/campaigns", content=multibody_zip(["shrink_fit.x3"]), headers=ZIP)
    assert bad.status_code == 422 and bad.headers["content-type"].startswith(PROBLEM)
    assert "identify.free_joint_parameters[0]" in bad.text
