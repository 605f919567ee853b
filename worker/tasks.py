"""Celery tasks of the distributed mode: thin wrappers around :func:`execute.run_unit`.

Started by ``millstab worker`` (``celery -A worker.tasks worker``). Each worker process
warms the numba kernels once (``worker_process_init``) and runs with one BLAS/numba thread.
"""

from __future__ import annotations

import os
import socket
import time
from functools import lru_cache

from .process import single_thread_env

single_thread_env()

from celery.exceptions import SoftTimeLimitExceeded  # noqa: E402
from celery.signals import worker_process_init  # noqa: E402
from celery.worker.request import Request  # noqa: E402

import json  # noqa: E402
import logging  # noqa: E402
import threading  # noqa: E402

from .celery_app import TASK_CUT_BATCH, TASK_RUN_UNIT, make_celery  # noqa: E402
from .config import Settings  # noqa: E402
from .logs import configure_from, get_logger, log_event  # noqa: E402
from .store import TRANSIENT_ERRORS, Store, Unit, open_store  # noqa: E402, F401

settings = Settings()
configure_from(settings)
app = make_celery(settings)
log = get_logger("worker")
#: seconds between two "alive" records of a pool process (for the live-workers metric)
BEAT_S = 2.0


@lru_cache(maxsize=1)
def _store() -> "Store":
    return open_store(settings)


def worker_id() -> str:
    return f"celery:{socket.gethostname()}:{os.getpid()}"


@worker_process_init.connect
def _init(**_kwargs) -> None:
    from .process import init_process

    configure_from(settings)
    warm_s = init_process()
    if settings.test_kinds:
        from .testkinds import enable

        enable()
    threading.Thread(target=_beat, name="millstab-alive", daemon=True).start()
    log_event(log, "worker.started", worker=worker_id(), pid=os.getpid(), warmup_s=round(warm_s, 3))


def _beat() -> None:
    """Record this pool process as alive every BEAT_S, busy or idle."""
    while True:
        try:
            _store().worker_beat(worker_id())
        except Exception:  # noqa: BLE001 - the beat must outlive a store error; the metric shows the gap
            log_event(log, "worker.beat_failed", logging.WARNING, exc_info=True, worker=worker_id())
        time.sleep(BEAT_S)


class UnitRequest(Request):
    """A ``run_unit`` task as the worker's main process sees it.

    Celery's hard time limit kills a pool process whose kernel did not stop at the soft limit.
    Left alone, the task would be delivered again and the job end, after
    ``MILLSTAB_MAX_ATTEMPTS`` such kills, as a lost worker; instead the main process fails the
    job with the time-limit problem before the kill, fenced by the dying process's claim.
    """

    def on_timeout(self, soft, timeout):
        if not soft:
            fail_at_hard_limit(str(self.args[0]), int(self.args[1]), self.worker_pid)
        super().on_timeout(soft, timeout)


def fail_at_hard_limit(job_id: str, idx: int, pid: int | None) -> bool:
    """Fail job ``job_id`` with the time-limit problem if pool process ``pid`` still holds the
    claim of its unit ``idx``; True if the job failed now."""
    from .execute import time_limit_problem

    claimant = f"celery:{socket.gethostname()}:{pid}"
    hard = float(app.conf.task_time_limit)
    store = open_store(settings)
    try:
        failed = store.fail_job(Unit(job_id, idx, "", "", 0, claimant), job_id,
                                json.dumps(time_limit_problem(settings.job_time_limit_s, hard)))
    except TRANSIENT_ERRORS:
        # the store is away: the task comes back, and the job ends by MILLSTAB_MAX_ATTEMPTS
        log_event(log, "chunk.time_limit_unrecorded", logging.ERROR, exc_info=True, job_id=job_id, chunk=idx,
                  worker=claimant)
        return False
    finally:
        store.close()
    log_event(log, "worker.killed", logging.ERROR, worker=claimant, job_id=job_id, chunk=idx,
              reason="hard time limit", time_limit_s=settings.job_time_limit_s, hard_time_limit_s=hard,
              job_failed=failed)
    return failed


@app.task(
    name=TASK_RUN_UNIT,
    bind=True,
    Request=UnitRequest,
    # infrastructure errors (a locked or unreachable store) are retried with backoff;
    # invalid input and non-convergence are not: the job fails with its message
    autoretry_for=TRANSIENT_ERRORS,
    retry_backoff=True,
    retry_backoff_max=60,
    max_retries=20,
)
def run_unit_task(self, job_id: str, idx: int) -> str:
    """Run unit ``idx`` of job ``job_id`` unless it is done or another live worker runs it."""
    from .execute import TimeLimitExceeded, run_unit

    store = _store()
    # claim first: one round trip to the store in the common case (a queued unit)
    unit = store.claim(worker_id(), job_id, idx)
    if unit is None:
        status = store.unit_status(job_id, idx)
        if status is None or status[0] in ("succeeded", "failed", "cancelled"):
            return "nothing to do"
        # running under a live lease elsewhere: look again when the lease would have expired,
        # so that the unit is taken over if that worker dies
        raise self.retry(countdown=settings.lease_s, max_retries=None)
    try:
        return run_unit(store, unit, settings.job_time_limit_s, max_attempts=settings.max_attempts)
    except SoftTimeLimitExceeded:
        from .execute import time_limit_problem

        log_event(log, "chunk.time_limit", logging.WARNING, job_id=job_id, chunk=idx, worker=worker_id())
        store.fail_job(unit, job_id, json.dumps(time_limit_problem(settings.job_time_limit_s)))
        return "failed"
    except TimeLimitExceeded:
        return "failed"


@app.task(
    name=TASK_CUT_BATCH,
    autoretry_for=TRANSIENT_ERRORS,
    retry_backoff=True,
    retry_backoff_max=60,
    max_retries=20,
)
def cut_batch_task(job_id: str, batch_id: int) -> str:
    """Run batch ``batch_id`` of a diagnosis job ``job_id`` (:mod:`worker.fanout`) unless it is
    done, its job ended or another worker holds it. A store error is retried with backoff; a
    batch held elsewhere is not waited for: the job's own unit runs it again if its worker dies."""
    from .fanout import run_batch

    store = _store()
    if not settings.diagnosis_fanout:
        return "fan-out off"
    batch = store.claim_batch(worker_id(), job_id, int(batch_id))
    if batch is None:
        return "nothing to do"
    return "done" if run_batch(store, batch) else "given up"
