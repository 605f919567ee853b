"""Operations side of the two job stores: content-addressed blobs and campaigns, worker heartbeats and the
metrics snapshot, the request id kept with a job, the attempts that count towards
MILLSTAB_MAX_ATTEMPTS, queued units for republishing. Every test runs against both stores."""

from __future__ import annotations

import json
import time
import uuid

from worker.execute import run_unit
from worker.store import Store, request_hash

from _store_kit import LEASE_S


def ping_job(store, owner="alice", request_id=None, kind="ping"):
    return store.create_job(owner, kind, "{}", ["{}"], request_hash(kind, {}), None, request_id=request_id)[0]


def test_blobs_are_stored_once_under_their_sha256(store):
    import hashlib

    data = bytes(range(256)) * 100  # binary, not text
    d1, d2 = store.put_blob(data), store.put_blob(data)
    assert d1 == d2 == hashlib.sha256(data).hexdigest()
    assert store.get_blob(d1) == data and store.get_blob("0" * 64) is None


def _campaign(owner: str, created_at: float) -> dict:
    return {"id": uuid.uuid4().hex, "owner": owner, "created_at": created_at, "title": f"of {owner}"}


def test_campaigns_keep_their_zip_once_per_content_and_belong_to_their_owner(store):
    import hashlib

    zip_a, zip_b = b"PK\x03\x04" + bytes(range(256)) * 40, b"PK\x03\x04 another"
    a1 = store.put_campaign(_campaign("alice", 100.0), zip_a)
    a2 = store.put_campaign(_campaign("alice", 200.0), zip_b)
    b1 = store.put_campaign(_campaign("bob", 150.0), zip_a)  # the same bytes as a1
    assert a1["sha256"] == b1["sha256"] == hashlib.sha256(zip_a).hexdigest()
    assert store.get_campaign(a1["id"]) == a1 and store.get_campaign(a1["id"], "alice") == a1
    assert store.get_campaign(a1["id"], "bob") is None and store.get_campaign(uuid.uuid4().hex) is None
    assert [m["id"] for m in store.list_campaigns("alice")] == [a2["id"], a1["id"]]  # newest first
    assert [m["id"] for m in store.list_campaigns("bob")] == [b1["id"]] and store.list_campaigns("eve") == []
    assert store.get_blob(a1["sha256"]) == zip_a and store.get_blob(a2["sha256"]) == zip_b
    # the zip goes with the last campaign that holds it
    assert store.delete_campaign(a1["id"]) and not store.delete_campaign(a1["id"])
    assert store.get_campaign(a1["id"]) is None and store.get_blob(a1["sha256"]) == zip_a
    assert store.delete_campaign(b1["id"])
    assert store.get_blob(a1["sha256"]) is None and store.list_campaigns("bob") == []
    assert store.get_blob(a2["sha256"]) == zip_b


def test_request_id_is_kept_with_the_job(store):
    job = ping_job(store, request_id="req-1")
    assert store.get_job(job.id).request_id == "req-1"
    assert store.get_job(ping_job(store).id).request_id is None


def test_snapshot_counts_jobs_units_durations_retries_and_workers(store):
    a = store.create_job("alice", "lobes", "{}", ["{}", "{}"], request_hash("lobes", 1))[0]
    store.create_job("alice", "simulate", "{}", ["{}"], request_hash("simulate", 2))
    ping_job(store)  # probes are left out
    u = store.claim("w1", a.id, 0)
    time.sleep(LEASE_S + 0.1)  # w1 dies: its lease expires and w2 takes the unit over
    u = store.claim("w2", a.id, 0)
    store.finish_unit(u, "{}")
    store.worker_beat("w2")
    snap = store.snapshot()
    assert snap.jobs == {("lobes", "running"): 1, ("simulate", "queued"): 1}
    assert snap.queued_units == 2 and snap.running_units == 0
    assert snap.retries == {"lobes": 1}
    assert len(snap.chunk_durations_s) == 1 and snap.chunk_durations_s[0][1] >= LEASE_S
    assert set(snap.workers) == {"w2"} and abs(snap.now - snap.workers["w2"]) < 5
    u1 = store.claim("w2", a.id, 1)
    store.finish_unit(u1, "{}")
    store.complete_job(a.id, "{}")
    snap = store.snapshot()
    assert snap.jobs[("lobes", "succeeded")] == 1 and len(snap.job_durations_s) == 1


def test_a_released_run_is_not_an_attempt_and_the_cap_fails_the_job(store):
    job = ping_job(store)
    u = store.claim("w1")
    store.release(u)  # a worker that shuts down gives the unit back
    u = store.claim("w2")
    assert u.attempts == 1
    time.sleep(LEASE_S + 0.1)  # w2 dies
    u = store.claim("w3")
    assert u.attempts == 2
    assert run_unit(store, u, max_attempts=1) == "failed"
    err = json.loads(store.get_job(job.id).error)
    assert err["type"] == "/problems/worker-lost" and err["attempts"] == 1


def test_queued_units_older_than_a_lease_are_listed_for_republishing(store):
    job = store.create_job("alice", "lobes", "{}", ["{}"], request_hash("lobes", 3))[0]
    assert store.queued_units(older_than_s=0.3) == []
    time.sleep(0.35)
    assert store.queued_units(older_than_s=0.3) == [(job.id, 0)]
    store.claim("w")
    assert store.queued_units(older_than_s=0.3) == []
    assert store.active_jobs("alice") == 1 and store.active_jobs("bob") == 0


def test_the_job_of_an_idempotency_key_is_found_for_its_owner_only(store):
    job, created = store.create_job("alice", "lobes", "{}", ["{}"], "h1", "key-1")
    assert created
    assert store.idempotent_job("alice", "key-1").id == job.id
    assert store.idempotent_job("alice", "key-2") is None
    assert store.idempotent_job("bob", "key-1") is None


def test_a_boolean_for_a_number_fails_the_job_with_the_field(tmp_path):
    from _service_kit import benchmark_lobe_request

    store = Store(tmp_path / "jobs.sqlite3", lease_s=LEASE_S)
    body = benchmark_lobe_request(count=3)
    body["system"]["tool"]["flutes"] = True
    text = json.dumps(body)
    job = store.create_job("alice", "lobes", text, [text], request_hash("lobes", body))[0]
    assert run_unit(store, store.claim("w1"), max_attempts=1) == "failed"
    err = json.loads(store.get_job(job.id).error)
    assert err["status"] == 422
    assert [e["field"] for e in err["errors"]] == ["system.tool.flutes"]
    assert err["errors"][0]["message"] == "Input should be a number, not a boolean"
    store.close()
