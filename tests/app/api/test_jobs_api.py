"""The REST API through the ASGI transport, with real embedded workers running the real solver."""

from __future__ import annotations

import asyncio
import json
import time

import pytest

from solver import spec
from solver.api import solve_lobes

pytestmark = pytest.mark.anyio

PROBLEM = "application/problem+json"


async def wait_done(client, location: str, timeout: float = 60.0) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        r = await client.get(location)
        assert r.status_code == 200, r.text
        job = r.json()
        if job["state"] in ("succeeded", "failed", "cancelled"):
            return job
        assert time.monotonic() < deadline, f"job still {job['state']} after {timeout} s"
        await asyncio.sleep(0.05)


def direct(request: dict) -> dict:
    """The same request solved in-process, without the service: the reference for the service."""
    return json.loads(solve_lobes(spec.LobeRequest.model_validate(request)).model_dump_json())


async def test_lobe_job_runs_and_matches_the_direct_solver(client, lobe_request):
    body = lobe_request(count=15)
    r = await client.post("/v1/lobes", json=body)
    assert r.status_code == 202, r.text
    location = r.headers["location"]
    assert location == f"/v1/jobs/{r.json()['id']}"
    assert r.json()["state"] in ("queued", "running", "succeeded")
    job = await wait_done(client, location)
    assert job["state"] == "succeeded", job
    assert job["progress"] == 1.0 and job["started_at"] and job["finished_at"]
    result = (await client.get(f"{location}/result")).json()
    want = direct(body)
    # the same code on the same input: identical boundaries
    assert result["boundary"] == want["boundary"]
    assert result["format"] == "millstab.lobes-result/1"


async def test_large_lobe_job_is_chunked_and_merged_exactly(client, app, lobe_request):
    body = lobe_request(count=67)  # chunk_speeds=20 -> 4 chunks of 17/17/16/17 speeds
    r = await client.post("/v1/lobes", json=body)
    assert r.status_code == 202
    assert r.json()["chunks"]["total"] == 4
    job = await wait_done(client, r.headers["location"])
    assert job["state"] == "succeeded" and job["chunks"] == {"total": 4, "done": 4}
    units = app.state.service.store.unit_rows(job["id"])
    assert [u["state"] for u in units] == ["succeeded"] * 4
    result = (await client.get(f"/v1/jobs/{job['id']}/result")).json()
    want = direct(body)
    got_rpm = [p["spindle_speed_rpm"] for p in result["boundary"]]
    want_rpm = [p["spindle_speed_rpm"] for p in want["boundary"]]
    # the speeds as the request in one piece gives them (chunks re-space theirs, the merge does not)
    assert got_rpm == want_rpm
    for g, w in zip(result["boundary"], want["boundary"]):
        if w["axial_depth_limit_mm"] is None:
            assert g["axial_depth_limit_mm"] is None
        else:
            assert g["axial_depth_limit_mm"] == pytest.approx(w["axial_depth_limit_mm"], rel=1e-9)


async def test_idempotency_key_returns_the_same_job_and_refuses_another_body(client, lobe_request):
    body = lobe_request(count=5)
    h = {"Idempotency-Key": "retry-123"}
    a = await client.post("/v1/lobes", json=body, headers=h)
    b = await client.post("/v1/lobes", json=body, headers=h)
    assert a.status_code == b.status_code == 202
    assert a.json()["id"] == b.json()["id"]
    assert b.headers.get("idempotent-replayed") == "true"
    other = dict(body, max_axial_depth_mm=5.0)
    c = await client.post("/v1/lobes", json=other, headers=h)
    assert c.status_code == 422
    assert c.headers["content-type"] == PROBLEM
    assert c.json()["type"] == "/problems/idempotency-key-reused"
    listing = (await client.get("/v1/jobs")).json()
    assert listing["total"] == 1


async def test_validation_errors_are_problem_json_naming_the_field(client, lobe_request):
    body = lobe_request()
    body["system"]["tool"]["flutes"] = 0
    r = await client.post("/v1/lobes", json=body)
    assert r.status_code == 422
    assert r.headers["content-type"] == PROBLEM
    p = r.json()
    assert p["status"] == 422 and p["title"]
    assert [e["field"] for e in p["errors"]] == ["system.tool.flutes"]
    assert p["errors"][0]["value"] == 0

    body = lobe_request(radial_mm=12.0)  # wider than the 10 mm tool
    r = await client.post("/v1/lobes", json=body)
    assert r.status_code == 422
    assert "operation.radial_depth_mm" in r.json()["detail"]

    r = await client.post("/v1/lobes", content=b"{not json", headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.headers["content-type"] == PROBLEM


async def test_body_over_the_limit_gets_413(client, settings, lobe_request):
    body = lobe_request()
    body["padding"] = "x" * (settings.max_body_bytes + 10)
    r = await client.post("/v1/lobes", json=body)
    assert r.status_code == 413
    assert r.headers["content-type"] == PROBLEM
    assert str(settings.max_body_bytes) in r.json()["detail"]


async def test_unknown_job_is_404_problem(client):
    r = await client.get("/v1/jobs/doesnotexist")
    assert r.status_code == 404 and r.headers["content-type"] == PROBLEM


async def test_api_keys_isolate_owners_and_remote_calls_need_a_key(app, remote_client, lobe_request):
    store = app.state.service.store
    _, key_a = store.create_key("a")
    kb, key_b = store.create_key("b")
    anon = remote_client()
    r = await anon.post("/v1/lobes", json=lobe_request(count=3))
    assert r.status_code == 401 and r.headers["content-type"] == PROBLEM
    a, b = remote_client({"X-API-Key": key_a}), remote_client({"X-API-Key": key_b})
    ra = await a.post("/v1/lobes", json=lobe_request(count=3))
    assert ra.status_code == 202
    loc = ra.headers["location"]
    assert (await a.get(loc)).status_code == 200
    assert (await b.get(loc)).status_code == 404
    assert (await b.get(f"{loc}/result")).status_code == 404
    assert (await b.delete(loc)).status_code == 404
    assert (await b.get("/v1/jobs")).json()["total"] == 0
    assert (await a.get("/v1/jobs")).json()["total"] == 1
    assert store.revoke_key(kb.id)
    assert (await b.get("/v1/jobs")).status_code == 401
    for c in (anon, a, b):
        await c.aclose()


async def test_listing_is_paginated_newest_first(client, lobe_request):
    ids = []
    for i in range(5):
        r = await client.post("/v1/lobes", json=lobe_request(count=2 + i))
        ids.append(r.json()["id"])
    page1 = (await client.get("/v1/jobs", params={"limit": 2})).json()
    assert page1["total"] == 5 and [j["id"] for j in page1["items"]] == ids[::-1][:2]
    page2 = (await client.get(page1["next"])).json()
    page3 = (await client.get(page2["next"])).json()
    assert [j["id"] for j in page2["items"] + page3["items"]] == ids[::-1][2:]
    assert page3["next"] is None
    assert (await client.get("/v1/jobs", params={"limit": 0})).status_code == 422


async def test_events_stream_progress_until_the_end(client, lobe_request):
    r = await client.post("/v1/lobes", json=lobe_request(count=45))
    loc = r.headers["location"]
    async with client.stream("GET", f"{loc}/events") as s:
        assert s.headers["content-type"].startswith("text/event-stream")
        text = "".join([chunk async for chunk in s.aiter_text()])
    events = [blk for blk in text.split("\n\n") if blk.startswith("event:")]
    kinds = [e.split("\n")[0].removeprefix("event: ") for e in events]
    assert kinds[-1] == "end" and kinds.count("end") == 1
    datas = [json.loads(e.split("data: ", 1)[1]) for e in events]
    assert datas[-1]["state"] == "succeeded"
    progress = [d["progress"] for d in datas]
    assert progress == sorted(progress)  # never goes backwards


async def test_cancel_stops_a_running_solver_within_a_second(client, app, workers, lobe_request):
    # sdm over 2000 speeds runs for several seconds: long enough to be cancelled mid-way
    body = lobe_request(count=2000, method="sdm")
    body["discretization"] = 120
    r = await client.post("/v1/lobes", json=body)
    loc = r.headers["location"]
    deadline = time.monotonic() + 30
    while (await client.get(loc)).json()["state"] != "running":
        assert time.monotonic() < deadline
        await asyncio.sleep(0.02)
    await asyncio.sleep(0.3)
    assert loc.rsplit("/", 1)[1] in workers.busy_jobs()  # mid-computation
    d = await client.delete(loc)
    t_cancel = time.monotonic()
    assert d.status_code == 202 and d.json()["state"] == "cancelled"
    # the worker threads let go of their units once the solver has stopped
    while d.json()["id"] in workers.busy_jobs():
        assert time.monotonic() - t_cancel < 1.0, "solver still running 1 s after cancel"
        await asyncio.sleep(0.02)
    job = (await client.get(loc)).json()
    assert job["state"] == "cancelled"
    assert (await client.get(f"{loc}/result")).status_code == 409


async def test_delete_of_a_finished_job_removes_it(client, lobe_request):
    r = await client.post("/v1/lobes", json=lobe_request(count=3))
    loc = r.headers["location"]
    await wait_done(client, loc)
    assert (await client.delete(loc)).status_code == 204
    assert (await client.get(loc)).status_code == 404


async def test_schemas_are_the_spec_models(client):
    names = (await client.get("/v1/schemas")).json()
    assert set(names) == set(spec.schemas())
    for name, model in spec.schemas().items():
        r = await client.get(f"/v1/schemas/{name}")
        assert r.status_code == 200 and r.json() == model.model_json_schema()
    assert (await client.get("/v1/schemas/nope")).status_code == 404


async def test_healthz_runs_a_probe_job_through_a_worker(client):
    r = await client.get("/healthz")
    assert r.status_code == 200, r.text
    assert r.json()["status"] == "ok" and r.json()["mode"] == "embedded"
    assert (await client.get("/v1/jobs")).json()["total"] == 0  # the probe is not the caller's job


async def test_healthz_fails_when_no_worker_picks_up(app, settings):
    import httpx

    app.state.settings = settings.model_copy(update={"health_timeout_s": 0.5})
    transport = httpx.ASGITransport(app=app, client=("127.0.0.1", 50000))
    async with httpx.AsyncClient(transport=transport, base_url="http://t") as c:
        r = await c.get("/healthz")
    assert r.status_code == 503 and r.headers["content-type"] == PROBLEM


async def test_openapi_is_3_1_and_docs_are_served(client):
    o = (await client.get("/openapi.json")).json()
    assert o["openapi"].startswith("3.1")
    assert {"/v1/lobes", "/v1/simulations", "/v1/jobs/{job_id}/events", "/healthz"} <= set(o["paths"])
    assert (await client.get("/docs")).status_code == 200
