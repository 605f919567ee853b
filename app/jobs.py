"""Submitting and reading jobs, the same way in both execution modes.

:class:`JobService` validates a request against its kind's model, splits it into units, stores
the job and hands the units to the executors: in the embedded mode the local workers poll the
store; in the distributed mode one Celery task per unit goes through the broker. Only
:mod:`solver.spec` is imported here (never the kernels), so the API starts fast.
"""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from typing import Any

from worker.config import Settings
from worker.kinds import KINDS, dumps
from worker.store import Job, open_store, request_hash


class Dispatcher:
    """Hands stored units to executors. The embedded workers poll the store: nothing to send."""

    mode = "embedded"

    def send(self, job_id: str, idx: int) -> None:
        """Make unit ``idx`` of ``job_id`` run."""

    def close(self) -> None:
        pass


class CeleryDispatcher(Dispatcher):
    """Sends one ``millstab.run_unit`` task per unit through the broker."""

    mode = "distributed"

    def __init__(self, settings: Settings):
        from worker.celery_app import make_celery

        self.app = make_celery(settings)

    def send(self, job_id: str, idx: int) -> None:
        from worker.celery_app import QUEUE, TASK_RUN_UNIT

        self.app.send_task(TASK_RUN_UNIT, args=[job_id, idx], queue=QUEUE)

    def close(self) -> None:
        self.app.close()


@dataclass(frozen=True)
class Submitted:
    job: Job
    created: bool


class JobService:
    """The jobs of one store, dispatched in one mode.

    Parameters
    ----------
    settings : Settings
        Store location, chunk size, retention.
    dispatcher : Dispatcher, optional
        Default: embedded without a broker, Celery with one.
    """

    def __init__(self, settings: Settings, dispatcher: Dispatcher | None = None):
        self.settings = settings
        self.store = open_store(settings)
        if dispatcher is None:
            dispatcher = Dispatcher() if settings.embedded else CeleryDispatcher(settings)
        self.dispatcher = dispatcher
        self._resent: dict[tuple[str, int], float] = {}
        self._halt = threading.Event()
        self._maintainer: threading.Thread | None = None

    @property
    def mode(self) -> str:
        return self.dispatcher.mode

    def submit(self, owner: str, kind: str, body: Any, idempotency_key: str | None = None,
               payloads: list | None = None) -> Submitted:
        """Store a validated request as a queued job and dispatch its units.

        ``body`` is a request model instance (already validated) or plain JSON data. ``payloads``
        (optional) are the units' inputs when they differ from the request (an identification
        carries its campaign's files); by default the kind's ``split`` makes them.
        """
        spec = KINDS[kind]
        data = json.loads(dumps(body)) if hasattr(body, "model_dump_json") else body
        if payloads is None:
            payloads = spec.split(data, self.settings.chunk_speeds) if spec.split is not None else [data]
        job, created = self.store.create_job(
            owner, kind, dumps(data), [dumps(p) for p in payloads], request_hash(kind, data), idempotency_key
        )
        if created:
            for idx in range(len(payloads)):
                self.dispatcher.send(job.id, idx)
        return Submitted(job, created)

    # ------------------------------------------------------------------ maintenance
    def start_maintenance(self, period_s: float | None = None) -> None:
        """Run :meth:`maintain` periodically in a background thread."""
        period = period_s or max(1.0, self.settings.lease_s / 2)
        self._maintainer = threading.Thread(target=self._maintain_loop, args=(period,), daemon=True,
                                            name="millstab-maintenance")
        self._maintainer.start()

    def _maintain_loop(self, period: float) -> None:
        last_purge = 0.0
        while not self._halt.wait(period):
            try:
                self.redispatch_expired()
                if time.monotonic() - last_purge > 600:
                    self.store.purge(self.settings.result_ttl_days * 86400.0)
                    last_purge = time.monotonic()
            except Exception:  # noqa: BLE001 - maintenance must outlive a busy store
                pass

    def redispatch_expired(self) -> int:
        """Distributed mode: send again the units whose worker stopped sending heartbeats, so that
        a job of a dead worker resumes on another one without waiting for the broker's
        visibility timeout. (Embedded workers claim expired units from the store themselves.)"""
        if self.mode != "distributed":
            return 0
        now = time.monotonic()
        n = 0
        for key in self.store.expired_units():
            if now - self._resent.get(key, -1e9) >= self.settings.lease_s:
                self.dispatcher.send(*key)
                self._resent[key] = now
                n += 1
        return n

    def close(self) -> None:
        self._halt.set()
        if self._maintainer is not None:
            self._maintainer.join(timeout=5)
        self.dispatcher.close()
        self.store.close()


# ------------------------------------------------------------------------------- wire forms
def iso(t: float | None) -> str | None:
    return None if t is None else datetime.fromtimestamp(t, tz=timezone.utc).isoformat().replace("+00:00", "Z")


def job_view(job: Job, base: str = "") -> dict:
    """The wire form of a job's status (``GET /v1/jobs/{id}``)."""
    links = {"self": f"{base}/v1/jobs/{job.id}", "events": f"{base}/v1/jobs/{job.id}/events"}
    if job.state == "succeeded":
        links["result"] = f"{base}/v1/jobs/{job.id}/result"
        links["chart"] = f"{base}/v1/jobs/{job.id}/chart"
    return {
        "id": job.id,
        "kind": job.kind,
        "state": job.state,
        "progress": round(float(min(max(job.progress, 0.0), 1.0)), 6),
        "chunks": {"total": job.units_total, "done": job.units_done},
        "created_at": iso(job.created_at),
        "started_at": iso(job.started_at),
        "finished_at": iso(job.finished_at),
        "updated_at": iso(job.updated_at),
        "error": None if job.error is None else json.loads(job.error),
        "links": links,
    }
