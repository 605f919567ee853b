"""The one code path that runs a unit of a job, in the embedded workers and in Celery tasks alike.

``run_unit`` loads the unit's request, calls the kind's solver with a progress callback, stores the
result, and merges the job result when the unit was the last of its job. A heartbeat thread keeps
the unit's lease alive; when the job is cancelled (or the claim is lost to another worker after a
stall, or the time limit passes) the next progress call raises
:class:`~solver.errors.Cancelled`, which the solvers let through between speeds.
"""

from __future__ import annotations

import json
import threading
import time

from pydantic import ValidationError

from .kinds import KINDS, dumps
from .store import TRANSIENT_ERRORS, Store, Unit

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
                return  # a busy or briefly unreachable store is not a reason to stop; the next beat retries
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
             stop: threading.Event | None = None) -> str:
    """Run a claimed unit to its end and record the outcome.

    Returns
    -------
    str
        ``"succeeded"`` (the job is complete), ``"unit-done"`` (other units remain),
        ``"failed"``, ``"cancelled"``, ``"released"`` (``stop`` was set: the unit is queued
        again) or ``"lost"`` (another worker owns the unit now).
    """
    from solver.errors import Cancelled, InvalidInputError

    kind = KINDS[unit.kind]
    with Reporter(store, unit, time_limit_s, stop) as reporter:
        try:
            request = kind.model().model_validate(json.loads(unit.payload))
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
    store.complete_job(unit.job_id, merged)
    return "succeeded"


def time_limit_problem(limit: float | None) -> dict:
    return problem(504, "Time limit exceeded", f"the job ran longer than its limit of {limit} s",
                   "/problems/time-limit")


def _plain(v):
    return v if isinstance(v, (str, int, float, bool, type(None))) else repr(v)
