"""The server's view of job state changes made by any process (workers, the API, the supervisor): a
thread polls the store every ``POLL_S`` seconds, logs one structured line per change (queued, running,
succeeded, failed, cancelled) and observes the running time of finished jobs in the metrics.

The store's timestamps are written by several processes, and a row may commit a little after its
timestamp, so each poll looks back ``LOOKBACK_S`` seconds and remembers which changes it has reported.
While the store is unavailable it logs one warning, and reports the changes once the store is back.
"""

from __future__ import annotations

import logging
import threading
import time

from service.jobs.status import FINAL, JobStatus
from service.jobs.store import BaseJobStore, JobTimes, StoreUnavailableError
from service.metrics import Metrics

POLL_S = 0.5
LOOKBACK_S = 5.0

log = logging.getLogger("service.jobs")


class JobMonitor:
    def __init__(self, store: BaseJobStore, metrics: Metrics, poll_s: float = POLL_S):
        self.store, self.metrics, self.poll_s = store, metrics, poll_s
        self._seen: dict[tuple[str, str], float] = {}  # (job id, status) -> when that change happened
        self._since = time.time() - LOOKBACK_S
        self._halt = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="nemf-job-monitor", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._halt.set()
        if self._thread is not None:
            self._thread.join()
        try:
            self.poll()  # report what finished during shutdown
        except StoreUnavailableError as exc:
            log.warning(
                "job monitor: the last changes are not reported, the job store is unavailable: %s", exc
            )

    def _run(self) -> None:
        store_down = False
        while not self._halt.wait(self.poll_s):
            try:
                self.poll()
                store_down = False
            except StoreUnavailableError as exc:
                if not store_down:
                    log.warning("job monitor: the job store is unavailable: %s", exc)
                store_down = True
            except Exception:  # keep watching whatever happens
                log.exception("job monitor error")

    def poll(self) -> None:
        now = time.time()
        for job in self.store.changed_since(self._since):
            for status, at in _changes(job):
                if at >= self._since and (job.id, status) not in self._seen:
                    self._seen[job.id, status] = at
                    self._report(job, status)
        self._since = now - LOOKBACK_S
        self._seen = {k: at for k, at in self._seen.items() if at >= self._since}

    def _report(self, job: JobTimes, status: str) -> None:
        fields = {"job_id": job.id, "kind": job.kind, "status": status, "duration_s": None}
        if status == JobStatus.RUNNING:
            fields["duration_s"] = round(job.started_at - job.created_at, 3)  # time queued
        elif status in FINAL and job.started_at is not None:
            fields["duration_s"] = round(job.finished_at - job.started_at, 3)  # time running
            self.metrics.job_duration.labels(job.kind, status).observe(job.finished_at - job.started_at)
        log.info("job %s %s", job.id, status, extra=fields)


def _changes(job: JobTimes) -> list[tuple[str, float]]:
    changes = [(JobStatus.QUEUED.value, job.created_at)]
    if job.started_at is not None:
        changes.append((JobStatus.RUNNING.value, job.started_at))
    if job.status in FINAL and job.finished_at is not None:
        changes.append((job.status, job.finished_at))
    return changes
