"""The embedded mode as users run it: `millstab serve` with its own worker processes, killed with
SIGKILL and restarted on the same data folder."""

from __future__ import annotations

import time

import httpx
import pytest

from _service_kit import benchmark_lobe_request
from _cluster_kit import wait_job
from _diagnosis_kit import submit_diagnosis

pytestmark = pytest.mark.integration


def test_killed_server_resumes_its_jobs_after_restart(cluster):
    c = cluster(None, workers=1, lease_s=3)
    server = c.serve()
    slow = benchmark_lobe_request(count=1500, method="sdm")  # several seconds of work
    slow["discretization"] = 120
    quick = benchmark_lobe_request(count=30)
    with httpx.Client(base_url=c.url, timeout=30) as client:
        a = client.post("/v1/lobes", json=slow)
        b = client.post("/v1/lobes", json=quick)
        assert a.status_code == b.status_code == 202
        wait_job(client, a.headers["location"], timeout=60, states=("running",))
        assert client.get(b.headers["location"]).json()["state"] == "queued"  # one worker, busy
        server.kill()  # SIGKILL: the server and its worker processes
        server.popen.wait(10)
        c.serve()
        ja = wait_job(client, a.headers["location"], timeout=120)
        jb = wait_job(client, b.headers["location"], timeout=120)
        assert ja["state"] == jb["state"] == "succeeded", (ja, jb)
        ra = client.get(a.headers["location"] + "/result").json()
        assert len(ra["boundary"]) == 1500


def test_sigterm_stops_the_server_promptly_and_its_job_resumes_after_restart(cluster):
    import signal
    import threading
    import time

    c = cluster(None, workers=1, lease_s=3)
    server = c.serve()
    slow = benchmark_lobe_request(count=1500, method="sdm")
    slow["discretization"] = 120
    with httpx.Client(base_url=c.url, timeout=30) as client:
        a = client.post("/v1/lobes", json=slow)
        loc = a.headers["location"]
        wait_job(client, loc, timeout=60, states=("running",))
        # a dashboard following the job keeps an event stream open
        ended = threading.Event()

        def follow():
            try:
                with httpx.stream("GET", c.url + loc + "/events", timeout=30) as s:
                    for _ in s.iter_text():
                        pass
            except httpx.HTTPError:
                pass
            ended.set()

        threading.Thread(target=follow, daemon=True).start()
        time.sleep(0.5)
        t0 = time.monotonic()
        server.popen.send_signal(signal.SIGTERM)  # to the server process only, as a service manager does
        code = server.popen.wait(15)
        took = time.monotonic() - t0
        # well under the 3 s graceful timeout + 3 s worker join of a shutdown that waits for both
        assert took < 2.5, f"shutdown took {took:.1f} s"
        assert code == 0
        assert ended.wait(5)
        c.serve()
        job = wait_job(client, loc, timeout=120)
        assert job["state"] == "succeeded", job
        assert len(client.get(loc + "/result").json()["boundary"]) == 1500


@pytest.fixture(scope="module")
def small_campaign(tmp_path_factory):
    from _diagnosis_kit import direct_report, small_campaign_zip

    blob = small_campaign_zip(tmp_path_factory.mktemp("campaign"))
    return blob, direct_report(blob)


def _diagnose(client: httpx.Client, blob: bytes, timeout: float = 120) -> tuple[dict, dict]:
    _, loc = submit_diagnosis(client, blob)
    job = wait_job(client, loc, timeout=timeout)
    assert job["state"] == "succeeded", job
    return job, client.get(loc + "/result").json()


@pytest.mark.parametrize("fanout", [True, False])
def test_a_diagnosis_spreads_its_cut_simulations_over_both_workers(cluster, small_campaign, fanout):
    """Two local workers: the diagnosis job's unit runs on one, its batches of cut simulations on
    both; the report is the one of a serial run, and the one with the fan-out off."""
    from _diagnosis_kit import log_events, without_provenance

    blob, want = small_campaign
    c = cluster(None, workers=2, lease_s=3, diagnosis_fanout=str(fanout).lower())
    server = c.serve()
    with httpx.Client(base_url=c.url, timeout=30) as client:
        time.sleep(1.5)  # both workers record themselves alive (the fan-out counts the idle ones)
        job, report = _diagnose(client, blob)
    runs = [e for e in log_events(server.log, "batch.run") if e["job_id"] == job["id"]]
    assert without_provenance(report) == want
    if fanout:
        unit_worker = report["provenance"]["workers"][0]
        workers = {e["worker"] for e in runs}
        assert len(workers) == 2 and unit_worker in workers, workers
        assert sum(e["cuts"] for e in runs) >= 9
    else:
        assert runs == []


def _two_workers(cluster):
    """`millstab serve` with two workers and 2 s leases, once both have recorded themselves alive
    (the fan-out counts the idle ones): the cluster, the server and its job store."""
    from worker.store import Store

    c = cluster(None, workers=2, lease_s=2)
    server = c.serve()
    time.sleep(1.5)
    return c, server, Store(c.tmp / "data" / "jobs.sqlite3")


def test_a_helper_killed_while_it_holds_a_batch_the_diagnosis_still_completes(cluster, small_campaign):
    """SIGKILL to the worker running one of the job's batches: once its lease expires the batch
    is run again, by the job's unit or by the worker started in the victim's place (whichever
    claims it first), and the report is the serial run's."""
    import os
    import signal

    from _diagnosis_kit import held_by_a_helper, log_events, without_provenance

    blob, want = small_campaign
    c, server, store = _two_workers(cluster)
    with httpx.Client(base_url=c.url, timeout=30) as client:
        job_id, loc = submit_diagnosis(client, blob)
        pids = {e["worker"]: e["pid"] for e in log_events(server.log, "worker.started")}
        parent, victim, held = held_by_a_helper(store, job_id)
        os.kill(pids[victim], signal.SIGKILL)
        job = wait_job(client, loc, timeout=120)
        assert job["state"] == "succeeded", job
        report = client.get(loc + "/result").json()
    assert without_provenance(report) == want
    runs = [e for e in log_events(server.log, "batch.run") if e["job_id"] == job_id and e["batch"] == held]
    # run to its end once, by a live worker (the victim died before it stored anything)
    assert len(runs) == 1 and runs[0]["worker"] != victim, runs
    assert runs[0]["worker"] == parent or runs[0]["worker"] not in pids, runs
    assert any(e["worker"] == victim for e in log_events(server.log, "worker.died"))
    store.close()


def test_a_diagnosis_cancelled_while_a_helper_holds_a_batch_frees_both_workers(cluster, small_campaign):
    """DELETE while another worker runs one of the job's batches: the job ends cancelled, its unit
    stops, its batches go with it, the helper lets its batch go, and the next jobs run."""
    from _diagnosis_kit import held_by_a_helper, log_events

    blob, _ = small_campaign
    c, server, store = _two_workers(cluster)
    with httpx.Client(base_url=c.url, timeout=30) as client:
        job_id, loc = submit_diagnosis(client, blob)
        _, helper, _ = held_by_a_helper(store, job_id)
        gone = client.delete(loc)
        assert gone.status_code == 202 and gone.json()["state"] == "cancelled", gone.text

        def helper_done():  # it gave its batch up, or finished it into a store that keeps nothing
            return any(e["worker"] == helper and e["job_id"] == job_id for name in ("batch.given_up", "batch.run")
                       for e in log_events(server.log, name))

        deadline = time.monotonic() + 20
        while store.batch_rows(job_id) or any(u["state"] == "running" for u in store.unit_rows(job_id)) \
                or not helper_done():
            assert time.monotonic() < deadline, (store.batch_rows(job_id), store.unit_rows(job_id))
            time.sleep(0.05)
        quick = [client.post("/v1/lobes", json=benchmark_lobe_request(count=30)) for _ in range(2)]
        done = [wait_job(client, q.headers["location"], timeout=60) for q in quick]
        assert [j["state"] for j in done] == ["succeeded", "succeeded"], done
        assert client.get(loc).json()["state"] == "cancelled"
        assert client.get(loc + "/result").status_code == 409
    store.close()
