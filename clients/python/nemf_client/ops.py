"""What the client does, written once for the sync and the async client: each operation is a generator
that yields the I/O it needs (``Send`` a request, ``Open`` an event stream and ``ReadLine`` from it,
``Close`` it, ``Sleep``) and is sent back the outcome; a failed connection is thrown into it as
``ConnectionFailed``. ``Client`` runs these with httpx's sync API and ``time.sleep``, ``AsyncClient``
with its async API and ``asyncio.sleep`` (the "sans-I/O" pattern).

Operations: ``request`` (one request with its retries: 429/503 honouring ``Retry-After``, failed
connections), ``submit``, ``get_job``, ``list_jobs``, ``cancel``, ``result``, ``download``, ``wait``
(follows ``/v1/jobs/{id}/events``, falls back to polling when the stream drops) and ``run`` (submit,
wait, result). A success answer whose body is not what the service sends (not JSON, a job without its
fields, a result that is not one) raises ``NemfProtocolError`` with its status and the body's start.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Generator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import httpx

from nemf_client import endpoints
from nemf_client.endpoints import Call
from nemf_client.errors import (
    ConnectionFailed,
    JobCancelled,
    JobFailed,
    NemfProtocolError,
    NotFound,
    ProblemError,
    Unauthorized,
    WaitTimeout,
    decoded,
    json_object,
    raise_for_problem,
)
from nemf_client.events import EventParser
from nemf_client.files import Input
from nemf_client.models import Job, ProgressEvent
from nemf_client.progress import Reporter
from nemf_client.retry import RetryPolicy

log = logging.getLogger("nemf_client")
T = TypeVar("T")


@dataclass(frozen=True)
class Send:
    """Send ``call`` and read the whole response; answered with the ``httpx.Response``."""

    call: Call


@dataclass(frozen=True)
class Open:
    """Send ``call`` as a streamed request (an event stream); answered with the ``httpx.Response``, its
    body read only when it is an error (status >= 400)."""

    call: Call


@dataclass(frozen=True)
class ReadLine:
    """The next line of the open stream (without its line end); answered None at the stream's end."""


@dataclass(frozen=True)
class Close:
    """Close the open stream."""


@dataclass(frozen=True)
class Sleep:
    seconds: float


Step = Send | Open | ReadLine | Close | Sleep
Op = Generator[Step, Any, T]


def connection_failed(exc: httpx.TransportError, step: Step) -> ConnectionFailed:
    """The ``ConnectionFailed`` of a transport error at ``step`` (the httpx error as its cause)."""
    call = getattr(step, "call", None)
    where = "reading the event stream" if call is None else f"{call.method} {call.path}"
    error = ConnectionFailed(f"{where}: {type(exc).__name__}: {exc}")
    error.__cause__ = exc
    return error


# --- one request -------------------------------------------------------------------------------------


def request(call: Call, policy: RetryPolicy) -> Op[httpx.Response]:
    """Send ``call``, retrying as ``policy`` says; the success response, else its ``ProblemError``.
    Every try sends the same ``Call``, so a task's ``Idempotency-Key`` stays the same."""
    attempt = 1
    while True:
        try:
            response = yield Send(call)
        except ConnectionFailed as exc:
            if not policy.connection_errors or attempt >= policy.attempts:
                raise
            wait, why = policy.wait_s(attempt), str(exc)
        else:
            if not policy.retries(response, attempt):
                return raise_for_problem(response)
            wait, why = policy.wait_s(attempt, response), f"{response.status_code} {response.reason_phrase}"
        log.info(
            "retrying %s %s after %s (try %d of %d) in %.2f s",
            call.method, call.path, why, attempt + 1, policy.attempts, wait,
        )  # fmt: skip
        yield Sleep(wait)
        attempt += 1


def _job(call: Call, policy: RetryPolicy) -> Op[Job]:
    response = yield from request(call, policy)
    return decoded(response, "a job", Job.model_validate)


def submit(
    task: str, inputs: dict[str, Input], options: dict, policy: RetryPolicy, idempotency_key: str | None
) -> Op[Job]:
    """Queue a task job (``endpoints.task_call``); the job as accepted (queued, or running already)."""
    return (yield from _job(endpoints.task_call(task, inputs, options, idempotency_key), policy))


def get_job(job: Job | str, policy: RetryPolicy) -> Op[Job]:
    return (yield from _job(endpoints.job_call(job), policy))


def cancel(job: Job | str, policy: RetryPolicy) -> Op[Job]:
    """Cancel a job: a queued one at once, a running one within a few iterations; a finished one stays."""
    return (yield from _job(endpoints.cancel_call(job), policy))


def list_jobs(limit: int, policy: RetryPolicy) -> Op[list[Job]]:
    response = yield from request(endpoints.jobs_call(limit), policy)
    return decoded(response, "a job list", _jobs)


def _jobs(body) -> list[Job]:
    jobs = json_object(body)["jobs"]
    if not isinstance(jobs, list):
        raise TypeError("jobs is not an array")
    return [Job.model_validate(j) for j in jobs]


def get_json(path: str, policy: RetryPolicy) -> Op[Any]:
    """The JSON object at ``path``."""
    response = yield from request(Call("GET", path), policy)
    return decoded(response, "a JSON object", json_object)


# --- results -----------------------------------------------------------------------------------------


def result(job: Job | str, format: str, index: int | None, policy: RetryPolicy) -> Op[dict | str | bytes]:
    """A finished job's result: ``json`` the document (``{"motion": ...}`` or ``{"motions": [...]}``),
    ``bvh`` the BVH text (centimetres), ``glb`` the binary glTF bytes (metres, Y up)."""
    response = yield from request(endpoints.result_call(job, format, index), policy)
    return checked_result(response, format)


def checked_result(response: httpx.Response, format: str) -> dict | str | bytes:
    """A result answer's body in ``format``: the result document (a JSON object with ``motion`` or
    ``motions``), BVH text (from ``HIERARCHY``) or binary glTF bytes (from ``glTF``); any other body (a
    proxy's page) is a ``NemfProtocolError``."""
    if format == "json":
        return decoded(response, "a result document", _result_document)
    if format == "bvh":
        text = response.text
        if not text.lstrip("\ufeff \t\r\n").startswith("HIERARCHY"):
            raise NemfProtocolError("is not a BVH file (no HIERARCHY)", response)
        return text
    if not response.content.startswith(b"glTF"):
        raise NemfProtocolError("is not binary glTF (no glTF header)", response)
    return response.content


def _result_document(body) -> dict:
    if not {"motion", "motions"} & json_object(body).keys():
        raise KeyError("motion or motions")
    return body


def download(
    job: Job | str, path: str | Path, format: str | None, index: int | None, policy: RetryPolicy
) -> Op[Path]:
    """Write a job's result to ``path`` in ``format`` (default: by the suffix, .json/.bvh/.glb)."""
    path = Path(path)
    format = format or endpoints.format_of_path(path)
    response = yield from request(endpoints.result_call(job, format, index), policy)
    checked_result(response, format)  # nothing written for a body that is not the result
    path.write_bytes(response.content)
    return path


# --- waiting -----------------------------------------------------------------------------------------


def finished(job: Job) -> Job:
    """``job`` if it succeeded; ``JobFailed`` or ``JobCancelled`` if it ended otherwise."""
    if job.status == "failed":
        raise JobFailed(job)
    if job.status == "cancelled":
        raise JobCancelled(job)
    return job


def wait(
    job: Job | str, reporter: Reporter, policy: RetryPolicy, poll_s: float, timeout_s: float | None
) -> Op[Job]:
    """Follow a job until it ends, reporting its progress; the succeeded job, else ``JobFailed``,
    ``JobCancelled`` or (after ``timeout_s``) ``WaitTimeout``. The event stream is followed first; if it
    cannot be opened or drops before its ``end`` event, the job is polled every ``poll_s`` seconds. On the
    stream the deadline is checked at each line (a quiet stream sends one every 15 s)."""
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    try:
        current = yield from follow_events(job, reporter, deadline)
        while current is None or not current.done:
            current = yield from get_job(job, policy)
            reporter.update(current.progress_event())
            if current.done:
                break
            if deadline is not None and time.monotonic() >= deadline:
                raise WaitTimeout(current, timeout_s)
            yield Sleep(poll_s)
    finally:
        reporter.close()
    return finished(current)


def follow_events(job: Job | str, reporter: Reporter, deadline: float | None) -> Op[Job | None]:
    """Read ``/v1/jobs/{id}/events``, reporting each ``progress`` event; the job of its ``end`` event,
    or None when the stream could not be opened, dropped, or ran past ``deadline`` (``time.monotonic``).
    A 401 or 404 is raised: polling would get the same."""
    try:
        response = yield Open(endpoints.events_call(job))
    except ConnectionFailed as exc:
        log.info("no event stream (%s); polling", exc)
        return None
    if response.status_code >= 400:
        log.info("event stream refused (%s); polling", _stream_refused(response))
        job = None  # (the driver closes the refused stream)
    else:
        try:
            job = yield from _read_events(reporter, deadline, response)
        except ConnectionFailed as exc:
            log.info("event stream dropped (%s); polling", exc)
            job = None
    yield Close()  # not in a finally: a generator closed early must not yield; the driver closes it then
    return job


def _stream_refused(response: httpx.Response) -> str:
    """Raise the problem of a refused stream that polling would get too (401, 404); else describe it."""
    try:
        raise_for_problem(response)
    except (Unauthorized, NotFound):
        raise
    except ProblemError as exc:  # 503 and the like: polling retries them
        return str(exc)
    return str(response.status_code)


def _read_events(reporter: Reporter, deadline: float | None, response: httpx.Response) -> Op[Job | None]:
    """The job of the stream's ``end`` event (None: the stream ended or ran past ``deadline``); an event
    whose data is not what the service sends is a ``NemfProtocolError``."""
    parser = EventParser()
    while deadline is None or time.monotonic() < deadline:
        line = yield ReadLine()
        if line is None:
            return None
        event = parser.feed(line)
        if event is None:
            continue
        if event.event == "progress":
            progress = decoded(response, "a progress event", ProgressEvent.of_event, event.data)
            reporter.update(progress)
        elif event.event == "end":
            return decoded(response, "an end event (a job)", Job.model_validate, event.data)
    return None


def run(
    task: str,
    inputs: dict[str, Input],
    options: dict,
    progress,
    format: str,
    index: int | None,
    policy: RetryPolicy,
    poll_s: float,
    timeout_s: float | None,
) -> Op[dict | str | bytes]:
    """Submit a task, wait for it (``progress`` as ``wait`` takes it) and return its result in
    ``format``."""
    job = yield from submit(task, inputs, options, policy, None)
    reporter = Reporter(progress, f"{task} {job.id[:8]}")
    job = yield from wait(job, reporter, policy, poll_s, timeout_s)
    return (yield from result(job, format, index, policy))
