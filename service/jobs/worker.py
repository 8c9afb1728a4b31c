"""One worker process: load the checkpoint once, then claim and run jobs from the store until told to stop.

A worker never crashes on a job: every exception from ``run_job`` becomes a failed job whose ``error`` is
``service.errors.job_error`` (the problem the same exception gives an HTTP request).
Progress goes to the store every ``PROGRESS_EVERY`` iterations (and on the last); the cancel flag is
read at most every ``CANCEL_POLL_S`` seconds, through every stage of the job (``StopCheck`` is the
task's ``should_stop``, polled before each iteration and between the steps of the rendering,
retargeting, resampling and result encoding after it: ``nemf_core.optimization.stopping``). A job
stopped at any stage records no result: cancelled, or failed as timed out.

Faults around a worker: while the store is unavailable (read-only, disk full) progress is skipped, the
job keeps running and its outcome is written once the store takes it again (``Recorder``: retried every
``STORE_RETRY_EVERY_S`` seconds, for at most ``NEMF_STORE_RETRY_S`` a job). Meanwhile the job's cancel
request and timeout are honoured, and the worker's ``StoreReport`` tells the pool (and so
``/health/ready``) that the store is failing. When the time is up, a result that could not be stored
becomes a failure that says so ("the result (2.1 MB) could not be stored ..."), a small write; if even
that fails, the worker keeps it and writes it before it claims another job (or the next server start fails
the job). A worker whose server has exited (killed without a chance to stop its pool) abandons its job
unrecorded and exits; the next server start fails that job ("server restarted while running"), as for any
job it finds running. On a PostgreSQL store a worker also heartbeats the jobs it runs (``heartbeat_s``),
and ``execute`` is the body of the Procrastinate task too (``service.jobs.queue_procrastinate``).
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import logging
import multiprocessing
import os
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

from nemf_core.optimization.stopping import TaskStopped
from service.errors import job_error
from service.jobs.spec import batch_key
from service.jobs.status import JobStatus
from service.jobs.store import DEFAULT_STORE_RETRY_S, BaseJobStore, Job, StoreUnavailableError
from service.jobs.stores import open_store

PROGRESS_EVERY = 5
CANCEL_POLL_S = 0.2
IDLE_POLL_S = 0.1
STORE_RETRY_EVERY_S = 1.0  # between two tries of a store write

log = logging.getLogger(__name__)


def parent_alive() -> bool:
    """False once the process that spawned this one (the server) has exited; True in a process that
    was not spawned by ``multiprocessing``."""
    parent = multiprocessing.parent_process()
    return parent is None or parent.is_alive()


class ProgressWriter:
    """The ``callback(iteration, total, loss)`` of a job, writing to the store every few iterations."""

    def __init__(self, store: BaseJobStore, job_id: str, every: int = PROGRESS_EVERY):
        self.store, self.job_id, self.every = store, job_id, every

    def __call__(self, iteration: int, total: int, loss: float) -> None:
        if iteration % self.every == 0 or iteration == total or iteration == 1:
            try:
                self.store.update_progress(self.job_id, iteration, total, loss)
            except StoreUnavailableError:  # progress is best effort; the job goes on
                pass


class StopCheck:
    """The ``should_stop()`` of a job: True once its cancel flag is set, it has run ``timeout_s``, or
    ``server_alive()`` says the server is gone (``orphaned``)."""

    def __init__(
        self,
        store: BaseJobStore,
        job_id: str,
        timeout_s: float,
        poll_s: float = CANCEL_POLL_S,
        server_alive: Callable[[], bool] = parent_alive,
        abort: Callable[[], bool] | None = None,
    ):
        self.store, self.job_id, self.poll_s, self.server_alive = store, job_id, poll_s, server_alive
        self.abort = abort  # another source of cancellation (Procrastinate's abort request), read each poll
        self.timeout_s, self.deadline = timeout_s, time.monotonic() + timeout_s
        self.cancelled = self.timed_out = self.orphaned = False
        self._next_poll = 0.0

    def __call__(self) -> bool:
        now = time.monotonic()
        if now >= self.deadline:
            self.timed_out = True
        elif now >= self._next_poll:
            self._next_poll = now + self.poll_s
            self.orphaned = not self.server_alive()
            try:
                self.cancelled = self.store.cancel_requested(self.job_id)
            except StoreUnavailableError:  # ask again at the next poll
                pass
            if self.abort is not None and self.abort():
                self.cancelled = True
        return self.cancelled or self.timed_out or self.orphaned


def execute(
    model,
    store: BaseJobStore,
    job: Job,
    timeout_s: float,
    server_alive: Callable[[], bool] = parent_alive,
    recorder: Recorder | None = None,
    abort: Callable[[], bool] | None = None,
) -> None:
    """Run one claimed job and record its outcome (succeeded, failed or cancelled) with ``recorder``
    (default: one on ``store`` with the default retry time); nothing is recorded once the server is gone.
    ``abort``: True once the job is to be cancelled, beside the store's flag (a queue's abort request)."""
    from service.jobs.runner import run_job

    recorder = recorder or Recorder(store, server_alive=server_alive)
    stop = StopCheck(store, job.id, timeout_s, server_alive=server_alive, abort=abort)
    outcome = _attempt(job.id, stop, lambda: run_job(model, job.spec, ProgressWriter(store, job.id), stop))
    if stop.orphaned:
        log.warning("job %s abandoned: the server has exited", job.id)
        return
    recorder.record(job.id, outcome, stop)


def execute_batch(
    model,
    store: BaseJobStore,
    jobs: list[Job],
    timeout_s: float,
    server_alive: Callable[[], bool] = parent_alive,
    recorder: Recorder | None = None,
) -> None:
    """Run claimed in-betweening jobs of one length and iteration count in one batched optimization
    and record each one's outcome as ``execute`` would. A job whose input does not decode fails alone;
    if the batch itself raises, every job is run again alone, so one job cannot fail another. The
    batch stops early, at any stage, only when every job in it is cancelled (or timed out, or orphaned);
    a job cancelled while the others go on ends cancelled when the batch's in-betweening ends, without
    its result document being built. Each job's result is, bit for
    bit, the one it gets alone (``inbetween_batch``), and its progress (and so its final record) carries
    its own clip's loss, the one it reports alone, not the batch's mean."""
    from nemf_core.tasks.inbetween import inbetween_batch
    from service.jobs.spec import decode_inputs

    recorder = recorder or Recorder(store, server_alive=server_alive)
    ready, keyframes = [], []
    for job in jobs:
        try:
            keyframes.append(decode_inputs(job.spec, model.skeleton)["keyframes"])
            ready.append(job)
        except Exception as exc:
            recorder.record(job.id, Outcome(JobStatus.FAILED, error=job_error(exc)))
    if len(ready) < 2:
        for job in ready:
            execute(model, store, job, timeout_s, server_alive, recorder)
        return
    stops = [StopCheck(store, job.id, timeout_s, server_alive=server_alive) for job in ready]
    writers = [ProgressWriter(store, job.id) for job in ready]

    def progress(iteration: int, total: int, clip_losses: list[float]) -> None:
        for write, loss in zip(writers, clip_losses, strict=True):  # each job its own clip's loss
            write(iteration, total, loss)

    def should_stop() -> bool:
        return all([stop() for stop in stops])  # noqa: C419 (a list: every job's flags are refreshed)

    from service.jobs.runner import job_result

    try:
        opts = ready[0].spec.get("options", {})  # the same for every job of a batch (batch_key)
        motions = inbetween_batch(
            model,
            keyframes,
            opts.get("iterations"),  # None: the model's default
            should_stop=should_stop,
            clip_callback=progress,
            start=opts.get("start", "auto"),
            method=opts.get("method", "nemf"),
            foot_lock=opts.get("foot_lock", False),
            contact_weight=opts.get("contact_weight"),
            rig=opts.get("rig", "auto"),
        )
    except TaskStopped:  # every job of the batch is cancelled, timed out or orphaned
        for job, stop in zip(ready, stops):
            if not stop.orphaned:
                recorder.record(job.id, _outcome(stop, None), stop)
        return
    except Exception as exc:
        log.info("batch of %d jobs failed (%s); running each alone", len(ready), exc)
        for job in ready:
            execute(model, store, job, timeout_s, server_alive, recorder)
        return
    log.info("ran %d in-betweening jobs in one batch", len(ready))
    for job, stop, motion in zip(ready, stops, motions):
        if stop.orphaned:
            log.warning("job %s abandoned: the server has exited", job.id)
            continue
        build = partial(job_result, model, "inbetween", motion, job.spec.get("options", {}), stop)
        recorder.record(job.id, _attempt(job.id, stop, build), stop)


@dataclass(frozen=True)
class Outcome:
    """How a job came out, to be recorded: ``status`` with its ``result`` (succeeded) or ``error`` (failed)."""

    status: JobStatus
    result: dict | None = None
    error: dict | None = None

    def write(self, store: BaseJobStore, job_id: str) -> None:
        """Record it; StoreUnavailableError while the store takes no write."""
        if self.status is JobStatus.SUCCEEDED:
            _succeed(store, job_id, self.result)
        elif self.status is JobStatus.FAILED:
            store.fail(job_id, self.error)
        else:
            store.mark_cancelled(job_id)


CANCELLED = Outcome(JobStatus.CANCELLED)


def _outcome(stop: StopCheck, result: dict | None) -> Outcome:
    """How a job that ran to its end (``result``) or to its stop (None) came out."""
    if stop.timed_out:
        return _timed_out(stop.timeout_s)
    if stop.cancelled or result is None:
        return CANCELLED
    return Outcome(JobStatus.SUCCEEDED, result=result)


def _attempt(job_id: str, stop: StopCheck, work: Callable[[], dict]) -> Outcome:
    """How ``work()``, which makes job ``job_id``'s result with ``stop`` as its stop check, came out:
    its result; its cancel or timeout, at whatever stage ``stop`` stopped it (TaskStopped); or the
    failure it raised (any input may be bad; the worker must survive it)."""
    try:
        result = work()
    except TaskStopped as stopped:
        log.info("job %s stopped during %s", job_id, stopped.stage)
        return _outcome(stop, None)
    except Exception as exc:
        log.info("job %s failed: %s", job_id, exc)
        return Outcome(JobStatus.FAILED, error=job_error(exc))
    return _outcome(stop, result)


def _timed_out(timeout_s: float) -> Outcome:
    error = {"title": "Job timed out", "detail": f"the job ran longer than {timeout_s:g} s"}
    return Outcome(JobStatus.FAILED, error=error)


def _succeed(store: BaseJobStore, job_id: str, result: dict) -> None:
    try:
        store.succeed(job_id, result)
    except ValueError as exc:  # a result with NaN or Infinity is not JSON
        store.fail(job_id, {"title": "Job failed", "detail": f"the result could not be stored: {exc}"})


def _revised(outcome: Outcome, stop: StopCheck) -> Outcome:
    """A result not yet stored gives way to its job's timeout or cancel request (``stop`` is polled)."""
    if outcome.result is None:
        return outcome
    stop()
    if stop.timed_out:
        return _timed_out(stop.timeout_s)
    return CANCELLED if stop.cancelled else outcome


def _unstored(result: dict, retry_s: float, error: StoreUnavailableError) -> Outcome:
    """The failure recorded in place of a result the store did not take in ``retry_s`` seconds."""
    size_mb = len(json.dumps(result)) / 1e6
    detail = f"the result ({size_mb:.1f} MB) could not be stored in {retry_s:g} s of retries: {error}"
    return Outcome(JobStatus.FAILED, error={"title": "Result not stored", "detail": detail})


class StoreReport:
    """A worker's word to the pool about the job store: why its last write failed, or nothing once one
    went through. It lives in shared memory without a lock (``Array("c", SIZE, lock=False)`` of the
    pool's ``multiprocessing`` context), so a worker killed mid-write blocks no one; in a single
    process (tests, ``execute`` alone) it is a plain buffer."""

    SIZE = 512

    def __init__(self, buffer=None):
        self.buffer = buffer if buffer is not None else ctypes.create_string_buffer(self.SIZE)

    def failing(self, reason: str) -> None:
        """Say why the store is failing (cut to the buffer, at a character's end)."""
        cut = reason.encode("utf-8", "replace")[: self.SIZE - 1].decode("utf-8", "ignore")
        self.buffer.value = cut.encode()

    def clear(self) -> None:
        self.buffer.value = b""

    def reason(self) -> str | None:
        """Why the store is failing, or None."""
        return self.buffer.value.decode("utf-8", "replace") or None  # "replace": a read torn by a write


class SharedFlag:
    """A flag between the pool and one of its workers, without a lock: one byte of shared memory
    (``RawValue("b")`` of the pool's ``multiprocessing`` context; in a single process a plain ctypes
    byte). A ``multiprocessing.Event`` is not safe here: its ``set()`` waits until every process sleeping
    in its ``wait()`` has woken, so a worker killed while it waited (a SIGTERM to the whole process group,
    as ``kill -TERM -PGID`` or a systemd stop sends, or the kernel's OOM killer) blocked the server's
    drain for good. ``set`` and ``is_set`` are one write and one read; ``wait`` polls every ``POLL_S``."""

    POLL_S = 0.05

    def __init__(self, value=None):
        self.value = value if value is not None else ctypes.c_byte(0)

    def set(self) -> None:
        self.value.value = 1

    def is_set(self) -> bool:
        return bool(self.value.value)

    def wait(self, timeout: float | None = None) -> bool:
        """Whether the flag is set, once it is or after ``timeout`` seconds (None: until it is)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self.is_set():
            left = self.POLL_S if deadline is None else deadline - time.monotonic()
            if left <= 0:
                return False
            time.sleep(min(self.POLL_S, left))
        return True


class Recorder:
    """Records job outcomes, trying again every ``STORE_RETRY_EVERY_S`` while the store takes no write,
    for at most ``retry_s`` seconds a job. Meanwhile a result not yet stored gives way to its job's
    cancel request or timeout; once the time is up it becomes a failure saying why (``_unstored``),
    tried once. An outcome still not written waits in ``pending`` for ``flush``. ``report`` says
    whether the last write failed."""

    def __init__(
        self,
        store: BaseJobStore,
        retry_s: float = DEFAULT_STORE_RETRY_S,
        server_alive: Callable[[], bool] = parent_alive,
        report: StoreReport | None = None,
    ):
        self.store, self.retry_s, self.server_alive = store, retry_s, server_alive
        self.report = report or StoreReport()
        self.pending: list[tuple[str, Outcome]] = []

    def record(self, job_id: str, outcome: Outcome, stop: StopCheck | None = None) -> None:
        """Write ``outcome`` of job ``job_id`` (``stop``: its StopCheck, polled while retrying); returns
        once written, left pending, or abandoned because the server is gone."""
        give_up = time.monotonic() + self.retry_s
        while (error := self._try(job_id, outcome)) is not None:
            if not self.server_alive():
                log.warning("job %s abandoned: the server has exited", job_id)
                return
            outcome = outcome if stop is None else _revised(outcome, stop)
            if time.monotonic() >= give_up:
                self._give_up(job_id, outcome, error)
                return
            log.warning("job store unavailable, retrying in %g s: %s", STORE_RETRY_EVERY_S, error)
            time.sleep(STORE_RETRY_EVERY_S)

    def flush(self) -> bool:
        """Try each pending outcome once more; True when none is left."""
        if self.pending:
            self.pending = [(job_id, o) for job_id, o in self.pending if self._try(job_id, o) is not None]
            self.wrote()
        return not self.pending

    def wrote(self) -> None:
        """Another write went through: the store is not failing, unless outcomes still wait."""
        if not self.pending:
            self.report.clear()

    def failing(self, error: StoreUnavailableError) -> None:
        self.report.failing(f"worker {os.getpid()}: {error}")

    def _try(self, job_id: str, outcome: Outcome) -> StoreUnavailableError | None:
        """Write ``outcome`` once: None when written, else the store's error (reported)."""
        try:
            outcome.write(self.store, job_id)
        except StoreUnavailableError as exc:
            self.failing(exc)
            return exc
        self.wrote()
        return None

    def _give_up(self, job_id: str, outcome: Outcome, error: StoreUnavailableError) -> None:
        """After ``retry_s``: record a result as a failure saying why (or a failure, a cancel, as it is)
        with one more try, else keep it pending."""
        if outcome.result is not None:
            outcome = _unstored(outcome.result, self.retry_s, error)
        log.error(
            "job %s: not stored in %g s (%s); recording it %s", job_id, self.retry_s, error, outcome.status
        )
        if self._try(job_id, outcome) is not None:
            log.error("job %s: %s kept, to be recorded before the next job", job_id, outcome.status)
            self.pending.append((job_id, outcome))


def worker_main(
    checkpoint: str | None,
    database: str,
    threads: int,
    timeout_s: float,
    loaded,
    stop,
    log_level: str | None = None,
    batch_size: int = 1,
    store_retry_s: float = DEFAULT_STORE_RETRY_S,
    store_report=None,
    heartbeat_s: float = 5.0,
) -> None:
    """Process entry point (``multiprocessing`` spawn target). ``loaded`` and ``stop`` are the pool's
    ``SharedFlag`` objects: set here once the checkpoint is loaded, and set by the pool (or a SIGTERM) to stop.
    ``log_level``: set up JSON logs at that level (the server does when it logs JSON itself).
    ``batch_size``: up to this many queued jobs that ``batch_key`` groups run in one optimization.
    ``store_retry_s``: how long an outcome write is retried (``Recorder``); ``store_report``: the shared
    buffer of this worker's ``StoreReport``; ``heartbeat_s``: how often a PostgreSQL store hears that
    the running jobs are alive."""
    import torch

    from nemf_core.model.checkpoint import load_checkpoint
    from service.logs import configure_logging

    if log_level is not None:
        configure_logging(log_level)
    # Ctrl-C reaches the whole process group: the server, not each worker, decides how jobs end. So may
    # a SIGTERM (``kill -TERM -PGID``, systemd's default stop): the worker then stops as its pool would
    # tell it to (no new job, the running one goes on) while the server drains; the pool kills a worker
    # still running at the drain's end and puts its job back in the queue.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, lambda signum, frame: stop.set())

    torch.set_num_threads(threads)
    model = load_checkpoint(checkpoint)
    store = _open_store(database, stop)
    recorder = Recorder(store, store_retry_s, report=StoreReport(store_report))
    loaded.set()
    pid = os.getpid()
    while not stop.is_set() and parent_alive():
        try:
            if not recorder.flush():  # outcomes not yet stored come before another job
                stop.wait(STORE_RETRY_EVERY_S)
                continue
            job = store.claim(pid)
            recorder.wrote()
            if job is None:
                stop.wait(IDLE_POLL_S)
                continue
            more = store.claim_like(pid, job, batch_size - 1, batch_key) if batch_size > 1 else []
            with _heartbeat(store, [job, *more], heartbeat_s):
                if more:
                    execute_batch(model, store, [job, *more], timeout_s, recorder=recorder)
                else:
                    execute(model, store, job, timeout_s, recorder=recorder)
        except StoreUnavailableError as exc:  # read-only, disk full, locked: keep serving
            recorder.failing(exc)
            log.warning("worker %d: job store unavailable: %s", pid, exc)
            stop.wait(STORE_RETRY_EVERY_S)
        except Exception:
            log.exception("worker %d: unexpected error", pid)
            stop.wait(STORE_RETRY_EVERY_S)


def _heartbeat(store, jobs: list[Job], every_s: float):
    """PostgreSQL: heartbeats of the jobs while they run (else the sweeper fails them as lost,
    ``service.jobs.queue_procrastinate``); SQLite: nothing."""
    if not hasattr(store, "heartbeat"):
        return contextlib.nullcontext()
    from service.jobs.queue_procrastinate import Heartbeat

    return Heartbeat(store, [job.id for job in jobs], every_s)


def _open_store(database: str, stop) -> BaseJobStore:
    """The job store, retried while it cannot be opened (a replacement worker during a storage fault)."""
    while True:
        try:
            return open_store(database)  # a path or a PostgreSQL URL (service.jobs.stores)
        except StoreUnavailableError as exc:
            log.warning("job store unavailable, retrying in %g s: %s", STORE_RETRY_EVERY_S, exc)
            if stop.wait(STORE_RETRY_EVERY_S) or not parent_alive():
                raise
