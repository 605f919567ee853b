"""The Celery application of the distributed mode (Redis broker, JSON only).

Reliability settings, and why:

- ``task_acks_late`` + ``task_reject_on_worker_lost``: a task is acknowledged after it ran, so a
  worker that dies mid-job leaves it to be re-delivered to another worker.
- ``worker_prefetch_multiplier = 1``: a worker reserves one task at a time; long jobs do not wait
  behind a busy worker while others are idle.
- JSON serializer only; pickle is refused (``accept_content``), so a message can never execute code.
- time limits per task (soft: the job fails with a time-limit problem; hard: the process is killed).
- ``worker_proc_alive_timeout`` long: a new pool process warms the numba kernels before it
  reports up; under load that takes more than Celery's default of 4 s, and a pool whose
  processes are killed while warming never comes up.
- the job state lives in the job store (Redis, reachable from every machine), not in a Celery
  result backend (results are ignored).
"""

from __future__ import annotations

from celery import Celery

from .config import Settings

TASK_RUN_UNIT = "millstab.run_unit"
#: a batch of a diagnosis's cut simulations (:mod:`worker.fanout`)
TASK_CUT_BATCH = "millstab.cut_batch"
QUEUE = "millstab"


def make_celery(settings: Settings) -> Celery:
    """A Celery app configured for ``settings`` (which must name a broker)."""
    app = Celery("millstab", broker=settings.broker_url, include=["worker.tasks"])
    app.conf.update(
        task_serializer="json",
        result_serializer="json",
        accept_content=["json"],
        event_serializer="json",
        task_acks_late=True,
        task_reject_on_worker_lost=True,
        worker_prefetch_multiplier=1,
        task_time_limit=settings.job_time_limit_s + 30.0,
        task_soft_time_limit=settings.job_time_limit_s,
        task_ignore_result=True,
        result_backend=None,
        task_default_queue=QUEUE,
        task_routes={TASK_RUN_UNIT: {"queue": QUEUE}, TASK_CUT_BATCH: {"queue": QUEUE}},
        broker_connection_retry_on_startup=True,
        broker_transport_options={"visibility_timeout": settings.visibility_timeout_s},
        worker_hijack_root_logger=False,
        worker_proc_alive_timeout=300.0,
        worker_send_task_events=False,
        enable_utc=True,
    )
    return app
