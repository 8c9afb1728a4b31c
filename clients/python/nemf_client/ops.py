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

Timeouts are deadlines (``time.monotonic()``): each I/O step may carry one (``wait``'s), and the driver
ends a ``Send`` or an ``Open`` by the earlier of it and the client's timeout from the step's start
(``deadline_of``); a step that runs past its deadline has ``RequestTimeout`` thrown in. A request timeout
is not retried, and a retry whose pause would pass the deadline is not made.
"""

from __future__ import annotations

import logging
from collections.abc import Generator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import httpx

from nemf_client import deadlines, endpoints
from nemf_client.endpoints import Call
from nemf_client.errors import (
    ConnectionFailed,
    JobCancelled,
    JobFailed,
    NemfProtocolError,
    NotFound,
    ProblemError,
    RequestTimeout,
    ServiceUnavailable,
    TooManyRequests,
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
from nemf_client.retry import NO_RETRY, RetryPolicy

log = logging.getLogger("nemf_client")
T = TypeVar("T")

LAST_LOOK_S = 0.5
"""How long past its deadline ``wait`` gives its last status read (the job may just have ended)."""


@dataclass(frozen=True)
class Send:
    """Send ``call`` and read the whole response, by ``deadline`` (and the client's timeout); answered
    with the ``httpx.Response``."""

    call: Call
    deadline: float | None = None


@dataclass(frozen=True)
class Open:
    """Send ``call`` as a streamed request (an event stream); answered with the ``httpx.Response`` (by
    ``deadline`` and the client's timeout), its body read only when it is an error (status >= 400)."""

    call: Call
    deadline: float | None = None


@dataclass(frozen=True)
class ReadLine:
    """The next line of the open stream (without its line end), by ``deadline``; answered None at the
    stream's end."""

    deadline: float | None = None


@dataclass(frozen=True)
class Close:
    """Close the open stream."""


@dataclass(frozen=True)
class Sleep:
    seconds: float


Step = Send | Open | ReadLine | Close | Sleep
Op = Generator[Step, Any, T]


def deadline_of(step: Step, timeout_s: float | None) -> float | None:
    """When ``step``, starting now, must be done: a request (``Send``, ``Open``) by the earlier of its
    deadline and the client's timeout ``timeout_s`` from now; a stream read by its deadline."""
    if isinstance(step, ReadLine):
        return step.deadline
    return deadlines.earliest(getattr(step, "deadline", None), deadlines.after(timeout_s))


def connection_failed(exc: httpx.TransportError, step: Step) -> ConnectionFailed:
    """The ``ConnectionFailed`` of a transport error at ``step`` (the httpx error as its cause): a
    ``RequestTimeout`` for a timeout."""
    call = getattr(step, "call", None)
    where = "reading the event stream" if call is None else f"{call.method} {call.path}"
    kind = RequestTimeout if isinstance(exc, httpx.TimeoutException) else ConnectionFailed
    error = kind(f"{where}: {type(exc).__name__}: {exc}")
    error.__cause__ = exc
    return error


# --- one request -------------------------------------------------------------------------------------


def request(call: Call, policy: RetryPolicy, deadline: float | None = None) -> Op[httpx.Response]:
    """Send ``call``, retrying as ``policy`` says; the success response, else its ``ProblemError``.
    Every try sends the same ``Call``, so a task's ``Idempotency-Key`` stays the same. A try that runs
    past the client's timeout (or ``deadline``) raises ``RequestTimeout`` at once; a retry whose pause
    would end past ``deadline`` pauses until it, then raises ``RequestTimeout``."""
    attempt = 1
    while True:
        try:
            response = yield Send(call, deadline)
        except RequestTimeout:
            raise
        except ConnectionFailed as exc:
            if not policy.connection_errors or attempt >= policy.attempts:
                raise
            wait, why = policy.wait_s(attempt), str(exc)
        else:
            if not policy.retries(response, attempt):
                return raise_for_problem(response)
            wait, why = policy.wait_s(attempt, response), f"{response.status_code} {response.reason_phrase}"
        yield from _pause(call, why, attempt, policy, wait, deadline)
        attempt += 1


def _pause(
    call: Call, why: str, attempt: int, policy: RetryPolicy, wait: float, deadline: float | None
) -> Op[None]:
    """The pause before retry ``attempt + 1``; ``RequestTimeout`` (at the deadline) if it would end
    past ``deadline``."""
    left = deadlines.remaining(deadline)
    if left is not None and wait >= left:
        yield Sleep(max(0.0, left))
        raise RequestTimeout(f"{call.method} {call.path}: {why}; no time left to retry")
    log.info(
        "retrying %s %s after %s (try %d of %d) in %.2f s",
        call.method, call.path, why, attempt + 1, policy.attempts, wait,
    )  # fmt: skip
    yield Sleep(wait)


def _job(call: Call, policy: RetryPolicy, deadline: float | None = None) -> Op[Job]:
    response = yield from request(call, policy, deadline)
    return decoded(response, "a job", Job.model_validate)


def submit(
    task: str, inputs: dict[str, Input], options: dict, policy: RetryPolicy, idempotency_key: str | None
) -> Op[Job]:
    """Queue a task job (``endpoints.task_call``); the job as accepted (queued, or running already)."""
    return (yield from _job(endpoints.task_call(task, inputs, options, idempotency_key), policy))


def get_job(job: Job | str, policy: RetryPolicy, deadline: float | None = None) -> Op[Job]:
    """The job as the service shows it now (retries ending by ``deadline``)."""
    return (yield from _job(endpoints.job_call(job), policy, deadline))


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
    cannot be opened or drops before its ``end`` event, the job is polled every ``poll_s`` seconds.
    ``timeout_s`` is a deadline for the whole wait: every request and every read of the stream ends by
    it (a stream that drips bytes without a newline too); then one last status read, of at most
    ``LAST_LOOK_S``, says whether the job ended meanwhile or gives ``WaitTimeout`` its state."""
    deadline = deadlines.after(timeout_s)
    try:
        current = yield from follow_events(job, reporter, deadline)
        while current is None or not current.done:
            if deadlines.passed(deadline):
                current = yield from _last_look(job, timeout_s)
                break
            current = yield from _poll(job, policy, deadline)
            if current is None:
                continue  # the read ran to the deadline
            reporter.update(current.progress_event())
            if not current.done:
                yield Sleep(_nap(poll_s, deadline))
    finally:
        reporter.close()
    return finished(current)


def _poll(job: Job | str, policy: RetryPolicy, deadline: float | None) -> Op[Job | None]:
    """The job now; None when its read (or a retry's pause) ran to ``deadline``."""
    try:
        return (yield from get_job(job, policy, deadline))
    except RequestTimeout:
        if not deadlines.passed(deadline):
            raise  # the client's own timeout, with time left to wait
        return None


def _nap(poll_s: float, deadline: float | None) -> float:
    """The pause before the next poll: ``poll_s``, cut to the time left."""
    left = deadlines.remaining(deadline)
    return poll_s if left is None else max(0.0, min(poll_s, left))


def _last_look(job: Job | str, timeout_s: float) -> Op[Job]:
    """The job, if a status read within ``LAST_LOOK_S`` shows it ended; else ``WaitTimeout`` with its
    last state (None when that read failed too)."""
    last = job if isinstance(job, Job) else None
    try:
        last = yield from get_job(job, NO_RETRY, deadlines.after(LAST_LOOK_S))
    except (ConnectionFailed, TooManyRequests, ServiceUnavailable) as exc:  # RequestTimeout included
        log.info("no last look at the job (%s)", exc)
    if last is not None and last.done:
        return last
    raise WaitTimeout(last, timeout_s, endpoints.job_id(job))


def follow_events(job: Job | str, reporter: Reporter, deadline: float | None) -> Op[Job | None]:
    """Read ``/v1/jobs/{id}/events``, reporting each ``progress`` event; the job of its ``end`` event,
    or None when the stream could not be opened, dropped, or ran past ``deadline`` (``time.monotonic``).
    A 401 or 404 is raised: polling would get the same."""
    try:
        response = yield Open(endpoints.events_call(job), deadline)
    except ConnectionFailed as exc:  # RequestTimeout included: polling decides what comes next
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
    while not deadlines.passed(deadline):
        line = yield ReadLine(deadline)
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
