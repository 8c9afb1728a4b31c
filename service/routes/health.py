"""``/health/live`` (the process answers) and ``/health/ready`` (model metadata read, every worker up)."""

from __future__ import annotations

from fastapi import APIRouter

from service.problems import Problem
from service.state import StateDep

router = APIRouter(prefix="/health", tags=["health"])


@router.get("/live")
def live() -> dict:
    return {"status": "alive"}


@router.get("/ready", responses={503: {"description": "model not loaded or a worker down"}})
def ready(state: StateDep) -> dict:
    if state.skeleton is None:
        raise Problem(503, "Not ready", state.model_error or "the model is not loaded", slug="not-ready")
    if state.pool is None or not state.pool.ready():
        detail = "workers are starting or being replaced"
        raise Problem(503, "Not ready", detail, slug="not-ready", headers={"Retry-After": "5"})
    return {"status": "ready", "workers": state.settings.workers}
