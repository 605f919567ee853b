"""Local workers of the embedded mode: processes on this machine that take units from the store.

No broker: each worker claims the oldest claimable unit from the SQLite store and runs it through
:func:`worker.execute.run_unit`, the code path the Celery tasks use. A supervisor thread
in the server restarts a worker that dies and gives its unit back to the queue; at start-up it
requeues units left running by a previous server on this machine that is gone, so that jobs
interrupted by a kill resume when the server restarts.

Stopping: a worker process stops on SIGTERM (sent by :meth:`EmbeddedWorkers.stop`, or by a
service manager to the whole process group). Its running solver stops at its next progress call,
the unit goes back to the queue (so the job resumes at the next start) and the process exits 0.
No shared synchronisation object is used for this: a lock or event shared with a process that
is killed can be left held and hang the server (``multiprocessing.Event.set`` waits for sleepers
that are gone).
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import signal
import socket
import threading
import time

import logging

from .config import Settings
from .logs import configure_from, get_logger, log_event
from .store import open_store

POLL_S = 0.1
#: a worker that ran a batch of a diagnosis looks for the next one this often for a while: the
#: diagnosis hands out its rounds a few milliseconds apart [s]
BATCH_POLL_S = 0.01
#: ... for this long after its last batch [s]
BATCH_LINGER_S = 2.0
#: seconds between two "alive" records of an idle worker (for the live-workers metric)
BEAT_S = 1.0
#: a unit running this much longer than MILLSTAB_JOB_TIME_LIMIT_S (a kernel that never reports
#: progress, so its worker cannot stop it) gets its worker process killed by the supervisor [s]
HARD_LIMIT_GRACE_S = 2.0

log = get_logger("embedded")


def _prefix() -> str:
    return f"embedded:{socket.gethostname()}:"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def worker_loop(settings: Settings, worker_id: str, stop: threading.Event,
                warm: bool = True, current: dict | None = None, ready: threading.Event | None = None) -> None:
    """Claim and run units until ``stop`` is set; a unit running then goes back to the queue.
    ``current`` (threads only) maps the worker id to the job it is running; ``ready`` is set
    once the kernels are warm and the worker starts claiming."""
    from .execute import run_unit

    t0 = time.perf_counter()
    if warm:
        from .process import init_process

        init_process()
    if settings.test_kinds:
        from .testkinds import enable

        enable()
    store = open_store(settings)
    log_event(log, "worker.started", worker=worker_id, pid=os.getpid(), warmup_s=round(time.perf_counter() - t0, 3))
    if ready is not None:
        ready.set()
    last_beat = 0.0
    last_batch = -math.inf
    while not stop.is_set():
        try:
            if time.monotonic() - last_beat >= BEAT_S:
                store.worker_beat(worker_id)
                last_beat = time.monotonic()
            unit = store.claim(worker_id)
            # no unit to run: help a running diagnosis with a batch of its cut simulations
            batch = store.claim_batch(worker_id) if unit is None and settings.diagnosis_fanout else None
        except Exception:  # noqa: BLE001 - a locked or briefly unavailable store: try again
            log_event(log, "claim.failed", logging.WARNING, exc_info=True, worker=worker_id)
            time.sleep(POLL_S * 5)
            continue
        if batch is not None:
            _run_batch(store, batch, stop, worker_id)
            last_batch = time.monotonic()
            continue
        if unit is None:
            stop.wait(BATCH_POLL_S if time.monotonic() - last_batch < BATCH_LINGER_S else POLL_S)
            continue
        if current is not None:
            current[worker_id] = unit.job_id
        try:
            run_unit(store, unit, settings.job_time_limit_s, stop=stop, max_attempts=settings.max_attempts)
        except Exception:  # noqa: BLE001 - infrastructure error: the unit goes back to the queue
            log_event(log, "chunk.interrupted", logging.ERROR, exc_info=True, job_id=unit.job_id, chunk=unit.idx,
                      worker=worker_id)
            try:
                store.release(unit)
            except Exception:  # noqa: BLE001 - the store is away: the lease expires and another worker takes it
                log_event(log, "release.failed", logging.ERROR, exc_info=True, job_id=unit.job_id,
                          chunk=unit.idx, worker=worker_id)
        finally:
            if current is not None:
                current.pop(worker_id, None)
    log_event(log, "worker.stopped", worker=worker_id)
    store.close()


def _run_batch(store, batch, stop: threading.Event, worker_id: str) -> None:
    """Run a claimed batch; an infrastructure error leaves it to its lease (the job's unit runs
    it again)."""
    from .fanout import run_batch

    try:
        run_batch(store, batch, stop=stop)
    except Exception:  # noqa: BLE001 - a failed batch is run again by its job's unit, the worker goes on
        log_event(log, "batch.interrupted", logging.ERROR, exc_info=True, job_id=batch.job_id, batch=batch.id,
                  worker=worker_id)


def _process_main(settings_json: str, worker_id: str) -> None:
    stop, ready = threading.Event(), threading.Event()

    def on_term(*_):
        if not ready.is_set():
            os._exit(0)  # still warming the kernels, nothing claimed: no reason to wait
        stop.set()  # the running unit goes back to the queue at its next progress call

    # Ctrl-C reaches the whole foreground group, but only the server decides when its workers stop
    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    settings = Settings.model_validate_json(settings_json)
    configure_from(settings)
    worker_loop(settings, worker_id, stop, ready=ready)


class EmbeddedWorkers:
    """A supervised pool of local workers.

    Parameters
    ----------
    settings : Settings
        Store location, number of workers, limits.
    use_threads : bool
        Run the workers as threads of this process instead of processes (tests of the API, where a
        process per test would only add start-up time; the code path is the same).
    """

    def __init__(self, settings: Settings, use_threads: bool = False):
        self.settings = settings
        self.use_threads = use_threads
        self.server_id = f"{_prefix()}{os.getpid()}:"
        self._ctx = mp.get_context("spawn")
        self._stop = threading.Event()  # thread workers only; processes are sent SIGTERM
        self._workers: dict[int, tuple[object, str]] = {}
        self._generation = 0
        self._supervisor: threading.Thread | None = None
        self._halt = threading.Event()
        self._current: dict[str, str] = {}

    # ------------------------------------------------------------------ life cycle
    def start(self) -> None:
        store = open_store(self.settings)
        self.recover(store)
        store.close()
        for slot in range(self.settings.workers):
            self._spawn(slot)
        self._supervisor = threading.Thread(target=self._supervise, name="millstab-supervisor", daemon=True)
        self._supervisor.start()

    def recover(self, store) -> int:
        """Requeue units claimed by embedded servers of this machine that are no longer running."""
        prefix = _prefix()
        keep = set()
        for claim in store.running_claims(prefix):
            try:
                pid = int(claim[len(prefix):].split(":")[0])
            except ValueError:  # not a claim of an embedded server of this version: left to its lease
                log_event(log, "recover.unknown_claim", logging.WARNING, worker=claim)
                continue
            if pid != os.getpid() and _pid_alive(pid):
                keep.add(claim)
        return store.requeue_claims(prefix, keep)

    def _spawn(self, slot: int) -> None:
        self._generation += 1
        worker_id = f"{self.server_id}{slot}:{self._generation}"
        if self.use_threads:
            w = threading.Thread(target=worker_loop, args=(self.settings, worker_id, self._stop, False, self._current),
                                 name=f"millstab-worker-{slot}", daemon=True)
        else:
            w = self._ctx.Process(target=_process_main, args=(self.settings.model_dump_json(), worker_id),
                                  name=f"millstab-worker-{slot}", daemon=True)
        w.start()
        self._workers[slot] = (w, worker_id)

    def _supervise(self) -> None:
        running_since: dict[tuple[str, int, str], float] = {}
        while not self._halt.wait(0.5):
            try:
                if not self.use_threads:
                    self._enforce_hard_limit(running_since)
                for slot, (w, worker_id) in list(self._workers.items()):
                    if self._halt.is_set() or w.is_alive():
                        continue
                    # exit code 0: the worker was told to stop (SIGTERM, e.g. to the whole process
                    # group while the server shuts down): not restarted. Anything else is a crash.
                    if not self.use_threads and w.exitcode == 0:
                        continue
                    store = open_store(self.settings)
                    n = store.requeue_claims(worker_id)
                    store.close()
                    log_event(log, "worker.died", logging.ERROR, worker=worker_id,
                              exitcode=getattr(w, "exitcode", None), requeued_chunks=n)
                    self._spawn(slot)
            except Exception:  # noqa: BLE001 - the supervisor must outlive a busy store
                log_event(log, "supervisor.failed", logging.ERROR, exc_info=True)

    def _enforce_hard_limit(self, running_since: dict) -> None:
        """Kill a worker process whose unit runs past the time limit without stopping (its
        kernel never reports progress); its job fails with the time-limit problem."""
        import json

        from .execute import time_limit_problem

        limit = self.settings.job_time_limit_s + HARD_LIMIT_GRACE_S
        store = open_store(self.settings)
        try:
            now = time.monotonic()
            seen = set(store.running_units(self.server_id))
            for key in list(running_since):
                if key not in seen:
                    del running_since[key]
            for key in seen:
                running_since.setdefault(key, now)
            procs = {wid: w for w, wid in self._workers.values()}
            for (job_id, idx, worker_id), since in running_since.items():
                w = procs.get(worker_id)
                if w is None or not w.is_alive() or now - since < limit:
                    continue
                log_event(log, "worker.killed", logging.ERROR, worker=worker_id, job_id=job_id, chunk=idx,
                          reason="hard time limit", time_limit_s=self.settings.job_time_limit_s,
                          hard_time_limit_s=limit)
                store.fail_job(None, job_id, json.dumps(time_limit_problem(self.settings.job_time_limit_s, limit)))
                w.kill()
        finally:
            store.close()

    def begin_stop(self) -> None:
        """Tell every worker to stop (without waiting): running solvers stop at their next
        progress call and their units go back to the queue."""
        self._halt.set()
        self._stop.set()
        if self.use_threads:
            return
        for w, _ in self._workers.values():
            if w.is_alive():
                try:
                    os.kill(w.pid, signal.SIGTERM)
                except ProcessLookupError:
                    log_event(log, "worker.gone", logging.DEBUG, pid=w.pid)  # it exited meanwhile

    def stop(self, timeout: float = 3.0) -> None:
        """Stop the workers and wait for them; one still running after ``timeout`` [s] (a solver
        between two progress calls) is killed. Units that were running go back to the queue,
        so their jobs resume when the server starts again."""
        self.begin_stop()
        deadline = time.monotonic() + timeout
        for w, _ in self._workers.values():
            w.join(max(0.05, deadline - time.monotonic()))
        for w, _ in self._workers.values():
            if not self.use_threads and w.is_alive():
                w.kill()
                w.join(2)
        if self._supervisor is not None:
            self._supervisor.join(2)
        store = open_store(self.settings)
        store.requeue_claims(self.server_id)
        store.close()
        self._workers.clear()

    def busy_jobs(self) -> set[str]:
        """Ids of the jobs the workers are running now (thread workers only)."""
        return set(self._current.values())

    @property
    def worker_ids(self) -> list[str]:
        return [wid for _, wid in self._workers.values()]
