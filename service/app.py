"""The FastAPI application: ``create_app(settings)``. The lifespan opens the job store, reads the model's
metadata, starts the worker pool and the job monitor, and stops them on shutdown: the pool drains,
giving running jobs ``settings.drain_timeout_s`` to finish before it re-queues them. A job store that
fails while serving (read-only, disk full) answers 503 (``service.errors``).

When ``settings.api_key`` is set, the key guards every route but ``/health/*``: the API, ``/metrics``
and the documentation (``/docs``, ``/redoc``, ``/openapi.json``; the browser pages then need a client that
sends ``X-API-Key``).
"""

from __future__ import annotations

from contextlib import asynccontextmanager

from fastapi import Depends, FastAPI
from fastapi.middleware.cors import CORSMiddleware

from nemf_core.errors import CheckpointError
from nemf_core.model.checkpoint import DEFAULT_CHECKPOINT, read_metadata
from nemf_core.motion.skeleton import Skeleton
from service import metrics as metrics_routes
from service.docs import install_docs
from service.jobs.monitor import JobMonitor
from service.jobs.pool import WorkerPool
from service.jobs.stores import open_store
from service.logs import configure_logging
from service.metrics import Metrics
from service.middleware import BodyDeadlineMiddleware, RequestMiddleware
from service.problems import install_handlers
from service.routes import health, jobs, model, tasks
from service.settings import Settings
from service.state import ServiceState, require_api_key
from service.viewer import install_viewer


def open_state(settings: Settings, metrics: Metrics | None = None) -> ServiceState:
    """Open the store, fail jobs a dead server left running (SQLite; on PostgreSQL the sweeper fails jobs
    whose worker stopped heartbeating), read the model metadata, start the pool (unless
    ``local_workers`` is off: an API replica)."""
    store = open_store(settings.database)
    state = ServiceState(settings, store)
    if isinstance(settings.database, str):  # PostgreSQL: heartbeats, not a start, decide which jobs are lost
        from service.jobs import queue_procrastinate

        queue_procrastinate.upgrade_schema(store)
        state.queue = queue_procrastinate.QueueClient(store)
        lost_after_s = settings.worker_lost_after_s
        state.sweeper = queue_procrastinate.Sweeper(store, state.queue, lost_after_s)
        state.sweeper.start()
    else:
        store.fail_running("server restarted while running")
    store.purge_finished(settings.result_retention_s)
    try:
        state.metadata = read_metadata(settings.checkpoint or DEFAULT_CHECKPOINT)
        state.skeleton = Skeleton.from_dict(state.metadata["skeleton"])
    except (CheckpointError, KeyError, ValueError) as exc:
        state.model_error = f"cannot read the checkpoint: {exc}"
        return state
    if not settings.local_workers:  # an API replica: `nemf worker`s run the jobs
        return state
    state.pool = WorkerPool(settings, store, restarts=None if metrics is None else metrics.worker_restarts)
    state.pool.start()
    return state


def begin_drain(app: FastAPI) -> None:
    """Stop handing jobs to workers at once (``nemf serve`` calls it on SIGTERM); the lifespan's shutdown
    then waits for the running jobs, up to ``drain_timeout_s`` from now."""
    state = getattr(app.state, "service", None)
    if state is not None and state.pool is not None:
        state.pool.begin_drain()


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()
    configure_logging(settings.log_level)  # only if nothing configured logging before
    metrics = Metrics()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        state = app.state.service = open_state(settings, metrics)
        metrics.bind(state)
        monitor = JobMonitor(state.store, metrics)
        monitor.start()
        try:
            yield
        finally:
            if state.pool is not None:
                state.pool.stop(settings.drain_timeout_s)
            monitor.stop()
            if state.sweeper is not None:
                state.sweeper.stop()
            if state.queue is not None:
                state.queue.close()

    app = FastAPI(
        title="nemf",
        summary="Neural Motion Fields as a service: reconstruction, in-betweening, sampling, blends, fitting",
        version="0.1.0",
        lifespan=lifespan,
        openapi_url=None,  # served by service.docs, behind the API key
        docs_url=None,
        redoc_url=None,
    )
    app.state.metrics = metrics
    install_handlers(app)
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origins,
            allow_methods=["*"],
            allow_headers=["*"],
            expose_headers=["Location", "Retry-After", "X-Request-ID"],
        )
    app.add_middleware(BodyDeadlineMiddleware, timeout_s=settings.body_timeout_s)  # 408 on a slow body
    app.add_middleware(RequestMiddleware, metrics=metrics)
    secured = [Depends(require_api_key)]
    app.include_router(tasks.router, prefix="/v1", dependencies=secured)
    app.include_router(jobs.router, prefix="/v1", dependencies=secured)
    app.include_router(model.router, prefix="/v1", dependencies=secured)
    app.include_router(metrics_routes.router, dependencies=secured)
    install_docs(app, dependencies=secured)
    install_viewer(app)  # public static page; its data reads go through /v1 with the key
    app.include_router(health.router)
    return app
