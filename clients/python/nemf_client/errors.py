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
    │   └── RequestTimeout      a request ran past the client's ``timeout`` (connect, headers and the
    │                           whole body, however slowly its bytes come; also a ``TimeoutError``)
    ├── NemfProtocolError       a success answer whose body is not what the service sends (a proxy's HTML
    │                           page, a malformed job): .status, .excerpt (the body's start), .response
    ├── JobFailed               a job ended ``failed`` (.job, .problem: its recorded error)
    ├── JobCancelled            a job ended ``cancelled`` (.job)
    └── WaitTimeout             ``wait(timeout=...)`` ran out, event-stream reads included (also a
                                ``TimeoutError``; .job: the last known state, None if it never came)
"""

from __future__ import annotations

import json
import re
from typing import TYPE_CHECKING

import httpx
import pydantic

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


class RequestTimeout(ConnectionFailed, TimeoutError):
    """A request ran past the client's ``timeout``: a deadline for the request as a whole (connecting,
    sending, the headers and the complete body), however slowly the server sends its bytes. Not
    retried: the timeout bounds the call. A ``ConnectionFailed`` (as httpx's timeouts were before) and a
    ``TimeoutError``."""


EXCERPT_CHARS = 200
"""The most characters of a body that an error quotes."""


def excerpt(body: str | bytes | None, limit: int = EXCERPT_CHARS) -> str:
    """The start of a body for an error message: one line (runs of white space as one space), at most
    ``limit`` characters, bytes decoded as UTF-8 with replacement characters."""
    if isinstance(body, bytes):
        body = body[: limit * 4].decode("utf-8", errors="replace")
    text = re.sub(r"\s+", " ", body or "").strip()
    return text if len(text) <= limit else text[: limit - 3] + "..."


class NemfProtocolError(NemfError):
    """A success answer (or an event of the job's stream) whose body is not what the service sends: not
    JSON (a proxy's or a captive portal's HTML page), or JSON of another shape (a job without its id,
    a result that is not a result document). ``status``: its HTTP status; ``excerpt``: the body's start
    (``EXCERPT_CHARS`` at most); ``response``: the httpx response."""

    def __init__(self, what: str, response: httpx.Response | None = None, body: str | bytes | None = None):
        self.response = response
        self.status = None if response is None else response.status_code
        if body is None and response is not None:
            try:
                body = response.content
            except httpx.ResponseNotRead:  # a stream: its body was not read
                body = b""
        self.excerpt = excerpt(body)
        super().__init__(f"{_request_line(response)}{self.status} answer {what}; it starts {self.excerpt!r}")


def _request_line(response: httpx.Response | None) -> str:
    try:
        request = response.request  # RuntimeError for a response without its request
    except (AttributeError, RuntimeError):
        return ""
    return f"{request.method} {request.url.path}: "


def _reason(exc: Exception) -> str:
    """What a parser said about a body, short: the first pydantic error (its place and message)."""
    if isinstance(exc, pydantic.ValidationError) and exc.errors():
        first = exc.errors()[0]
        return f"{'.'.join(map(str, first.get('loc', ()))) or 'body'}: {first.get('msg', 'invalid')}"
    return excerpt(f"{type(exc).__name__}: {exc}", 120)


def decoded(response: httpx.Response, what: str, parse=lambda body: body, body: str | bytes | None = None):
    """``parse`` of the JSON of ``body`` (default: the response's body); a ``NemfProtocolError`` naming
    ``what`` was expected when it is not JSON or ``parse`` refuses it (a pydantic error, a missing key)."""
    text = response.content if body is None else body
    try:
        value = json.loads(text)
    except (ValueError, TypeError):  # json.JSONDecodeError and UnicodeDecodeError are ValueErrors
        raise NemfProtocolError(f"is not JSON ({what} expected)", response, text) from None
    try:
        return parse(value)
    except (pydantic.ValidationError, KeyError, IndexError, TypeError, ValueError, AttributeError) as exc:
        raise NemfProtocolError(f"is not {what} ({_reason(exc)})", response, text) from None


def json_object(value) -> dict:
    """``value`` when it is a JSON object; else a TypeError naming what it is."""
    if not isinstance(value, dict):
        kinds = {list: "an array", str: "a string", bool: "a boolean", int: "a number", float: "a number"}
        raise TypeError(f"a JSON object expected, got {kinds.get(type(value), 'null')}")
    return value


class JobFailed(NemfError):
    """A job ended ``failed``; ``problem`` is its recorded error (type, title, detail, errors)."""

    def __init__(self, job: Job):
        self.job = job
        try:
            self.problem = Problem.of_job_error(job.error or {})
        except pydantic.ValidationError:  # an error of another shape: its text as the detail
            self.problem = Problem(
                title="Job failed", detail=excerpt(json.dumps(job.error, default=str), 500)
            )
        super().__init__(f"job {job.id} ({job.kind}) failed: {self.problem.title}: {self.problem.detail}")


class JobCancelled(NemfError):
    """A job ended ``cancelled``."""

    def __init__(self, job: Job):
        self.job = job
        super().__init__(f"job {job.id} ({job.kind}) was cancelled")


class WaitTimeout(NemfError, TimeoutError):
    """``wait`` gave up before the job ended; the job goes on. ``job`` is its last known state (None when
    the service did not show it in time: a stream and a status read that never completed), ``job_id``
    its id."""

    def __init__(self, job: Job | None, timeout_s: float, job_id: str = ""):
        self.job, self.job_id = job, job.id if job is not None else job_id
        state = f"still {job.status}" if job is not None else "not known to have ended"
        super().__init__(f"job {self.job_id} is {state} after {timeout_s:g} s")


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
        try:
            return Problem.model_validate(body)
        except pydantic.ValidationError:  # a problem of another shape (a status that is not a number)
            pass
    detail = response.text[:500] if response.content else response.reason_phrase
    return Problem(status=response.status_code, title=response.reason_phrase or "HTTP error", detail=detail)


def raise_for_problem(response: httpx.Response) -> httpx.Response:
    """``response`` when it is a success (< 400), else its typed ``ProblemError`` (the body read)."""
    if response.status_code < 400:
        return response
    raise error_class(response.status_code)(problem_of(response), response)
