"""The supervised pool of worker processes (multiprocessing ``spawn``), owned by the server process.

A supervisor thread checks the workers every ``CHECK_S`` seconds. A dead worker is replaced, and the
job it held is marked failed ("worker died"), not retried: a job that killed one worker (out of memory,
a native crash) would likely kill the next. Every ``PURGE_S`` seconds it also deletes finished jobs older
than the retention time.
"""

from __future__ import annotations

import logging
import multiprocessing
import threading
import time
from dataclasses import dataclass

from service.jobs.store import JobStore
from service.jobs.worker import worker_main
from service.logs import json_logging
from service.settings import Settings

CHECK_S = 1.0
PURGE_S = 60.0
STOP_GRACE_S = 5.0

log = logging.getLogger(__name__)


@dataclass
class _Slot:
    process: multiprocessing.process.BaseProcess
    loaded: object  # multiprocessing Event, set once the worker has loaded the checkpoint


class WorkerPool:
    """``settings.workers`` processes running jobs from ``store``."""

    def __init__(self, settings: Settings, store: JobStore, restarts=None):
        """``restarts``: a Prometheus counter (or anything with ``inc()``) counting replaced workers."""
        self.settings, self.store, self._restarts = settings, store, restarts
        self._ctx = multiprocessing.get_context("spawn")
        self._stop = self._ctx.Event()
        self._halt = threading.Event()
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
        loaded = self._ctx.Event()
        args = (None if s.checkpoint is None else str(s.checkpoint), str(s.database), s.threads_per_worker,
                s.job_timeout_s, loaded, self._stop, s.log_level if json_logging() else None)
        proc = self._ctx.Process(target=worker_main, args=args, name="nemf-worker", daemon=True)
        proc.start()
        return _Slot(proc, loaded)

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

    def check(self) -> None:
        """Replace dead workers, failing the job each held."""
        with self._lock:
            for i, slot in enumerate(self._slots):
                if self._halt.is_set() or slot.process.is_alive():
                    continue
                pid, code = slot.process.pid, slot.process.exitcode
                failed = self.store.fail_running("worker died", worker_pid=pid)
                log.warning("worker %s died (exit code %s, %d job(s) failed); starting another", pid, code, failed)
                self._slots[i] = self._spawn()
                self.replaced += 1
                if self._restarts is not None:
                    self._restarts.inc()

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

    def stop(self) -> None:
        """Stop the workers: idle ones exit at once; after a grace period the rest are terminated and
        their jobs failed ("server stopped while running")."""
        self._halt.set()
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        deadline = time.monotonic() + STOP_GRACE_S
        with self._lock:
            for slot in self._slots:
                slot.process.join(max(0.0, deadline - time.monotonic()))
            for slot in self._slots:
                if slot.process.is_alive():
                    slot.process.terminate()
                    slot.process.join()
                    self.store.fail_running("server stopped while running", worker_pid=slot.process.pid)
            self._slots = []
