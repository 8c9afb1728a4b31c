"""One worker process: load the checkpoint once, then claim and run jobs from the store until told to stop.

A worker never crashes on a job: every exception from ``run_job`` becomes a failed job with a message.
Progress goes to the store every ``PROGRESS_EVERY`` iterations (and on the last); the cancel flag is
read at most every ``CANCEL_POLL_S`` seconds.
"""

from __future__ import annotations

import logging
import os
import time

from nemf_core.checkpoint import SkeletonMismatchError
from nemf_core.errors import MotionFormatError
from nemf_core.tasks.common import TaskInputError
from service.jobs.store import Job, JobStore

PROGRESS_EVERY = 5
CANCEL_POLL_S = 0.2
IDLE_POLL_S = 0.1

log = logging.getLogger(__name__)


class ProgressWriter:
    """The ``callback(iteration, total, loss)`` of a job, writing to the store every few iterations."""

    def __init__(self, store: JobStore, job_id: str, every: int = PROGRESS_EVERY):
        self.store, self.job_id, self.every = store, job_id, every

    def __call__(self, iteration: int, total: int, loss: float) -> None:
        if iteration % self.every == 0 or iteration == total or iteration == 1:
            self.store.update_progress(self.job_id, iteration, total, loss)


class StopCheck:
    """The ``should_stop()`` of a job: True once its cancel flag is set or it has run ``timeout_s``."""

    def __init__(self, store: JobStore, job_id: str, timeout_s: float, poll_s: float = CANCEL_POLL_S):
        self.store, self.job_id, self.poll_s = store, job_id, poll_s
        self.deadline = time.monotonic() + timeout_s
        self.cancelled = self.timed_out = False
        self._next_poll = 0.0

    def __call__(self) -> bool:
        now = time.monotonic()
        if now >= self.deadline:
            self.timed_out = True
        elif now >= self._next_poll:
            self._next_poll = now + self.poll_s
            self.cancelled = self.store.cancel_requested(self.job_id)
        return self.cancelled or self.timed_out


def error_document(exc: BaseException) -> dict:
    """A problem-details-like description of why a job failed."""
    if isinstance(exc, MotionFormatError):
        entry = {"field": exc.field or "body", "message": exc.reason}
        if exc.line is not None:
            entry["line"] = exc.line
        return {"title": "Invalid motion input", "detail": str(exc), "errors": [entry]}
    if isinstance(exc, (SkeletonMismatchError, TaskInputError)):
        return {"title": "Unusable input", "detail": str(exc)}
    return {"title": "Job failed", "detail": f"{type(exc).__name__}: {exc}"}


def execute(model, store: JobStore, job: Job, timeout_s: float) -> None:
    """Run one claimed job and record its outcome: succeeded, failed or cancelled."""
    from service.jobs.runner import run_job

    stop = StopCheck(store, job.id, timeout_s)
    try:
        result = run_job(model, job.spec, ProgressWriter(store, job.id), stop)
    except Exception as exc:  # any input may be bad; the worker must survive it
        log.info("job %s failed: %s", job.id, exc)
        store.fail(job.id, error_document(exc))
        return
    if stop.timed_out:
        store.fail(job.id, {"title": "Job timed out", "detail": f"the job ran longer than {timeout_s:g} s"})
    elif stop.cancelled:
        store.mark_cancelled(job.id)
    else:
        try:
            store.succeed(job.id, result)
        except ValueError as exc:  # a result with NaN or Infinity is not JSON
            store.fail(job.id, {"title": "Job failed", "detail": f"the result could not be stored: {exc}"})


def worker_main(checkpoint: str | None, database: str, threads: int, timeout_s: float, loaded, stop,
                log_level: str | None = None) -> None:
    """Process entry point (``multiprocessing`` spawn target). ``loaded`` and ``stop`` are Events.
    ``log_level``: set up JSON logs at that level (the server does when it logs JSON itself)."""
    import torch

    from nemf_core.checkpoint import load_checkpoint
    from service.logs import configure_logging

    if log_level is not None:
        configure_logging(log_level)

    torch.set_num_threads(threads)
    model = load_checkpoint(checkpoint)
    store = JobStore(database)
    loaded.set()
    pid = os.getpid()
    while not stop.is_set():
        try:
            job = store.claim(pid)
            if job is None:
                stop.wait(IDLE_POLL_S)
                continue
            execute(model, store, job, timeout_s)
        except Exception:  # the store was briefly unavailable (locked, disk): keep serving
            log.exception("worker %d: store error", pid)
            stop.wait(1.0)
