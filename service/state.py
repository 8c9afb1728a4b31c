"""What the running service holds (settings, store, pool, model metadata), and the shared dependencies
that routes take with ``Annotated[..., Depends(...)]``."""

from __future__ import annotations

import hmac
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Annotated

from fastapi import Depends, Header, Request

from nemf_core.motion.skeleton import Skeleton
from service.body import BodyParsing
from service.jobs.pool import WorkerPool
from service.jobs.store import BaseJobStore
from service.problems import Problem
from service.settings import Settings

if TYPE_CHECKING:
    from service.jobs.queue_procrastinate import QueueClient, Sweeper


@dataclass
class ServiceState:
    """Set up by the app's lifespan. ``metadata`` and ``skeleton`` are None when the checkpoint could not
    be read (``model_error`` says why); the service then answers but is not ready."""

    settings: Settings
    store: BaseJobStore
    pool: WorkerPool | None = None
    queue: QueueClient | None = None  # PostgreSQL: Procrastinate (service.jobs.queue_procrastinate)
    sweeper: Sweeper | None = None  # PostgreSQL: fails lost jobs, defers undeferred ones
    metadata: dict | None = None
    skeleton: Skeleton | None = None
    model_error: str | None = None
    parsing: BodyParsing = field(default_factory=BodyParsing)  # where task bodies are parsed

    def clip_length(self) -> int:
        return int(self.metadata["clip_length"])


def get_state(request: Request) -> ServiceState:
    return request.app.state.service


StateDep = Annotated[ServiceState, Depends(get_state)]


def loaded_state(state: StateDep) -> ServiceState:
    """The state, or 503 while the model is unavailable."""
    if state.skeleton is None:
        raise Problem(
            503,
            "Model unavailable",
            state.model_error or "the model is not loaded",
            slug="model-unavailable",
            headers={"Retry-After": "30"},
        )
    return state


LoadedDep = Annotated[ServiceState, Depends(loaded_state)]


def require_api_key(state: StateDep, x_api_key: Annotated[str | None, Header()] = None) -> None:
    """When ``settings.api_key`` is set, the ``X-API-Key`` header must equal it (constant-time compare of
    UTF-8 bytes; the key is visible ASCII, which settings check at start-up, so every client's bytes of it
    are the same)."""
    expected = state.settings.api_key
    if expected is None:
        return
    if x_api_key is None or not hmac.compare_digest(x_api_key.encode(), expected.encode()):
        raise Problem(401, "Unauthorized", "a valid X-API-Key header is required", slug="unauthorized")
