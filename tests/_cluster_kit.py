"""Real `millstab serve` and `millstab worker` processes for the integration and browser tests."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from _service_kit import free_port


class Proc:
    """A started command; :meth:`kill` sends a signal to its whole process group."""

    def __init__(self, args: list[str], env: dict, log: Path):
        self.log = log
        self._fh = open(log, "ab")
        self.popen = subprocess.Popen(args, env=env, stdout=self._fh, stderr=subprocess.STDOUT,
                                      start_new_session=True)

    @property
    def pid(self) -> int:
        return self.popen.pid

    def kill(self, sig: int = signal.SIGKILL) -> None:
        try:
            os.killpg(self.popen.pid, sig)
        except ProcessLookupError:
            pass

    def stop(self) -> None:
        if self.popen.poll() is None:
            self.kill(signal.SIGTERM)
            try:
                self.popen.wait(10)
            except subprocess.TimeoutExpired:
                self.kill(signal.SIGKILL)
                self.popen.wait(5)
        self.kill(signal.SIGKILL)  # stragglers of the group (pool children)
        self._fh.close()


class Cluster:
    """Processes sharing one data folder (and, if given, one broker)."""

    def __init__(self, tmp: Path, broker: str | None, **settings):
        self.tmp = tmp
        self.env = {k: v for k, v in os.environ.items() if not k.startswith("MILLSTAB_")}
        self.env.update({"MILLSTAB_DATA_DIR": str(tmp / "data"), "OPENBLAS_NUM_THREADS": "1",
                         "PYTHONUNBUFFERED": "1"})
        if broker:
            self.env["MILLSTAB_BROKER_URL"] = broker
        self.env.update({f"MILLSTAB_{k.upper()}": str(v) for k, v in settings.items()})
        self.procs: list[Proc] = []
        self.port: int | None = None

    def _cli(self, *args: str, log: str, env: dict | None = None) -> Proc:
        p = Proc([sys.executable, "-m", "app.cli.main", *args], env or self.env, self.tmp / log)
        self.procs.append(p)
        return p

    def serve(self) -> Proc:
        self.port = self.port or free_port()
        p = self._cli("serve", "--port", str(self.port), log=f"serve-{len(self.procs)}.log")
        self.wait_healthy()
        return p

    def replica(self, name: str) -> tuple[Proc, str]:
        """Another `millstab serve`, on a port and with a data folder of its own: an API replica
        on another machine, sharing only the broker and the job store. Returns it and its URL."""
        port = free_port()
        env = dict(self.env, MILLSTAB_DATA_DIR=str(self.tmp / f"api-{name}-data"))
        p = self._cli("serve", "--port", str(port), log=f"serve-{name}.log", env=env)
        url = f"http://127.0.0.1:{port}"
        self.wait_healthy(url=url)
        return p, url

    def worker(self, name: str) -> Proc:
        """A `millstab worker` with a data folder of its own: like a worker on another machine, it
        shares only the broker and the job store (Redis) with the API."""
        env = dict(self.env, MILLSTAB_DATA_DIR=str(self.tmp / f"worker-{name}-data"))
        return self._cli("worker", "-n", f"{name}@%h", "--loglevel", "info", log=f"worker-{name}.log", env=env)

    def key(self) -> str:
        out = subprocess.run([sys.executable, "-m", "app.cli.main", "keys", "create", "--name", "test"],
                             env=self.env, capture_output=True, text=True, check=True)
        return out.stdout.strip()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def wait_healthy(self, timeout: float = 60.0, headers: dict | None = None, url: str | None = None) -> None:
        deadline = time.monotonic() + timeout
        while True:
            try:
                r = httpx.get(f"{url or self.url}/healthz", timeout=15, headers=headers)
                if r.status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                logs = "\n".join(p.log.read_text(errors="replace")[-2000:] for p in self.procs)
                pytest.fail(f"service not healthy after {timeout} s:\n{logs}")
            time.sleep(0.2)

    def stop(self) -> None:
        for p in reversed(self.procs):
            p.stop()


def wait_job(client: httpx.Client, location: str, timeout: float = 120.0, states=("succeeded", "failed", "cancelled")) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        job = client.get(location).json()
        if job["state"] in states:
            return job
        assert time.monotonic() < deadline, f"job {job['state']} after {timeout} s"
        time.sleep(0.1)
