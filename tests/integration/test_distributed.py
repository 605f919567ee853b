"""The distributed mode end to end: a real Redis, real `millstab worker` processes, a real
`millstab serve` API; and a worker killed with SIGKILL in the middle of a job."""

from __future__ import annotations

import json
import time

import httpx
import pytest

from _service_kit import benchmark_lobe_request
from solver import spec
from solver.api import solve_lobes
from solver.stability.tracer import RTOL
from worker.redis_store import RedisStore
from _cluster_kit import wait_job

pytestmark = pytest.mark.integration


def direct(body: dict) -> dict:
    return json.loads(solve_lobes(spec.LobeRequest.model_validate(body)).model_dump_json())


def assert_same_boundary(got: dict, want: dict, rel: float = 1e-9) -> None:
    assert len(got["boundary"]) == len(want["boundary"])
    for g, w in zip(got["boundary"], want["boundary"]):
        assert g["spindle_speed_rpm"] == pytest.approx(w["spindle_speed_rpm"], rel=1e-12)
        if w["axial_depth_limit_mm"] is None:
            assert g["axial_depth_limit_mm"] is None
        else:
            assert g["axial_depth_limit_mm"] == pytest.approx(w["axial_depth_limit_mm"], rel=rel)


def test_chunked_job_runs_on_two_workers_and_merges(cluster, redis_url):
    broker = f"{redis_url.rsplit('/', 1)[0]}/1"
    c = cluster(broker, chunk_speeds=100, lease_s=3)
    c.worker("w1"), c.worker("w2")
    c.serve()
    key = c.key()
    body = benchmark_lobe_request(count=400, method="sdm")
    body["discretization"] = 120
    with httpx.Client(base_url=c.url, headers={"X-API-Key": key}, timeout=30) as client:
        assert client.get("/healthz").json()["mode"] == "distributed"
        r = client.post("/v1/lobes", json=body)
        assert r.status_code == 202 and r.json()["chunks"]["total"] == 4
        seen_progress = set()
        deadline = time.monotonic() + 120
        while (job := client.get(r.headers["location"]).json())["state"] not in ("succeeded", "failed"):
            seen_progress.add(job["chunks"]["done"])
            assert time.monotonic() < deadline
            time.sleep(0.05)
        assert job["state"] == "succeeded", job
        result = client.get(f"{r.headers['location']}/result").json()
    # the speed tracer refines each depth to a bracket of relative width RTOL, continuing from the
    # previous speed: a chunk that starts afresh may land anywhere in that bracket
    assert_same_boundary(result, direct(body), rel=2 * RTOL)
    # the job store is the broker's Redis (no shared folder): read the claims from there
    units = RedisStore(broker).unit_rows(job["id"])
    workers = {u["claimed_by"].rsplit(":", 1)[0] for u in units}
    # prefetch 1: with two idle workers the chunks spread over both
    assert len({u["claimed_by"] for u in units}) >= 2, workers
    assert len(seen_progress) >= 2  # progress was reported as chunks finished


def test_worker_killed_mid_job_the_job_finishes_once_elsewhere(cluster, redis_url):
    broker = f"{redis_url.rsplit('/', 1)[0]}/2"
    c = cluster(broker, chunk_speeds=5000, lease_s=2)
    w1, w2 = c.worker("w1"), c.worker("w2")
    c.serve()
    key = c.key()
    body = benchmark_lobe_request(count=1500, method="sdm")  # several seconds of work
    body["discretization"] = 120
    store = RedisStore(broker)
    with httpx.Client(base_url=c.url, headers={"X-API-Key": key}, timeout=30) as client:
        r = client.post("/v1/lobes", json=body)
        assert r.status_code == 202 and r.json()["chunks"]["total"] == 1
        loc = r.headers["location"]
        job_id = r.json()["id"]
        deadline = time.monotonic() + 60
        while not ((u := store.unit_rows(job_id)[0])["state"] == "running" and
                   client.get(loc).json()["progress"] > 0.1):
            assert time.monotonic() < deadline, u
            time.sleep(0.05)
        first = u["claimed_by"]
        child_pid = int(first.rsplit(":", 1)[1])
        victim = w1 if _in_group(child_pid, w1.pid) else w2
        survivor = w2 if victim is w1 else w1
        victim.kill()  # SIGKILL to the whole worker: main process and pool child
        job = wait_job(client, loc, timeout=120)
        assert job["state"] == "succeeded", job
        result = client.get(f"{loc}/result").json()
    unit = store.unit_rows(job_id)[0]
    assert unit["claimed_by"] != first
    assert _in_group(int(unit["claimed_by"].rsplit(":", 1)[1]), survivor.pid)
    assert unit["attempts"] == 2  # run once on each worker, completed once
    # one unit, run whole on the survivor: the same code on the same speeds gives the same roots
    assert_same_boundary(result, direct(body))


def _in_group(pid: int, pgid: int) -> bool:
    import os

    try:
        return os.getpgid(pid) == pgid
    except ProcessLookupError:
        return False


def test_simulation_and_identification_run_on_a_worker_that_shares_no_folder(cluster, redis_url):
    """A short simulation and an identification of an uploaded campaign, run by a worker whose
    data folder is its own (the campaign's zip and the state are in Redis)."""
    import io
    import zipfile
    from pathlib import Path

    from solver.api import solve_simulation

    root = Path(__file__).resolve().parents[2]
    broker = f"{redis_url.rsplit('/', 1)[0]}/3"
    c = cluster(broker, lease_s=3)
    c.worker("w1")
    c.serve()
    key = c.key()
    sim = json.loads((root / "app" / "examples" / "simulate_seed_stable_16400rpm.json").read_text())
    sim["revolutions"], sim["ramp_revolutions"] = 15, None
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.write(root / "tests" / "data" / "seed-paper-stability" / "campaign.json", "campaign.json")
    with httpx.Client(base_url=c.url, headers={"X-API-Key": key}, timeout=30) as client:
        rs = client.post("/v1/simulations", json=sim)
        cid = client.post("/v1/campaigns", content=buf.getvalue(), headers={"content-type": "application/zip"}).json()["id"]
        ri = client.post("/v1/identifications", json={"campaign_id": cid})
        assert rs.status_code == ri.status_code == 202
        js = wait_job(client, rs.headers["location"], timeout=120)
        ji = wait_job(client, ri.headers["location"], timeout=120)
        assert js["state"] == ji["state"] == "succeeded", (js, ji)
        result = client.get(rs.headers["location"] + "/result").json()
        chart = client.get(rs.headers["location"] + "/chart")
        report = client.get(ri.headers["location"] + "/result").json()
        ichart = client.get(ri.headers["location"] + "/chart")
    want = json.loads(solve_simulation(spec.SimulationRequest.model_validate(sim)).model_dump_json())
    # the same deterministic integration on the worker as here
    assert result["signals"] == want["signals"] and result["stable"] == want["stable"]
    assert chart.status_code == 200 and chart.headers["x-chart-figures"].startswith("force")
    fx = next(t for t in chart.json()["data"] if t["name"] == "Fx")
    assert fx["y"][:50] == result["signals"]["Fx_N"][:50]
    assert report["format"] == "millstab.identification/1"
    assert ichart.status_code == 200 and ichart.headers["x-chart-figures"].startswith("stability")


def test_api_replicas_share_campaigns_through_the_job_store(cluster, redis_url):
    """Two `millstab serve` replicas, each with a data folder of its own, on one Redis: a
    campaign uploaded through one is diagnosed through the other, and stays its key's own."""
    import hashlib
    import io
    import zipfile
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    broker = f"{redis_url.rsplit('/', 1)[0]}/4"
    c = cluster(broker, lease_s=3)
    c.worker("w1")
    _, url_a = c.replica("a")
    _, url_b = c.replica("b")
    k1, k2 = c.key(), c.key()
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.write(root / "tests" / "data" / "seed-paper-stability" / "campaign.json", "campaign.json")
    blob = buf.getvalue()
    zip_type = {"content-type": "application/zip"}
    with httpx.Client(base_url=url_a, headers={"X-API-Key": k1}, timeout=30) as a1, \
            httpx.Client(base_url=url_b, headers={"X-API-Key": k1}, timeout=30) as b1, \
            httpx.Client(base_url=url_b, headers={"X-API-Key": k2}, timeout=30) as b2:
        up = a1.post("/v1/campaigns", content=blob, headers=zip_type)
        assert up.status_code == 201, up.text
        cid = up.json()["id"]
        assert up.json()["sha256"] == hashlib.sha256(blob).hexdigest()
        assert b1.get(f"/v1/campaigns/{cid}").json() == up.json()
        assert [m["id"] for m in b1.get("/v1/campaigns").json()["items"]] == [cid]
        # another key sees nothing of it, through either replica
        assert b2.get(f"/v1/campaigns/{cid}").status_code == 404
        assert b2.get("/v1/campaigns").json()["items"] == []
        assert b2.post("/v1/diagnoses", json={"campaign_id": cid}).status_code == 404
        assert b2.delete(f"/v1/campaigns/{cid}").status_code == 404
        with httpx.Client(base_url=url_a, headers={"X-API-Key": k2}, timeout=30) as a2:
            assert a2.get(f"/v1/campaigns/{cid}").status_code == 404
        r = b1.post("/v1/diagnoses", json={"campaign_id": cid})
        assert r.status_code == 202, r.text
        job = wait_job(a1, r.headers["location"], timeout=180)  # followed through the other replica
        assert job["state"] == "succeeded", job
        report = a1.get(r.headers["location"] + "/result").json()
        assert b2.get(r.headers["location"]).status_code == 404
        # deleted through one replica, gone for both; the zip leaves the store with it
        assert b1.delete(f"/v1/campaigns/{cid}").status_code == 204
        assert a1.get(f"/v1/campaigns/{cid}").status_code == 404
    assert report["format"] == "millstab.diagnosis/1" and report["provenance"]["workers"][0].startswith("celery:")
    store = RedisStore(broker)
    assert store.get_blob(hashlib.sha256(blob).hexdigest()) is None
    # neither replica wrote a campaign to its own folder
    assert not list(c.tmp.glob("api-*-data/campaigns"))


def test_the_request_rate_is_one_budget_over_every_api_replica(cluster, redis_url):
    """Two replicas on one Redis share a key's token bucket: what one has granted, the other
    does not grant again; another key has its own."""
    broker = f"{redis_url.rsplit('/', 1)[0]}/5"
    c = cluster(broker, lease_s=3, rate_limit_per_minute=6)
    c.worker("w1")  # the replicas' health checks run a probe job
    _, url_a = c.replica("a")
    _, url_b = c.replica("b")
    k1, k2 = c.key(), c.key()
    with httpx.Client(base_url=url_a, headers={"X-API-Key": k1}, timeout=30) as a1, \
            httpx.Client(base_url=url_b, headers={"X-API-Key": k1}, timeout=30) as b1, \
            httpx.Client(base_url=url_b, headers={"X-API-Key": k2}, timeout=30) as b2:
        codes = [a1.get("/v1/jobs").status_code for _ in range(3)] + [b1.get("/v1/jobs").status_code for _ in range(3)]
        assert codes == [200] * 6  # the burst, spent on both replicas together
        refused = b1.get("/v1/jobs")
        assert refused.status_code == 429 and int(refused.headers["retry-after"]) >= 1
        assert refused.json()["limit"] == "MILLSTAB_RATE_LIMIT_PER_MINUTE"
        assert a1.get("/v1/jobs").status_code == 429
        assert b2.get("/v1/jobs").status_code == 200


def _two_celery_workers(cluster, broker: str, lease_s: float):
    """A server and two `millstab worker`s on ``broker``, returned once both pools record
    themselves alive: the cluster, the two workers and the Redis store."""
    c = cluster(broker, lease_s=lease_s)
    workers = c.worker("w1"), c.worker("w2")
    c.serve()
    store = RedisStore(broker)
    deadline = time.monotonic() + 60
    while len([w for w in store.live_workers(3.0) if w.startswith("celery:")]) < 2:
        assert time.monotonic() < deadline, store.live_workers(60.0)
        time.sleep(0.2)
    return c, workers, store


def test_a_diagnosis_spreads_its_cut_simulations_over_both_celery_workers(cluster, redis_url, tmp_path):
    """Two `millstab worker`s: the diagnosis job's unit runs on one, and the `millstab.cut_batch`
    tasks it sends run its batches on both; the report is the one of a serial run, and no batch
    is left in the store."""
    from _diagnosis_kit import direct_report, log_events, small_campaign_zip, submit_diagnosis, without_provenance

    broker = f"{redis_url.rsplit('/', 1)[0]}/10"
    c, (w1, w2), store = _two_celery_workers(cluster, broker, lease_s=3)
    key = c.key()
    blob = small_campaign_zip(tmp_path)
    want = direct_report(blob)
    with httpx.Client(base_url=c.url, headers={"X-API-Key": key}, timeout=30) as client:
        _, loc = submit_diagnosis(client, blob)
        job = wait_job(client, loc, timeout=120)
        assert job["state"] == "succeeded", job
        report = client.get(loc + "/result").json()
    assert without_provenance(report) == want
    runs = {name: [e for e in log_events(w.log, "batch.run") if e["job_id"] == job["id"]]
            for name, w in (("w1", w1), ("w2", w2))}
    assert runs["w1"] and runs["w2"], {k: len(v) for k, v in runs.items()}
    assert store.batch_rows(job["id"]) == []


def test_a_celery_worker_killed_while_it_holds_a_batch_the_diagnosis_still_completes(cluster, redis_url, tmp_path):
    """SIGKILL to the `millstab worker` running one of a diagnosis's batches (main process and
    pool child): the job's unit, on the other worker, runs that batch again once its lease
    expires, and the report is the serial run's."""
    from _diagnosis_kit import (direct_report, held_by_a_helper, log_events, small_campaign_zip, submit_diagnosis,
                                without_provenance)

    broker = f"{redis_url.rsplit('/', 1)[0]}/11"
    c, (w1, w2), store = _two_celery_workers(cluster, broker, lease_s=2)
    key = c.key()
    blob = small_campaign_zip(tmp_path)
    want = direct_report(blob)
    with httpx.Client(base_url=c.url, headers={"X-API-Key": key}, timeout=30) as client:
        job_id, loc = submit_diagnosis(client, blob)
        parent, victim, held = held_by_a_helper(store, job_id)
        victim_proc = w1 if _in_group(int(victim.rsplit(":", 1)[1]), w1.pid) else w2
        survivor = w2 if victim_proc is w1 else w1
        victim_proc.kill()
        job = wait_job(client, loc, timeout=120)
        assert job["state"] == "succeeded", job
        report = client.get(loc + "/result").json()
    assert without_provenance(report) == want
    assert report["provenance"]["workers"] == [parent]
    again = [e for e in log_events(survivor.log, "batch.run") if e["job_id"] == job_id and e["batch"] == held]
    assert [e["worker"] for e in again] == [parent], again
    assert not [e for e in log_events(victim_proc.log, "batch.run") if e["job_id"] == job_id and e["batch"] == held]
    assert store.batch_rows(job_id) == []
