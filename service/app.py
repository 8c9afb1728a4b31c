"""The FastAPI application: ``create_app(settings)``. The lifespan opens the job store, reads the model's
metadata, starts the worker pool and stops it on shutdown."""

from __future__ import annotations

from contextlib import asynccontextmanager

from fastapi import Depends, FastAPI
from fastapi.middleware.cors import CORSMiddleware

from nemf_core.checkpoint import DEFAULT_CHECKPOINT, CheckpointError, read_metadata
from service.jobs.pool import WorkerPool
from service.jobs.store import JobStore
from service.problems import install_handlers
from service.routes import health, jobs, model, tasks
from service.settings import Settings
from service.state import ServiceState, metadata_model, require_api_key


def open_state(settings: Settings) -> ServiceState:
    """Open the store, fail jobs a dead server left running, read the model metadata, start the pool."""
    store = JobStore(settings.database)
    store.fail_running("server restarted while running")
    store.purge_finished(settings.result_retention_s)
    state = ServiceState(settings, store)
    try:
        state.metadata = read_metadata(settings.checkpoint or DEFAULT_CHECKPOINT)
        state.model_view = metadata_model(state.metadata)
        state.skeleton = state.model_view.skeleton
    except (CheckpointError, KeyError, ValueError) as exc:
        state.model_error = f"cannot read the checkpoint: {exc}"
        return state
    state.pool = WorkerPool(settings, store)
    state.pool.start()
    return state


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        app.state.service = open_state(settings)
        try:
            yield
        finally:
            if app.state.service.pool is not None:
                app.state.service.pool.stop()

    app = FastAPI(
        title="nemf",
        summary="Neural Motion Fields as a service: reconstruction, in-betweening, sampling, blends, fitting",
        version="0.1.0",
        lifespan=lifespan,
    )
    install_handlers(app)
    if settings.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins, allow_methods=["*"], allow_headers=["*"],
                           expose_headers=["Location", "Retry-After"])
    secured = [Depends(require_api_key)]
    app.include_router(tasks.router, prefix="/v1", dependencies=secured)
    app.include_router(jobs.router, prefix="/v1", dependencies=secured)
    app.include_router(model.router, prefix="/v1", dependencies=secured)
    app.include_router(health.router)
    return app
