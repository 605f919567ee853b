"""The two job stores (SQLite for the embedded mode, Redis for the distributed mode) hold to one
contract: claims, heartbeat expiry and take-over, exactly-once results, idempotency keys, API key
isolation, retention. Every test runs against both, the Redis one on the real server of the
``redis_url`` fixture."""

from __future__ import annotations

import threading
import time

import pytest

from worker.store import IdempotencyConflict, Store, request_hash

from _store_kit import LEASE_S


def make_job(store, owner="alice", units=1, key=None, body=None):
    body = body if body is not None else {"n": units}
    payloads = [f'{{"part": {i}}}' for i in range(units)]
    return store.create_job(owner, "lobes", '{"req": 1}', payloads, request_hash("lobes", body), key)


def test_job_round_trip_and_owner_listing(store):
    job, created = make_job(store, units=3)
    assert created and job.state == "queued" and job.units_total == 3 and job.units_done == 0
    assert job.progress == 0.0 and job.started_at is None and job.created_at > 0
    assert store.get_job(job.id) == job
    assert store.get_job(job.id, owner="bob") is None  # another owner does not see it
    for _ in range(2):
        make_job(store, owner="bob")
    jobs, total = store.list_jobs("alice", 10, 0)
    assert total == 1 and [j.id for j in jobs] == [job.id]
    jobs, total = store.list_jobs("bob", 1, 1)
    assert total == 2 and len(jobs) == 1
    assert [u["state"] for u in store.unit_rows(job.id)] == ["queued"] * 3
    assert store.unfinished_jobs() == sorted([job.id] + [j.id for j in store.list_jobs("bob", 10, 0)[0]])


def test_idempotency_key_same_body_same_job_other_body_refused(store):
    a, created_a = make_job(store, key="k1", body={"x": 1})
    b, created_b = make_job(store, key="k1", body={"x": 1})
    assert created_a and not created_b and a.id == b.id
    with pytest.raises(IdempotencyConflict) as exc:
        make_job(store, key="k1", body={"x": 2})
    assert exc.value.job_id == a.id
    # keys are per owner
    c, created_c = make_job(store, owner="bob", key="k1", body={"x": 2})
    assert created_c and c.id != a.id
    # deleting the job frees its key
    store.delete_job(a.id)
    d, created_d = make_job(store, key="k1", body={"x": 2})
    assert created_d and d.id != a.id


def test_each_unit_is_claimed_once_under_concurrent_claims(store):
    jobs = [make_job(store, units=4)[0] for _ in range(5)]
    got: list = []
    lock = threading.Lock()

    def claimer(n):
        while (u := store.claim(f"w{n}")) is not None:
            with lock:
                got.append((u.job_id, u.idx))

    threads = [threading.Thread(target=claimer, args=(n,)) for n in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    assert sorted(got) == sorted((j.id, i) for j in jobs for i in range(4))  # all 20, none twice
    assert store.claim("late") is None
    assert all(store.get_job(j.id).state == "running" for j in jobs)
    assert store.get_job(jobs[0].id).started_at is not None


def test_claim_by_id_and_oldest_first(store):
    first, _ = make_job(store)
    time.sleep(0.01)
    second, _ = make_job(store)
    u = store.claim("w1", second.id, 0)
    assert u is not None and (u.job_id, u.idx, u.kind, u.attempts) == (second.id, 0, "lobes", 1)
    assert u.payload == '{"part": 0}'
    assert store.claim("w2", second.id, 0) is None  # held under a live lease
    assert store.claim("w2").job_id == first.id
    assert store.unit_status(second.id, 0)[0] == "running"
    assert store.unit_status("nope", 0) is None


def test_expired_lease_is_taken_over_and_the_result_is_written_once(store):
    job, _ = make_job(store)
    u1 = store.claim("w1")
    assert store.heartbeat(u1, 0.5)
    assert store.get_job(job.id).progress == pytest.approx(0.5)
    assert store.claim("w2") is None
    time.sleep(LEASE_S + 0.3)  # w1 "dies": no heartbeat for longer than the lease
    assert store.expired_units() == [(job.id, 0)]
    u2 = store.claim("w2")
    assert u2 is not None and u2.job_id == job.id and u2.attempts == 2
    assert store.expired_units() == []
    # the stale worker wakes up: its heartbeat and its result are refused (fencing)
    assert not store.heartbeat(u1, 0.9)
    assert store.finish_unit(u1, '{"by": "w1"}') is None
    assert store.heartbeat(u2, 0.2)
    results = store.finish_unit(u2, '{"by": "w2"}')
    assert results == ['{"by": "w2"}']
    assert store.complete_job(job.id, results[0])
    assert not store.complete_job(job.id, '{"again": true}')  # completes once
    done = store.get_job(job.id)
    assert done.state == "succeeded" and done.result == '{"by": "w2"}' and done.progress == 1.0
    assert done.finished_at >= done.started_at
    assert store.unit_rows(job.id)[0]["claimed_by"] == "w2"


def test_only_the_last_unit_returns_the_results_in_order(store):
    job, _ = make_job(store, units=3)
    units = [store.claim(f"w{i}") for i in range(3)]
    assert sorted(u.idx for u in units) == [0, 1, 2]
    by_idx = {u.idx: u for u in units}
    assert store.finish_unit(by_idx[2], "r2") is None
    assert store.get_job(job.id).units_done == 1
    assert store.get_job(job.id).progress == pytest.approx(1 / 3)
    assert store.finish_unit(by_idx[0], "r0") is None
    assert store.finish_unit(by_idx[1], "r1") == ["r0", "r1", "r2"]
    assert store.finish_unit(by_idx[1], "r1") is None  # a repeat is refused


def test_cancel_stops_heartbeats_and_claims(store):
    job, _ = make_job(store, units=2)
    u = store.claim("w1")
    cancelled = store.cancel_job(job.id)
    assert cancelled.state == "cancelled" and cancelled.finished_at is not None
    assert not store.heartbeat(u)  # the worker learns it must stop
    assert store.claim("w2") is None
    assert store.finish_unit(u, "late") is None
    assert {r["state"] for r in store.unit_rows(job.id)} == {"cancelled"}
    assert store.cancel_job("nope") is None
    assert store.unfinished_jobs() == []


def test_failure_of_one_unit_fails_the_job_and_cancels_the_rest(store):
    job, _ = make_job(store, units=3)
    u = store.claim("w1")
    assert store.fail_job(u, job.id, '{"status": 422}')
    j = store.get_job(job.id)
    assert j.state == "failed" and j.error == '{"status": 422}'
    states = [r["state"] for r in store.unit_rows(job.id)]
    assert states.count("failed") == 1 and states.count("cancelled") == 2
    assert not store.fail_job(None, job.id, "{}")  # already finished


def test_release_and_requeue_give_units_back(store):
    job, _ = make_job(store, units=2)
    a = store.claim("embedded:h:1:0:1")
    b = store.claim("embedded:h:2:0:1")
    assert store.running_claims("embedded:h:") == {a.claimed_by, b.claimed_by}
    store.release(a)
    assert store.unit_status(a.job_id, a.idx)[0] == "queued"
    # requeue the claims of server pid 2 (dead), keep those of pid 1
    assert store.requeue_claims("embedded:h:", keep={"embedded:h:1:0:1"}) == 1
    assert store.running_claims("embedded:h:") == set()
    again = {(u.job_id, u.idx) for u in (store.claim("x"), store.claim("y"))}
    assert again == {(job.id, 0), (job.id, 1)}


def test_retention_purges_only_finished_jobs(store):
    done, _ = make_job(store)
    u = store.claim("w")
    store.finish_unit(u, "r")
    store.complete_job(done.id, "r")
    waiting, _ = make_job(store)
    assert store.purge(3600) == 0  # finished just now: kept
    time.sleep(0.05)
    assert store.purge(0.01) == 1
    assert store.get_job(done.id) is None and store.get_job(waiting.id) is not None
    assert store.list_jobs("alice", 10, 0)[1] == 1
    # a tombstone tells that the job expired (the API answers 410), to its owner only
    assert store.expired(done.id, "alice") and not store.expired(done.id, "bob")
    assert not store.expired(waiting.id) and not store.expired("0" * 32)


def test_api_keys_are_hashed_isolated_and_revocable(store):
    ka, secret_a = store.create_key("ci")
    kb, secret_b = store.create_key("dashboard")
    assert secret_a != secret_b and secret_a.startswith(f"msk_{ka.id}_")
    assert store.owner_of_key(secret_a) == f"key:{ka.id}"
    assert store.owner_of_key(secret_b) == f"key:{kb.id}"
    assert store.owner_of_key(secret_a + "x") is None
    assert [k.name for k in store.list_keys()] == ["ci", "dashboard"]
    assert store.revoke_key(ka.id) and not store.revoke_key(ka.id)
    assert store.owner_of_key(secret_a) is None and store.owner_of_key(secret_b) == f"key:{kb.id}"
    assert [k.revoked_at is not None for k in store.list_keys()] == [True, False]
    # only the hash is stored: the secret appears nowhere in the store
    assert secret_b not in _everything(store)


def _everything(store) -> str:
    if isinstance(store, Store):
        return "\n".join(str(tuple(r)) for r in store._conn().execute("SELECT * FROM api_keys"))
    out = []
    for k in store.r.scan_iter(match=store.prefix + "*"):
        kind = store.r.type(k)
        out.append(k)
        out.append(str(store.r.hgetall(k) if kind == "hash" else store.r.get(k) if kind == "string"
                       else store.r.zrange(k, 0, -1)))
    return "\n".join(out)
