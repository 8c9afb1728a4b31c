"""Typed errors: every error answer of the service is a ``ProblemError`` carrying its RFC 9457 problem
document, of the subclass for its status; jobs that end badly raise ``JobFailed`` or ``JobCancelled``.

The hierarchy::

    NemfError
    ├── ProblemError            an HTTP error answer (.problem, .status, .errors, .retry_after_s)
    │   ├── BadRequest          400 and the other input errors:
    │   │   ├── PayloadTooLarge         413
    │   │   ├── UnsupportedMediaType    415
    │   │   └── ValidationError         422
    │   ├── Unauthorized        401
    │   ├── NotFound            404
    │   ├── Conflict            409 (result not ready, Idempotency-Key reused with another body)
    │   ├── TooManyRequests     429 (queue full; raised once the retries are spent)
    │   ├── ServiceUnavailable  503 (model or job store unavailable, too many connections)
    │   └── ServerError         any other 5xx
    ├── ConnectionFailed        the service could not be reached (the httpx error is the cause)
    ├── JobFailed               a job ended ``failed`` (.job, .problem: its recorded error)
    ├── JobCancelled            a job ended ``cancelled`` (.job)
    └── WaitTimeout             ``wait(timeout=...)`` ran out (also a ``TimeoutError``)
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

import httpx

from nemf_client.models import Problem

if TYPE_CHECKING:
    from nemf_client.models import Job


class NemfError(Exception):
    """Base of every error this client raises."""


class ProblemError(NemfError):
    """An error answer of the service, with its problem document (``problem``) and response."""

    def __init__(self, problem: Problem, response: httpx.Response | None = None):
        super().__init__(f"{problem.status} {problem.title}: {problem.detail}")
        self.problem, self.response = problem, response

    @property
    def status(self) -> int:
        return self.problem.status

    @property
    def type(self) -> str:
        return self.problem.type

    @property
    def title(self) -> str:
        return self.problem.title

    @property
    def detail(self) -> str:
        return self.problem.detail

    @property
    def errors(self) -> list:
        """The ``errors`` list: ``FieldError``s naming the field (``keyframes.length``), the message and,
        for texts, the line."""
        return self.problem.errors

    @property
    def fields(self) -> list[str]:
        """The fields the errors name, in order."""
        return [e.field for e in self.problem.errors]

    @property
    def retry_after_s(self) -> float | None:
        """The ``Retry-After`` header's delay in seconds, if the answer had one."""
        from nemf_client.retry import retry_after_s  # retry imports this module

        return None if self.response is None else retry_after_s(self.response)


class BadRequest(ProblemError):
    """400, and the base of the other input errors (413, 415, 422)."""


class PayloadTooLarge(BadRequest):
    """413: the request body is over the server's size limit."""


class UnsupportedMediaType(BadRequest):
    """415: a body of a content type the endpoint does not take."""


class ValidationError(BadRequest):
    """422: invalid input; ``errors`` names each field that is wrong."""


class Unauthorized(ProblemError):
    """401: a missing or wrong API key (``api_key=`` or ``NEMF_API_KEY``)."""


class NotFound(ProblemError):
    """404: no such job (unknown, or its result expired), or no such route."""


class Conflict(ProblemError):
    """409: the job's result is not available, or an Idempotency-Key was reused with another body."""


class TooManyRequests(ProblemError):
    """429: the job queue is full (raised once the client's retries are spent)."""


class ServiceUnavailable(ProblemError):
    """503: the model is not loaded, the job store is unavailable or the server is over its connections."""


class ServerError(ProblemError):
    """Any other 5xx answer."""


class ConnectionFailed(NemfError):
    """The service could not be reached, or the connection broke (the httpx error is ``__cause__``)."""


class JobFailed(NemfError):
    """A job ended ``failed``; ``problem`` is its recorded error (type, title, detail, errors)."""

    def __init__(self, job: Job):
        self.job = job
        self.problem = Problem.of_job_error(job.error or {})
        super().__init__(f"job {job.id} ({job.kind}) failed: {self.problem.title}: {self.problem.detail}")


class JobCancelled(NemfError):
    """A job ended ``cancelled``."""

    def __init__(self, job: Job):
        self.job = job
        super().__init__(f"job {job.id} ({job.kind}) was cancelled")


class WaitTimeout(NemfError, TimeoutError):
    """``wait`` gave up before the job ended; the job goes on (``job`` is its last known state)."""

    def __init__(self, job: Job, timeout_s: float):
        self.job = job
        super().__init__(f"job {job.id} is still {job.status} after {timeout_s:g} s")


BY_STATUS: dict[int, type[ProblemError]] = {
    400: BadRequest,
    401: Unauthorized,
    404: NotFound,
    409: Conflict,
    413: PayloadTooLarge,
    415: UnsupportedMediaType,
    422: ValidationError,
    429: TooManyRequests,
    503: ServiceUnavailable,
}


def error_class(status: int) -> type[ProblemError]:
    """The error class of an HTTP status (>= 400)."""
    return BY_STATUS.get(status) or (ServerError if status >= 500 else BadRequest)


def problem_of(response: httpx.Response) -> Problem:
    """The problem document of an error answer; a body that is not one (a proxy's HTML page) becomes a
    problem of the status with the body's start as its detail."""
    try:
        body = response.json()
    except (json.JSONDecodeError, UnicodeDecodeError, ValueError):
        body = None
    if isinstance(body, dict) and {"title", "status"} <= body.keys():
        return Problem.model_validate(body)
    detail = response.text[:500] if response.content else response.reason_phrase
    return Problem(status=response.status_code, title=response.reason_phrase or "HTTP error", detail=detail)


def raise_for_problem(response: httpx.Response) -> httpx.Response:
    """``response`` when it is a success (< 400), else its typed ``ProblemError`` (the body read)."""
    if response.status_code < 400:
        return response
    raise error_class(response.status_code)(problem_of(response), response)
