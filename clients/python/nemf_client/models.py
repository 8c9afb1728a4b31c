"""The service's documents as pydantic models: a job (``Job``, as ``GET /v1/jobs/{id}`` shows it), its
progress (``Progress``, also each ``progress`` server-sent event) and problem documents (``Problem``,
RFC 9457 with the service's ``errors`` list).

Every model keeps fields it does not know (``extra="allow"``), so a newer server does not break an older
client.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict

JobStatus = Literal["queued", "running", "succeeded", "failed", "cancelled"]
FINAL_STATUSES: frozenset[str] = frozenset({"succeeded", "failed", "cancelled"})
"""The statuses a job never leaves."""
TASKS: tuple[str, ...] = ("reconstruct", "inbetween", "sample", "interpolate", "compose", "fit")
"""The task endpoints, ``POST /v1/{task}``."""


class _Document(BaseModel):
    model_config = ConfigDict(extra="allow")


class FieldError(_Document):
    """One entry of a problem's ``errors``: the field (``keyframes.length``, ``body``, ``iterations``),
    what is wrong, and for a text (BVH, JSON) its line and column."""

    field: str = "body"
    message: str = ""
    line: int | None = None
    column: int | None = None


class Problem(_Document):
    """An RFC 9457 problem document (``application/problem+json``)."""

    type: str = "about:blank"
    title: str = ""
    status: int = 0
    detail: str = ""
    errors: list[FieldError] = []

    @classmethod
    def of_job_error(cls, error: dict[str, Any]) -> Problem:
        """A failed job's ``error`` (the problem less its HTTP status) as a problem."""
        return cls.model_validate({"title": "Job failed", "detail": "", **error})


class Progress(_Document):
    """Optimization progress: ``iteration`` of ``total`` test-time optimization steps, and the loss."""

    iteration: int
    total: int
    loss: float | None = None


class ProgressEvent(Progress):
    """One ``event: progress`` of ``/v1/jobs/{id}/events`` (or one poll of the job): its status too.
    ``iteration``/``total`` are 0 while the job has not reported progress yet."""

    status: JobStatus
    iteration: int = 0
    total: int = 0

    @classmethod
    def of_event(cls, data: dict[str, Any]) -> ProgressEvent:
        """The data of an ``event: progress`` (iteration and total null before the first report)."""
        return cls(
            status=data["status"],
            iteration=data.get("iteration") or 0,
            total=data.get("total") or 0,
            loss=data.get("loss"),
        )


class Job(_Document):
    """A job as the service shows it. ``links`` has its ``self`` and ``result`` paths."""

    id: str
    kind: str
    status: JobStatus
    created_at: datetime
    started_at: datetime | None = None
    finished_at: datetime | None = None
    progress: Progress | None = None
    cancel_requested: bool = False
    error: dict[str, Any] | None = None
    links: dict[str, str] = {}

    @property
    def done(self) -> bool:
        """Whether the job has ended (succeeded, failed or cancelled)."""
        return self.status in FINAL_STATUSES

    def progress_event(self) -> ProgressEvent:
        """The job's status and progress as a ``ProgressEvent``."""
        p = self.progress
        if p is None:
            return ProgressEvent(status=self.status)
        return ProgressEvent(status=self.status, iteration=p.iteration, total=p.total, loss=p.loss)
