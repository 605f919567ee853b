"""Celery tasks of the distributed mode: thin wrappers around :func:`execute.run_unit`.

Started by ``millstab worker`` (``celery -A worker.tasks worker``). Each worker process
warms the numba kernels once (``worker_process_init``) and runs with one BLAS/numba thread.
"""

from __future__ import annotations

import os
import socket
from functools import lru_cache

from .process import single_thread_env

single_thread_env()

from celery.exceptions import SoftTimeLimitExceeded  # noqa: E402
from celery.signals import worker_process_init  # noqa: E402

from .celery_app import TASK_RUN_UNIT, make_celery  # noqa: E402
from .config import Settings  # noqa: E402
from .store import TRANSIENT_ERRORS, Store, open_store  # noqa: E402, F401

settings = Settings()
app = make_celery(settings)


@lru_cache(maxsize=1)
def _store() -> "Store":
    return open_store(settings)


def worker_id() -> str:
    return f"celery:{socket.gethostname()}:{os.getpid()}"


@worker_process_init.connect
def _init(**_kwargs) -> None:
    from .process import init_process

    init_process()


@app.task(
    name=TASK_RUN_UNIT,
    bind=True,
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
        return run_unit(store, unit, settings.job_time_limit_s)
    except SoftTimeLimitExceeded:
        from .execute import time_limit_problem
        import json

        store.fail_job(unit, job_id, json.dumps(time_limit_problem(settings.job_time_limit_s)))
        return "failed"
    except TimeLimitExceeded:
        return "failed"
