"""The job store in PostgreSQL: the SQLite store's table, statuses and semantics (``service.jobs.store``),
for servers on several machines sharing one database (``NEMF_DATABASE=postgresql://...``).

The schema comes from the versioned migrations of ``service.jobs.migrations``, applied when a store opens
(under an advisory lock, so servers starting together apply each once) or by ``nemf db upgrade``.

Where SQLite serializes every write transaction (``BEGIN IMMEDIATE``), this store keeps the same outcomes
with row locks under READ COMMITTED:

- ``create`` holds a transaction-scoped advisory lock, so creators take turns: the queue limit and the
  Idempotency-Key check (same key and body: the same job; another body: a conflict) hold exactly;
- ``claim`` takes the oldest queued job with ``FOR UPDATE SKIP LOCKED``: two workers never get one job and
  never wait on each other;
- ``claim_like`` picks its batch from a plain read, then takes it with an ``UPDATE`` that re-checks each
  job is still queued, so a job another worker took meanwhile is left out.

Every call takes a connection of its own, so one store object is safe in any thread (each worker process
makes its own store). Unlike SQLite's, a connection costs: opening one took 5 ms on a local server (a
backend process forked and authenticated; more over a network with TLS) against 0.05 ms for a query, and
an idle worker claims ten times a second. So a store keeps up to ``pool_size`` (2) idle connections for
its next calls: one the server has closed (its socket is readable) is dropped without a round trip, one
idle for over ``PING_AFTER_S`` is checked with a round trip, and a storage error drops them all. A process
holds at most 2 idle connections; ``pool_size=0`` opens one per call. ``connect_timeout`` is 10 s unless
the URL says otherwise.

Status reads select the summary's columns only (``SUMMARY_COLUMNS``): PostgreSQL keeps a large spec or result
out of the row (TOAST), so a read that does not name them never fetches them. ``result_motions`` (migration
4) counts a result's motion documents; downloads built from a result are kept in ``job_exports``, deleted
with their job (``ON DELETE CASCADE``).

Storage failures (server down or unreachable, read-only, disk full, out of connections, a serialization
failure) raise ``StoreUnavailableError``; errors that are bugs (a constraint, bad SQL) propagate as they
are. NaN losses are stored as NULL, as SQLite stores them.
"""

from __future__ import annotations

import json
import math
import os
import select
import socket
import threading
import time
import uuid
from collections.abc import Callable
from contextlib import contextmanager

import psycopg
from psycopg.conninfo import conninfo_to_dict
from psycopg.pq import TransactionStatus
from psycopg.rows import dict_row

from service.jobs import migrations
from service.jobs.status import FINAL, UNFINISHED, JobStatus, sql_list
from service.jobs.store import (
    QUEUED,
    RUNNING,
    BaseJobStore,
    IdempotencyConflictError,
    Job,
    JobSummary,
    JobTimes,
    QueueFullError,
    StoredResult,
    StoreUnavailableError,
    interrupted_error,
    motion_count,
)
from service.jobs.stores import check_postgres_url

CREATE_LOCK = 0x6E656D66_0000_0002  # pg_advisory_xact_lock key ("nemf", 2) held while queueing a job
CONNECT_TIMEOUT_S = 10
POOL_SIZE = 2  # idle connections a store keeps
DB_NOW = "extract(epoch FROM clock_timestamp())"  # the database's clock: one for every machine's heartbeats
HOST = socket.gethostname()
"""This machine, in ``jobs.worker_host`` beside ``worker_pid``: a pid names a worker only on its host."""
PING_AFTER_S = 2.0  # a kept connection idle longer is checked before it is used again
SUMMARY_COLUMNS = (
    "id, kind, status, created_at, started_at, finished_at, iteration, total, loss, error, cancel_requested,"
    " result_motions AS motions"
)
"""What ``JobSummary.from_row`` reads: a job without its spec and result."""
STORAGE_ERRORS = (psycopg.OperationalError, psycopg.InternalError, psycopg.InterfaceError)
"""What a failing server raises: connection lost or refused, admin shutdown, disk full, too many
connections, statement timeout, serialization failure (OperationalError); read-only transaction, a
transaction aborted (InternalError); a connection closed under us (InterfaceError)."""


class PostgresJobStore(BaseJobStore):
    """Jobs in the PostgreSQL database at ``url`` (``postgresql://user:password@host:port/dbname``, any
    libpq URL or key=value string); pending migrations are applied on open unless ``migrate`` is False.
    ``pool_size``: idle connections kept for the next calls (0: a new connection every call)."""

    def __init__(self, url: str, migrate: bool = True, pool_size: int = POOL_SIZE):
        check_postgres_url(url)
        params = conninfo_to_dict(url)
        params.setdefault("connect_timeout", CONNECT_TIMEOUT_S)
        params.setdefault("application_name", "nemf")
        self._params = params
        self.url = url
        self.pool_size = pool_size
        self._idle: list[tuple[psycopg.Connection, float]] = []  # (connection, time.monotonic() kept)
        self._lock = threading.Lock()
        self._pid = os.getpid()
        self.connections_opened = 0
        if migrate:
            self.upgrade()

    def __repr__(self) -> str:  # without the password
        where = (
            f"{self._params.get('host', '')}:{self._params.get('port', '')}/{self._params.get('dbname', '')}"
        )
        return f"PostgresJobStore({where!r})"

    def upgrade(self) -> tuple[int, int]:
        """Apply the pending migrations; returns the schema version before and after."""
        with self._connect() as db:
            return migrations.upgrade(db)

    def schema_version(self) -> int:
        with self._connect() as db:
            return migrations.current_version(db)

    def close(self) -> None:
        """Close the idle connections (the store stays usable: later calls open new ones)."""
        with self._lock:
            idle, self._idle = self._idle, []
        for db, _ in idle:
            db.close()

    def _take(self) -> psycopg.Connection | None:
        """A kept connection that still works, or None."""
        while True:
            with self._lock:
                if self._pid != os.getpid():  # a forked child never uses its parent's connections
                    self._idle, self._pid = [], os.getpid()
                if not self._idle:
                    return None
                db, kept = self._idle.pop()
            if _closed_by_server(db):
                db.close()
                continue
            if time.monotonic() - kept < PING_AFTER_S:
                return db
            try:
                db.execute("SELECT 1")
                return db
            except psycopg.Error:
                db.close()

    def _keep(self, db: psycopg.Connection) -> None:
        """Keep ``db`` for a later call if it is sound and idle, and there is room; else close it."""
        if not db.closed and not db.broken and db.info.transaction_status == TransactionStatus.IDLE:
            with self._lock:
                if self._pid == os.getpid() and len(self._idle) < self.pool_size:
                    self._idle.append((db, time.monotonic()))
                    return
        db.close()

    @contextmanager
    def _connect(self):
        """An autocommit connection returning dict rows (kept afterwards, or closed); storage errors
        become StoreUnavailableError."""
        db = self._take()
        if db is None:
            try:
                db = psycopg.connect(**self._params, autocommit=True, row_factory=dict_row)
            except psycopg.Error as exc:
                self.close()
                raise StoreUnavailableError(f"cannot connect to the job database: {_one_line(exc)}") from exc
            with self._lock:
                self.connections_opened += 1
        try:
            yield db
        except STORAGE_ERRORS as exc:
            self.close()  # a server that failed one connection has likely closed the others too
            raise StoreUnavailableError(f"job database error: {_one_line(exc)}") from exc
        except psycopg.DatabaseError as exc:
            if type(exc) is not psycopg.DatabaseError:  # IntegrityError, ProgrammingError: a bug, not storage
                raise
            self.close()
            raise StoreUnavailableError(f"job database error: {_one_line(exc)}") from exc
        finally:
            self._keep(db)

    @contextmanager
    def _transaction(self):
        """A transaction (READ COMMITTED), committed when the block ends, rolled back if it raises."""
        with self._connect() as db, db.transaction():
            yield db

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
            db.execute("SELECT pg_advisory_xact_lock(%s)", (CREATE_LOCK,))
            if idempotency_key is not None:
                row = db.execute(
                    "SELECT id, body_hash FROM jobs WHERE idempotency_key = %s", (idempotency_key,)
                ).fetchone()
                if row is not None:
                    if row["body_hash"] != body_hash:
                        raise IdempotencyConflictError(
                            f"Idempotency-Key {idempotency_key!r} was used with another request"
                        )
                    job = db.execute("SELECT * FROM jobs WHERE id = %s", (row["id"],)).fetchone()
                    return Job.from_row(job), False
            queued = db.execute("SELECT COUNT(*) AS n FROM jobs WHERE status = %s", (QUEUED,)).fetchone()["n"]
            if queued >= queue_limit:
                raise QueueFullError(queue_limit)
            row = db.execute(
                "INSERT INTO jobs (id, kind, spec, status, idempotency_key, body_hash, created_at)"
                " VALUES (%s, %s, %s, %s, %s, %s, %s) RETURNING *",
                (uuid.uuid4().hex, kind, json.dumps(spec), QUEUED, idempotency_key, body_hash, time.time()),
            ).fetchone()
            return Job.from_row(row), True

    def claim(self, worker_pid: int) -> Job | None:
        """Atomically take the oldest queued job (now ``running``, held by ``worker_pid``), or None.
        Jobs other workers are taking at this moment are skipped, not waited for."""
        with self._connect() as db:
            row = db.execute(
                "UPDATE jobs SET status = %s, started_at = %s, worker_pid = %s, worker_host = %s,"
                f" heartbeat_at = {DB_NOW} WHERE id = ("
                " SELECT id FROM jobs WHERE status = %s ORDER BY created_at, seq LIMIT 1 FOR UPDATE SKIP LOCKED"
                ") RETURNING *",
                (RUNNING, time.time(), worker_pid, HOST, QUEUED),
            ).fetchone()
        return None if row is None else Job.from_row(row)

    def claim_like(
        self, worker_pid: int, job: Job, limit: int, key: Callable[[dict], object], scan: int = 256
    ) -> list[Job]:
        """Atomically take up to ``limit`` more queued jobs of ``job``'s kind whose ``key(spec)`` equals
        ``job``'s (oldest first, among the ``scan`` oldest queued of that kind), to run in one batch."""
        want = key(job.spec)
        if limit < 1 or want is None:
            return []
        with self._connect() as db:
            rows = db.execute(
                "SELECT id, spec FROM jobs WHERE status = %s AND kind = %s ORDER BY created_at, seq LIMIT %s",
                (QUEUED, job.kind, scan),
            ).fetchall()
            ids = [r["id"] for r in rows if key(json.loads(r["spec"])) == want][:limit]
            if not ids:
                return []
            taken = db.execute(
                "UPDATE jobs SET status = %s, started_at = %s, worker_pid = %s, worker_host = %s,"
                f" heartbeat_at = {DB_NOW}"
                " WHERE id = ANY(%s) AND status = %s RETURNING *",
                (
                    RUNNING,
                    job.started_at or time.time(),
                    worker_pid,
                    HOST,
                    ids,
                    QUEUED,
                ),  # they start with ``job``
            ).fetchall()
        return [Job.from_row(r) for r in sorted(taken, key=lambda r: (r["created_at"], r["seq"]))]

    def update_progress(self, job_id: str, iteration: int, total: int, loss: float) -> None:
        if loss is not None and math.isnan(loss):
            loss = None  # as SQLite stores NaN
        with self._connect() as db:
            db.execute(
                "UPDATE jobs SET iteration = %s, total = %s, loss = %s WHERE id = %s AND status = %s",
                (iteration, total, loss, job_id, RUNNING),
            )

    def _finish(
        self, job_id: str, status: JobStatus, result: dict | None = None, error: dict | None = None
    ) -> None:
        """Record a final status (a result with its motion count); raises ValueError for a result holding NaN
        or Infinity (not JSON)."""
        result_text = None if result is None else json.dumps(result, allow_nan=False)
        motions = None if result is None else motion_count(result)
        error_text = None if error is None else json.dumps(error)
        with self._connect() as db:
            db.execute(
                "UPDATE jobs SET status = %s, result = %s, result_motions = %s, error = %s, finished_at = %s"
                f" WHERE id = %s AND status IN {sql_list(UNFINISHED)}",
                (status.value, result_text, motions, error_text, time.time(), job_id),
            )

    def request_cancel(self, job_id: str) -> JobSummary | None:
        """Cancel a job: a queued one becomes ``cancelled`` at once, a running one gets the flag its
        worker polls. Finished jobs are left as they are. Returns the job as it is then (without its spec
        or result), None if the id is unknown."""
        with self._connect() as db:
            row = db.execute(
                "UPDATE jobs SET"
                " status = CASE WHEN status = %(queued)s THEN %(cancelled)s ELSE status END,"
                " finished_at = CASE WHEN status = %(queued)s THEN %(now)s ELSE finished_at END,"
                " cancel_requested = cancel_requested OR status = %(running)s"
                f" WHERE id = %(id)s RETURNING {SUMMARY_COLUMNS}",
                {
                    "queued": QUEUED,
                    "running": RUNNING,
                    "cancelled": JobStatus.CANCELLED.value,
                    "now": time.time(),
                    "id": job_id,
                },
            ).fetchone()
        return None if row is None else JobSummary.from_row(row)

    def cancel_requested(self, job_id: str) -> bool:
        with self._connect() as db:
            row = db.execute("SELECT cancel_requested FROM jobs WHERE id = %s", (job_id,)).fetchone()
        return bool(row and row["cancel_requested"])

    def get(self, job_id: str) -> Job | None:
        """The whole job, its spec and result decoded (a worker's read: the routes read ``summary``,
        ``spec`` or ``open_result``); None if unknown."""
        with self._connect() as db:
            row = db.execute("SELECT * FROM jobs WHERE id = %s", (job_id,)).fetchone()
        return None if row is None else Job.from_row(row)

    def summary(self, job_id: str) -> JobSummary | None:
        """The job without its spec or result (neither is fetched); None if unknown."""
        with self._connect() as db:
            row = db.execute(f"SELECT {SUMMARY_COLUMNS} FROM jobs WHERE id = %s", (job_id,)).fetchone()
        return None if row is None else JobSummary.from_row(row)

    def spec(self, job_id: str) -> dict | None:
        """The job's spec alone, decoded; None if unknown."""
        with self._connect() as db:
            row = db.execute("SELECT spec FROM jobs WHERE id = %s", (job_id,)).fetchone()
        return None if row is None else json.loads(row["spec"])

    def open_result(self, job_id: str) -> StoredResult | None:
        """The job's result as stored (JSON text, fetched as UTF-8 bytes in one piece, not decoded); None if
        the job has none (unknown, unfinished, failed or purged)."""
        with self._connect() as db:
            row = (
                db.cursor(binary=True)
                .execute(
                    "SELECT convert_to(result, 'UTF8') AS result FROM jobs"
                    " WHERE id = %s AND result IS NOT NULL",
                    (job_id,),
                )
                .fetchone()
            )
        return None if row is None else StoredResult(row["result"])

    def export(self, job_id: str, name: str) -> bytes | None:
        """The download ``name`` (``service.jobs.exports.export_name``) built from the job's result, or None
        if it was not built yet."""
        with self._connect() as db:
            row = (
                db.cursor(binary=True)
                .execute("SELECT data FROM job_exports WHERE job_id = %s AND name = %s", (job_id, name))
                .fetchone()
            )
        return None if row is None else bytes(row["data"])

    def put_export(self, job_id: str, name: str, data: bytes) -> None:
        """Keep download ``name`` of a succeeded job (one of that name kept already stays: the same
        build's); nothing for a job that is gone (purged meanwhile) or has no result."""
        try:
            with self._connect() as db:
                db.execute(
                    "INSERT INTO job_exports (job_id, name, data, created_at)"
                    " SELECT %s, %s, %s, %s WHERE EXISTS"
                    " (SELECT 1 FROM jobs WHERE id = %s AND result IS NOT NULL)"
                    " ON CONFLICT (job_id, name) DO NOTHING",
                    (job_id, name, data, time.time(), job_id),
                )
        except psycopg.errors.ForeignKeyViolation:
            pass  # the job was purged between the check and the insert

    def recent(self, limit: int = 50) -> list[JobSummary]:
        """The newest jobs first, without their specs or results."""
        with self._connect() as db:
            rows = db.execute(
                f"SELECT {SUMMARY_COLUMNS} FROM jobs ORDER BY created_at DESC, seq DESC LIMIT %s", (limit,)
            ).fetchall()
        return [JobSummary.from_row(r) for r in rows]

    def count(self, status: JobStatus | str) -> int:
        """How many jobs have ``status`` (``queued``: the queue depth)."""
        with self._connect() as db:
            row = db.execute("SELECT COUNT(*) AS n FROM jobs WHERE status = %s", (str(status),)).fetchone()
        return row["n"]

    def changed_since(self, since: float) -> list[JobTimes]:
        """Jobs created, started or finished at or after ``since`` (a ``time.time()`` value), oldest first:
        their status and times only, without specs or results."""
        with self._connect() as db:
            rows = db.execute(
                "SELECT id, kind, status, created_at, started_at, finished_at FROM jobs"
                " WHERE created_at >= %(s)s OR started_at >= %(s)s OR finished_at >= %(s)s"
                " ORDER BY created_at, seq",
                {"s": since},
            ).fetchall()
        return [JobTimes(**r) for r in rows]

    def fail_running(self, reason: str, worker_pid: int | None = None) -> int:
        """Fail the running jobs (all of them, or those held by ``worker_pid`` of this host); returns how
        many."""
        where, args = "status = %s", (RUNNING,)
        if worker_pid is not None:
            where, args = "status = %s AND worker_pid = %s AND worker_host = %s", (RUNNING, worker_pid, HOST)
        with self._connect() as db:
            sql = f"UPDATE jobs SET status = %s, error = %s, finished_at = %s WHERE {where}"
            return db.execute(
                sql, (JobStatus.FAILED.value, interrupted_error(reason), time.time(), *args)
            ).rowcount

    def requeue_running(self, worker_pid: int) -> int:
        """Put the jobs held by ``worker_pid`` of this host back in the queue (progress cleared) after the server
        interrupted them; those with a pending cancel request become ``cancelled``. Returns how many."""
        with self._transaction() as db:
            cancelled = db.execute(
                "UPDATE jobs SET status = %s, finished_at = %s"
                " WHERE status = %s AND worker_pid = %s AND worker_host = %s AND cancel_requested",
                (JobStatus.CANCELLED.value, time.time(), RUNNING, worker_pid, HOST),
            ).rowcount
            requeued = db.execute(
                "UPDATE jobs SET status = %s, started_at = NULL, worker_pid = NULL, worker_host = NULL,"
                " iteration = NULL, total = NULL, loss = NULL, heartbeat_at = NULL, queue_job_id = NULL"
                " WHERE status = %s AND worker_pid = %s AND worker_host = %s",
                (QUEUED, RUNNING, worker_pid, HOST),
            ).rowcount
        return cancelled + requeued

    # Jobs run by workers on other machines (service.jobs.queue_procrastinate): heartbeats on the database's
    # clock, the Procrastinate job that runs each one.

    def claim_id(self, job_id: str, worker_pid: int) -> Job | None:
        """Take job ``job_id`` if it is still queued (now ``running``, held by ``worker_pid``, its heartbeat
        now), else None: another worker took it, or it was cancelled."""
        with self._connect() as db:
            row = db.execute(
                "UPDATE jobs SET status = %s, started_at = %s, worker_pid = %s, worker_host = %s,"
                f" heartbeat_at = {DB_NOW}"
                " WHERE id = %s AND status = %s RETURNING *",
                (RUNNING, time.time(), worker_pid, HOST, job_id, QUEUED),
            ).fetchone()
        return None if row is None else Job.from_row(row)

    def heartbeat(self, job_ids: list[str]) -> None:
        """Say the worker running these jobs is alive (their ``heartbeat_at``: the database's now)."""
        with self._connect() as db:
            db.execute(
                f"UPDATE jobs SET heartbeat_at = {DB_NOW} WHERE id = ANY(%s) AND status = %s",
                (list(job_ids), RUNNING),
            )

    def fail_stale(self, timeout_s: float, reason: str = "worker lost") -> list[tuple[str, int | None]]:
        """Fail the running jobs whose heartbeat (or start, before any) is older than ``timeout_s`` seconds
        of the database's clock; returns their ids with their Procrastinate job's."""
        with self._connect() as db:
            rows = db.execute(
                "UPDATE jobs SET status = %s, error = %s, finished_at = %s"
                f" WHERE status = %s AND COALESCE(heartbeat_at, started_at) < {DB_NOW} - %s"
                " RETURNING id, queue_job_id",
                (JobStatus.FAILED.value, interrupted_error(reason), time.time(), RUNNING, timeout_s),
            ).fetchall()
        return [(r["id"], r["queue_job_id"]) for r in rows]

    def requeue_job(self, job_id: str) -> int:
        """Put running job ``job_id`` back in the queue (progress cleared, to be deferred again) after its
        worker was stopped mid-job; cancelled instead if a cancel was requested. Returns 1, or 0 if it was
        not running."""
        with self._connect() as db:
            return db.execute(
                "UPDATE jobs SET"
                " status = CASE WHEN cancel_requested THEN %(cancelled)s ELSE %(queued)s END,"
                " finished_at = CASE WHEN cancel_requested THEN %(now)s END,"
                " started_at = CASE WHEN cancel_requested THEN started_at END,"
                " worker_pid = NULL, worker_host = NULL, iteration = NULL, total = NULL, loss = NULL,"
                " heartbeat_at = NULL, queue_job_id = NULL WHERE id = %(id)s AND status = %(running)s",
                {
                    "cancelled": JobStatus.CANCELLED.value,
                    "queued": QUEUED,
                    "running": RUNNING,
                    "now": time.time(),
                    "id": job_id,
                },
            ).rowcount

    def set_queue_job(self, job_id: str, queue_job_id: int) -> None:
        with self._connect() as db:
            db.execute("UPDATE jobs SET queue_job_id = %s WHERE id = %s", (queue_job_id, job_id))

    def queue_job(self, job_id: str) -> int | None:
        """The id of the Procrastinate job that runs job ``job_id`` (None: not deferred, or unknown)."""
        with self._connect() as db:
            row = db.execute("SELECT queue_job_id FROM jobs WHERE id = %s", (job_id,)).fetchone()
        return None if row is None else row["queue_job_id"]

    def undeferred(self, older_than_s: float, limit: int = 100) -> list[str]:
        """Queued jobs without a live Procrastinate job, created over ``older_than_s`` seconds ago, oldest
        first: their deferral failed, they were queued again, or the Procrastinate job that should have run
        them ended without taking them (the database failed between Procrastinate handing it to a worker
        and the worker's claim, so it failed and was deleted while the job stayed queued)."""
        with self._connect() as db:
            queue = db.execute("SELECT to_regclass('procrastinate_jobs') AS t").fetchone()["t"] is not None
            alive = (
                " OR NOT EXISTS (SELECT 1 FROM procrastinate_jobs q WHERE q.id = jobs.queue_job_id"
                " AND q.status IN ('todo', 'doing'))"
                if queue
                else ""
            )
            rows = db.execute(
                f"SELECT id FROM jobs WHERE status = %s AND (queue_job_id IS NULL{alive})"
                f" AND created_at < {DB_NOW} - %s ORDER BY created_at, seq LIMIT %s",
                (QUEUED, older_than_s, limit),
            ).fetchall()
        return [r["id"] for r in rows]

    def taken_queue_jobs(self, limit: int = 100) -> list[int]:
        """Procrastinate jobs still waiting (``todo``) for a job that is no longer queued: a server's local
        pool took it, or it was cancelled while queued. No worker needs them (one would find the job taken);
        the sweeper deletes them so the queue does not grow. Empty before Procrastinate's schema."""
        with self._connect() as db:
            if db.execute("SELECT to_regclass('procrastinate_jobs') AS t").fetchone()["t"] is None:
                return []
            rows = db.execute(
                "SELECT p.id FROM jobs j JOIN procrastinate_jobs p ON p.id = j.queue_job_id"
                " WHERE j.status <> %s AND p.status = 'todo' ORDER BY p.id LIMIT %s",
                (QUEUED, limit),
            ).fetchall()
        return [r["id"] for r in rows]

    def worker_counts(self, fresh_s: float) -> tuple[int, int]:
        """``(alive, busy)``: the Procrastinate workers (``nemf worker`` processes, on any machine) whose
        heartbeat in ``procrastinate_workers`` is under ``fresh_s`` seconds old (the database's clock), and
        those of them running a job now. ``(0, 0)`` before Procrastinate's schema is applied."""
        with self._connect() as db:
            if db.execute("SELECT to_regclass('procrastinate_workers') AS t").fetchone()["t"] is None:
                return 0, 0
            row = db.execute(
                "SELECT COUNT(*) AS alive, COUNT(*) FILTER (WHERE EXISTS (SELECT 1 FROM procrastinate_jobs j"
                " WHERE j.worker_id = w.id AND j.status = 'doing')) AS busy FROM procrastinate_workers w"
                " WHERE w.last_heartbeat > clock_timestamp() - make_interval(secs => %s)",
                (fresh_s,),
            ).fetchone()
        return row["alive"], row["busy"]

    def check_writable(self) -> None:
        """Write one tiny row (the ``probe`` table's only one): raises StoreUnavailableError while the store
        takes no write (server down, read-only, disk full)."""
        with self._connect() as db:
            db.execute(
                "INSERT INTO probe (id, at) VALUES (1, %s) ON CONFLICT (id) DO UPDATE SET at = EXCLUDED.at",
                (time.time(),),
            )

    def purge_finished(self, older_than_s: float) -> int:
        """Delete finished jobs (with their results and, by the cascade, their downloads) that finished more
        than ``older_than_s`` ago; returns how many jobs."""
        with self._connect() as db:
            return db.execute(
                f"DELETE FROM jobs WHERE status IN {sql_list(FINAL)} AND finished_at < %s",
                (time.time() - older_than_s,),
            ).rowcount


def _closed_by_server(db: psycopg.Connection) -> bool:
    """Whether an idle connection has something to read: the end of a connection the server closed (a
    restart, an administrator's kill) or its farewell message. Costs no round trip."""
    try:
        readable, _, _ = select.select([db.fileno()], [], [], 0)
    except (OSError, ValueError, psycopg.Error):
        return True
    return bool(readable)


def _one_line(exc: Exception) -> str:
    """libpq's message on one line (it spreads a connection failure over several)."""
    return " ".join(str(exc).split())
