"""The durable job store of the embedded mode: one SQLite file shared by the API and its workers.

(The distributed mode keeps the same model in Redis: :mod:`worker.redis_store`;
:func:`open_store` picks the store named by the settings.)

One job model for all kinds: a job (id, owner, kind, request, state, progress, result, error,
timestamps) is made of one or more *units* (chunks of work). A worker claims a unit with a lease,
renews the lease with heartbeats while it runs, and writes its result only while it still holds
the claim (``claimed_by`` acts as a fencing token), so a unit taken over after its worker died
is completed exactly once. When the last unit of a job succeeds, its worker merges the unit
results into the job result.

SQLite runs in WAL mode with a busy timeout; every write is one short ``BEGIN IMMEDIATE``
transaction, so several processes on one machine share the file safely.
"""

from __future__ import annotations

import hashlib
import json
import os
import secrets
import sqlite3
import threading
import time
import uuid
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

STATES = ("queued", "running", "succeeded", "failed", "cancelled")
TERMINAL = frozenset({"succeeded", "failed", "cancelled"})

_SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY,
    owner TEXT NOT NULL,
    kind TEXT NOT NULL,
    state TEXT NOT NULL,
    progress REAL NOT NULL DEFAULT 0,
    request TEXT NOT NULL,
    result TEXT,
    error TEXT,
    idempotency_key TEXT,
    request_hash TEXT NOT NULL,
    units_total INTEGER NOT NULL,
    units_done INTEGER NOT NULL DEFAULT 0,
    created_at REAL NOT NULL,
    started_at REAL,
    finished_at REAL,
    updated_at REAL NOT NULL,
    request_id TEXT
);
CREATE UNIQUE INDEX IF NOT EXISTS jobs_idem ON jobs(owner, idempotency_key)
    WHERE idempotency_key IS NOT NULL;
CREATE INDEX IF NOT EXISTS jobs_owner ON jobs(owner, created_at);
CREATE TABLE IF NOT EXISTS units (
    job_id TEXT NOT NULL REFERENCES jobs(id) ON DELETE CASCADE,
    idx INTEGER NOT NULL,
    state TEXT NOT NULL,
    progress REAL NOT NULL DEFAULT 0,
    payload TEXT NOT NULL,
    result TEXT,
    claimed_by TEXT,
    lease_until REAL,
    attempts INTEGER NOT NULL DEFAULT 0,
    created_at REAL NOT NULL,
    started_at REAL,
    finished_at REAL,
    PRIMARY KEY (job_id, idx)
);
CREATE INDEX IF NOT EXISTS units_state ON units(state, created_at);
CREATE TABLE IF NOT EXISTS batches (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    job_id TEXT NOT NULL REFERENCES jobs(id) ON DELETE CASCADE,
    state TEXT NOT NULL,
    payload TEXT NOT NULL,
    result TEXT,
    claimed_by TEXT,
    lease_until REAL,
    attempts INTEGER NOT NULL DEFAULT 0,
    created_at REAL NOT NULL
);
CREATE INDEX IF NOT EXISTS batches_job ON batches(job_id, state);
CREATE TABLE IF NOT EXISTS blobs (
    sha256 TEXT PRIMARY KEY,
    data BLOB NOT NULL,
    created_at REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS campaigns (
    id TEXT PRIMARY KEY,
    owner TEXT NOT NULL,
    sha256 TEXT NOT NULL,
    created_at REAL NOT NULL,
    meta TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS campaigns_owner ON campaigns(owner, created_at);
CREATE INDEX IF NOT EXISTS campaigns_sha256 ON campaigns(sha256);
CREATE TABLE IF NOT EXISTS expired_jobs (
    id TEXT PRIMARY KEY,
    owner TEXT NOT NULL,
    expired_at REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS workers (
    id TEXT PRIMARY KEY,
    last_seen REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS api_keys (
    id TEXT PRIMARY KEY,
    name TEXT NOT NULL,
    hash TEXT NOT NULL UNIQUE,
    created_at REAL NOT NULL,
    revoked_at REAL
);
"""


class IdempotencyConflict(Exception):
    """An Idempotency-Key was reused with a different request body."""

    def __init__(self, job_id: str):
        self.job_id = job_id
        super().__init__(f"idempotency key already used for job {job_id} with another body")


@dataclass(frozen=True)
class Job:
    """A job as stored. Times are UNIX seconds; ``request``/``result``/``error`` are JSON text."""

    id: str
    owner: str
    kind: str
    state: str
    progress: float
    request: str
    result: str | None
    error: str | None
    idempotency_key: str | None
    request_hash: str
    units_total: int
    units_done: int
    created_at: float
    started_at: float | None
    finished_at: float | None
    updated_at: float
    request_id: str | None = None

    @property
    def terminal(self) -> bool:
        return self.state in TERMINAL


@dataclass(frozen=True)
class Unit:
    """One chunk of a job, as claimed by a worker."""

    job_id: str
    idx: int
    kind: str
    payload: str
    attempts: int
    claimed_by: str


@dataclass(frozen=True)
class Batch:
    """A batch of work a running unit hands out to idle workers (a diagnosis's cut simulations),
    as claimed by a worker."""

    job_id: str
    id: int
    payload: str
    claimed_by: str


@dataclass(frozen=True)
class ApiKey:
    id: str
    name: str
    created_at: float
    revoked_at: float | None


def request_hash(kind: str, body: Any) -> str:
    """A stable digest of a request, for Idempotency-Key checks."""
    text = json.dumps({"kind": kind, "body": body}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def hash_key(key: str) -> str:
    return hashlib.sha256(key.encode()).hexdigest()


class Store:
    """The job store in the SQLite file ``path`` (created with its folder on first use).

    Parameters
    ----------
    path : Path
        The SQLite file.
    lease_s : float
        How long a claim lasts without a heartbeat [s].
    """

    def __init__(self, path: Path | str, lease_s: float = 10.0):
        self.path = Path(path)
        self.lease_s = float(lease_s)
        self._local = threading.local()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # executescript manages its own transaction
        self._conn().executescript(_SCHEMA)
        columns = {r[1] for r in self._conn().execute("PRAGMA table_info(jobs)")}
        if "request_id" not in columns:  # a store written by an earlier version
            self._conn().execute("ALTER TABLE jobs ADD COLUMN request_id TEXT")

    # ------------------------------------------------------------------ connections
    def _conn(self) -> sqlite3.Connection:
        # One connection per thread and per process: a forked child must not reuse its parent's.
        conn = getattr(self._local, "conn", None)
        if conn is None or self._local.pid != os.getpid():
            conn = sqlite3.connect(self.path, timeout=30.0, isolation_level=None, check_same_thread=False)
            conn.row_factory = sqlite3.Row
            conn.execute("PRAGMA journal_mode=WAL")
            conn.execute("PRAGMA synchronous=NORMAL")
            conn.execute("PRAGMA foreign_keys=ON")
            conn.execute("PRAGMA busy_timeout=30000")
            self._local.conn = conn
            self._local.pid = os.getpid()
        return conn

    @contextmanager
    def _tx(self) -> Iterator[sqlite3.Connection]:
        db = self._conn()
        db.execute("BEGIN IMMEDIATE")
        try:
            yield db
        except BaseException:
            db.execute("ROLLBACK")
            raise
        db.execute("COMMIT")

    def close(self) -> None:
        conn = getattr(self._local, "conn", None)
        if conn is not None and self._local.pid == os.getpid():
            conn.close()
        self._local.conn = None

    # ------------------------------------------------------------------ jobs
    def create_job(
        self,
        owner: str,
        kind: str,
        request: str,
        payloads: list[str],
        req_hash: str,
        idempotency_key: str | None = None,
        request_id: str | None = None,
    ) -> tuple[Job, bool]:
        """Insert a queued job with one unit per payload (``request_id``: the HTTP request that
        submitted it, carried into the workers' log lines).

        Returns
        -------
        (Job, bool)
            The job and whether it was created now (False: an earlier submit with the same
            Idempotency-Key and body).

        Raises
        ------
        IdempotencyConflict
            The key was used before with another body.
        """
        now = time.time()
        with self._tx() as db:
            if idempotency_key is not None:
                row = db.execute(
                    "SELECT * FROM jobs WHERE owner=? AND idempotency_key=?", (owner, idempotency_key)
                ).fetchone()
                if row is not None:
                    if row["request_hash"] != req_hash:
                        raise IdempotencyConflict(row["id"])
                    return _job(row), False
            job_id = uuid.uuid4().hex
            db.execute(
                "INSERT INTO jobs (id, owner, kind, state, request, idempotency_key, request_hash,"
                " units_total, created_at, updated_at, request_id) VALUES (?,?,?,?,?,?,?,?,?,?,?)",
                (job_id, owner, kind, "queued", request, idempotency_key, req_hash, len(payloads), now, now,
                 request_id),
            )
            db.executemany(
                "INSERT INTO units (job_id, idx, state, payload, created_at) VALUES (?,?,?,?,?)",
                [(job_id, i, "queued", p, now) for i, p in enumerate(payloads)],
            )
            row = db.execute("SELECT * FROM jobs WHERE id=?", (job_id,)).fetchone()
        return _job(row), True

    def idempotent_job(self, owner: str, idempotency_key: str) -> Job | None:
        """The job ``owner`` submitted with ``idempotency_key``, if any."""
        row = self._conn().execute(
            "SELECT * FROM jobs WHERE owner=? AND idempotency_key=?", (owner, idempotency_key)
        ).fetchone()
        return None if row is None else _job(row)

    def get_job(self, job_id: str, owner: str | None = None) -> Job | None:
        """The job ``job_id`` (None if absent, or owned by someone else when ``owner`` is given)."""
        row = self._conn().execute("SELECT * FROM jobs WHERE id=?", (job_id,)).fetchone()
        if row is None or (owner is not None and row["owner"] != owner):
            return None
        return _job(row)

    def list_jobs(self, owner: str, limit: int, offset: int) -> tuple[list[Job], int]:
        """The owner's jobs, newest first, and how many there are in all."""
        db = self._conn()
        rows = db.execute(
            "SELECT * FROM jobs WHERE owner=? ORDER BY created_at DESC, id LIMIT ? OFFSET ?",
            (owner, limit, offset),
        ).fetchall()
        total = db.execute("SELECT COUNT(*) FROM jobs WHERE owner=?", (owner,)).fetchone()[0]
        return [_job(r) for r in rows], int(total)

    def active_jobs(self, owner: str) -> int:
        """How many jobs of ``owner`` are queued or running."""
        return int(self._conn().execute(
            "SELECT COUNT(*) FROM jobs WHERE owner=? AND state IN ('queued','running')", (owner,)).fetchone()[0])

    def unfinished_jobs(self) -> list[str]:
        """Ids of the queued and running jobs (all owners)."""
        rows = self._conn().execute("SELECT id FROM jobs WHERE state IN ('queued','running') ORDER BY id").fetchall()
        return [r[0] for r in rows]

    def cancel_job(self, job_id: str) -> Job | None:
        """Cancel a queued or running job; its workers see the state at their next progress call."""
        now = time.time()
        with self._tx() as db:
            db.execute(
                "UPDATE jobs SET state='cancelled', finished_at=?, updated_at=? WHERE id=? "
                "AND state IN ('queued','running')",
                (now, now, job_id),
            )
            db.execute(
                "UPDATE units SET state='cancelled', finished_at=? WHERE job_id=? "
                "AND state IN ('queued','running')",
                (now, job_id),
            )
            db.execute("DELETE FROM batches WHERE job_id=? AND (SELECT state FROM jobs WHERE id=?) "
                       "NOT IN ('queued','running')", (job_id, job_id))
            row = db.execute("SELECT * FROM jobs WHERE id=?", (job_id,)).fetchone()
        return None if row is None else _job(row)

    def delete_job(self, job_id: str) -> None:
        with self._tx() as db:
            db.execute("DELETE FROM jobs WHERE id=?", (job_id,))

    def job_state(self, job_id: str) -> str | None:
        row = self._conn().execute("SELECT state FROM jobs WHERE id=?", (job_id,)).fetchone()
        return None if row is None else row[0]

    def unit_rows(self, job_id: str) -> list[dict]:
        """The units of a job (for tests and diagnostics)."""
        rows = self._conn().execute(
            "SELECT job_id, idx, state, progress, claimed_by, attempts, started_at, finished_at "
            "FROM units WHERE job_id=? ORDER BY idx",
            (job_id,),
        ).fetchall()
        return [dict(r) for r in rows]

    # ------------------------------------------------------------------ units (worker side)
    def claim(self, worker_id: str, job_id: str | None = None, idx: int | None = None) -> Unit | None:
        """Claim a unit: ``(job_id, idx)`` if given, else the oldest claimable one.

        A unit is claimable when it is queued, or running under a lease that has expired (its
        worker died). Returns None when there is nothing to claim.
        """
        now = time.time()
        cond = "(u.state='queued' OR (u.state='running' AND u.lease_until < ?)) AND j.state IN ('queued','running')"
        with self._tx() as db:
            if job_id is None:
                row = db.execute(
                    f"SELECT u.job_id, u.idx FROM units u JOIN jobs j ON j.id=u.job_id WHERE {cond} "
                    "ORDER BY (j.kind='ping') DESC, u.created_at, u.idx LIMIT 1",
                    (now,),
                ).fetchone()
            else:
                row = db.execute(
                    f"SELECT u.job_id, u.idx FROM units u JOIN jobs j ON j.id=u.job_id WHERE {cond} "
                    "AND u.job_id=? AND u.idx=?",
                    (now, job_id, idx),
                ).fetchone()
            if row is None:
                return None
            jid, i = row["job_id"], row["idx"]
            db.execute(
                "UPDATE units SET state='running', claimed_by=?, lease_until=?, attempts=attempts+1, "
                "started_at=COALESCE(started_at, ?), progress=0 WHERE job_id=? AND idx=?",
                (worker_id, now + self.lease_s, now, jid, i),
            )
            db.execute(
                "UPDATE jobs SET state='running', started_at=COALESCE(started_at, ?), updated_at=? "
                "WHERE id=? AND state='queued'",
                (now, now, jid),
            )
            u = db.execute(
                "SELECT u.*, j.kind FROM units u JOIN jobs j ON j.id=u.job_id WHERE u.job_id=? AND u.idx=?",
                (jid, i),
            ).fetchone()
        return Unit(u["job_id"], u["idx"], u["kind"], u["payload"], u["attempts"], worker_id)

    def unit_status(self, job_id: str, idx: int) -> tuple[str, float | None] | None:
        """(state, lease_until) of a unit, None if the job is gone."""
        row = self._conn().execute(
            "SELECT state, lease_until FROM units WHERE job_id=? AND idx=?", (job_id, idx)
        ).fetchone()
        return None if row is None else (row[0], row[1])

    def heartbeat(self, unit: Unit, progress: float | None = None) -> bool:
        """Renew the lease of ``unit`` (and store its progress); False if the claim is lost or the
        job was cancelled, in which case the worker must stop."""
        now = time.time()
        with self._tx() as db:
            if progress is None:
                cur = db.execute(
                    "UPDATE units SET lease_until=? WHERE job_id=? AND idx=? AND claimed_by=? AND state='running'",
                    (now + self.lease_s, unit.job_id, unit.idx, unit.claimed_by),
                )
            else:
                cur = db.execute(
                    "UPDATE units SET lease_until=?, progress=? WHERE job_id=? AND idx=? AND claimed_by=? "
                    "AND state='running'",
                    (now + self.lease_s, progress, unit.job_id, unit.idx, unit.claimed_by),
                )
            if cur.rowcount == 0:
                return False
            if progress is not None:
                db.execute(
                    "UPDATE jobs SET progress=(SELECT AVG(CASE WHEN state='succeeded' THEN 1.0 ELSE progress END) "
                    "FROM units WHERE job_id=?), updated_at=? WHERE id=? AND state='running'",
                    (unit.job_id, now, unit.job_id),
                )
        return True

    def finish_unit(self, unit: Unit, result: str) -> list[str] | None:
        """Store the result of ``unit``.

        Returns
        -------
        list of str or None
            The results of every unit of the job, in order, when this was the last unit to
            finish (the caller merges them and calls :meth:`complete_job`); otherwise None. Also
            None when the claim was lost (another worker owns the unit now) or the job was cancelled.
        """
        now = time.time()
        with self._tx() as db:
            cur = db.execute(
                "UPDATE units SET state='succeeded', result=?, progress=1, finished_at=?, lease_until=NULL "
                "WHERE job_id=? AND idx=? AND claimed_by=? AND state='running'",
                (result, now, unit.job_id, unit.idx, unit.claimed_by),
            )
            if cur.rowcount == 0:
                return None
            db.execute(
                "UPDATE jobs SET units_done=units_done+1, updated_at=?, progress=(SELECT AVG(CASE WHEN "
                "state='succeeded' THEN 1.0 ELSE progress END) FROM units WHERE job_id=?) WHERE id=?",
                (now, unit.job_id, unit.job_id),
            )
            row = db.execute("SELECT state, units_done, units_total FROM jobs WHERE id=?", (unit.job_id,)).fetchone()
            if row["state"] != "running" or row["units_done"] < row["units_total"]:
                return None
            rows = db.execute(
                "SELECT result FROM units WHERE job_id=? ORDER BY idx", (unit.job_id,)
            ).fetchall()
            # mark the merge as taken, so that no other finisher merges again
            db.execute("UPDATE jobs SET progress=1 WHERE id=?", (unit.job_id,))
        return [r[0] for r in rows]

    def complete_job(self, job_id: str, result: str) -> bool:
        """Mark the job succeeded with its merged result (unless it was cancelled meanwhile)."""
        now = time.time()
        with self._tx() as db:
            cur = db.execute(
                "UPDATE jobs SET state='succeeded', result=?, progress=1, finished_at=?, updated_at=? "
                "WHERE id=? AND state='running'",
                (result, now, now, job_id),
            )
            # unit results are merged into the job result: keep the store small
            db.execute("UPDATE units SET result=NULL WHERE job_id=?", (job_id,))
            if cur.rowcount == 1:
                db.execute("DELETE FROM batches WHERE job_id=?", (job_id,))
        return cur.rowcount == 1

    def fail_job(self, unit: Unit | None, job_id: str, error: str) -> bool:
        """Mark the job failed with ``error`` (problem details JSON); its other units stop."""
        now = time.time()
        with self._tx() as db:
            if unit is not None:
                cur = db.execute(
                    "UPDATE units SET state='failed', finished_at=?, lease_until=NULL "
                    "WHERE job_id=? AND idx=? AND claimed_by=? AND state='running'",
                    (now, unit.job_id, unit.idx, unit.claimed_by),
                )
                if cur.rowcount == 0:
                    return False
            db.execute(
                "UPDATE units SET state='cancelled', finished_at=? WHERE job_id=? AND state IN ('queued','running')",
                (now, job_id),
            )
            cur = db.execute(
                "UPDATE jobs SET state='failed', error=?, finished_at=?, updated_at=? "
                "WHERE id=? AND state IN ('queued','running')",
                (error, now, now, job_id),
            )
            if cur.rowcount == 1:
                db.execute("DELETE FROM batches WHERE job_id=?", (job_id,))
        return cur.rowcount == 1

    # ------------------------------------------------------------------ batches (work a unit hands out)
    def add_batches(self, job_id: str, payloads: list[str]) -> list[int]:
        """Store ``payloads`` as pending batches of job ``job_id``; returns their ids, in order.
        Any worker may claim them while the job runs; they are deleted when the job ends."""
        now = time.time()
        with self._tx() as db:
            return [db.execute("INSERT INTO batches (job_id, state, payload, created_at) VALUES (?,?,?,?)",
                               (job_id, "pending", p, now)).lastrowid for p in payloads]

    def claim_batch(self, worker_id: str, job_id: str | None = None, batch_id: int | None = None) -> Batch | None:
        """Claim a batch of a running job: ``batch_id`` if given, else the oldest claimable one
        (of ``job_id`` if given). A batch is claimable when pending, or claimed under a lease that
        has expired (its worker died or stalled). None when there is nothing to claim."""
        now = time.time()
        cond = ("(b.state='pending' OR (b.state='running' AND b.lease_until < ?)) AND j.state='running'")
        args: list = [now]
        if batch_id is not None:
            cond += " AND b.id=?"
            args.append(int(batch_id))
        if job_id is not None:
            cond += " AND b.job_id=?"
            args.append(job_id)
        with self._tx() as db:
            row = db.execute(f"SELECT b.id, b.job_id, b.payload FROM batches b JOIN jobs j ON j.id=b.job_id "
                             f"WHERE {cond} ORDER BY b.id LIMIT 1", args).fetchone()
            if row is None:
                return None
            db.execute("UPDATE batches SET state='running', claimed_by=?, lease_until=?, attempts=attempts+1 "
                       "WHERE id=?", (worker_id, now + self.lease_s, row["id"]))
        return Batch(row["job_id"], int(row["id"]), row["payload"], worker_id)

    def renew_batch(self, batch: Batch) -> bool:
        """Renew the lease of a claimed batch; False if it is no longer ours to run (done,
        taken over, or its job ended)."""
        with self._tx() as db:
            cur = db.execute(
                "UPDATE batches SET lease_until=? WHERE id=? AND claimed_by=? AND state='running' AND "
                "(SELECT state FROM jobs WHERE id=batches.job_id)='running'",
                (time.time() + self.lease_s, batch.id, batch.claimed_by))
        return cur.rowcount == 1

    def finish_batch(self, batch: Batch, result: str) -> bool:
        """Store the result of ``batch``, unless one is stored already: a batch run twice (after
        its lease expired) gives the same result, and the first one stored wins. True if stored."""
        with self._tx() as db:
            cur = db.execute("UPDATE batches SET state='done', result=?, lease_until=NULL WHERE id=? "
                             "AND state != 'done'", (result, batch.id))
        return cur.rowcount == 1

    def release_batch(self, batch: Batch) -> None:
        """Give a claimed batch back (its worker is stopping); the run is not counted."""
        with self._tx() as db:
            db.execute("UPDATE batches SET state='pending', claimed_by=NULL, lease_until=NULL, "
                       "attempts=MAX(attempts-1, 0) WHERE id=? AND claimed_by=? AND state='running'",
                       (batch.id, batch.claimed_by))

    def batch_results(self, job_id: str, ids: list[int]) -> dict[int, str]:
        """``id -> result`` of the batches among ``ids`` that are done."""
        rows = self._conn().execute(
            f"SELECT id, result FROM batches WHERE job_id=? AND state='done' AND id IN ({','.join('?' * len(ids))})",
            (job_id, *[int(i) for i in ids])).fetchall() if ids else []
        return {int(r[0]): r[1] for r in rows}

    def drop_batches(self, job_id: str, ids: list[int] | None = None) -> None:
        """Delete the batches ``ids`` of ``job_id`` (all of them if None)."""
        with self._tx() as db:
            if ids is None:
                db.execute("DELETE FROM batches WHERE job_id=?", (job_id,))
            else:
                db.executemany("DELETE FROM batches WHERE job_id=? AND id=?", [(job_id, int(i)) for i in ids])

    def batch_rows(self, job_id: str) -> list[dict]:
        """The batches of a job (for tests and diagnostics), oldest first."""
        rows = self._conn().execute("SELECT id, job_id, state, claimed_by, attempts FROM batches WHERE job_id=? "
                                    "ORDER BY id", (job_id,)).fetchall()
        return [dict(r) for r in rows]

    def live_workers(self, within_s: float) -> list[str]:
        """Ids of the workers that recorded themselves alive (:meth:`worker_beat`) within the
        last ``within_s`` seconds, sorted."""
        rows = self._conn().execute("SELECT id FROM workers WHERE last_seen >= ? ORDER BY id",
                                    (time.time() - within_s,)).fetchall()
        return [r[0] for r in rows]

    def release(self, unit: Unit) -> None:
        """Give a claimed unit back to the queue (the worker is shutting down); the run does not
        count as an attempt (see ``MILLSTAB_MAX_ATTEMPTS``)."""
        with self._tx() as db:
            db.execute(
                "UPDATE units SET state='queued', claimed_by=NULL, lease_until=NULL, attempts=MAX(attempts-1, 0) "
                "WHERE job_id=? AND idx=? AND claimed_by=? AND state='running'",
                (unit.job_id, unit.idx, unit.claimed_by),
            )

    def requeue_claims(self, prefix: str, keep: set[str] = frozenset()) -> int:
        """Requeue running units claimed by workers whose id starts with ``prefix`` (and is not in
        ``keep``): the embedded server calls it at start-up and when a local worker dies, so
        that interrupted jobs resume at once instead of after the lease."""
        with self._tx() as db:
            rows = db.execute(
                "SELECT job_id, idx, claimed_by FROM units WHERE state='running' AND claimed_by LIKE ?",
                (prefix + "%",),
            ).fetchall()
            n = 0
            for r in rows:
                if r["claimed_by"] in keep:
                    continue
                db.execute(
                    "UPDATE units SET state='queued', claimed_by=NULL, lease_until=NULL WHERE job_id=? AND idx=?",
                    (r["job_id"], r["idx"]),
                )
                n += 1
        return n

    def running_claims(self, prefix: str) -> set[str]:
        """Worker ids holding running units, among those starting with ``prefix``."""
        rows = self._conn().execute(
            "SELECT DISTINCT claimed_by FROM units WHERE state='running' AND claimed_by LIKE ?", (prefix + "%",)
        ).fetchall()
        return {r[0] for r in rows}

    def running_units(self, prefix: str) -> list[tuple[str, int, str]]:
        """``(job_id, idx, claimed_by)`` of the running units claimed by workers whose id starts
        with ``prefix``."""
        rows = self._conn().execute(
            "SELECT job_id, idx, claimed_by FROM units WHERE state='running' AND claimed_by LIKE ?", (prefix + "%",)
        ).fetchall()
        return [(r[0], r[1], r[2]) for r in rows]

    def queued_units(self, older_than_s: float) -> list[tuple[str, int]]:
        """``(job_id, idx)`` of the units queued for longer than ``older_than_s`` (oldest first)."""
        rows = self._conn().execute(
            "SELECT u.job_id, u.idx FROM units u JOIN jobs j ON j.id=u.job_id WHERE u.state='queued' "
            "AND u.created_at < ? AND j.state IN ('queued','running') ORDER BY u.created_at, u.idx",
            (time.time() - older_than_s,),
        ).fetchall()
        return [(r[0], r[1]) for r in rows]

    def expired_units(self) -> list[tuple[str, int]]:
        """Running units whose lease has expired (their worker is gone)."""
        rows = self._conn().execute(
            "SELECT u.job_id, u.idx FROM units u JOIN jobs j ON j.id=u.job_id WHERE u.state='running' "
            "AND u.lease_until < ? AND j.state='running'",
            (time.time(),),
        ).fetchall()
        return [(r[0], r[1]) for r in rows]

    def purge(self, older_than_s: float) -> int:
        """Delete finished jobs (and their results) that finished more than ``older_than_s`` ago.
        Each leaves a tombstone (id and owner) for as long again, so that a late reader learns
        that the job expired (:meth:`expired`) instead of never having existed."""
        now = time.time()
        cutoff = now - older_than_s
        with self._tx() as db:
            db.execute("DELETE FROM expired_jobs WHERE expired_at < ?", (cutoff,))
            db.execute(
                "INSERT OR REPLACE INTO expired_jobs (id, owner, expired_at) SELECT id, owner, ? FROM jobs "
                "WHERE state IN ('succeeded','failed','cancelled') AND finished_at < ?", (now, cutoff))
            cur = db.execute(
                "DELETE FROM jobs WHERE state IN ('succeeded','failed','cancelled') AND finished_at < ?", (cutoff,))
        return cur.rowcount

    def expired(self, job_id: str, owner: str | None = None) -> bool:
        """Whether ``job_id`` (of ``owner``, when given) was purged after its retention."""
        row = self._conn().execute("SELECT owner FROM expired_jobs WHERE id=?", (job_id,)).fetchone()
        return row is not None and (owner is None or row[0] == owner)

    # ------------------------------------------------------------------ content-addressed blobs
    def put_blob(self, data: bytes) -> str:
        """Store ``data`` once under its SHA-256 (a second put of the same bytes stores nothing);
        returns the digest (hex)."""
        digest = hashlib.sha256(data).hexdigest()
        with self._tx() as db:
            db.execute("INSERT OR IGNORE INTO blobs (sha256, data, created_at) VALUES (?,?,?)",
                       (digest, sqlite3.Binary(data), time.time()))
        return digest

    def get_blob(self, digest: str) -> bytes | None:
        """The bytes stored under ``digest``, None if absent."""
        row = self._conn().execute("SELECT data FROM blobs WHERE sha256=?", (digest,)).fetchone()
        return None if row is None else bytes(row[0])

    # ------------------------------------------------------------------ campaigns
    def put_campaign(self, meta: dict, data: bytes) -> dict:
        """Store an uploaded campaign in one transaction: its zip once under its SHA-256 (shared
        with any other campaign of the same bytes) and ``meta`` (a JSON object with ``id``,
        ``owner``, ``created_at``; ``sha256`` is set here). Either both are stored or neither.
        Returns the metadata as stored."""
        digest = hashlib.sha256(data).hexdigest()
        meta = {**meta, "sha256": digest}
        with self._tx() as db:
            db.execute("INSERT OR IGNORE INTO blobs (sha256, data, created_at) VALUES (?,?,?)",
                       (digest, sqlite3.Binary(data), time.time()))
            db.execute("INSERT INTO campaigns (id, owner, sha256, created_at, meta) VALUES (?,?,?,?,?)",
                       (meta["id"], meta["owner"], digest, float(meta["created_at"]), json.dumps(meta)))
        return meta

    def get_campaign(self, campaign_id: str, owner: str | None = None) -> dict | None:
        """The metadata of campaign ``campaign_id`` (None if absent, or owned by someone else
        when ``owner`` is given)."""
        row = self._conn().execute("SELECT owner, meta FROM campaigns WHERE id=?", (campaign_id,)).fetchone()
        if row is None or (owner is not None and row["owner"] != owner):
            return None
        return json.loads(row["meta"])

    def list_campaigns(self, owner: str) -> list[dict]:
        """The metadata of the owner's campaigns, newest first."""
        rows = self._conn().execute(
            "SELECT meta FROM campaigns WHERE owner=? ORDER BY created_at DESC, id", (owner,)).fetchall()
        return [json.loads(r[0]) for r in rows]

    def delete_campaign(self, campaign_id: str) -> bool:
        """Delete a campaign, and its zip unless another campaign holds the same bytes; False if
        there was no such campaign."""
        with self._tx() as db:
            row = db.execute("SELECT sha256 FROM campaigns WHERE id=?", (campaign_id,)).fetchone()
            if row is None:
                return False
            db.execute("DELETE FROM campaigns WHERE id=?", (campaign_id,))
            db.execute("DELETE FROM blobs WHERE sha256=? AND NOT EXISTS "
                       "(SELECT 1 FROM campaigns WHERE sha256=?)", (row[0], row[0]))
        return True

    # ------------------------------------------------------------------ monitoring
    def worker_beat(self, worker_id: str) -> None:
        """Record that worker ``worker_id`` is alive (idle or busy) now."""
        with self._tx() as db:
            db.execute("INSERT INTO workers (id, last_seen) VALUES (?, ?) "
                       "ON CONFLICT(id) DO UPDATE SET last_seen=excluded.last_seen", (worker_id, time.time()))
            # forget workers silent for a day
            db.execute("DELETE FROM workers WHERE last_seen < ?", (time.time() - 86400.0,))

    def snapshot(self) -> "Snapshot":
        """Counts and durations for the metrics, read in one pass over the store."""
        db = self._conn()
        jobs = [tuple(r) for r in db.execute(
            "SELECT kind, state, started_at, finished_at FROM jobs WHERE kind != 'ping'")]
        units = [tuple(r) for r in db.execute(
            "SELECT j.kind, u.state, u.attempts, u.started_at, u.finished_at FROM units u "
            "JOIN jobs j ON j.id=u.job_id WHERE j.kind != 'ping'")]
        workers = {r[0]: r[1] for r in db.execute("SELECT id, last_seen FROM workers")}
        return Snapshot.build(jobs, units, workers, time.time())

    # ------------------------------------------------------------------ API keys
    def create_key(self, name: str) -> tuple[ApiKey, str]:
        """A new API key; returns its record and the secret (shown once, stored hashed)."""
        # 128 random bits: two keys never share an id (an id names the owner of its jobs)
        key_id = secrets.token_hex(16)
        secret = f"msk_{key_id}_{secrets.token_urlsafe(24)}"
        now = time.time()
        with self._tx() as db:
            db.execute(
                "INSERT INTO api_keys (id, name, hash, created_at) VALUES (?,?,?,?)",
                (key_id, name, hash_key(secret), now),
            )
        return ApiKey(key_id, name, now, None), secret

    def list_keys(self) -> list[ApiKey]:
        rows = self._conn().execute("SELECT * FROM api_keys ORDER BY created_at").fetchall()
        return [ApiKey(r["id"], r["name"], r["created_at"], r["revoked_at"]) for r in rows]

    def revoke_key(self, key_id: str) -> bool:
        with self._tx() as db:
            cur = db.execute(
                "UPDATE api_keys SET revoked_at=? WHERE id=? AND revoked_at IS NULL", (time.time(), key_id)
            )
        return cur.rowcount == 1

    def owner_of_key(self, secret: str) -> str | None:
        """The owner id (``key:<id>``) of a valid, unrevoked key, else None."""
        row = self._conn().execute(
            "SELECT id FROM api_keys WHERE hash=? AND revoked_at IS NULL", (hash_key(secret),)
        ).fetchone()
        return None if row is None else f"key:{row[0]}"


@dataclass(frozen=True)
class Snapshot:
    """What :meth:`Store.snapshot` reads for the metrics.

    Attributes
    ----------
    jobs : dict
        ``(kind, state) -> count`` of the stored jobs (finished ones until their retention ends).
    queued_units, running_units : int
        Chunks waiting for a worker, and being run.
    job_durations_s : list of (kind, outcome, seconds)
        Start-to-finish time of each finished job that started.
    chunk_durations_s : list of (kind, seconds)
        Run time of each succeeded chunk (its last attempt started at ``started_at`` of its first).
    retries : dict
        ``kind -> count`` of chunk starts beyond the first (a worker died or stopped mid-chunk).
    workers : dict
        ``worker id -> time of its last heartbeat`` (UNIX seconds, the store's clock).
    now : float
        The store's clock at the snapshot.
    """

    jobs: dict
    queued_units: int
    running_units: int
    job_durations_s: list
    chunk_durations_s: list
    retries: dict
    workers: dict
    now: float

    @classmethod
    def build(cls, jobs, units, workers, now) -> "Snapshot":
        counts: dict[tuple[str, str], int] = {}
        durations = []
        for kind, state, started, finished in jobs:
            counts[(kind, state)] = counts.get((kind, state), 0) + 1
            if started is not None and finished is not None and state in TERMINAL:
                durations.append((kind, state, max(0.0, finished - started)))
        queued = running = 0
        chunks, retries = [], {}
        for kind, state, attempts, started, finished in units:
            queued += state == "queued"
            running += state == "running"
            if attempts and attempts > 1:
                retries[kind] = retries.get(kind, 0) + attempts - 1
            if state == "succeeded" and started is not None and finished is not None:
                chunks.append((kind, max(0.0, finished - started)))
        return cls(counts, queued, running, durations, chunks, retries, dict(workers), now)


def _transient_errors() -> tuple[type[BaseException], ...]:
    import redis

    return (sqlite3.OperationalError, redis.ConnectionError, redis.TimeoutError, redis.BusyLoadingError)


#: errors of an unavailable store (locked SQLite file, unreachable or loading Redis): the work is
#: retried later, the job does not fail
TRANSIENT_ERRORS = _transient_errors()


def open_store(settings) -> "Store":
    """The job store named by ``settings.resolved_store_url``: a :class:`Store` on a SQLite file
    (``sqlite:///path``) or a :class:`~worker.redis_store.RedisStore`
    (``redis://``, ``rediss://``, ``unix://``). Both have the same interface."""
    url = settings.resolved_store_url
    if url.startswith("sqlite:///"):
        return Store(Path(url.removeprefix("sqlite:///")), lease_s=settings.lease_s)
    if url.startswith(("redis://", "rediss://", "unix://")):
        from .redis_store import RedisStore

        return RedisStore(url, lease_s=settings.lease_s)
    raise ValueError(f"MILLSTAB_STORE_URL {url!r}: expected redis://host:port/db or sqlite:///path")


def _job(row: sqlite3.Row) -> Job:
    return Job(**{k: row[k] for k in row.keys()})
