"""The one map from exceptions to problems (RFC 9457 problem details), for HTTP answers and failed jobs.

``problem_of(exc)`` turns the library's input errors (``nemf_core.errors``), the job store's errors and
``Problem`` itself into a ``Problem``: status, title, detail, ``errors: [{field, message, line?}]`` and a
type slug. ``service.problems`` answers requests with it; a worker records ``job_error(exc)``, the same
problem less its HTTP status, as a failed job's ``error``. No FastAPI here, so that workers (of this
service or of a distributed engine) import nothing of the web layer.
"""

from __future__ import annotations

from dataclasses import dataclass

from nemf_core.errors import (
    CheckpointError,
    MotionFormatError,
    RigMapError,
    SkeletonMismatchError,
    TaskInputError,
)
from service.jobs.store import IdempotencyConflictError, QueueFullError, StoreUnavailableError
from service.limits import ERROR_DETAIL_BYTES, ResultTooLarge, bounded_errors, brief

TYPE_BASE = "urn:nemf:problem:"
QUEUE_RETRY_AFTER_S = 5
STORE_RETRY_AFTER_S = 10


class Problem(Exception):
    """An error to answer with a problem-details body (``slug``: the type's last part).

    Its document is bounded whatever it echoes (``service.limits``): ``detail`` and each entry's
    ``field`` and ``message`` are cut (``brief``), ``errors`` keeps its first ``ERROR_ENTRIES`` entries
    and ``errors_left_out`` counts the rest, which the detail also says."""

    def __init__(
        self,
        status: int,
        title: str,
        detail: str,
        errors: list[dict] | None = None,
        slug: str | None = None,
        headers: dict[str, str] | None = None,
    ):
        self.errors, self.errors_left_out = bounded_errors(errors or [])
        if self.errors_left_out:
            noun = "error" if self.errors_left_out == 1 else "errors"
            detail = (
                f"{brief(detail, ERROR_DETAIL_BYTES - 64)} ({self.errors_left_out:,} more {noun} left out)"
            )
        detail = brief(detail, ERROR_DETAIL_BYTES)
        super().__init__(detail)
        self.status, self.title, self.detail = status, title, detail
        self.slug, self.headers = slug, headers or {}

    @property
    def type(self) -> str:
        return TYPE_BASE + self.slug if self.slug else "about:blank"


def field_error(field: str, message: str, line: int | None = None, column: int | None = None) -> dict:
    """One entry of a problem's ``errors``: the field (or ``body``), what is wrong, and where in a text."""
    entry = {"field": field, "message": message}
    if line is not None:
        entry["line"] = line
    if column is not None:
        entry["column"] = column
    return entry


def invalid(field: str, message: str, line: int | None = None) -> Problem:
    """A 422 for one bad field."""
    return Problem(
        422, "Invalid request", f"{field}: {message}", [field_error(field, message, line)], "invalid-request"
    )


@dataclass(frozen=True)
class _Rule:
    status: int
    title: str
    slug: str
    retry_after_s: int | None = None


# the first rule whose class the exception is an instance of applies (BVHError is a MotionFormatError)
RULES: tuple[tuple[type[Exception], _Rule], ...] = (
    (MotionFormatError, _Rule(422, "Invalid motion input", "invalid-motion")),
    (ResultTooLarge, _Rule(422, "Result too large", "result-too-large")),
    (SkeletonMismatchError, _Rule(422, "Unusable input", "unusable-input")),
    (RigMapError, _Rule(422, "Rig not mapped", "rig-not-mapped")),
    (TaskInputError, _Rule(422, "Unusable input", "unusable-input")),
    (CheckpointError, _Rule(503, "Model unavailable", "model-unavailable", 30)),
    (QueueFullError, _Rule(429, "Queue full", "queue-full", QUEUE_RETRY_AFTER_S)),
    (IdempotencyConflictError, _Rule(409, "Idempotency-Key reused", "idempotency-conflict")),
    (StoreUnavailableError, _Rule(503, "Job store unavailable", "store-unavailable", STORE_RETRY_AFTER_S)),
)
MAPPED: tuple[type[Exception], ...] = tuple(cls for cls, _ in RULES)


def _detail(exc: Exception) -> str:
    if isinstance(exc, StoreUnavailableError):
        return f"the job store cannot be used right now ({exc}); nothing was changed, retry later"
    return str(exc)


def _errors(exc: Exception) -> list[dict]:
    if isinstance(exc, MotionFormatError):
        return [field_error(exc.field or "body", exc.reason, exc.line)]
    if isinstance(exc, RigMapError):  # one entry per model joint the input's rig leaves unmapped
        unmapped = [
            field_error(f"rig.{joint}", "no joint of the input's skeleton stands for it")
            for joint in exc.unmapped
        ]
        return [field_error("rig", str(exc)), *unmapped]
    if isinstance(exc, ResultTooLarge):  # one entry per field that sets a factor of its size
        return [field_error(name, message) for name, message in exc.errors]
    if isinstance(exc, (SkeletonMismatchError, TaskInputError)):
        return [field_error("body", str(exc))]
    return []


def problem_of(exc: Exception) -> Problem | None:
    """The problem ``exc`` stands for, or None for an exception with no rule (an internal error)."""
    if isinstance(exc, Problem):
        return exc
    rule = next((r for cls, r in RULES if isinstance(exc, cls)), None)
    if rule is None:
        return None
    headers = {} if rule.retry_after_s is None else {"Retry-After": str(rule.retry_after_s)}
    return Problem(rule.status, rule.title, _detail(exc), _errors(exc), rule.slug, headers)


def job_error(exc: Exception) -> dict:
    """A failed job's ``error``: ``{type, title, detail, errors}`` of ``problem_of(exc)`` (and
    ``errors_left_out`` where some were); an exception with no rule is ``{"title": "Job failed",
    "detail": "<its type>: <its message>"}``, its message cut as a problem's detail is."""
    problem = problem_of(exc)
    if problem is None:
        return {"title": "Job failed", "detail": brief(f"{type(exc).__name__}: {exc}", ERROR_DETAIL_BYTES)}
    error = {"type": problem.type, "title": problem.title, "detail": problem.detail, "errors": problem.errors}
    return error | ({"errors_left_out": problem.errors_left_out} if problem.errors_left_out else {})
