"""Structured logs (one JSON line per request and per chunk/job transition, carrying the
request id) and the Prometheus metrics of GET /metrics."""

from __future__ import annotations

import io
import json
import logging

import httpx
import pytest
from prometheus_client.parser import text_string_to_metric_families

from worker.logs import JsonFormatter, configure, get_logger

pytestmark = pytest.mark.anyio


@pytest.fixture
def log_lines():
    """The JSON lines the ``millstab`` loggers write during the test."""
    configure("json", "INFO")
    buf = io.StringIO()
    handler = logging.StreamHandler(buf)
    handler.setFormatter(JsonFormatter())
    root = get_logger("millstab")
    root.addHandler(handler)
    yield lambda: [json.loads(line) for line in buf.getvalue().splitlines()]
    root.removeHandler(handler)


async def _wait(client, loc):
    import anyio

    for _ in range(600):
        job = (await client.get(loc)).json()
        if job["state"] in ("succeeded", "failed", "cancelled"):
            return job
        await anyio.sleep(0.05)
    raise AssertionError(job)


def _samples(text: str) -> dict:
    out = {}
    for fam in text_string_to_metric_families(text):
        for s in fam.samples:
            out[(s.name, tuple(sorted(s.labels.items())))] = s.value
    return out


async def test_request_and_job_lines_carry_the_request_id_and_never_the_secret(app, remote_client, log_lines,
                                                                             lobe_request):
    _, secret = app.state.service.store.create_key("ops")
    client = remote_client({"X-API-Key": secret})
    r = await client.post("/v1/lobes", json=lobe_request(count=30), headers={"X-Request-ID": "trace-42"})
    assert r.status_code == 202 and r.headers["x-request-id"] == "trace-42"
    job = await _wait(client, r.headers["location"])
    assert job["state"] == "succeeded"
    lines = log_lines()
    assert all(secret not in json.dumps(line) for line in lines)
    req = next(x for x in lines if x["event"] == "request" and x["route"] == "/v1/lobes")
    key_id = app.state.service.store.list_keys()[0].id
    assert req["method"] == "POST" and req["status"] == 202 and req["request_id"] == "trace-42"
    assert req["key_id"] == key_id and req["duration_s"] >= 0
    polled = [x for x in lines if x["event"] == "request" and x["route"] == "/v1/jobs/{job_id}"]
    assert polled and all(x["request_id"] != "trace-42" for x in polled)  # each request its own id
    # the workers' lines of this job carry the id of the request that submitted it
    started = [x for x in lines if x["event"] == "chunk.started" and x["job_id"] == job["id"]]
    finished = [x for x in lines if x["event"] == "chunk.finished" and x["job_id"] == job["id"]]
    done = [x for x in lines if x["event"] == "job.finished" and x["job_id"] == job["id"]]
    assert len(started) == len(finished) == job["chunks"]["total"] == 2
    for x in started + finished + done:
        assert x["request_id"] == "trace-42" and x["kind"] == "lobes" and x["worker"]
    assert {x["attempt"] for x in started} == {1}
    assert {x["outcome"] for x in finished} == {"unit-done", "succeeded"}
    assert len(done) == 1 and done[0]["state"] == "succeeded" and done[0]["duration_s"] > 0


async def test_a_bad_request_id_is_replaced_and_a_crash_is_logged_with_its_traceback(app, log_lines):
    def boom():
        raise RuntimeError("kaboom")

    app.add_api_route("/boom", boom)
    transport = httpx.ASGITransport(app=app, client=("127.0.0.1", 5), raise_app_exceptions=False)
    async with httpx.AsyncClient(transport=transport, base_url="http://t") as c:
        r = await c.get("/boom", headers={"X-Request-ID": "bad id\twith spaces"})
    assert r.status_code == 500 and r.headers["content-type"] == "application/problem+json"
    rid = r.headers["x-request-id"]
    assert len(rid) == 32 and rid != "bad id\twith spaces"
    crash = next(x for x in log_lines() if x["event"] == "request.crashed")
    assert crash["level"] == "error" and crash["request_id"] == rid and crash["exc_type"] == "RuntimeError"
    assert "kaboom" in crash["traceback"] and "in boom" in crash["traceback"]
    line = next(x for x in log_lines() if x["event"] == "request")
    assert line["status"] == 500 and line["route"] == "/boom"


async def test_errors_answered_as_problems_are_logged_with_their_cause(client, app, log_lines, lobe_request,
                                                                       monkeypatch):
    import sqlite3

    from app.api import routes

    # a store that is away: 503 to the client, the store's own error in the log
    def locked(*args):
        raise sqlite3.OperationalError("database is locked")

    with monkeypatch.context() as m:
        m.setattr(app.state.service.store, "put_campaign", locked)
        r = await client.post("/v1/campaigns", content=_campaign_zip(), headers={"content-type": "application/zip"})
    assert r.status_code == 503
    line = next(x for x in log_lines() if x["event"] == "request.unavailable")
    assert line["level"] == "warning" and line["path"] == "/v1/campaigns" and line["request_id"] == r.headers["x-request-id"]
    assert "OperationalError: database is locked" in line["traceback"]
    # a chart builder that fails: 500 problem to the client, its traceback in the log
    job = await _wait(client, (await client.post("/v1/lobes", json=lobe_request(count=10))).headers["location"])

    def broken(kind, result, context=None):
        raise ZeroDivisionError("no axis")

    monkeypatch.setattr(routes, "figures", broken)
    r = await client.get(f"/v1/jobs/{job['id']}/chart")
    assert r.status_code == 500 and r.json()["type"] == "/problems/chart-failed"
    line = next(x for x in log_lines() if x["event"] == "chart.failed")
    assert line["level"] == "error" and line["job_id"] == job["id"] and line["kind"] == "lobes"
    assert line["exc_type"] == "ZeroDivisionError" and "in broken" in line["traceback"]


async def test_cancel_and_delete_are_logged_with_the_request_id(app, log_lines, lobe_request):
    transport = httpx.ASGITransport(app=app, client=("127.0.0.1", 5))  # no workers: the job stays queued
    async with httpx.AsyncClient(transport=transport, base_url="http://t") as c:
        loc = (await c.post("/v1/lobes", json=lobe_request(count=10))).headers["location"]
        r = await c.delete(loc, headers={"X-Request-ID": "stop-1"})
        assert r.status_code == 202 and r.json()["state"] == "cancelled"
        assert (await c.delete(loc, headers={"X-Request-ID": "drop-1"})).status_code == 204
    job_id = loc.rsplit("/", 1)[1]
    cancelled = next(x for x in log_lines() if x["event"] == "job.cancelled")
    assert cancelled["job_id"] == job_id and cancelled["request_id"] == "stop-1" and cancelled["kind"] == "lobes"
    assert cancelled["previous_state"] == "queued" and cancelled["state"] == "cancelled"
    deleted = next(x for x in log_lines() if x["event"] == "job.deleted")
    assert deleted["job_id"] == job_id and deleted["request_id"] == "drop-1" and deleted["state"] == "cancelled"


def _campaign_zip() -> bytes:
    from pathlib import Path
    import zipfile

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.write(Path(__file__).resolve().parents[2] / "data" / "seed-paper-stability" / "campaign.json",
                 "campaign.json")
    return buf.getvalue()


async def test_text_format_is_one_readable_line(log_lines):
    buf = io.StringIO()
    configure("text", "INFO", stream=buf)
    try:
        get_logger("jobs").info("x", extra={"event": "job.submitted", "job_id": "abc"})
    finally:
        configure("json", "INFO")
    line = buf.getvalue().strip()
    assert "INFO" in line and "job.submitted" in line and "job_id=abc" in line and not line.startswith("{")


async def test_metrics_report_jobs_queue_durations_workers_and_request_latency(client, lobe_request):
    r = await client.post("/v1/lobes", json=lobe_request(count=30))
    job = await _wait(client, r.headers["location"])
    assert job["state"] == "succeeded"
    m = await client.get("/metrics")
    assert m.status_code == 200 and m.headers["content-type"].startswith("text/plain")
    s = _samples(m.text)
    assert s[("millstab_jobs", (("kind", "lobes"), ("state", "succeeded")))] == 1
    assert s[("millstab_jobs", (("kind", "lobes"), ("state", "queued")))] == 0
    assert s[("millstab_queue_depth", ())] == 0
    assert s[("millstab_job_duration_seconds_count", (("kind", "lobes"), ("state", "succeeded")))] == 1
    assert s[("millstab_chunk_duration_seconds_count", (("kind", "lobes"),))] == 2
    assert s[("millstab_chunk_retries_total", (("kind", "lobes"),))] == 0
    assert s[("millstab_workers_live", ())] == 2  # both embedded workers beat while idle
    latency = [k for k in s if k[0] == "millstab_http_request_duration_seconds_count"
               and dict(k[1]).get("route") == "/v1/lobes"]
    assert latency and s[latency[0]] == 1 and dict(latency[0][1])["status"] == "202"
    # a queued job is counted as such (no worker takes the probe-free store's job while we look)
    assert all(k[0] != "millstab_jobs" or dict(k[1])["kind"] != "ping" for k in s)


async def test_results_carry_their_provenance(client, app, lobe_request):
    from solver import spec
    from worker.execute import canonical_sha256

    body = lobe_request(count=30)
    r = await client.post("/v1/lobes", json=body)
    job = await _wait(client, r.headers["location"])
    result = (await client.get(r.headers["location"] + "/result")).json()
    prov = spec.LobeResult.model_validate(result).provenance
    stored = json.loads(app.state.service.store.get_job(job["id"]).request)
    assert prov.request_sha256 == canonical_sha256(stored) and prov.job_id == job["id"]
    assert prov.settings["method"] == body.get("method", stored["method"]) == stored["method"]
    assert len(prov.workers) == job["chunks"]["total"] == 2 and all(w.startswith("embedded:") for w in prov.workers)
    assert prov.elapsed_s > 0 and prov.millstab_version
    # the request as stored validates again: a rerun gets the same request
    assert canonical_sha256(json.loads(spec.LobeRequest.model_validate(stored).model_dump_json())) == prov.request_sha256
