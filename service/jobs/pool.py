"""The supervised pool of worker processes (multiprocessing ``spawn``), owned by the server process.

A supervisor thread checks the workers every ``CHECK_S`` seconds. A dead worker is replaced, and the
job it held is marked failed ("worker died"), not retried: a job that killed one worker (out of memory,
a native crash) would likely kill the next. While the store is unavailable the replacement still starts,
and the failure is recorded once the store is back. Every ``PURGE_S`` seconds it also deletes finished
jobs older than the retention time.

Each worker has its own stop and loaded flags (``SharedFlag``: a byte of shared memory, no lock), so a
worker killed anywhere, even while it waits on one, cannot block the server (a ``multiprocessing.Event``'s
``set()`` waits for every process sleeping on it to wake). Each worker also has a ``StoreReport``
(lock-free shared memory) saying why its last write to the job store failed, if it did: ``store_problem`` gives the first such reason, for ``/health/ready``.
Draining (``begin_drain``, on SIGTERM, then ``stop(drain_timeout_s)``): no worker claims
another job, running jobs get up to the drain timeout from the start of the drain to finish, and those
still running are then interrupted and put back in the queue.
"""

from __future__ import annotations

import logging
import multiprocessing
import threading
import time
from dataclasses import dataclass

from service.jobs.store import BaseJobStore, StoreUnavailableError
from service.jobs.worker import SharedFlag, StoreReport, worker_main
from service.logs import json_logging
from service.settings import Settings

CHECK_S = 1.0
PURGE_S = 60.0
STOP_GRACE_S = 5.0  # the default drain timeout

log = logging.getLogger(__name__)


@dataclass
class _Slot:
    process: multiprocessing.process.BaseProcess
    loaded: SharedFlag  # set once the worker has loaded the checkpoint
    stop: SharedFlag  # claim no more jobs, exit when idle
    report: StoreReport  # why the worker's last store write failed (shared memory), if it did


class WorkerPool:
    """``settings.workers`` processes running jobs from ``store``."""

    def __init__(self, settings: Settings, store: BaseJobStore, restarts=None):
        """``restarts``: a Prometheus counter (or anything with ``inc()``) counting replaced workers."""
        self.settings, self.store, self._restarts = settings, store, restarts
        self._ctx = multiprocessing.get_context("spawn")
        self._halt = threading.Event()
        self._dead: set[int] = set()  # pids of dead workers whose jobs are not yet marked failed
        self._drain_started: float | None = None  # time.monotonic() of begin_drain
        self._slots: list[_Slot] = []
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self.replaced = 0  # workers replaced after dying

    def start(self) -> None:
        with self._lock:
            self._slots = [self._spawn() for _ in range(self.settings.workers)]
        self._thread = threading.Thread(target=self._supervise, name="nemf-pool-supervisor", daemon=True)
        self._thread.start()

    def _spawn(self) -> _Slot:
        s = self.settings
        loaded, stop = (SharedFlag(self._ctx.RawValue("b", 0)) for _ in range(2))
        report = self._ctx.Array("c", StoreReport.SIZE, lock=False)
        args = (
            None if s.checkpoint is None else str(s.checkpoint),
            str(s.database),
            s.threads_per_worker,
            s.job_timeout_s,
            loaded,
            stop,
            s.log_level if json_logging() else None,
            s.batch_size,
            s.store_retry_s,
            report,
            s.heartbeat_s,
        )
        proc = self._ctx.Process(target=worker_main, args=args, name="nemf-worker", daemon=True)
        proc.start()
        return _Slot(proc, loaded, stop, StoreReport(report))

    def pids(self) -> list[int]:
        with self._lock:
            return [slot.process.pid for slot in self._slots]

    def alive(self) -> int:
        """How many workers are alive."""
        with self._lock:
            return sum(slot.process.is_alive() for slot in self._slots)

    def ready(self) -> bool:
        """Every worker alive and holding the model."""
        with self._lock:
            return bool(self._slots) and all(s.process.is_alive() and s.loaded.is_set() for s in self._slots)

    def store_problem(self) -> str | None:
        """Why a live worker cannot write to the job store (its last write failed), or None."""
        with self._lock:
            reasons = [slot.report.reason() for slot in self._slots if slot.process.is_alive()]
        return next((r for r in reasons if r), None)

    def check(self) -> None:
        """Replace dead workers, then fail the job each held (later, if the store is unavailable)."""
        with self._lock:
            for i, slot in enumerate(self._slots):
                if self._halt.is_set() or slot.process.is_alive():
                    continue
                pid, code = slot.process.pid, slot.process.exitcode
                log.warning("worker %s died (exit code %s); starting another", pid, code)
                self._dead.add(pid)
                self._slots[i] = self._spawn()
                self.replaced += 1
                if self._restarts is not None:
                    self._restarts.inc()
            for pid in sorted(self._dead):
                try:
                    failed = self.store.fail_running("worker died", worker_pid=pid)
                except StoreUnavailableError as exc:
                    log.warning("job store unavailable, the job of dead worker %s fails later: %s", pid, exc)
                    return
                self._dead.discard(pid)
                log.warning("worker %s died: %d job(s) failed", pid, failed)

    def _supervise(self) -> None:
        waited = 0.0
        while not self._halt.wait(CHECK_S):
            try:
                self.check()
                waited += CHECK_S
                if waited >= PURGE_S:
                    waited = 0.0
                    self.store.purge_finished(self.settings.result_retention_s)
            except Exception:  # keep supervising whatever happens
                log.exception("pool supervisor error")

    def begin_drain(self) -> None:
        """Start draining: workers claim no more jobs and exit once idle; nothing is replaced any more.
        Takes no lock, so a signal handler may call it."""
        if self._drain_started is None:
            self._drain_started = time.monotonic()
        self._halt.set()
        for slot in list(self._slots):
            _tell_stop(slot)

    def stop(self, drain_timeout_s: float = STOP_GRACE_S) -> None:
        """Drain and stop the workers: idle ones exit at once, busy ones when their job ends; once
        ``drain_timeout_s`` has passed since the drain began, the rest are killed and their jobs put
        back in the queue."""
        self.begin_drain()
        if self._thread is not None:
            self._thread.join()
        deadline = self._drain_started + drain_timeout_s
        with self._lock:
            for slot in self._slots:
                _tell_stop(slot)
            for slot in self._slots:
                slot.process.join(max(0.0, deadline - time.monotonic()))
            for slot in self._slots:
                if slot.process.is_alive():
                    slot.process.kill()  # a worker's SIGTERM only tells it to stop after its job
                    slot.process.join()
                    self._settle(slot.process.pid, requeue=True)
                elif slot.process.exitcode != 0:  # died during the drain
                    self._settle(slot.process.pid, requeue=False)
            self._slots = []

    def _settle(self, pid: int, requeue: bool) -> None:
        """Re-queue the job of a worker the drain stopped, or fail that of one that died."""
        try:
            if requeue:
                n = self.store.requeue_running(pid)
                log.warning("worker %s stopped before its job ended: %d job(s) queued again", pid, n)
            else:
                self.store.fail_running("worker died", worker_pid=pid)
        except StoreUnavailableError as exc:  # left running: the next start fails it
            log.error("worker %s stopped mid-job and the store is unavailable: %s", pid, exc)


def _tell_stop(slot: _Slot) -> None:
    """Set a worker's stop flag (a write to shared memory: never blocks, whether the worker lives or not)."""
    slot.stop.set()
