"""Request and response schemas (pydantic). Requests carry motions as the core's JSON documents, which
the routes validate with the core's readers; responses describe jobs."""

from __future__ import annotations

from datetime import datetime, timezone
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from service.jobs.store import Job

Fps = Field(None, gt=0, le=240, description="output frame rate (30, 60, 120, 240 or any positive rate up to 240)")
MotionDoc = Field(..., description="a JSON motion document (README: JSON motion format) on the model's skeleton")


class RequestModel(BaseModel):
    model_config = ConfigDict(extra="forbid", populate_by_name=True)


class ReconstructRequest(RequestModel):
    motion: dict[str, Any] = MotionDoc
    iterations: int = Field(600, ge=0, description="test-time optimization steps (0: the encoder alone)")
    fps: float | None = Fps


class ReconstructQuery(RequestModel):
    """Options of a BVH upload (``text/plain`` or ``application/octet-stream`` body)."""

    iterations: int = Field(600, ge=0)
    fps: float | None = Fps
    units: Literal["cm", "m", "mm", "in"] = "cm"


class InbetweenRequest(RequestModel):
    keyframes: dict[str, Any] = Field(..., description="a keyframe document (README: Keyframe JSON)")
    iterations: int = Field(600, ge=0)


class SampleRequest(RequestModel):
    count: int = Field(1, ge=1, le=16)
    seed: int = 0
    fps: float | None = Fps


MotionOrBvh = Field(..., description="a JSON motion document on the model's skeleton, or the text of a BVH file (centimetres)")


class InterpolateRequest(RequestModel):
    a: dict[str, Any] | str = MotionOrBvh
    b: dict[str, Any] | str = MotionOrBvh
    steps: int = Field(5, ge=2, le=16, description="motions from A (first) to B (last)")
    iterations: int = Field(0, ge=0)
    fps: float | None = Fps


class ComposeRequest(RequestModel):
    local: dict[str, Any] | str = Field(..., description="JSON motion (or BVH text) whose body (local) motion is kept")
    global_: dict[str, Any] | str = Field(..., alias="global", description="JSON motion (or BVH text) whose root orientation is used")
    iterations: int = Field(0, ge=0)
    fps: float | None = Fps


class FitRequest(RequestModel):
    motion: dict[str, Any] = Field(..., description="a JSON motion on any skeleton (with its skeleton block)")
    iterations: int | None = Field(None, ge=1, description="default: 500 per 32 frames, capped by the server limit")
    fps: float | None = Fps


class FitQuery(RequestModel):
    iterations: int | None = Field(None, ge=1)
    fps: float | None = Fps
    units: Literal["cm", "m", "mm", "in"] = "cm"


class Progress(BaseModel):
    iteration: int
    total: int
    loss: float | None


class JobOut(BaseModel):
    """A job as the API shows it (its result is at ``links.result``)."""

    id: str
    kind: str
    status: Literal["queued", "running", "succeeded", "failed", "cancelled"]
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    progress: Progress | None
    cancel_requested: bool
    error: dict | None
    links: dict[str, str]

    @classmethod
    def of(cls, job: Job) -> JobOut:
        def when(t):
            return None if t is None else datetime.fromtimestamp(t, timezone.utc)

        progress = None if job.iteration is None else Progress(iteration=job.iteration, total=job.total, loss=job.loss)
        return cls(
            id=job.id, kind=job.kind, status=job.status, created_at=when(job.created_at), started_at=when(job.started_at),
            finished_at=when(job.finished_at), progress=progress, cancel_requested=job.cancel_requested, error=job.error,
            links={"self": f"/v1/jobs/{job.id}", "result": f"/v1/jobs/{job.id}/result"},
        )  # fmt: skip


class JobList(BaseModel):
    jobs: list[JobOut]
