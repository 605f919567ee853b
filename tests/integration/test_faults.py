"""Fault scenarios with real processes: a poison job that kills its worker each time (R9), a
runaway kernel stopped by the hard time limit (R10), in both modes; the broker down at submit
(R17); the broker's Redis restarted empty, the job store republishes the unfinished work (R6).

The misbehaving jobs are the test kinds of :mod:`worker.testkinds`, which workers run only
with ``MILLSTAB_TEST_KINDS=true`` and which no API route submits: the test writes them to the
job store directly, as the API would.
"""

from __future__ import annotations

import time

import httpx
import pytest

from _cluster_kit import wait_job
from _service_kit import benchmark_lobe_request, free_port
from app.jobs import JobService
from worker.config import Settings
from worker.testkinds import enable

pytestmark = pytest.mark.integration


@pytest.fixture(autouse=True)
def _test_kinds():
    enable()


def _wait_state(service: JobService, job_id: str, timeout: float) -> object:
    deadline = time.monotonic() + timeout
    while True:
        job = service.store.get_job(job_id)
        if job.terminal:
            return job
        assert time.monotonic() < deadline, f"job still {job.state} after {timeout} s"
        time.sleep(0.1)


def _kernel_cache() -> dict:
    """mtime of every file of the compiled-kernel cache."""
    from worker.process import kernel_cache_dir

    return {p.name: p.stat().st_mtime_ns for p in kernel_cache_dir().glob("*.nb*")}


def _problem(job) -> dict:
    import json

    return json.loads(job.error)


def assert_time_limit(job, limit_s: float, hard_s: float) -> None:
    """The job failed with the time-limit problem, whose reason names the limit and the hard
    limit at which the runaway's process was killed."""
    err = _problem(job)
    assert job.state == "failed" and err["type"] == "/problems/time-limit", job
    assert err["detail"].startswith(f"time limit of {limit_s:g} s exceeded") and err["time_limit_s"] == limit_s
    assert "MILLSTAB_JOB_TIME_LIMIT_S" in err["detail"]
    assert f"killed at the hard time limit of {hard_s:g} s" in err["detail"] and err["hard_time_limit_s"] == hard_s


def test_embedded_poison_job_fails_after_capped_attempts_and_runaway_is_killed(cluster, tmp_path):
    c = cluster(None, workers=1, lease_s=2, max_attempts=2, job_time_limit_s=1.5, test_kinds="true")
    c.serve()
    cache = _kernel_cache()
    assert cache  # the first worker is warm: the kernels are in the cache
    service = JobService(Settings(data_dir=tmp_path / "data", lease_s=2))
    try:
        # R10: a kernel that never reports progress runs past the limit: the supervisor kills its worker
        t0 = time.monotonic()
        spin = service.submit("local", "test_spin", {}).job
        job = _wait_state(service, spin.id, timeout=60)
        assert_time_limit(job, 1.5, 1.5 + 2)  # the supervisor's grace: 2 s
        assert time.monotonic() - t0 >= 1.5
        # R9: a job that kills its worker: started max_attempts times, then failed with the reason
        crash = service.submit("local", "test_crash", {}).job
        job = _wait_state(service, crash.id, timeout=120)
        err = _problem(job)
        assert job.state == "failed" and err["type"] == "/problems/worker-lost", job
        assert err["attempts"] == 2 and "MILLSTAB_MAX_ATTEMPTS=2" in err["detail"]
        assert service.store.unit_rows(crash.id)[0]["attempts"] == 3  # the third claim refused to run it
        # the restarted worker serves the next job
        c.wait_healthy(timeout=60)
    finally:
        service.close()
    log = c.procs[0].log.read_text()
    assert '"event": "worker.killed"' in log and '"event": "worker.died"' in log
    # R14: the restarted workers loaded the compiled kernels from the cache: nothing recompiled
    assert log.count('"event": "worker.started"') >= 4
    assert _kernel_cache() == cache


def test_distributed_poison_job_fails_after_capped_attempts_and_runaway_hits_the_time_limit(cluster, redis_url):
    broker = f"{redis_url.rsplit('/', 1)[0]}/5"
    c = cluster(broker, lease_s=1, max_attempts=2, job_time_limit_s=1.5, test_kinds="true")
    w1 = c.worker("w1")
    service = JobService(Settings(broker_url=broker, lease_s=1))
    service.start_maintenance(0.5)
    try:
        probe = service.submit("k", "ping", {}).job
        assert _wait_state(service, probe.id, 90).state == "succeeded"  # the pool process is warm
        cache = _kernel_cache()
        assert cache
        # R10: the kernel does not hear Celery's soft limit; the hard limit kills its pool process
        spin = service.submit("k", "test_spin", {}).job
        t0 = time.monotonic()
        job = _wait_state(service, spin.id, timeout=120)
        assert_time_limit(job, 1.5, 1.5 + 30)
        assert time.monotonic() - t0 >= 1.5 + 30  # the hard limit: 30 s after the soft one
        assert service.store.unit_rows(spin.id)[0]["attempts"] == 1  # not delivered again
        crash = service.submit("k", "test_crash", {}).job
        job = _wait_state(service, crash.id, timeout=120)
        err = _problem(job)
        assert job.state == "failed" and err["type"] == "/problems/worker-lost", job
        assert err["attempts"] == 2
    finally:
        service.close()
    log = w1.log.read_text()
    assert '"event": "worker.killed"' in log and '"reason": "hard time limit"' in log
    # R14: the pool processes Celery started after each crash loaded the kernels from the cache
    assert log.count('"event": "worker.started"') >= 3
    assert _kernel_cache() == cache


def test_broker_down_at_submit_is_503_with_retry_after_and_stores_nothing(tmp_path):
    import asyncio

    from app.api import create_app
    from app.api.settings import ApiSettings

    dead = f"redis://127.0.0.1:{free_port()}/0"  # nothing listens there
    settings = ApiSettings(data_dir=tmp_path, broker_url=dead, store_url=f"sqlite:///{tmp_path / 'jobs.sqlite3'}")
    app = create_app(settings)
    _, secret = app.state.service.store.create_key("t")

    async def calls():
        transport = httpx.ASGITransport(app=app, client=("192.0.2.1", 1))
        async with httpx.AsyncClient(transport=transport, base_url="http://t", headers={"X-API-Key": secret}) as c:
            t0 = time.monotonic()
            r = await c.post("/v1/lobes", json=benchmark_lobe_request(count=30))
            took = time.monotonic() - t0
            return r, took, (await c.get("/v1/jobs")).json()

    try:
        r, took, listed = asyncio.run(calls())
    finally:
        app.state.service.close()
    assert r.status_code == 503 and r.headers["content-type"] == "application/problem+json"
    assert int(r.headers["retry-after"]) > 0 and "broker" in r.json()["detail"]
    assert listed["total"] == 0 and app.state.service.store.unfinished_jobs() == []
    assert took < 20


def _redis(binary: str, port: int, folder, aof: bool):
    import subprocess

    import redis

    args = [binary, "--port", str(port), "--bind", "127.0.0.1", "--dir", str(folder), "--save", "",
            "--daemonize", "no"]
    args += ["--appendonly", "yes", "--appendfsync", "always"] if aof else ["--appendonly", "no"]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    client = redis.Redis(port=port)
    deadline = time.monotonic() + 15
    while True:
        try:
            client.ping()
            return proc
        except (redis.ConnectionError, redis.BusyLoadingError):
            assert time.monotonic() < deadline and proc.poll() is None, "redis-server did not start"
            time.sleep(0.05)


def test_broker_restarted_empty_the_job_store_republishes_unfinished_units(cluster, tmp_path):
    """R6: the broker's Redis loses every message (restarted without persistence); the jobs are
    in the job store (here its own SQLite file), which sends their units again."""
    from _service_kit import redis_server_binary

    binary = redis_server_binary()
    port = free_port()
    (tmp_path / "broker").mkdir()
    proc = _redis(binary, port, tmp_path / "broker", aof=False)
    broker = f"redis://127.0.0.1:{port}/0"
    store = f"sqlite:///{tmp_path / 'shared' / 'jobs.sqlite3'}"
    try:
        c = cluster(broker, store_url=store, lease_s=2)
        first = c.worker("w1")
        api = c.serve()
        key = c.key()
        first.stop()  # no worker for a while: the units wait in the broker
        with httpx.Client(base_url=c.url, headers={"X-API-Key": key}, timeout=30) as client:
            locs = [client.post("/v1/lobes", json=benchmark_lobe_request(count=20 + i)).headers["location"]
                    for i in range(3)]
            proc.terminate()
            proc.wait(10)
            proc = _redis(binary, port, tmp_path / "broker", aof=False)  # empty
            c.worker("w2")
            jobs = [wait_job(client, loc, timeout=120) for loc in locs]
        assert [j["state"] for j in jobs] == ["succeeded"] * 3, jobs
        assert "chunk.republished" in api.log.read_text()
    finally:
        proc.terminate()
        proc.wait(10)


def _chunk_starts(log_path, job_id: str) -> int:
    import json

    n = 0
    for line in log_path.read_text(errors="replace").splitlines():
        if line.startswith("{"):
            rec = json.loads(line)
            n += rec.get("event") == "chunk.started" and rec.get("job_id") == job_id
    return n


def test_distributed_sigterm_cancel_and_duplicate_delivery(cluster, redis_url):
    """R4: SIGTERM to a worker lets its running chunk finish, once. R11: cancel a queued, a
    running and a finished job. R8: a task delivered again for a finished chunk does nothing."""
    import os
    import signal

    from app.jobs import CeleryDispatcher
    from worker.redis_store import RedisStore

    broker = f"{redis_url.rsplit('/', 1)[0]}/6"
    c = cluster(broker, lease_s=2, chunk_speeds=5000)  # each lobe job one chunk
    w1 = c.worker("w1")
    c.serve()
    key = c.key()
    store = RedisStore(broker)
    slow = benchmark_lobe_request(count=600, method="sdm")
    slow["discretization"] = 100
    with httpx.Client(base_url=c.url, headers={"X-API-Key": key}, timeout=30) as client:
        a = client.post("/v1/lobes", json=slow).headers["location"]
        wait_job(client, a, timeout=60, states=("running",))
        queued = client.post("/v1/lobes", json=benchmark_lobe_request(count=30)).headers["location"]
        # R11 queued: the only worker is busy
        r = client.delete(queued)
        assert r.status_code == 202 and r.json()["state"] == "cancelled"
        # R4: SIGTERM to the worker's main process, as a service manager sends it
        os.kill(w1.pid, signal.SIGTERM)
        job = wait_job(client, a, timeout=120)
        assert job["state"] == "succeeded", job
        w1.popen.wait(30)
        a_id = a.rsplit("/", 1)[1]
        assert store.unit_rows(a_id)[0]["attempts"] == 1 and _chunk_starts(w1.log, a_id) == 1
        result = client.get(a + "/result").content
        # R11 running
        w2 = c.worker("w2")
        b = client.post("/v1/lobes", json=slow).headers["location"]
        wait_job(client, b, timeout=60, states=("running",))
        t0 = time.monotonic()
        assert client.delete(b).json()["state"] == "cancelled"
        deadline = time.monotonic() + 10
        while store.unit_rows(b.rsplit("/", 1)[1])[0]["state"] != "cancelled":
            assert time.monotonic() < deadline
            time.sleep(0.1)
        assert time.monotonic() - t0 < 10
        # R8: the finished chunk's task delivered again
        dispatcher = CeleryDispatcher(Settings(broker_url=broker))
        dispatcher.send(a_id, 0)
        dispatcher.close()
        ping = client.post("/v1/lobes", json=benchmark_lobe_request(count=30)).headers["location"]
        assert wait_job(client, ping, timeout=60)["state"] == "succeeded"  # the duplicate went before it
        assert _chunk_starts(w2.log, a_id) == 0 and store.unit_rows(a_id)[0]["attempts"] == 1
        assert client.get(a + "/result").content == result
        # R11 finished: deleted with its result
        assert client.delete(a).status_code == 204
        assert client.get(a).status_code == 404


@pytest.mark.parametrize("mode", ["embedded", "distributed"])
@pytest.mark.parametrize("folder", ["MILLSTAB_DATA_DIR", "NUMBA_CACHE_DIR"])
def test_unwritable_folder_fails_at_start_with_a_clear_message(tmp_path, redis_url, mode, folder):
    """R15: a folder under a regular file cannot be created (even by root)."""
    import os
    import subprocess
    import sys

    blocker = tmp_path / "a-file"
    blocker.write_text("")
    env = {k: v for k, v in os.environ.items() if not k.startswith("MILLSTAB_")}
    env.update(MILLSTAB_DATA_DIR=str(tmp_path / "data"), OPENBLAS_NUM_THREADS="1")
    env[folder] = str(blocker / "sub")
    cmd = ["serve", "--port", str(free_port())]
    if mode == "distributed":
        env["MILLSTAB_BROKER_URL"] = redis_url
        if folder == "NUMBA_CACHE_DIR":
            cmd = ["worker"]  # the workers compile the kernels; only the API keeps a data folder
    out = subprocess.run([sys.executable, "-m", "app.cli.main", *cmd], env=env, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 2, out.stderr
    assert folder in out.stderr and str(blocker / "sub") in out.stderr and "writable folder" in out.stderr


def _successful_chunk_writes(log_paths) -> "Counter":
    import json
    from collections import Counter

    out = Counter()
    for path in log_paths:
        for line in path.read_text(errors="replace").splitlines():
            if line.startswith("{"):
                rec = json.loads(line)
                if rec.get("event") == "chunk.finished" and rec.get("outcome") in ("succeeded", "unit-done"):
                    out[(rec["job_id"], rec["chunk"])] += 1
    return out


def test_redis_restarted_with_aof_mid_run_loses_nothing(cluster, tmp_path):
    """R5: Redis (broker and job store, AOF with fsync always) restarted while jobs are queued
    and running: every job succeeds, every chunk result is written once."""
    from _service_kit import redis_server_binary

    binary = redis_server_binary()
    port = free_port()
    folder = tmp_path / "redis"
    folder.mkdir()
    proc = _redis(binary, port, folder, aof=True)
    broker = f"redis://127.0.0.1:{port}/0"
    try:
        c = cluster(broker, lease_s=3, chunk_speeds=150)
        w1, w2 = c.worker("w1"), c.worker("w2")
        c.serve()
        key = c.key()
        body = benchmark_lobe_request(count=300, method="sdm")
        body["discretization"] = 80
        with httpx.Client(base_url=c.url, headers={"X-API-Key": key}, timeout=30) as client:
            locs = [client.post("/v1/lobes", json={**body, "max_axial_depth_mm": 10.0 + i}).headers["location"]
                    for i in range(4)]
            wait_job(client, locs[0], timeout=60, states=("running",))
            proc.terminate()  # SIGTERM: Redis writes its AOF and exits
            proc.wait(10)
            time.sleep(1.0)
            proc = _redis(binary, port, folder, aof=True)
            jobs = [wait_job(client, loc, timeout=180) for loc in locs]
        assert [j["state"] for j in jobs] == ["succeeded"] * 4, jobs
        writes = _successful_chunk_writes([w1.log, w2.log])
        ids = {loc.rsplit("/", 1)[1] for loc in locs}
        assert {k for k in writes if k[0] in ids} == {(i, n) for i in ids for n in range(2)}
        assert all(v == 1 for k, v in writes.items() if k[0] in ids), writes
    finally:
        proc.terminate()
        proc.wait(10)


def _events(url: str, headers: dict, stop_after_progress: bool) -> list[tuple[str, str, dict]]:
    """(event, id, data) of an event stream, until its end (or the first event of a running job
    with progress when ``stop_after_progress``)."""
    import json

    out, event, eid = [], None, None
    with httpx.stream("GET", url, headers=headers, timeout=60) as s:
        for line in s.iter_lines():
            if line.startswith("event: "):
                event = line[7:]
            elif line.startswith("id: "):
                eid = line[4:]
            elif line.startswith("data: "):
                data = json.loads(line[6:])
                out.append((event, eid, data))
                if event == "end" or (stop_after_progress and data and data["progress"] > 0):
                    return out
                eid = None
    return out


def test_api_restarted_mid_job_events_resume_with_last_event_id(cluster, redis_url):
    """R7: the API killed and restarted while a worker runs the job; the client reconnects with
    Last-Event-ID and gets only what it has not seen, up to the end."""
    broker = f"{redis_url.rsplit('/', 1)[0]}/7"
    c = cluster(broker, lease_s=3, chunk_speeds=5000)
    c.worker("w1")
    api = c.serve()
    key = c.key()
    body = benchmark_lobe_request(count=1200, method="sdm")
    body["discretization"] = 100
    headers = {"X-API-Key": key}
    loc = httpx.post(c.url + "/v1/lobes", json=body, headers=headers, timeout=30).headers["location"]
    before = _events(c.url + loc + "/events", headers, stop_after_progress=True)
    assert before[-1][2]["state"] == "running"
    last_id = before[-1][1]
    api.kill()  # SIGKILL: the API only; the worker goes on
    api.popen.wait(10)
    c.serve()
    after = _events(c.url + loc + "/events", {**headers, "Last-Event-ID": last_id}, stop_after_progress=False)
    assert after[-1][0] == "end" and after[-1][2]["state"] == "succeeded", after[-1]
    progress = [e for e in after if e[0] == "progress"]
    assert progress and all(float(e[1]) > float(last_id) for e in progress)
    assert (progress[0][2]["progress"], progress[0][2]["updated_at"]) != (before[-1][2]["progress"],
                                                                         before[-1][2]["updated_at"])


def test_worker_killed_before_its_first_heartbeat_the_job_runs_elsewhere(cluster, redis_url):
    """R3: a worker that has taken the task from the broker dies (SIGKILL) before its pool
    process is warm and has claimed the chunk or sent a heartbeat. The task is stuck in the
    dead worker's unacknowledged set until the visibility timeout, but the chunk is still queued
    in the job store: the API's maintenance sends it again and another worker runs it."""
    broker = f"{redis_url.rsplit('/', 1)[0]}/8"
    c = cluster(broker, lease_s=1)
    w1 = c.worker("w1")
    service = JobService(Settings(broker_url=broker, lease_s=1))
    service.start_maintenance(0.5)
    try:
        job = service.submit("k", "lobes", benchmark_lobe_request(count=30)).job
        deadline = time.monotonic() + 60
        while "millstab.run_unit" not in w1.log.read_text(errors="replace") or "received" not in \
                w1.log.read_text(errors="replace"):
            assert time.monotonic() < deadline, w1.log.read_text()
            time.sleep(0.02)
        w1.kill()
        w1.popen.wait(10)
        rows = service.store.unit_rows(job.id)
        assert rows[0]["state"] == "queued" and rows[0]["claimed_by"] is None  # never claimed, no heartbeat
        c.worker("w2")
        done = _wait_state(service, job.id, timeout=120)
        assert done.state == "succeeded", done
        final = service.store.unit_rows(job.id)[0]
        assert final["claimed_by"].startswith("celery:") and final["attempts"] == 1
    finally:
        service.close()


def _running_unit(rows_of, client, location: str, job_id: str, timeout: float = 60.0) -> dict:
    """The job's one chunk once it runs and has reported progress."""
    deadline = time.monotonic() + timeout
    while not ((u := rows_of(job_id)[0])["state"] == "running" and client.get(location).json()["progress"] > 0.1):
        assert time.monotonic() < deadline and u["state"] in ("queued", "running"), u
        time.sleep(0.05)
    return u


def test_distributed_pool_child_killed_mid_job_the_job_finishes_once(cluster, redis_url):
    """R1: SIGKILL to the Celery pool process running a chunk (its worker's main process lives
    on and starts a new pool process): the chunk runs again and the job succeeds, once."""
    import os
    import signal

    from worker.redis_store import RedisStore

    broker = f"{redis_url.rsplit('/', 1)[0]}/9"
    c = cluster(broker, lease_s=2, chunk_speeds=5000)  # one chunk
    w1 = c.worker("w1")
    c.serve()
    body = benchmark_lobe_request(count=1500, method="sdm")  # several seconds of work
    body["discretization"] = 120
    store = RedisStore(broker)
    with httpx.Client(base_url=c.url, headers={"X-API-Key": c.key()}, timeout=30) as client:
        r = client.post("/v1/lobes", json=body)
        assert r.status_code == 202, r.text
        first = _running_unit(store.unit_rows, client, r.headers["location"], r.json()["id"])
        child = int(first["claimed_by"].rsplit(":", 1)[1])
        assert child != w1.pid and os.getpgid(child) == w1.pid  # the pool process of the worker we started
        os.kill(child, signal.SIGKILL)
        job = wait_job(client, r.headers["location"], timeout=180)
        assert job["state"] == "succeeded", job
        result = client.get(r.headers["location"] + "/result").json()
    assert w1.popen.poll() is None  # the worker itself lives on
    unit = store.unit_rows(r.json()["id"])[0]
    assert unit["claimed_by"] != first["claimed_by"] and unit["attempts"] == 2
    assert len(result["boundary"]) == 1500


def test_embedded_worker_process_killed_mid_job_the_job_finishes_once(cluster):
    """R1 embedded: SIGKILL to the server's worker process running a chunk: the supervisor
    gives the chunk back and starts a new worker process, which completes the job once."""
    import json
    import os
    import signal

    from worker.store import Store

    c = cluster(None, workers=1, lease_s=2, chunk_speeds=5000)  # one chunk
    server = c.serve()
    body = benchmark_lobe_request(count=1500, method="sdm")
    body["discretization"] = 120
    store = Store(c.tmp / "data" / "jobs.sqlite3")
    with httpx.Client(base_url=c.url, timeout=30) as client:
        r = client.post("/v1/lobes", json=body)
        assert r.status_code == 202, r.text
        first = _running_unit(store.unit_rows, client, r.headers["location"], r.json()["id"])
        started = [json.loads(line) for line in server.log.read_text(errors="replace").splitlines()
                   if line.startswith("{") and '"worker.started"' in line]
        pid = next(e["pid"] for e in started if e.get("worker") == first["claimed_by"])
        assert pid != server.pid
        os.kill(pid, signal.SIGKILL)
        job = wait_job(client, r.headers["location"], timeout=180)
        assert job["state"] == "succeeded", job
        result = client.get(r.headers["location"] + "/result").json()
    assert server.popen.poll() is None  # the server lives on
    unit = store.unit_rows(r.json()["id"])[0]
    assert unit["claimed_by"] != first["claimed_by"] and unit["attempts"] == 2
    assert len(result["boundary"]) == 1500
