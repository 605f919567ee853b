"""Batches a running unit hands out (a diagnosis's cut simulations) in both job stores: claimed
once each under a lease, taken over when the lease expires, the first result stored wins, and
gone when their job ends however it ends. Every test runs against both stores."""

from __future__ import annotations

import threading
import time

import pytest

from worker.redis_store import RedisStore
from worker.store import Store, request_hash

from _store_kit import LEASE_S


def running_job(store, kind="diagnose"):
    """A job whose one unit a worker runs; returns (job id, unit)."""
    job, _ = store.create_job("alice", kind, "{}", ["{}"], request_hash(kind, {}))
    unit = store.claim("parent", job.id, 0)
    assert unit is not None
    return job.id, unit


def test_batches_are_claimed_once_each_and_the_first_result_wins(store):
    job_id, _ = running_job(store)
    ids = store.add_batches(job_id, ['{"n":0}', '{"n":1}', '{"n":2}'])
    assert len(set(ids)) == 3 and ids == sorted(ids)
    a = store.claim_batch("helper", job_id)
    assert (a.job_id, a.id, a.payload, a.claimed_by) == (job_id, ids[0], '{"n":0}', "helper")
    b = store.claim_batch("other")  # any running job's oldest claimable batch
    assert b.id == ids[1]
    c = store.claim_batch("parent", job_id, ids[2])
    assert c.id == ids[2]
    assert store.claim_batch("parent", job_id) is None and store.claim_batch("x") is None
    assert store.batch_results(job_id, ids) == {}
    assert store.finish_batch(b, "r1") and not store.finish_batch(b, "again")
    assert store.batch_results(job_id, ids) == {ids[1]: "r1"}
    rows = {r["id"]: r for r in store.batch_rows(job_id)}
    assert rows[ids[0]]["state"] == "running" and rows[ids[0]]["claimed_by"] == "helper"
    assert rows[ids[1]]["state"] == "done" and rows[ids[1]]["attempts"] == 1
    store.drop_batches(job_id, [ids[1]])
    assert [r["id"] for r in store.batch_rows(job_id)] == [ids[0], ids[2]]


def test_an_expired_lease_lets_another_worker_run_the_batch_and_the_late_result_is_ignored(store):
    job_id, _ = running_job(store)
    (n,) = store.add_batches(job_id, ["{}"])
    first = store.claim_batch("helper", job_id)
    time.sleep(LEASE_S / 2)
    assert store.renew_batch(first)  # renewed: still its own
    time.sleep(LEASE_S * 0.7)
    assert store.claim_batch("parent", job_id) is None
    time.sleep(LEASE_S * 0.6)  # no renewal: the helper died or stalled
    second = store.claim_batch("parent", job_id)
    assert second is not None and second.id == n
    assert not store.renew_batch(first)  # the first claimer lost it
    assert store.finish_batch(second, "by parent")
    assert not store.finish_batch(first, "by helper, late")
    assert store.batch_results(job_id, [n]) == {n: "by parent"}
    assert store.batch_rows(job_id)[0]["attempts"] == 2


def test_a_released_batch_is_pending_again(store):
    job_id, _ = running_job(store)
    (n,) = store.add_batches(job_id, ["{}"])
    b = store.claim_batch("helper")
    store.release_batch(b)
    row = store.batch_rows(job_id)[0]
    assert row["state"] == "pending" and row["attempts"] == 0
    assert store.claim_batch("other").id == n


def test_concurrent_claims_take_each_batch_once(store):
    job_id, _ = running_job(store)
    ids = store.add_batches(job_id, [f'{{"n":{i}}}' for i in range(40)])
    got: list[int] = []
    lock = threading.Lock()

    def claimer(name):
        s = store if isinstance(store, RedisStore) else Store(store.path, lease_s=LEASE_S)
        while (b := s.claim_batch(name, job_id)) is not None:
            with lock:
                got.append(b.id)

    threads = [threading.Thread(target=claimer, args=(f"w{k}",)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(got) == ids


@pytest.mark.parametrize("end", ["complete", "fail", "cancel", "delete", "purge"])
def test_batches_go_when_their_job_ends(store, end):
    import json

    job_id, unit = running_job(store)
    other_id, _ = running_job(store)
    store.add_batches(job_id, ["{}", "{}"])
    (kept,) = store.add_batches(other_id, ["{}"])
    store.claim_batch("helper", job_id)
    if end == "complete":
        assert store.finish_unit(unit, "{}") == ["{}"]
        store.complete_job(job_id, "{}")
    elif end == "fail":
        store.fail_job(unit, job_id, json.dumps({"detail": "x"}))
    elif end == "cancel":
        store.cancel_job(job_id)
    elif end == "delete":
        store.delete_job(job_id)
    else:
        store.cancel_job(job_id)
        time.sleep(0.05)
        store.purge(0.01)
    assert store.batch_rows(job_id) == []
    assert store.claim_batch("helper", job_id) is None
    # another job's batches stay, and are the only ones left to claim
    assert [r["id"] for r in store.batch_rows(other_id)] == [kept]
    assert store.claim_batch("helper").id == kept


def test_a_cancelled_jobs_batches_are_not_claimed_even_before_they_are_dropped(store):
    job_id, _ = running_job(store)
    store.add_batches(job_id, ["{}"])
    store.cancel_job(job_id)
    assert store.claim_batch("helper") is None and store.claim_batch("helper", job_id) is None


def test_live_workers_are_those_that_beat_recently(store):
    store.worker_beat("a")
    store.worker_beat("b")
    assert store.live_workers(5.0) == ["a", "b"]
    time.sleep(0.3)
    store.worker_beat("b")
    assert store.live_workers(0.2) == ["b"]
