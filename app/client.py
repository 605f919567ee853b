"""A Python client of the millstab web service (``httpx``).

>>> from app.client import Client
>>> with Client("http://127.0.0.1:8000") as c:                      # doctest: +SKIP
...     job = c.submit("lobes", request)
...     job = c.wait(job["id"], progress=lambda f: print(f"{f:.0%}"))
...     result = c.result(job["id"])

Every error answer of the service (RFC 9457 problem details) is raised as :class:`ServiceError`
carrying the problem; a job that ends failed or cancelled is raised by :meth:`Client.wait` as
:class:`JobFailed`, with the job's own problem. :meth:`Client.wait` follows the job's server-sent
events (``/v1/jobs/{id}/events``), reconnecting when the stream drops, and polls the status when
no stream can be had.
"""

from __future__ import annotations

import io
import json
import os
import time
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx

#: job kind -> the route that submits it
SUBMIT_ROUTES = {
    "lobes": "/v1/lobes",
    "simulate": "/v1/simulations",
    "identify": "/v1/identifications",
    "diagnose": "/v1/diagnoses",
    "atlas": "/v1/atlases",
}
TERMINAL = ("succeeded", "failed", "cancelled")


class ServiceError(Exception):
    """An error answer of the service.

    Attributes
    ----------
    status : int
        HTTP status.
    problem : dict
        The problem details (``type``, ``title``, ``detail``, ``errors``, ...).
    """

    def __init__(self, status: int, problem: dict):
        self.status = status
        self.problem = problem
        super().__init__(self.describe())

    @property
    def errors(self) -> list[dict]:
        return self.problem.get("errors") or []

    def describe(self) -> str:
        """The problem as lines a user can act on: title and detail, then one line per field."""
        head = f"{self.status} {self.problem.get('title', 'error')}"
        detail = self.problem.get("detail")
        lines = [f"{head}: {detail}" if detail and not self.errors else head]
        for e in self.errors:
            where = e.get("field") or ""
            if e.get("file"):
                where = f"{e['file']}:{e.get('where') or ''}".rstrip(":")
            got = f" (got {json.dumps(e['value'])[:80]})" if "value" in e else ""
            lines.append(f"  {where}: {e.get('message', '')}{got}")
        return "\n".join(lines)


class JobFailed(ServiceError):
    """A job that ended ``failed`` or ``cancelled``; ``job`` is its last status."""

    def __init__(self, job: dict):
        self.job = job
        problem = job.get("error") or {"title": f"job {job['state']}", "detail": f"job {job['id']} was {job['state']}"}
        super().__init__(int(problem.get("status", 500)), problem)


def _raise_for_problem(response: httpx.Response) -> httpx.Response:
    if response.is_success:
        return response
    try:
        problem = response.json()
    except ValueError:
        problem = {"title": response.reason_phrase, "detail": response.text[:500]}
    if not isinstance(problem, dict):
        problem = {"title": response.reason_phrase, "detail": str(problem)[:500]}
    raise ServiceError(response.status_code, problem)


def campaign_zip(path: str | os.PathLike) -> bytes:
    """The bytes of a campaign zip: ``path`` itself, or a folder zipped as it is laid out."""
    path = Path(path)
    if path.is_file():
        return path.read_bytes()
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for f in sorted(path.rglob("*")):
            if f.is_file():
                zf.write(f, f.relative_to(path).as_posix())
    return buf.getvalue()


class Client:
    """The millstab REST API.

    Parameters
    ----------
    base_url : str
        E.g. ``http://127.0.0.1:8000``.
    api_key : str, optional
        Sent as ``X-API-Key``; default ``MILLSTAB_API_KEY`` from the environment (keyless calls
        are accepted from localhost by an embedded-mode service).
    timeout_s : float
        Timeout of each request (the event stream waits as long as the job runs).
    transport : httpx.BaseTransport, optional
        For tests (``httpx.MockTransport``, ...).
    """

    def __init__(self, base_url: str, api_key: str | None = None, timeout_s: float = 30.0,
                 transport: httpx.BaseTransport | None = None):
        key = api_key if api_key is not None else os.environ.get("MILLSTAB_API_KEY")
        headers = {"X-API-Key": key} if key else {}
        self.http = httpx.Client(base_url=base_url.rstrip("/"), headers=headers, timeout=timeout_s,
                                 transport=transport)

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self.http.close()

    # ------------------------------------------------------------------------------- jobs
    def submit(self, kind: str, request: dict | Any, idempotency_key: str | None = None) -> dict:
        """Submit a job; returns its status (202). ``request``: a dict or a pydantic model (for
        ``identify`` and ``diagnose``: ``{"campaign_id": ...}``)."""
        if kind not in SUBMIT_ROUTES:
            raise ValueError(f"kind: got {kind!r}, expected one of {', '.join(SUBMIT_ROUTES)}")
        if hasattr(request, "model_dump"):
            request = request.model_dump(mode="json", exclude_none=True)
        headers = {"Idempotency-Key": idempotency_key} if idempotency_key else {}
        return _raise_for_problem(self.http.post(SUBMIT_ROUTES[kind], json=request, headers=headers)).json()

    def job(self, job_id: str) -> dict:
        """The status of a job."""
        return _raise_for_problem(self.http.get(f"/v1/jobs/{job_id}")).json()

    def events(self, job_id: str) -> Iterator[tuple[str, dict | None]]:
        """The job's server-sent events as ``(event, job status)`` until ``end``."""
        with self.http.stream("GET", f"/v1/jobs/{job_id}/events", timeout=httpx.Timeout(30.0, read=60.0)) as r:
            if not r.is_success:
                r.read()
                _raise_for_problem(r)
            event, data = "message", []
            for line in r.iter_lines():
                if line == "":
                    if data:
                        text = "\n".join(data)
                        yield event, (None if text == "null" else json.loads(text))
                        if event == "end":
                            return
                    event, data = "message", []
                elif line.startswith(":"):
                    continue  # keep-alive
                elif line.startswith("event:"):
                    event = line[6:].strip()
                elif line.startswith("data:"):
                    data.append(line[5:].strip())

    def wait(self, job_id: str, progress: Callable[[float], None] | None = None,
             timeout_s: float | None = None) -> dict:
        """Follow a job to its end; returns its final status. ``progress(fraction)`` is called on
        every change. Raises :class:`JobFailed` when it fails or is cancelled, ``TimeoutError``
        after ``timeout_s``."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        job = None
        while True:
            try:
                for _, view in self.events(job_id):
                    if view is None:  # deleted meanwhile
                        raise ServiceError(404, {"title": "Not found", "detail": f"job {job_id} was deleted"})
                    job = view
                    if progress is not None:
                        progress(float(view["progress"]))
                    if view["state"] in TERMINAL or (deadline is not None and time.monotonic() > deadline):
                        break
            except httpx.TransportError:
                time.sleep(0.5)  # the stream dropped (a restart, a proxy): read the status and follow again
                job = self.job(job_id)
            if job is not None and job["state"] in TERMINAL:
                break
            if deadline is not None and time.monotonic() > deadline:
                raise TimeoutError(f"job {job_id} still {job['state'] if job else 'unknown'} after {timeout_s} s")
        if job["state"] != "succeeded":
            raise JobFailed(job)
        return job

    def result(self, job_id: str) -> dict:
        """The result JSON of a succeeded job."""
        return _raise_for_problem(self.http.get(f"/v1/jobs/{job_id}/result")).json()

    def chart(self, job_id: str, figure: str | None = None) -> dict:
        """A Plotly figure (``{"data", "layout"}``) of a succeeded job's result."""
        params = {"figure": figure} if figure else {}
        return _raise_for_problem(self.http.get(f"/v1/jobs/{job_id}/chart", params=params)).json()

    def run(self, kind: str, request: dict | Any, progress: Callable[[float], None] | None = None,
            timeout_s: float | None = None) -> dict:
        """Submit, wait and return the result."""
        job = self.submit(kind, request)
        self.wait(job["id"], progress, timeout_s)
        return self.result(job["id"])

    def cancel(self, job_id: str) -> None:
        """Cancel a queued or running job, or delete a finished one."""
        _raise_for_problem(self.http.delete(f"/v1/jobs/{job_id}"))

    # -------------------------------------------------------------------------- campaigns
    def upload_campaign(self, campaign: str | os.PathLike | bytes) -> dict:
        """Upload a campaign (zip bytes, a zip file or a folder); returns its summary with ``id``."""
        blob = campaign if isinstance(campaign, bytes) else campaign_zip(campaign)
        r = self.http.post("/v1/campaigns", content=blob, headers={"Content-Type": "application/zip"})
        return _raise_for_problem(r).json()

    def delete_campaign(self, campaign_id: str) -> None:
        _raise_for_problem(self.http.delete(f"/v1/campaigns/{campaign_id}"))
