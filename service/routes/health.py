"""``/health`` (the service is up: a person's first check, which also says where the probes are),
``/health/live`` (the process answers) and ``/health/ready`` (model metadata read, every worker up, the
job store taking writes: no worker's last write failed, and the server's own probe write goes through).
None needs the API key."""

from __future__ import annotations

from fastapi import APIRouter, Request

from service.errors import STORE_RETRY_AFTER_S
from service.jobs.store import StoreUnavailableError
from service.problems import Problem
from service.state import ServiceState, StateDep, get_state

router = APIRouter(prefix="/health", tags=["health"])


@router.get("", summary="The service is up")
async def health(request: Request) -> dict:
    """200 while the process answers, whatever the model and the workers do: ``model`` says whether the
    model was read (``loaded``) or not (``unavailable``, the reason in ``/health/ready``). It does no work
    and reads no job; ``ready`` names the route that says whether jobs can run. Like ``/health/live`` it
    runs on the event loop, not in the request thread pool, so busy request threads (downloads, bodies
    being parsed) never delay it."""
    state = get_state(request)
    return {
        "status": "up",
        "model": "loaded" if state.skeleton is not None else "unavailable",
        "live": "/health/live",
        "ready": "/health/ready",
    }


@router.get("/live")
async def live() -> dict:
    return {"status": "alive"}


@router.get(
    "/ready", responses={503: {"description": "model not loaded, a worker down, or the job store failing"}}
)
def ready(state: StateDep) -> dict:
    if state.skeleton is None:
        raise Problem(503, "Not ready", state.model_error or "the model is not loaded", slug="not-ready")
    if state.settings.local_workers and (state.pool is None or not state.pool.ready()):
        detail = "workers are starting or being replaced"
        raise Problem(503, "Not ready", detail, slug="not-ready", headers={"Retry-After": "5"})
    failing = store_problem(state)
    if failing is not None:
        retry = {"Retry-After": str(STORE_RETRY_AFTER_S)}
        raise Problem(
            503, "Not ready", f"the job store is failing: {failing}", slug="store-unavailable", headers=retry
        )
    return {"status": "ready", "workers": state.settings.workers if state.settings.local_workers else 0}


def store_problem(state: ServiceState) -> str | None:
    """Why job outcomes cannot be recorded now (a worker's last write failed, or the server's probe write
    does), or None."""
    reason = None if state.pool is None else state.pool.store_problem()
    if reason is not None:
        return reason
    try:
        state.store.check_writable()
    except StoreUnavailableError as exc:
        return str(exc)
    return None
