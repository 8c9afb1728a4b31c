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

Reads take what they need. ``summary`` and ``recent`` (the status, list, cancel and event routes) read a
job's status, times, progress and error without its spec or result; ``spec`` reads the spec alone;
``open_result`` reads the result's stored JSON text in pieces, undecoded (the result download sends it as it
is). The SQLite store keeps results in a table of their own (``job_results``), so that a job's row stays
small whatever its result: SQLite reads a row's columns in order, and a column behind a 50 MB value costs a
walk through its pages. Downloads built from a result (``service.jobs.exports``: binary glTF, BVH) are kept
beside it (``export``, ``put_export``), each built once, and purged with it.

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
CREATE INDEX IF NOT EXISTS jobs_created ON jobs (created_at);
CREATE TABLE IF NOT EXISTS probe (id INTEGER PRIMARY KEY CHECK (id = 1), at REAL NOT NULL);
CREATE TABLE IF NOT EXISTS job_results (
    job_id TEXT PRIMARY KEY,
    motions INTEGER,
    result TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS job_exports (
    job_id TEXT NOT NULL,
    name TEXT NOT NULL,
    data BLOB NOT NULL,
    created_at REAL NOT NULL,
    PRIMARY KEY (job_id, name)
);
"""
"""``jobs.result`` stays for databases written before ``job_results`` (moved there when a store opens:
``_move_legacy_results``); it is NULL in every row after that. ``job_results.motions``: how many motion
documents the result holds (``motion_count``), before the text so that it reads without touching it."""

_JOB_COLUMNS = (
    "j.id, j.kind, j.spec, j.status, j.created_at, j.started_at, j.finished_at, j.iteration, j.total,"
    " j.loss, r.result, j.error, j.cancel_requested, j.worker_pid"
)
_SUMMARY_COLUMNS = (
    "j.id, j.kind, j.status, j.created_at, j.started_at, j.finished_at, j.iteration, j.total, j.loss,"
    " j.error, j.cancel_requested, r.motions"
)
_WITH_RESULT = "FROM jobs j LEFT JOIN job_results r ON r.job_id = j.id"
JOB_SQL = f"SELECT {_JOB_COLUMNS} {_WITH_RESULT}"
"""A whole job (``Job.from_row``), its result included: add ``WHERE j.id = ?``."""
SUMMARY_SQL = f"SELECT {_SUMMARY_COLUMNS} {_WITH_RESULT}"
"""A job without its spec or result (``JobSummary.from_row``): add a ``WHERE`` on ``j``."""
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

        return cls(
            row["id"], row["kind"], json.loads(row["spec"]), row["status"], row["created_at"], row["started_at"],
            row["finished_at"], row["iteration"], row["total"], row["loss"], _decoded(row["result"]),
            _decoded(row["error"]), bool(row["cancel_requested"]), row["worker_pid"],
        )  # fmt: skip


def _decoded(text: str | bytes | None):
    """JSON text (or None) decoded."""
    return None if text is None else json.loads(text)


@dataclass(frozen=True)
class JobSummary:
    """A job without its spec and result: what the status, list, cancel and event routes show (the fields
    ``schemas.JobOut.of`` reads, as ``Job`` has them). ``error`` is decoded JSON (or None); ``motions`` is
    how many motion documents the result holds (None: no result yet, or one stored before the count was)."""

    id: str
    kind: str
    status: str
    created_at: float
    started_at: float | None
    finished_at: float | None
    iteration: int | None
    total: int | None
    loss: float | None
    error: dict | None
    cancel_requested: bool
    motions: int | None

    @classmethod
    def from_row(cls, row) -> JobSummary:
        """From a row read by column name holding the summary's columns (and perhaps others)."""
        return cls(
            row["id"], row["kind"], row["status"], row["created_at"], row["started_at"], row["finished_at"],
            row["iteration"], row["total"], row["loss"], _decoded(row["error"]), bool(row["cancel_requested"]),
            row["motions"],
        )  # fmt: skip


def motion_count(result: dict) -> int:
    """How many motion documents ``result`` holds: ``{"motions": [doc, ...]}`` as many as listed,
    ``{"motion": doc}`` one, anything else none."""
    if isinstance(result.get("motions"), list):
        return len(result["motions"])
    return 1 if "motion" in result else 0


class StoredResult:
    """A job's result as the store holds it: ``size`` bytes of JSON text (UTF-8), read in pieces with
    ``read(n)`` (``b""`` at the end), never decoded; close it (or use it in a ``with``) when done. This one
    holds the text in memory; the SQLite store's reads it from the file as it goes."""

    def __init__(self, data: bytes):
        self.size = len(data)
        self._data = memoryview(data)
        self._at = 0

    def read(self, n: int) -> bytes:
        """Up to ``n`` (> 0) more bytes of the text; ``b""`` once all were read."""
        piece = bytes(self._data[self._at : self._at + n])
        self._at += len(piece)
        return piece

    def close(self) -> None:
        self._data = memoryview(b"")

    def __enter__(self) -> StoredResult:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _BlobResult(StoredResult):
    """A result read from the SQLite file through an incremental blob handle, on a connection of its own
    (any thread may read it: the response's pieces are read in the request thread pool)."""

    def __init__(self, db: sqlite3.Connection, blob: sqlite3.Blob):
        self.size, self._db, self._blob = len(blob), db, blob

    def read(self, n: int) -> bytes:
        try:
            return self._blob.read(n)
        except sqlite3.Error as exc:
            raise StoreUnavailableError(f"job database error while reading a result: {exc}") from exc

    def close(self) -> None:
        try:
            self._blob.close()
        finally:
            self._db.close()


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
    def request_cancel(self, job_id: str) -> JobSummary | None: ...

    @abstractmethod
    def cancel_requested(self, job_id: str) -> bool: ...

    @abstractmethod
    def get(self, job_id: str) -> Job | None: ...

    @abstractmethod
    def summary(self, job_id: str) -> JobSummary | None: ...

    @abstractmethod
    def spec(self, job_id: str) -> dict | None: ...

    @abstractmethod
    def open_result(self, job_id: str) -> StoredResult | None: ...

    @abstractmethod
    def export(self, job_id: str, name: str) -> bytes | None: ...

    @abstractmethod
    def put_export(self, job_id: str, name: str, data: bytes) -> None: ...

    @abstractmethod
    def recent(self, limit: int = 50) -> list[JobSummary]: ...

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
        self._move_legacy_results()

    def _move_legacy_results(self) -> None:
        """Move results stored in ``jobs.result`` (before ``job_results`` existed) to ``job_results``, with
        their motion counts (NULL for a text SQLite does not take for JSON). A no-op, without a write lock,
        once none is left."""
        with self._connect() as db:
            if db.execute("SELECT 1 FROM jobs WHERE result IS NOT NULL LIMIT 1").fetchone() is None:
                return
        count = (
            "CASE WHEN NOT json_valid(result) THEN NULL"
            " WHEN json_type(result, '$.motions') = 'array' THEN json_array_length(result, '$.motions')"
            " WHEN json_type(result, '$.motion') IS NOT NULL THEN 1 ELSE 0 END"
        )
        with self._transaction() as db:
            db.execute(
                f"INSERT OR IGNORE INTO job_results (job_id, motions, result)"
                f" SELECT id, {count}, result FROM jobs WHERE result IS NOT NULL"
            )
            db.execute("UPDATE jobs SET result = NULL WHERE result IS NOT NULL")

    def _open(self, check_same_thread: bool = True) -> sqlite3.Connection:
        """A new connection (autocommit, rows by column name); StoreUnavailableError if the file cannot be
        opened."""
        try:
            db = sqlite3.connect(
                self.path, timeout=30.0, isolation_level=None, check_same_thread=check_same_thread
            )
        except sqlite3.Error as exc:
            raise StoreUnavailableError(f"cannot open the job database: {exc}") from exc
        db.row_factory = sqlite3.Row
        return db

    @contextmanager
    def _connect(self):
        """A connection, closed afterwards; SQLite's storage errors become StoreUnavailableError."""
        db = self._open()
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
                    "SELECT id, body_hash FROM jobs WHERE idempotency_key = ?", (idempotency_key,)
                ).fetchone()
                if row is not None:
                    if row["body_hash"] != body_hash:
                        raise IdempotencyConflictError(
                            f"Idempotency-Key {idempotency_key!r} was used with another request"
                        )
                    return self._job(db, row["id"]), False
            (queued,) = db.execute("SELECT COUNT(*) FROM jobs WHERE status = ?", (QUEUED,)).fetchone()
            if queued >= queue_limit:
                raise QueueFullError(queue_limit)
            job_id = uuid.uuid4().hex
            db.execute(
                "INSERT INTO jobs (id, kind, spec, status, idempotency_key, body_hash, created_at)"
                " VALUES (?, ?, ?, ?, ?, ?, ?)",
                (job_id, kind, json.dumps(spec), QUEUED, idempotency_key, body_hash, time.time()),
            )
            return self._job(db, job_id), True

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
            return self._job(db, row["id"])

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
            return [self._job(db, i) for i in ids]

    @staticmethod
    def _job(db: sqlite3.Connection, job_id: str) -> Job | None:
        """Job ``job_id``, its spec and result decoded, read on ``db``; None if unknown."""
        row = db.execute(f"{JOB_SQL} WHERE j.id = ?", (job_id,)).fetchone()
        return None if row is None else Job.from_row(row)

    @staticmethod
    def _summary(db: sqlite3.Connection, job_id: str) -> JobSummary | None:
        row = db.execute(f"{SUMMARY_SQL} WHERE j.id = ?", (job_id,)).fetchone()
        return None if row is None else JobSummary.from_row(row)

    def update_progress(self, job_id: str, iteration: int, total: int, loss: float) -> None:
        with self._connect() as db:
            db.execute(
                "UPDATE jobs SET iteration = ?, total = ?, loss = ? WHERE id = ? AND status = ?",
                (iteration, total, loss, job_id, RUNNING),
            )

    def _finish(
        self, job_id: str, status: JobStatus, result: dict | None = None, error: dict | None = None
    ) -> None:
        """Record a final status (a result in ``job_results``, with its motion count); raises ValueError for a
        result holding NaN or Infinity (not JSON)."""
        result_text = None if result is None else json.dumps(result, allow_nan=False)
        error_text = None if error is None else json.dumps(error)
        with self._transaction() as db:
            finished = db.execute(
                "UPDATE jobs SET status = ?, error = ?, finished_at = ?"
                f" WHERE id = ? AND status IN {sql_list(UNFINISHED)}",
                (status.value, error_text, time.time(), job_id),
            ).rowcount
            if finished and result_text is not None:
                db.execute(
                    "INSERT OR REPLACE INTO job_results (job_id, motions, result) VALUES (?, ?, ?)",
                    (job_id, motion_count(result), result_text),
                )

    def request_cancel(self, job_id: str) -> JobSummary | None:
        """Cancel a job: a queued one becomes ``cancelled`` at once, a running one gets the flag its
        worker polls. Finished jobs are left as they are. Returns the job as it is then (without its spec
        or result), None if the id is unknown."""
        with self._transaction() as db:
            db.execute(
                "UPDATE jobs SET status = ?, finished_at = ? WHERE id = ? AND status = ?",
                (JobStatus.CANCELLED.value, time.time(), job_id, QUEUED),
            )
            db.execute("UPDATE jobs SET cancel_requested = 1 WHERE id = ? AND status = ?", (job_id, RUNNING))
            return self._summary(db, job_id)

    def cancel_requested(self, job_id: str) -> bool:
        with self._connect() as db:
            row = db.execute("SELECT cancel_requested FROM jobs WHERE id = ?", (job_id,)).fetchone()
        return bool(row and row[0])

    def get(self, job_id: str) -> Job | None:
        """The whole job, its spec and result decoded (a worker's read: the routes read ``summary``,
        ``spec`` or ``open_result``); None if unknown."""
        with self._connect() as db:
            return self._job(db, job_id)

    def summary(self, job_id: str) -> JobSummary | None:
        """The job without its spec or result (neither is read); None if unknown."""
        with self._connect() as db:
            return self._summary(db, job_id)

    def spec(self, job_id: str) -> dict | None:
        """The job's spec alone, decoded; None if unknown."""
        with self._connect() as db:
            row = db.execute("SELECT spec FROM jobs WHERE id = ?", (job_id,)).fetchone()
        return None if row is None else json.loads(row["spec"])

    def open_result(self, job_id: str) -> StoredResult | None:
        """The job's result as stored (JSON text, read from the file piece by piece on a connection of its
        own until closed); None if the job has none (unknown, unfinished, failed or purged)."""
        db = self._open(check_same_thread=False)
        try:
            row = db.execute("SELECT rowid FROM job_results WHERE job_id = ?", (job_id,)).fetchone()
            if row is None:
                db.close()
                return None
            return _BlobResult(db, db.blobopen("job_results", "result", row[0], readonly=True))
        except sqlite3.Error as exc:
            db.close()
            raise StoreUnavailableError(f"job database error: {exc}") from exc

    def export(self, job_id: str, name: str) -> bytes | None:
        """The download ``name`` (``service.jobs.exports.export_name``) built from the job's result, or None
        if it was not built yet."""
        with self._connect() as db:
            row = db.execute(
                "SELECT data FROM job_exports WHERE job_id = ? AND name = ?", (job_id, name)
            ).fetchone()
        return None if row is None else bytes(row["data"])

    def put_export(self, job_id: str, name: str, data: bytes) -> None:
        """Keep download ``name`` of a succeeded job (replacing one of that name); nothing for a job that is
        gone (purged meanwhile) or has no result."""
        with self._connect() as db:
            db.execute(
                "INSERT OR REPLACE INTO job_exports (job_id, name, data, created_at)"
                " SELECT ?, ?, ?, ? WHERE EXISTS (SELECT 1 FROM job_results WHERE job_id = ?)",
                (job_id, name, data, time.time(), job_id),
            )

    def recent(self, limit: int = 50) -> list[JobSummary]:
        """The newest jobs first, without their specs or results."""
        with self._connect() as db:
            rows = db.execute(
                f"{SUMMARY_SQL} ORDER BY j.created_at DESC, j.rowid DESC LIMIT ?", (limit,)
            ).fetchall()
        return [JobSummary.from_row(r) for r in rows]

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
        """Delete finished jobs (with their results and downloads) that finished more than ``older_than_s``
        ago; returns how many jobs."""
        old = f"SELECT id FROM jobs WHERE status IN {sql_list(FINAL)} AND finished_at < ?"
        cutoff = (time.time() - older_than_s,)
        with self._transaction() as db:
            db.execute(f"DELETE FROM job_results WHERE job_id IN ({old})", cutoff)
            db.execute(f"DELETE FROM job_exports WHERE job_id IN ({old})", cutoff)
            return db.execute(f"DELETE FROM jobs WHERE id IN ({old})", cutoff).rowcount
