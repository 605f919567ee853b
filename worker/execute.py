"""The one code path that runs a unit of a job, in the embedded workers and in Celery tasks alike.

``run_unit`` loads the unit's request, calls the kind's solver with a progress callback, stores the
result, and merges the job result when the unit was the last of its job. A heartbeat thread keeps
the unit's lease alive; when the job is cancelled (or the claim is lost to another worker after a
stall, or the time limit passes) the next progress call raises
:class:`~solver.errors.Cancelled`, which the solvers let through between speeds.
"""

from __future__ import annotations

import json
import logging
import threading
import time

from pydantic import ValidationError

from .kinds import KINDS, dumps
from .logs import get_logger, log_event, request_id_var
from .store import TRANSIENT_ERRORS, Store, Unit

log = get_logger("worker")

#: seconds between two progress writes (and cancellation checks) from inside a solver
PROGRESS_INTERVAL_S = 0.2


class TimeLimitExceeded(Exception):
    """The unit ran longer than its time limit."""


def problem(status: int, title: str, detail: str, type_: str = "about:blank", **extra) -> dict:
    """An RFC 9457 problem details object."""
    return {"type": type_, "title": title, "status": status, "detail": detail, **extra}


def validation_problem(err: ValidationError, prefix: tuple = ()) -> dict:
    """Problem details of a pydantic validation error, one entry per field path."""
    errors = []
    for e in err.errors():
        loc = [*prefix, *e["loc"]]
        got = e.get("input")
        if isinstance(got, (dict, list)):
            got = type(got).__name__
        errors.append({
            "field": ".".join(str(p) for p in loc) or "(body)",
            "message": e["msg"].removeprefix("Value error, "),
            "value": got if isinstance(got, (str, int, float, bool, type(None))) else str(got),
        })
    return problem(
        422, "Invalid request", "; ".join(f"{x['field']}: {x['message']}" for x in errors),
        "/problems/invalid-input", errors=errors,
    )


class Reporter:
    """Progress callback and lease keeper of one running unit.

    Parameters
    ----------
    store : Store
        The job store.
    unit : Unit
        The claimed unit.
    time_limit_s : float or None
        Stop the unit after this long [s].
    stop : threading.Event, optional
        Set when the worker shuts down: the solver stops and the unit goes back to the queue.
    """

    def __init__(self, store: Store, unit: Unit, time_limit_s: float | None = None,
                 stop: threading.Event | None = None):
        self.store = store
        self.unit = unit
        self.stop = stop
        self.deadline = None if time_limit_s is None else time.monotonic() + time_limit_s
        self.stop_reason: str | None = None
        self._last = 0.0
        self._done = threading.Event()
        self._lock = threading.Lock()
        # the beat also notices a cancellation while the solver is between progress calls
        self._period = min(0.25, store.lease_s / 3)
        self._thread = threading.Thread(target=self._beat, name="millstab-heartbeat", daemon=True)

    def __enter__(self) -> "Reporter":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._done.set()
        self._thread.join(timeout=5)

    def _renew(self, progress: float | None) -> None:
        with self._lock:
            try:
                alive = self.store.heartbeat(self.unit, progress)
            except TRANSIENT_ERRORS:
                # a busy or briefly unreachable store is not a reason to stop; the next beat retries
                log_event(log, "heartbeat.failed", logging.WARNING, exc_info=True, job_id=self.unit.job_id,
                          chunk=self.unit.idx, worker=self.unit.claimed_by)
                return
        if not alive and self.stop_reason is None:
            self.stop_reason = "cancelled"
        if self.deadline is not None and time.monotonic() > self.deadline and self.stop_reason is None:
            self.stop_reason = "time_limit"

    def _beat(self) -> None:
        while not self._done.wait(self._period):
            self._renew(None)

    def __call__(self, fraction: float) -> None:
        from solver.errors import Cancelled

        now = time.monotonic()
        if now - self._last >= PROGRESS_INTERVAL_S or fraction >= 1.0:
            self._last = now
            self._renew(min(max(float(fraction), 0.0), 1.0))
        if self.stop is not None and self.stop.is_set() and self.stop_reason is None:
            self.stop_reason = "shutdown"
        if self.stop_reason is not None:
            raise Cancelled(self.stop_reason)


def run_unit(store: Store, unit: Unit, time_limit_s: float | None = None,
             stop: threading.Event | None = None, max_attempts: int | None = None) -> str:
    """Run a claimed unit to its end, record the outcome and log it.

    Parameters
    ----------
    max_attempts : int, optional
        A unit claimed for the ``max_attempts + 1``-th time (each earlier run ended with its
        worker's death) is not run: its job fails with the reason.

    Returns
    -------
    str
        ``"succeeded"`` (the job is complete), ``"unit-done"`` (other units remain),
        ``"failed"``, ``"cancelled"``, ``"released"`` (``stop`` was set: the unit is queued
        again) or ``"lost"`` (another worker owns the unit now).
    """
    job = store.get_job(unit.job_id)
    token = request_id_var.set(None if job is None else job.request_id)
    fields = dict(job_id=unit.job_id, chunk=unit.idx, kind=unit.kind, worker=unit.claimed_by, attempt=unit.attempts)
    t0 = time.perf_counter()
    if unit.kind != "ping":
        log_event(log, "chunk.started", **fields)
    outcome = "failed"
    try:
        if max_attempts is not None and unit.attempts > max_attempts:
            err = problem(500, "Worker lost", f"chunk {unit.idx} was started {unit.attempts - 1} times and its "
                          f"worker died each time; not started again (MILLSTAB_MAX_ATTEMPTS={max_attempts})",
                          "/problems/worker-lost", attempts=unit.attempts - 1)
            store.fail_job(unit, unit.job_id, json.dumps(err))
            return outcome
        outcome = _run_unit(store, unit, time_limit_s, stop)
        return outcome
    except BaseException as exc:
        outcome = f"error: {type(exc).__name__}"
        raise
    finally:
        if unit.kind != "ping":
            duration = round(time.perf_counter() - t0, 6)
            level = logging.INFO if outcome in ("succeeded", "unit-done", "cancelled", "released") else logging.WARNING
            log_event(log, "chunk.finished", level, duration_s=duration, outcome=outcome, **fields)
            if outcome in ("succeeded", "failed") and job is not None:
                final = store.get_job(unit.job_id)
                if final is not None and final.terminal and final.started_at is not None:
                    log_event(log, "job.finished", level, job_id=unit.job_id, kind=unit.kind, worker=unit.claimed_by,
                              state=final.state, outcome=final.state,
                              duration_s=round((final.finished_at or time.time()) - final.started_at, 6),
                              error=None if final.error is None else json.loads(final.error).get("detail"))
        request_id_var.reset(token)


def _run_unit(store: Store, unit: Unit, time_limit_s: float | None, stop: threading.Event | None) -> str:
    from solver.errors import Cancelled, InvalidInputError

    kind = KINDS[unit.kind]
    with Reporter(store, unit, time_limit_s, stop) as reporter:
        try:
            request = kind.model().model_validate(_resolve_blobs(store, json.loads(unit.payload)))
            result = kind.solve()(request, reporter)
            text = dumps(result)
        except Cancelled:
            if reporter.stop_reason == "shutdown":
                store.release(unit)
                return "released"
            if reporter.stop_reason == "time_limit":
                store.fail_job(unit, unit.job_id, json.dumps(time_limit_problem(time_limit_s)))
                return "failed"
            return "cancelled"
        except TimeLimitExceeded:
            store.fail_job(unit, unit.job_id, json.dumps(time_limit_problem(time_limit_s)))
            return "failed"
        except InvalidInputError as exc:
            err = problem(422, "Invalid request", str(exc), "/problems/invalid-input",
                          errors=[{"field": exc.field, "message": f"expected {exc.expected}",
                                   "value": _plain(exc.value)}])
            store.fail_job(unit, unit.job_id, json.dumps(err))
            return "failed"
        except ValidationError as exc:
            store.fail_job(unit, unit.job_id, json.dumps(validation_problem(exc)))
            return "failed"
        except TRANSIENT_ERRORS:
            raise  # infrastructure: the caller retries
        except Exception as exc:  # noqa: BLE001 - a failed job, never a crashed worker
            if type(exc).__name__ == "SoftTimeLimitExceeded":  # Celery's soft limit
                store.fail_job(unit, unit.job_id, json.dumps(time_limit_problem(time_limit_s)))
                return "failed"
            log_event(log, "chunk.crashed", logging.ERROR, exc_info=True, job_id=unit.job_id, chunk=unit.idx,
                      kind=unit.kind, worker=unit.claimed_by, attempt=unit.attempts)
            err = problem(500, "Computation failed", f"{type(exc).__name__}: {exc}", "/problems/computation-failed")
            store.fail_job(unit, unit.job_id, json.dumps(err))
            return "failed"
    if reporter.stop_reason == "cancelled" and store.job_state(unit.job_id) != "running":
        return "cancelled"
    results = store.finish_unit(unit, text)
    if results is None:
        state = store.job_state(unit.job_id)
        return "unit-done" if state == "running" else ("lost" if state is None else state)
    merged = (results[0] if kind.merge is None
              else dumps(kind.merge([json.loads(r) for r in results], json.loads(unit.payload))))
    if unit.kind in PROVENANCE_KINDS:
        merged = with_provenance(store, unit.job_id, merged, json.loads(unit.payload))
    store.complete_job(unit.job_id, merged)
    return "succeeded"


#: kinds whose results have a ``provenance`` field (:class:`solver.spec.Provenance`)
PROVENANCE_KINDS = frozenset({"lobes", "atlas", "simulate", "identify", "diagnose"})
#: kinds that run on a stored campaign: their request is digested with the campaign's content
CAMPAIGN_KINDS = frozenset({"identify", "diagnose"})


def canonical_sha256(data) -> str:
    """SHA-256 of ``data`` as canonical JSON (sorted keys, no spaces, UTF-8)."""
    import hashlib

    return hashlib.sha256(json.dumps(data, sort_keys=True, separators=(",", ":"),
                                     ensure_ascii=False).encode("utf-8")).hexdigest()


def millstab_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("millstab")
    except PackageNotFoundError:  # a source tree that is not installed
        return "0+unknown"


def report_settings(kind: str, report: dict) -> dict:
    """The method settings an identification or diagnosis report records about itself."""
    if kind == "identify":
        predicted = report.get("predicted_stability") or {}
        return {"lobe_method": predicted.get("method")}
    if kind == "diagnose":
        return {"method": report.get("method"), "margin": report.get("label_margin")}
    raise ValueError(f"kind: got {kind!r}, expected one of {sorted(CAMPAIGN_KINDS)}")


def campaign_request(campaign_sha256: str, settings: dict) -> dict:
    """An identification or diagnosis request as it is digested (``request_sha256``): the
    campaign named by the SHA-256 of its zip, and the method settings."""
    return {"campaign_sha256": campaign_sha256, **settings}


def with_provenance(store: Store, job_id: str, result_text: str, payload: dict | None = None) -> str:
    """The result with its ``provenance``: version, request digest and settings, wall time and
    the workers of its chunks.

    A lobe or simulation request is digested as submitted. An identification or diagnosis is
    digested as :func:`campaign_request` of the campaign's content (``payload`` names it) and the
    report's method settings, so that the same campaign gives the same digest whatever its
    upload's id, here and in the CLI.
    """
    job = store.get_job(job_id)
    if job is None:
        return result_text
    request = json.loads(job.request)
    result = json.loads(result_text)
    settings = {k: v for k, v in request.items() if isinstance(v, (str, int, float, bool, type(None)))}
    digested = request
    if job.kind in CAMPAIGN_KINDS and isinstance(payload, dict) and "campaign_sha256" in payload:
        method = report_settings(job.kind, result)
        settings.update(method)
        digested = campaign_request(str(payload["campaign_sha256"]), method)
    result["provenance"] = {
        "millstab_version": millstab_version(),
        "request_sha256": canonical_sha256(digested),
        "settings": settings,
        "elapsed_s": round(time.time() - (job.started_at or job.created_at), 6),
        "workers": [u["claimed_by"] for u in store.unit_rows(job_id)],
        "job_id": job_id,
    }
    return dumps(result)


def campaign_sha256(path) -> str:
    """SHA-256 of a campaign on disk: of the zip's bytes (as the service stores an upload), or of
    a folder as :func:`canonical_sha256` of ``{relative path: SHA-256 of the file}``."""
    import hashlib
    from pathlib import Path

    path = Path(path)
    if path.is_file():
        return hashlib.sha256(path.read_bytes()).hexdigest()
    files = sorted(p for p in path.rglob("*") if p.is_file())
    return canonical_sha256({p.relative_to(path).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
                             for p in files})


def local_provenance(kind: str, report, campaign_path, elapsed_s: float):
    """``report`` (an identification or diagnosis model) with the provenance of a run outside
    the service (the CLI): the same ``request_sha256`` as a service job on the same zip."""
    import socket

    from solver import spec

    settings = report_settings(kind, json.loads(report.model_dump_json()))
    prov = spec.Provenance(
        millstab_version=millstab_version(),
        request_sha256=canonical_sha256(campaign_request(campaign_sha256(campaign_path), settings)),
        settings=settings,
        elapsed_s=round(float(elapsed_s), 6),
        workers=[f"cli@{socket.gethostname()}"],
    )
    return report.model_copy(update={"provenance": prov})


def _resolve_blobs(store: Store, payload):
    """A payload naming its campaign by ``campaign_sha256`` gets the campaign's zip from the job
    store (where it is kept once, however many jobs use it)."""
    from solver.errors import InvalidInputError

    if not isinstance(payload, dict) or "campaign_sha256" not in payload or "zip_base64" in payload:
        return payload
    import base64

    blob = store.get_blob(str(payload["campaign_sha256"]))
    if blob is None:
        raise InvalidInputError("campaign_sha256", payload["campaign_sha256"], "a campaign kept in the job store")
    return {**payload, "zip_base64": base64.b64encode(blob).decode("ascii")}


def time_limit_problem(limit: float, hard_limit: float | None = None) -> dict:
    """The reason of a job stopped by its chunk time limit (``MILLSTAB_JOB_TIME_LIMIT_S``).

    ``hard_limit`` [s] is given when the chunk did not stop at ``limit`` and its worker process
    was killed at this later, hard limit; the reason then says so."""
    detail = (f"time limit of {float(limit):g} s exceeded: a chunk of the job ran longer than "
              "MILLSTAB_JOB_TIME_LIMIT_S and was stopped")
    extra = {}
    if hard_limit is not None:
        detail += (f"; it did not stop at the limit, so its worker process was killed at the hard time limit "
                   f"of {float(hard_limit):g} s")
        extra["hard_time_limit_s"] = float(hard_limit)
    return problem(504, "Time limit exceeded", detail, "/problems/time-limit", time_limit_s=limit, **extra)


def _plain(v):
    return v if isinstance(v, (str, int, float, bool, type(None))) else repr(v)
