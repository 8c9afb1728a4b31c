"""The queue and the workers on PostgreSQL: Procrastinate (https://procrastinate.readthedocs.io) on the job
database, beside the job records of ``service.jobs.store_postgres`` (the SQLite store and the local pool of
``service.jobs.pool`` stay the embedded default and never touch this module).

- A job is created in the store (the record the API serves), then a Procrastinate job of the one task
  ``run_nemf_job(job_id)`` is deferred **right after**, not in the same transaction (Procrastinate defers on
  its own connections); its id is kept in ``jobs.queue_job_id``. A deferral that fails (database down between
  the two) is made good by the sweeper: a queued job with no Procrastinate job after ``SWEEP_S`` is deferred
  again. A job deferred twice runs once: the task takes it only while it is queued (``claim_id``).
- ``nemf worker`` (``run_worker``) loads the model once and runs Procrastinate's worker; each job is
  ``service.jobs.worker.execute`` (the local pool's code: ``run_job``, progress to the store, the outcome
  recorded with its retries), its ``should_stop`` reading the store's cancel flag and Procrastinate's abort
  request (``context.should_abort()``).
- Cancelling a running job sets the store's flag and requests Procrastinate's abort
  (``cancel_job_by_id(abort=True)``); either stops the optimization within a few iterations (the flag is read
  every 0.2 s).
- Worker lost: a worker heartbeats the jobs it runs every ``HEARTBEAT_S`` seconds (``jobs.heartbeat_at``, on
  the database's clock). The sweeper (in every API server on PostgreSQL and in every ``nemf worker``) fails
  a running job whose heartbeat is older than ``LOST_AFTER_S`` ("worker lost"), not retried, as the local
  pool fails a dead worker's job: a job that killed one worker could kill the next. A late write of such a
  job's outcome changes nothing (a final status is final). A server starting fails no running job on
  PostgreSQL: the heartbeats decide.
- A worker stopped (SIGTERM) gives running jobs ``NEMF_DRAIN_TIMEOUT_S``; those still running are then
  aborted (``AbortReason.SHUTDOWN``) and put back in the queue, to be deferred again by the sweeper.
- Schema: ``upgrade_schema`` applies Procrastinate's schema once (only if its tables are missing, under an
  advisory lock) and records it in ``queue_schema``; ``nemf db upgrade`` and every opening on PostgreSQL
  call it.
"""

from __future__ import annotations

import logging
import os
import threading
import time

import procrastinate
import procrastinate.exceptions
from procrastinate import sql as procrastinate_sql
from procrastinate.job_context import AbortReason, JobContext
from procrastinate.schema import SchemaManager

from service.jobs.store import StoreUnavailableError
from service.jobs.store_postgres import PostgresJobStore
from service.jobs.worker import Recorder, execute

TASK_NAME = "run_nemf_job"
QUEUE = "nemf"
HEARTBEAT_S = 5.0  # how often a worker says the jobs it runs are alive
LOST_AFTER_S = 30.0  # a running job whose heartbeat is older is failed: "worker lost"
SWEEP_S = 5.0  # how often the sweeper looks for lost and undeferred jobs
SCHEMA_LOCK = (
    0x6E656D66_0000_0003  # pg_advisory_xact_lock key ("nemf", 3) held while applying Procrastinate's
)
WORKER_LOST = "worker lost"

log = logging.getLogger(__name__)


def make_app(url: str, sync: bool = False) -> procrastinate.App:
    """A Procrastinate App on the database at ``url`` with the task registered: ``sync`` for deferring from
    threads (the API server: ``app.open()``), else the asyncio connector its worker runs on."""
    if sync:
        connector = procrastinate.SyncPsycopgConnector(conninfo=url, min_size=1, max_size=4)
    else:
        connector = procrastinate.PsycopgConnector(conninfo=url, min_size=1, max_size=4)
    app = procrastinate.App(connector=connector)
    app.task(name=TASK_NAME, queue=QUEUE, pass_context=True)(run_nemf_job)
    return app


def upgrade_schema(store: PostgresJobStore) -> bool:
    """Apply Procrastinate's schema if its tables are missing (idempotent; servers and ``nemf db upgrade``
    starting together apply it once) and record it in ``queue_schema``; True if it was applied now. Our
    migrations (``queue_schema`` is in 0002) come first."""
    store.upgrade()
    with store._connect() as db, db.transaction():
        db.execute("SELECT pg_advisory_xact_lock(%s)", (SCHEMA_LOCK,))
        if db.execute("SELECT to_regclass('procrastinate_jobs') AS t").fetchone()["t"] is not None:
            row = db.execute("SELECT version FROM queue_schema WHERE name = 'procrastinate'").fetchone()
            if row is not None and row["version"] != procrastinate.__version__:
                log.warning(
                    "Procrastinate's schema was applied by version %s, this is %s: apply its migrations "
                    "between them (https://procrastinate.readthedocs.io/en/stable/howto/production/migrations.html)",
                    row["version"],
                    procrastinate.__version__,
                )
            return False
        db.execute(SchemaManager.get_schema().encode())  # no parameters: sent as is
        db.execute(
            "INSERT INTO queue_schema (name, version, applied_at) VALUES ('procrastinate', %s, %s)"
            " ON CONFLICT (name) DO UPDATE SET version = EXCLUDED.version, applied_at = EXCLUDED.applied_at",
            (procrastinate.__version__, time.time()),
        )
    return True


class QueueClient:
    """What an API server does with the queue: defer a created job, request a running job's abort."""

    def __init__(self, store: PostgresJobStore):
        self.store = store
        self.app = make_app(store.url, sync=True)
        self.app.open()

    def close(self) -> None:
        self.app.close()

    def defer(self, job_id: str) -> int:
        """Defer the Procrastinate job that runs ``job_id``; its id (kept in the store)."""
        queue_job_id = self.app.tasks[TASK_NAME].defer(job_id=job_id)
        self.store.set_queue_job(job_id, queue_job_id)
        return queue_job_id

    def try_defer(self, job_id: str) -> None:
        """``defer``, or a warning: the sweeper defers it later."""
        try:
            self.defer(job_id)
        except (procrastinate.exceptions.ConnectorException, StoreUnavailableError) as exc:
            log.warning("job %s not deferred yet (the sweeper will): %s", job_id, exc)

    def drop(self, queue_job_id: int) -> None:
        """Delete the Procrastinate job of a job failed as lost (its worker will never finish it), as the
        workers delete the jobs they finish (``delete_jobs="always"``): the store keeps the record."""
        try:
            self.app.connector.get_sync_connector().execute_query(
                query=procrastinate_sql.queries["finish_job"],
                job_id=queue_job_id,
                status="failed",
                delete_job=True,
            )
        except procrastinate.exceptions.ConnectorException as exc:  # finished meanwhile, or the database
            log.info("Procrastinate job %s not deleted: %s", queue_job_id, exc)

    def discard(self, queue_job_ids: list[int]) -> int:
        """Delete Procrastinate jobs that no worker has fetched (``todo``); returns how many went (one a
        worker fetched meanwhile stays: it finds its job taken and ends)."""
        gone = 0
        for queue_job_id in queue_job_ids:
            try:
                gone += self.app.job_manager.cancel_job_by_id(queue_job_id, delete_job=True)
            except procrastinate.exceptions.ConnectorException as exc:
                log.info("Procrastinate job %s not deleted: %s", queue_job_id, exc)
        return gone

    def abort(self, job_id: str) -> bool:
        """Request the abort of the Procrastinate job running ``job_id`` (best effort: the store's cancel
        flag stops it as well); True if one was asked."""
        try:
            queue_job_id = self.store.queue_job(job_id)
            if queue_job_id is None:
                return False
            return self.app.job_manager.cancel_job_by_id(queue_job_id, abort=True)
        except (procrastinate.exceptions.ConnectorException, StoreUnavailableError) as exc:
            log.warning("abort of job %s not requested: %s", job_id, exc)
            return False


class Sweeper:
    """A thread failing lost jobs (heartbeat older than ``lost_after_s``), deferring queued jobs that have
    no Procrastinate job and deleting the waiting Procrastinate jobs of jobs taken otherwise (a local pool,
    a cancel), every ``every_s`` seconds."""

    def __init__(
        self,
        store: PostgresJobStore,
        queue: QueueClient,
        lost_after_s: float = LOST_AFTER_S,
        every_s: float | None = None,
    ):
        """``every_s``: default ``SWEEP_S``, or a third of ``lost_after_s`` if less."""
        every_s = min(SWEEP_S, lost_after_s / 3) if every_s is None else every_s
        self.store, self.queue, self.lost_after_s, self.every_s = store, queue, lost_after_s, every_s
        self._halt = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> Sweeper:
        self._thread = threading.Thread(target=self._run, name="nemf-queue-sweeper", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._halt.set()
        if self._thread is not None:
            self._thread.join()

    def sweep(self) -> tuple[list[str], list[str]]:
        """One pass: (ids failed as lost, ids deferred again)."""
        lost = self.store.fail_stale(self.lost_after_s, WORKER_LOST)
        for job_id, queue_job_id in lost:
            log.warning("job %s failed: %s (no heartbeat for %g s)", job_id, WORKER_LOST, self.lost_after_s)
            if queue_job_id is not None:
                self.queue.drop(queue_job_id)
        deferred = self.store.undeferred(self.every_s)
        for job_id in deferred:
            self.queue.try_defer(job_id)
        self.queue.discard(self.store.taken_queue_jobs())
        return [job_id for job_id, _ in lost], deferred

    def _run(self) -> None:
        while not self._halt.wait(self.every_s):
            try:
                self.sweep()
            except Exception as exc:  # keep sweeping whatever happens (database down: next pass)
                log.warning("queue sweeper: %s", exc)


class Heartbeat:
    """While the block runs, a thread writes ``job_ids``' heartbeat every ``every_s`` seconds."""

    def __init__(self, store: PostgresJobStore, job_ids: list[str], every_s: float = HEARTBEAT_S):
        self.store, self.job_ids, self.every_s = store, job_ids, every_s
        self._halt = threading.Event()
        self._thread = threading.Thread(target=self._run, name="nemf-heartbeat", daemon=True)

    def __enter__(self) -> Heartbeat:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._halt.set()
        self._thread.join()

    def _run(self) -> None:
        while not self._halt.wait(self.every_s):
            try:
                self.store.heartbeat(self.job_ids)
            except StoreUnavailableError as exc:  # the next beat may go through; else the job is lost
                log.warning("heartbeat of %s not written: %s", self.job_ids, exc)


class WorkerRuntime:
    """What a worker process holds for its jobs: the model, the store, the recorder, the settings."""

    def __init__(
        self,
        model,
        store: PostgresJobStore,
        timeout_s: float,
        store_retry_s: float | None = None,
        heartbeat_s: float = HEARTBEAT_S,
    ):
        self.model, self.store, self.timeout_s, self.heartbeat_s = model, store, timeout_s, heartbeat_s
        self.recorder_args = {} if store_retry_s is None else {"retry_s": store_retry_s}

    def run(self, job_id: str, context: JobContext) -> None:
        job = self.store.claim_id(job_id, os.getpid())
        if job is None:  # taken by another worker (deferred twice), cancelled, or purged
            log.info("job %s is not queued any more; nothing to run", job_id)
            return

        def not_shut_down() -> bool:  # a worker shutting down abandons the job unrecorded: requeued below
            return context.abort_reason() is not AbortReason.SHUTDOWN

        def user_abort() -> bool:
            return context.abort_reason() is AbortReason.USER_REQUEST

        recorder = Recorder(self.store, server_alive=not_shut_down, **self.recorder_args)
        with Heartbeat(self.store, [job.id], self.heartbeat_s):
            execute(
                self.model,
                self.store,
                job,
                self.timeout_s,
                not_shut_down,
                recorder=recorder,
                abort=user_abort,
            )
        if not not_shut_down():
            n = self.store.requeue_job(job.id)
            log.warning("job %s interrupted by the worker's shutdown: %d queued again", job.id, n)


def run_nemf_job(context: JobContext, job_id: str) -> None:
    """The Procrastinate task: run job ``job_id`` of the store (``WorkerRuntime.run``)."""
    context.additional_context["nemf"].run(job_id, context)


def run_worker(
    runtime: WorkerRuntime,
    concurrency: int = 1,
    drain_timeout_s: float | None = None,
    lost_after_s: float = LOST_AFTER_S,
    install_signal_handlers: bool = True,
) -> None:
    """Run Procrastinate's worker (``concurrency`` jobs at once, threads sharing the model) until SIGINT or
    SIGTERM, with a sweeper beside it."""
    store = runtime.store
    upgrade_schema(store)
    client = QueueClient(store)
    sweeper = Sweeper(store, client, lost_after_s).start()
    try:
        make_app(store.url).run_worker(
            queues=[QUEUE],
            concurrency=concurrency,
            additional_context={"nemf": runtime},
            shutdown_graceful_timeout=drain_timeout_s,
            install_signal_handlers=install_signal_handlers,
            delete_jobs="always",  # the store keeps the record: Procrastinate's table holds todo and doing
            name=f"nemf-{os.uname().nodename}-{os.getpid()}",
        )
    finally:
        sweeper.stop()
        client.close()
