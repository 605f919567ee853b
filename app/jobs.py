"""Submitting and reading jobs, the same way in both execution modes.

:class:`JobService` validates a request against its kind's model, splits it into units, stores
the job and hands the units to the executors: in the embedded mode the local workers poll the
store; in the distributed mode one Celery task per unit goes through the broker. Only
:mod:`solver.spec` is imported here (never the kernels), so the API starts fast.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from typing import Any

from worker.config import Settings
from worker.kinds import KINDS, dumps
from worker.logs import get_logger, log_event, request_id_var
from worker.store import TRANSIENT_ERRORS, Job, open_store, request_hash

log = get_logger("jobs")


class ServiceUnavailable(Exception):
    """The job store or the broker cannot take a job now; nothing was stored. The API answers
    503 with ``Retry-After: retry_after_s``."""

    def __init__(self, detail: str, retry_after_s: int = 5):
        self.retry_after_s = retry_after_s
        super().__init__(detail)


class TooManyJobs(Exception):
    """The owner has ``MILLSTAB_MAX_ACTIVE_JOBS_PER_KEY`` queued or running jobs already; the
    API answers 429 with ``Retry-After: retry_after_s``."""

    def __init__(self, detail: str, retry_after_s: int = 10):
        self.retry_after_s = retry_after_s
        super().__init__(detail)


def _broker_errors() -> tuple[type[BaseException], ...]:
    from kombu.exceptions import OperationalError

    return (*TRANSIENT_ERRORS, OperationalError, ConnectionError, TimeoutError)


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

    def queue_length(self) -> int:
        """Messages waiting in the broker's queue (not those a worker has reserved)."""
        from worker.celery_app import QUEUE

        with self.app.connection_for_read() as conn:
            return int(conn.default_channel.client.llen(QUEUE))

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
        t0 = time.perf_counter()
        errors = _broker_errors()
        limit = getattr(self.settings, "max_active_jobs_per_key", 0)
        if limit and kind != "ping":
            try:
                active = self.store.active_jobs(owner)
                # a retry of a submit that was accepted is answered with its job, not refused
                replay = (active >= limit and idempotency_key is not None
                          and self.store.idempotent_job(owner, idempotency_key) is not None)
            except errors as exc:
                raise ServiceUnavailable(f"the job store is unavailable: {type(exc).__name__}: {exc}") from exc
            if active >= limit and not replay:
                log_event(log, "job.refused", kind=kind, owner=owner, active=active, limit=limit)
                raise TooManyJobs(f"{active} jobs of this key are queued or running, at most {limit} are "
                                  "allowed (MILLSTAB_MAX_ACTIVE_JOBS_PER_KEY); retry when some have finished")
        try:
            job, created = self.store.create_job(
                owner, kind, dumps(data), [dumps(p) for p in payloads], request_hash(kind, data), idempotency_key,
                request_id=request_id_var.get(),
            )
        except errors as exc:
            log_event(log, "job.submit_failed", logging.ERROR, exc_info=True, kind=kind, stage="store")
            raise ServiceUnavailable(f"the job store is unavailable: {type(exc).__name__}: {exc}") from exc
        if created:
            try:
                for idx in range(len(payloads)):
                    self.dispatcher.send(job.id, idx)
            except errors as exc:
                # the broker is down: take the job back, so that nothing is stored half-dispatched
                log_event(log, "job.submit_failed", logging.ERROR, exc_info=True, job_id=job.id, kind=kind,
                          stage="broker")
                try:
                    self.store.cancel_job(job.id)
                    self.store.delete_job(job.id)
                except errors:
                    log_event(log, "job.rollback_failed", logging.ERROR, exc_info=True, job_id=job.id)
                raise ServiceUnavailable(f"the broker is unavailable: {type(exc).__name__}: {exc}") from exc
        if kind != "ping":
            log_event(log, "job.submitted", job_id=job.id, kind=kind, owner=owner, chunks=len(payloads),
                      replayed=not created, duration_s=round(time.perf_counter() - t0, 6))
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
                self.republish_lost()
                if time.monotonic() - last_purge > 600:
                    self.store.purge(self.settings.result_ttl_days * 86400.0)
                    last_purge = time.monotonic()
            except Exception:  # noqa: BLE001 - maintenance must outlive a busy store
                log_event(log, "maintenance.failed", logging.WARNING, exc_info=True)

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
                log_event(log, "chunk.redispatched", job_id=key[0], chunk=key[1], reason="lease expired")
        return n

    def _forget_old_resends(self, now: float) -> None:
        """Drop the resend times that no longer hold back a resend (keeps the map small)."""
        for key in [k for k, t in self._resent.items() if now - t > 10 * self.settings.lease_s]:
            del self._resent[key]

    def republish_lost(self) -> int:
        """Distributed mode: when the broker's queue is empty but the job store has units queued
        for longer than a lease, their messages were lost (the broker restarted without its
        data): send them again. A message sent twice is harmless: the second finds the unit
        claimed or done and does nothing."""
        if self.mode != "distributed":
            return 0
        self._forget_old_resends(time.monotonic())
        waiting = self.store.queued_units(older_than_s=self.settings.lease_s)
        if not waiting or self.dispatcher.queue_length() > 0:
            return 0
        now = time.monotonic()
        n = 0
        for key in waiting:
            if now - self._resent.get(key, -1e9) >= self.settings.lease_s:
                self.dispatcher.send(*key)
                self._resent[key] = now
                n += 1
                log_event(log, "chunk.republished", logging.WARNING, job_id=key[0], chunk=key[1],
                          reason="queued in the job store but absent from the broker")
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
