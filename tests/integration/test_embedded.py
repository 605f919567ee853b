"""The embedded mode as users run it: `millstab serve` with its own worker processes, killed with
SIGKILL and restarted on the same data folder."""

from __future__ import annotations

import httpx
import pytest

from _service_kit import benchmark_lobe_request
from _cluster_kit import wait_job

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
