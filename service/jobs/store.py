"""The job store: one table of jobs, shared by the server process and its workers.

``BaseJobStore`` is the interface; ``JobStore`` keeps them in a SQLite file in WAL mode (one machine), and
``service.jobs.store_postgres.PostgresJobStore`` in PostgreSQL (servers on several machines), with the same
semantics. ``service.jobs.stores.open_store(NEMF_DATABASE)`` opens the one a setting names.

Every method takes a connection of its own (SQLite: a short-lived one; PostgreSQL: one of the couple it
keeps), so one store object is safe in any thread and each worker process makes its own. Job states are ``service.jobs.status.JobStatus``:
``queued -> running -> succeeded | failed | cancelled`` (``queued -> cancelled`` directly when a queued
job is cancelled).

Restart policy: on SQLite, a job found ``running`` when the server starts was held by a process that no
longer exists; it is marked failed ("server restarted while running"), not re-run, because a job that
crashed its process could crash the next one. Queued jobs survive restarts and run. A job the server
itself interrupted while draining (``requeue_running``) goes back to the queue. On PostgreSQL a starting
server fails no running job (others' workers may hold them): the workers heartbeat their jobs and a job
without a heartbeat for ``NEMF_WORKER_LOST_AFTER_S`` is failed ("worker lost"), by the same rule
(``service.jobs.queue_procrastinate``).

Storage failures (a read-only file, a full disk, a corrupt or locked database) raise
``StoreUnavailableError`` from every method, which the service answers with 503. ``check_writable``
writes one tiny row, the readiness probe's test that the store takes writes at all.
"""

from __future__ import annotations

import json
import sqlite3
import time
import uuid
from abc import ABC, abstractmethod
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

from service.jobs.status import FINAL, UNFINISHED, JobStatus, sql_list

QUEUED, RUNNING = JobStatus.QUEUED.value, JobStatus.RUNNING.value

SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY,
    kind TEXT NOT NULL,
    spec TEXT NOT NULL,
    status TEXT NOT NULL,
    idempotency_key TEXT UNIQUE,
    body_hash TEXT,
    created_at REAL NOT NULL,
    started_at REAL,
    finished_at REAL,
    iteration INTEGER,
    total INTEGER,
    loss REAL,
    result TEXT,
    error TEXT,
    cancel_requested INTEGER NOT NULL DEFAULT 0,
    worker_pid INTEGER
);
CREATE INDEX IF NOT EXISTS jobs_status ON jobs (status, created_at);
CREATE TABLE IF NOT EXISTS probe (id INTEGER PRIMARY KEY CHECK (id = 1), at REAL NOT NULL);
"""
DEFAULT_STORE_RETRY_S = 30.0
"""How long a worker retries writing a job's outcome while the store takes no write (``NEMF_STORE_RETRY_S``)
before it fails the job and moves on: longer than a brief fault (a full disk being cleaned, a database
made read-only for a backup), short enough that a result that can never fit does not hold the worker."""


class QueueFullError(Exception):
    """The queue holds ``limit`` jobs already."""

    def __init__(self, limit: int):
        super().__init__(f"the queue is full ({limit} jobs waiting)")
        self.limit = limit


class IdempotencyConflictError(Exception):
    """An Idempotency-Key was reused with a different request body."""


class StoreUnavailableError(Exception):
    """The database cannot be read or written (read-only, disk full, locked, corrupt); worth a retry later."""


@dataclass(frozen=True)
class Job:
    """One row of the store; ``spec``, ``result`` and ``error`` are decoded JSON (or None)."""

    id: str
    kind: str
    spec: dict
    status: str
    created_at: float
    started_at: float | None
    finished_at: float | None
    iteration: int | None
    total: int | None
    loss: float | None
    result: dict | None
    error: dict | None
    cancel_requested: bool
    worker_pid: int | None

    @classmethod
    def from_row(cls, row) -> Job:
        """From a row read by column name (a ``sqlite3.Row``, a psycopg ``dict_row``)."""

        def decoded(text):
            return None if text is None else json.loads(text)

        return cls(
            row["id"], row["kind"], json.loads(row["spec"]), row["status"], row["created_at"], row["started_at"],
            row["finished_at"], row["iteration"], row["total"], row["loss"], decoded(row["result"]),
            decoded(row["error"]), bool(row["cancel_requested"]), row["worker_pid"],
        )  # fmt: skip


class JobTimes(NamedTuple):
    """A job's status and times (``JobStore.changed_since``)."""

    id: str
    kind: str
    status: str
    created_at: float
    started_at: float | None
    finished_at: float | None


class BaseJobStore(ABC):
    """What every job store does; ``JobStore`` (SQLite) documents each method. Each one opens its own
    connection (or takes one from a pool), so a store object is safe in any thread, and each raises
    StoreUnavailableError when the storage fails."""

    @abstractmethod
    def create(
        self,
        kind: str,
        spec: dict,
        queue_limit: int,
        idempotency_key: str | None = None,
        body_hash: str | None = None,
    ) -> tuple[Job, bool]: ...

    @abstractmethod
    def claim(self, worker_pid: int) -> Job | None: ...

    @abstractmethod
    def claim_like(
        self, worker_pid: int, job: Job, limit: int, key: Callable[[dict], object], scan: int = 256
    ) -> list[Job]: ...

    @abstractmethod
    def update_progress(self, job_id: str, iteration: int, total: int, loss: float) -> None: ...

    def succeed(self, job_id: str, result: dict) -> None:
        self._finish(job_id, JobStatus.SUCCEEDED, result=result)

    def fail(self, job_id: str, error: dict) -> None:
        self._finish(job_id, JobStatus.FAILED, error=error)

    def mark_cancelled(self, job_id: str) -> None:
        self._finish(job_id, JobStatus.CANCELLED)

    @abstractmethod
    def _finish(
        self, job_id: str, status: JobStatus, result: dict | None = None, error: dict | None = None
    ) -> None: ...

    @abstractmethod
    def request_cancel(self, job_id: str) -> Job | None: ...

    @abstractmethod
    def cancel_requested(self, job_id: str) -> bool: ...

    @abstractmethod
    def get(self, job_id: str) -> Job | None: ...

    @abstractmethod
    def recent(self, limit: int = 50) -> list[Job]: ...

    @abstractmethod
    def count(self, status: JobStatus | str) -> int: ...

    @abstractmethod
    def changed_since(self, since: float) -> list[JobTimes]: ...

    @abstractmethod
    def fail_running(self, reason: str, worker_pid: int | None = None) -> int: ...

    @abstractmethod
    def requeue_running(self, worker_pid: int) -> int: ...

    @abstractmethod
    def check_writable(self) -> None: ...

    @abstractmethod
    def purge_finished(self, older_than_s: float) -> int: ...


def interrupted_error(reason: str) -> str:
    """The error (JSON text) that ``fail_running`` records."""
    return json.dumps({"title": "Job interrupted", "detail": reason})


class JobStore(BaseJobStore):
    """Jobs in the SQLite file at ``path`` (created with its table on first use)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self._connect() as db:
            db.execute("PRAGMA journal_mode=WAL")
            db.executescript(SCHEMA)

    @contextmanager
    def _connect(self):
        """A connection, closed afterwards; SQLite's storage errors become StoreUnavailableError."""
        try:
            db = sqlite3.connect(self.path, timeout=30.0, isolation_level=None)
        except sqlite3.Error as exc:
            raise StoreUnavailableError(f"cannot open the job database: {exc}") from exc
        db.row_factory = sqlite3.Row
        try:
            yield db
        except (sqlite3.OperationalError, sqlite3.InternalError) as exc:
            raise StoreUnavailableError(f"job database error: {exc}") from exc
        except sqlite3.DatabaseError as exc:
            if type(exc) is not sqlite3.DatabaseError:  # IntegrityError, ProgrammingError: a bug, not storage
                raise
            raise StoreUnavailableError(f"job database error: {exc}") from exc
        finally:
            db.close()

    @contextmanager
    def _transaction(self):
        """A write transaction taken at once (BEGIN IMMEDIATE), so read-then-write steps are atomic."""
        with self._connect() as db:
            db.execute("BEGIN IMMEDIATE")
            try:
                yield db
                db.execute("COMMIT")
            except BaseException:
                if db.in_transaction:  # a failed COMMIT may have rolled back already
                    db.execute("ROLLBACK")
                raise

    def create(
        self,
        kind: str,
        spec: dict,
        queue_limit: int,
        idempotency_key: str | None = None,
        body_hash: str | None = None,
    ) -> tuple[Job, bool]:
        """Queue a job; returns (job, created). The same key with the same body hash returns the
        existing job (created False); with another hash it raises IdempotencyConflictError."""
        with self._transaction() as db:
            if idempotency_key is not None:
                row = db.execute(
                    "SELECT * FROM jobs WHERE idempotency_key = ?", (idempotency_key,)
                ).fetchone()
                if row is not None:
                    if row["body_hash"] != body_hash:
                        raise IdempotencyConflictError(
                            f"Idempotency-Key {idempotency_key!r} was used with another request"
                        )
                    return Job.from_row(row), False
            (queued,) = db.execute("SELECT COUNT(*) FROM jobs WHERE status = ?", (QUEUED,)).fetchone()
            if queued >= queue_limit:
                raise QueueFullError(queue_limit)
            job_id = uuid.uuid4().hex
            db.execute(
                "INSERT INTO jobs (id, kind, spec, status, idempotency_key, body_hash, created_at)"
                " VALUES (?, ?, ?, ?, ?, ?, ?)",
                (job_id, kind, json.dumps(spec), QUEUED, idempotency_key, body_hash, time.time()),
            )
            return Job.from_row(db.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone()), True

    def claim(self, worker_pid: int) -> Job | None:
        """Atomically take the oldest queued job (now ``running``, held by ``worker_pid``), or None."""
        with self._transaction() as db:
            row = db.execute(
                "SELECT id FROM jobs WHERE status = ? ORDER BY created_at, rowid LIMIT 1", (QUEUED,)
            ).fetchone()
            if row is None:
                return None
            db.execute(
                "UPDATE jobs SET status = ?, started_at = ?, worker_pid = ? WHERE id = ?",
                (RUNNING, time.time(), worker_pid, row["id"]),
            )
            return Job.from_row(db.execute("SELECT * FROM jobs WHERE id = ?", (row["id"],)).fetchone())

    def claim_like(
        self, worker_pid: int, job: Job, limit: int, key: Callable[[dict], object], scan: int = 256
    ) -> list[Job]:
        """Atomically take up to ``limit`` more queued jobs of ``job``'s kind whose ``key(spec)`` equals
        ``job``'s (oldest first, among the ``scan`` oldest queued of that kind), to run in one batch."""
        want = key(job.spec)
        if limit < 1 or want is None:
            return []
        with self._transaction() as db:
            rows = db.execute(
                "SELECT id, spec FROM jobs WHERE status = ? AND kind = ? ORDER BY created_at, rowid LIMIT ?",
                (QUEUED, job.kind, scan),
            ).fetchall()
            ids = [r["id"] for r in rows if key(json.loads(r["spec"])) == want][:limit]
            now = job.started_at or time.time()  # they start with the job they join
            for job_id in ids:
                db.execute(
                    "UPDATE jobs SET status = ?, started_at = ?, worker_pid = ? WHERE id = ?",
                    (RUNNING, now, worker_pid, job_id),
                )
            return [Job.from_row(db.execute("SELECT * FROM jobs WHERE id = ?", (i,)).fetchone()) for i in ids]

    def update_progress(self, job_id: str, iteration: int, total: int, loss: float) -> None:
        with self._connect() as db:
            db.execute(
                "UPDATE jobs SET iteration = ?, total = ?, loss = ? WHERE id = ? AND status = ?",
                (iteration, total, loss, job_id, RUNNING),
            )

    def _finish(
        self, job_id: str, status: JobStatus, result: dict | None = None, error: dict | None = None
    ) -> None:
        """Record a final status; raises ValueError for a result holding NaN or Infinity (not JSON)."""
        result_text = None if result is None else json.dumps(result, allow_nan=False)
        error_text = None if error is None else json.dumps(error)
        with self._connect() as db:
            db.execute(
                "UPDATE jobs SET status = ?, result = ?, error = ?, finished_at = ?"
                f" WHERE id = ? AND status IN {sql_list(UNFINISHED)}",
                (status.value, result_text, error_text, time.time(), job_id),
            )

    def request_cancel(self, job_id: str) -> Job | None:
        """Cancel a job: a queued one becomes ``cancelled`` at once, a running one gets the flag its
        worker polls. Finished jobs are left as they are. None if the id is unknown."""
        with self._transaction() as db:
            db.execute(
                "UPDATE jobs SET status = ?, finished_at = ? WHERE id = ? AND status = ?",
                (JobStatus.CANCELLED.value, time.time(), job_id, QUEUED),
            )
            db.execute("UPDATE jobs SET cancel_requested = 1 WHERE id = ? AND status = ?", (job_id, RUNNING))
            row = db.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone()
        return None if row is None else Job.from_row(row)

    def cancel_requested(self, job_id: str) -> bool:
        with self._connect() as db:
            row = db.execute("SELECT cancel_requested FROM jobs WHERE id = ?", (job_id,)).fetchone()
        return bool(row and row[0])

    def get(self, job_id: str) -> Job | None:
        with self._connect() as db:
            row = db.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone()
        return None if row is None else Job.from_row(row)

    def recent(self, limit: int = 50) -> list[Job]:
        """The newest jobs first (results included)."""
        with self._connect() as db:
            rows = db.execute(
                "SELECT * FROM jobs ORDER BY created_at DESC, rowid DESC LIMIT ?", (limit,)
            ).fetchall()
        return [Job.from_row(r) for r in rows]

    def count(self, status: JobStatus | str) -> int:
        """How many jobs have ``status`` (``queued``: the queue depth)."""
        with self._connect() as db:
            (n,) = db.execute("SELECT COUNT(*) FROM jobs WHERE status = ?", (str(status),)).fetchone()
        return n

    def changed_since(self, since: float) -> list[JobTimes]:
        """Jobs created, started or finished at or after ``since`` (a ``time.time()`` value), oldest first:
        their status and times only, without specs or results."""
        with self._connect() as db:
            rows = db.execute(
                "SELECT id, kind, status, created_at, started_at, finished_at FROM jobs"
                " WHERE created_at >= ?1 OR started_at >= ?1 OR finished_at >= ?1 ORDER BY created_at, rowid",
                (since,),
            ).fetchall()
        return [JobTimes(*r) for r in rows]

    def fail_running(self, reason: str, worker_pid: int | None = None) -> int:
        """Fail the running jobs (all of them, or those held by ``worker_pid``); returns how many."""
        error = interrupted_error(reason)
        where, args = "status = ?", (RUNNING,)
        if worker_pid is not None:
            where, args = "status = ? AND worker_pid = ?", (RUNNING, worker_pid)
        with self._connect() as db:
            sql = f"UPDATE jobs SET status = ?, error = ?, finished_at = ? WHERE {where}"
            cur = db.execute(sql, (JobStatus.FAILED.value, error, time.time(), *args))
            return cur.rowcount

    def requeue_running(self, worker_pid: int) -> int:
        """Put the jobs held by ``worker_pid`` back in the queue (progress cleared) after the server
        interrupted them; those with a pending cancel request become ``cancelled``. Returns how many."""
        with self._transaction() as db:
            now = time.time()
            cur = db.execute(
                "UPDATE jobs SET status = ?, finished_at = ?"
                " WHERE status = ? AND worker_pid = ? AND cancel_requested = 1",
                (JobStatus.CANCELLED.value, now, RUNNING, worker_pid),
            )
            cancelled = cur.rowcount
            cur = db.execute(
                "UPDATE jobs SET status = ?, started_at = NULL, worker_pid = NULL, iteration = NULL,"
                " total = NULL, loss = NULL WHERE status = ? AND worker_pid = ?",
                (QUEUED, RUNNING, worker_pid),
            )
            return cancelled + cur.rowcount

    def check_writable(self) -> None:
        """Write one tiny row (the ``probe`` table's only one): raises StoreUnavailableError while the store
        takes no write (read-only, disk full, locked)."""
        with self._connect() as db:
            db.execute("INSERT OR REPLACE INTO probe (id, at) VALUES (1, ?)", (time.time(),))

    def purge_finished(self, older_than_s: float) -> int:
        """Delete finished jobs (with their results) that finished more than ``older_than_s`` ago."""
        with self._connect() as db:
            cur = db.execute(
                f"DELETE FROM jobs WHERE status IN {sql_list(FINAL)} AND finished_at < ?",
                (time.time() - older_than_s,),
            )
            return cur.rowcount
