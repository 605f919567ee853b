"""A diagnosis's cut simulations spread over the idle job workers (``MILLSTAB_DIAGNOSIS_FANOUT``).

A diagnosis job is one unit, but its search asks, step after step, for a batch of cut
simulations and waits for them. The unit's :class:`CutBatches` (the simulator's ``mapper``)
splits each such round into batches of a few cuts, stores them under the job (JSON: the cuts'
:class:`~solver.diagnose.simulated.Task` documents), and makes them known: the embedded workers
look for batches whenever they find no unit to run; in the distributed mode one
``millstab.cut_batch`` task per batch goes through the broker. The unit then runs its own
pending batches until none remain, and waits for those other workers hold; a batch whose
worker has not renewed its lease (it died or stalled) is run again by the unit itself. Each cut
carries its own noise seed, so a batch run twice gives the same features; the first result
stored wins. While the unit waits, its progress callback is called, so that its heartbeat,
cancellation and time limit work as in any other job.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from functools import lru_cache
from typing import Callable

from .logs import get_logger, log_event
from .store import TRANSIENT_ERRORS, Batch

log = get_logger("worker")

#: fewest cut simulations in a batch; a round of fewer than two batches runs in the unit itself
MIN_BATCH = 1
#: batches per worker in a round: many, so that the workers finish a round together (a cut takes
#: tens of milliseconds, a batch's claim and result a few) and one slow batch does not hold the
#: round back
BATCHES_PER_WORKER = 8
#: a worker that recorded itself alive within this long counts as one that may help [s]
LIVE_S = 5.0
#: seconds between two looks at the batches other workers run, while the unit waits
WAIT_S = 0.02


def batch_size(n: int, workers: int) -> int:
    """Cuts per batch of a round of ``n`` cuts over ``workers`` workers (the unit's included)."""
    return max(MIN_BATCH, math.ceil(n / (BATCHES_PER_WORKER * max(1, workers))))


def batch_payload(tasks: list) -> str:
    """The JSON text of a batch: ``{"tasks": [task document, ...]}``."""
    from solver.diagnose.simulated import task_to_json

    return json.dumps({"tasks": [task_to_json(t) for t in tasks]}, separators=(",", ":"), allow_nan=False)


def run_batch(store, batch: Batch, progress: Callable[[], None] | None = None,
              stop: threading.Event | None = None) -> bool:
    """Simulate the cuts of a claimed ``batch`` and store their features (a JSON list, in the
    order of its tasks), renewing its lease meanwhile.

    ``progress`` is called after each cut (the unit's own batches: its heartbeat; it may raise
    :class:`~solver.errors.Cancelled`); ``stop`` set gives the batch back between two cuts.
    Returns False when the batch was given up: its job ended, another worker took it over, or
    ``stop`` was set."""
    from solver.diagnose.simulated import features_to_json, simulate_task, task_from_json

    tasks = [task_from_json(doc) for doc in json.loads(batch.payload)["tasks"]]
    t0 = time.perf_counter()
    lost, done = threading.Event(), threading.Event()

    def beat() -> None:
        while not done.wait(store.lease_s / 3):
            try:
                if not store.renew_batch(batch):
                    lost.set()
                    return
            except TRANSIENT_ERRORS:  # the next beat retries; the lease outlasts a short outage
                log_event(log, "batch.renew_failed", logging.WARNING, exc_info=True, job_id=batch.job_id,
                          batch=batch.id, worker=batch.claimed_by)

    thread = threading.Thread(target=beat, name="millstab-batch-lease", daemon=True)
    thread.start()
    try:
        features = []
        for task in tasks:
            if lost.is_set() or (stop is not None and stop.is_set()):
                break
            features.append(features_to_json(simulate_task(task)))
            if progress is not None:
                progress()
    finally:
        done.set()
        thread.join(timeout=5)
    if len(features) < len(tasks):
        if not lost.is_set():
            store.release_batch(batch)
        log_event(log, "batch.given_up", job_id=batch.job_id, batch=batch.id, worker=batch.claimed_by,
                  reason="lost" if lost.is_set() else "shutdown")
        return False
    stored = store.finish_batch(batch, json.dumps(features, separators=(",", ":"), allow_nan=False))
    log_event(log, "batch.run", job_id=batch.job_id, batch=batch.id, worker=batch.claimed_by, cuts=len(tasks),
              stored=stored, duration_s=round(time.perf_counter() - t0, 6))
    return True


class CutBatches:
    """The cut-simulation mapper of a running diagnosis unit: spreads each round of cut
    simulations over the idle workers as batches, and runs what nobody else does.

    Parameters
    ----------
    store : Store or RedisStore
        The job store.
    job_id, worker_id : str
        The unit's job, and the worker running the unit (its claim).
    progress : callable
        Called without arguments while the unit runs or waits (the unit's heartbeat; it may
        raise :class:`~solver.errors.Cancelled`).
    notify : callable, optional
        ``notify(job_id, batch_id)`` makes a new batch known to the other workers (the
        distributed mode's ``millstab.cut_batch`` task); None where they look for batches
        themselves (the embedded workers).
    """

    def __init__(self, store, job_id: str, worker_id: str, progress: Callable[[], None],
                 notify: Callable[[str, int], None] | None = None):
        self.store = store
        self.job_id = job_id
        self.worker_id = worker_id
        self.progress = progress
        self.notify = notify

    def __call__(self, tasks: list) -> list:
        from solver.diagnose.simulated import features_from_json, simulate_task

        helpers = [w for w in self.store.live_workers(LIVE_S) if w != self.worker_id]
        size = batch_size(len(tasks), len(helpers) + 1)
        if not helpers or len(tasks) < 2 * size:
            out = []
            for task in tasks:
                out.append(simulate_task(task))
                self.progress()
            return out
        chunks = [tasks[i:i + size] for i in range(0, len(tasks), size)]
        ids = self.store.add_batches(self.job_id, [batch_payload(c) for c in chunks])
        try:
            self._announce(ids)
            results = self._collect(ids)
        finally:
            self._drop(ids)
        return [features_from_json(doc) for n in ids for doc in json.loads(results[n])]

    def _announce(self, ids: list[int]) -> None:
        if self.notify is None:
            return
        for n in ids:
            try:
                self.notify(self.job_id, n)
            except Exception:  # noqa: BLE001 - the broker is away: the unit runs the batch itself
                log_event(log, "batch.notify_failed", logging.WARNING, exc_info=True, job_id=self.job_id, batch=n)

    def _collect(self, ids: list[int]) -> dict[int, str]:
        """Run the pending (or abandoned) batches of ``ids``, then wait for the others."""
        while True:
            batch = self.store.claim_batch(self.worker_id, self.job_id)
            if batch is not None and batch.id in ids:
                run_batch(self.store, batch, self.progress)
                continue
            if batch is not None:  # a batch of an earlier, interrupted round: not ours to finish
                self.store.drop_batches(self.job_id, [batch.id])
                continue
            results = self.store.batch_results(self.job_id, ids)
            if len(results) == len(ids):
                return results
            self.progress()
            time.sleep(WAIT_S)

    def _drop(self, ids: list[int]) -> None:
        try:
            self.store.drop_batches(self.job_id, ids)
        except TRANSIENT_ERRORS:  # they go with the job at its end
            log_event(log, "batch.drop_failed", logging.WARNING, exc_info=True, job_id=self.job_id)


@lru_cache(maxsize=1)
def _celery(settings):
    from .celery_app import make_celery

    return make_celery(settings)


def diagnosis_mapper(progress, settings) -> tuple[CutBatches | None, Callable]:
    """The cut-batch mapper of the diagnosis unit that ``progress`` (its
    :class:`~worker.execute.Reporter`) reports for, and the progress callback to give the solver
    (it remembers the last fraction, which the mapper reports again while it waits); ``(None,
    progress)`` when the fan-out is off or the diagnosis does not run as a job unit."""
    from .execute import Reporter

    if not settings.diagnosis_fanout or not isinstance(progress, Reporter):
        return None, progress
    last = [0.0]

    def tracked(fraction: float) -> None:
        last[0] = fraction
        progress(fraction)

    notify = None
    if settings.broker_url:
        from .celery_app import QUEUE, TASK_CUT_BATCH

        app = _celery(settings)

        def notify(job_id: str, batch_id: int) -> None:
            app.send_task(TASK_CUT_BATCH, args=[job_id, int(batch_id)], queue=QUEUE)

    unit = progress.unit
    return CutBatches(progress.store, unit.job_id, unit.claimed_by, lambda: progress(last[0]), notify), tracked
