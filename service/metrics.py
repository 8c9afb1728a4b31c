"""Prometheus metrics of one app, in its own ``CollectorRegistry`` (several apps in one process, as in
the tests, do not clash), exposed at ``GET /metrics`` behind the API key like every non-health route.

| metric | type | labels |
|---|---|---|
| ``nemf_http_requests_total`` | counter | method, route (the path template; ``unmatched`` for 404s), status |
| ``nemf_job_duration_seconds`` | histogram | kind, status (final); running time, jobs that started only |
| ``nemf_queue_depth`` | gauge | queued jobs in the store |
| ``nemf_jobs_running`` | gauge | running jobs in the store |
| ``nemf_workers_alive`` | gauge | worker processes alive |
| ``nemf_workers_busy`` | gauge | PostgreSQL only: live ``nemf worker`` processes running a job |
| ``nemf_worker_restarts_total`` | counter | dead workers the supervisor replaced |
| ``nemf_cpu_info`` | info | model, isa, hardware_isa, bf16_hardware, torch_capability: this server's CPU (``nemf_core.cpu``) |

The gauges are read at each scrape. On SQLite ``nemf_workers_alive`` counts this server's pool. On
PostgreSQL every figure comes from the database, so that every API replica reports the same ones:
``nemf_workers_alive`` and ``nemf_workers_busy`` count the ``nemf worker`` processes on any machine whose
Procrastinate heartbeat (``procrastinate_workers.last_heartbeat``, every 10 s) is under
``NEMF_WORKER_LOST_AFTER_S`` old (plus, for ``alive``, this server's own local pool, if it runs one).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from fastapi import APIRouter, Request, Response
from prometheus_client import (
    CONTENT_TYPE_LATEST,
    CollectorRegistry,
    Counter,
    Gauge,
    Histogram,
    Info,
    generate_latest,
)

from service.jobs.status import JobStatus

if TYPE_CHECKING:
    from service.state import ServiceState

JOB_BUCKETS = (0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60, 120, 300, 600, 1800)


def _cpu_labels() -> dict[str, str]:
    from nemf_core.cpu import cpu_features

    cpu = cpu_features()
    return {
        "model": cpu.model,
        "isa": cpu.isa,
        "hardware_isa": cpu.hardware_isa,
        "bf16_hardware": str(cpu.bf16_hardware).lower(),
        "torch_capability": cpu.torch_capability,
    }


class Metrics:
    def __init__(self):
        self.registry = CollectorRegistry()
        r = self.registry
        self.http_requests = Counter(
            "nemf_http_requests", "HTTP requests answered", ["method", "route", "status"], registry=r
        )
        self.job_duration = Histogram(
            "nemf_job_duration_seconds",
            "Running time of finished jobs",
            ["kind", "status"],
            buckets=JOB_BUCKETS,
            registry=r,
        )
        self.queue_depth = Gauge("nemf_queue_depth", "Jobs queued, not yet running", registry=r)
        self.jobs_running = Gauge("nemf_jobs_running", "Jobs running", registry=r)
        self.workers_alive = Gauge("nemf_workers_alive", "Worker processes alive", registry=r)
        self.cpu = Info("nemf_cpu", "The CPU's matrix-product kind (nemf_core.cpu)", registry=r)
        self.cpu.info(_cpu_labels())
        self.workers_busy: Gauge | None = None  # PostgreSQL only (bind)
        self.worker_restarts = Counter(
            "nemf_worker_restarts", "Dead workers replaced by the supervisor", registry=r
        )

    def bind(self, state: ServiceState) -> None:
        """Read the gauges from the running service at each scrape."""
        self.queue_depth.set_function(lambda: state.store.count(JobStatus.QUEUED))
        self.jobs_running.set_function(lambda: state.store.count(JobStatus.RUNNING))

        def local() -> int:
            return 0 if state.pool is None else state.pool.alive()

        if not hasattr(state.store, "worker_counts"):  # SQLite: this server's pool
            self.workers_alive.set_function(local)
            return
        fresh_s = state.settings.worker_lost_after_s
        if self.workers_busy is None:
            self.workers_busy = Gauge(
                "nemf_workers_busy", "nemf worker processes running a job", registry=self.registry
            )
        self.workers_alive.set_function(lambda: state.store.worker_counts(fresh_s)[0] + local())
        self.workers_busy.set_function(lambda: state.store.worker_counts(fresh_s)[1])

    def exposition(self) -> bytes:
        return generate_latest(self.registry)


router = APIRouter(tags=["operations"])


@router.get("/metrics", response_class=Response, responses={200: {"content": {"text/plain": {}}}})
def metrics(request: Request) -> Response:
    """Prometheus text exposition."""
    return Response(request.app.state.metrics.exposition(), media_type=CONTENT_TYPE_LATEST)
