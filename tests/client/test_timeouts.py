"""Total timeouts (issue 27, item 9): ``Client(timeout=...)`` bounds each request as a whole (connect,
headers, the complete body) and ``wait(timeout=...)`` the whole wait (event-stream reads, polls and
their retries), however slowly a server drips its bytes, for the sync and the async client alike. On
expiry the typed errors: ``RequestTimeout`` (a ``ConnectionFailed``, a ``TimeoutError``; not retried)
and ``WaitTimeout``. Servers: ``DripServer``, a real local socket (httpx's own read timeout restarts
with every byte, so a mock could not show the fault)."""

from __future__ import annotations

import asyncio
import json
import time

import httpx
import pytest

from nemf_client import (
    AsyncClient,
    Client,
    ConnectionFailed,
    NemfError,
    RequestTimeout,
    ServiceUnavailable,
    WaitTimeout,
)
from nemf_client.deadlines import total_s
from nemf_client.events import LineReader, LineTooLong
from tests.client.drip_server import (
    DripServer,
    complete,
    dripped_body,
    dripped_headers,
    event_stream,
)

JOB_ID = "0123456789abcdef0123456789abcdef"
RUNNING = {"id": JOB_ID, "kind": "sample", "status": "running", "created_at": "2024-01-01T00:00:00Z"}
STATUS = f"/v1/jobs/{JOB_ID}"
EVENTS = f"/v1/jobs/{JOB_ID}/events"

DEADLINE_S = 1.0
MARGIN_S = 3.0
"""Generous, for a slow shared machine: the old client took the server's whole drip (10 s) or more."""
DRIP_EVERY_S = 0.2

CLIENTS = pytest.mark.parametrize("run_async", [False, True], ids=["sync", "async"])


def call(url: str, run_async: bool, name: str, *args, client_timeout: float = 60.0, **kwargs):
    """The client method ``name`` run against ``url`` (the async client's awaited), default retries;
    (what it raised, seconds it took)."""

    def sync():
        with Client(url, timeout=client_timeout) as c:
            return getattr(c, name)(*args, **kwargs)

    async def in_loop():
        async with AsyncClient(url, timeout=client_timeout) as c:
            return await getattr(c, name)(*args, **kwargs)

    start = time.monotonic()
    try:
        if run_async:
            asyncio.run(in_loop())
        else:
            sync()
    except Exception as exc:  # noqa: BLE001 - the test inspects what it was
        return exc, time.monotonic() - start
    pytest.fail(f"{name} returned after {time.monotonic() - start:.1f} s")


def within_deadline(elapsed: float, deadline_s: float = DEADLINE_S) -> None:
    assert deadline_s * 0.9 <= elapsed < deadline_s + MARGIN_S, (
        f"{elapsed:.2f} s for a {deadline_s} s deadline"
    )


# --- Client(timeout=...): the request as a whole -----------------------------------------------------


@CLIENTS
def test_get_of_a_status_body_dripped_a_byte_per_0_2_s_raises_request_timeout_by_its_timeout(run_async):
    with DripServer({STATUS: dripped_body(RUNNING, DRIP_EVERY_S)}) as server:
        error, elapsed = call(server.url, run_async, "get", JOB_ID, client_timeout=DEADLINE_S)
    assert isinstance(error, RequestTimeout), repr(error)
    within_deadline(elapsed)
    assert isinstance(error, ConnectionFailed) and isinstance(error, TimeoutError)
    assert isinstance(error, NemfError) and f"GET {STATUS}" in str(error)
    assert server.seen == [STATUS]  # not retried: the timeout bounds the call


@CLIENTS
def test_get_of_headers_that_never_end_raises_request_timeout_by_its_timeout(run_async):
    with DripServer({STATUS: dripped_headers(DRIP_EVERY_S)}) as server:
        error, elapsed = call(server.url, run_async, "get", JOB_ID, client_timeout=DEADLINE_S)
    assert isinstance(error, RequestTimeout), repr(error)
    within_deadline(elapsed)


@CLIENTS
def test_a_result_dripped_slowly_raises_request_timeout_and_download_writes_nothing(run_async, tmp_path):
    with DripServer({f"{STATUS}/result": dripped_body({"motion": {}}, DRIP_EVERY_S)}) as server:
        target = tmp_path / "result.json"
        error, elapsed = call(server.url, run_async, "download", JOB_ID, target, client_timeout=DEADLINE_S)
    assert isinstance(error, RequestTimeout), repr(error)
    within_deadline(elapsed)
    assert not target.exists()


def test_a_timeout_given_as_httpx_timeout_bounds_the_request_by_its_longest_phase():
    assert total_s(httpx.Timeout(2.0, connect=0.5)) == 2.0 and total_s(httpx.Timeout(None)) is None
    assert total_s(httpx.Timeout(2.0, read=None)) is None
    assert total_s(3) == 3.0 and total_s(None) is None
    with DripServer({STATUS: dripped_body(RUNNING, DRIP_EVERY_S)}) as server:
        start = time.monotonic()
        with pytest.raises(RequestTimeout), Client(server.url, timeout=httpx.Timeout(DEADLINE_S)) as c:
            c.get(JOB_ID)
    within_deadline(time.monotonic() - start)


# --- wait(timeout=...): the whole wait ----------------------------------------------------------------


@CLIENTS
def test_wait_on_an_event_stream_dripping_without_a_newline_raises_wait_timeout_by_its_timeout(run_async):
    routes = {EVENTS: event_stream(b"x", DRIP_EVERY_S), STATUS: complete(200, RUNNING)}
    with DripServer(routes) as server:
        error, elapsed = call(server.url, run_async, "wait", JOB_ID, progress=False, timeout=DEADLINE_S)
    assert isinstance(error, WaitTimeout), repr(error)
    within_deadline(elapsed)
    assert error.job is not None and error.job.status == "running" and error.job_id == JOB_ID


@CLIENTS
def test_wait_on_a_silent_event_stream_ends_by_its_timeout_not_the_clients(run_async):
    routes = {EVENTS: event_stream(), STATUS: complete(200, RUNNING)}
    with DripServer(routes) as server:
        error, elapsed = call(
            server.url, run_async, "wait", JOB_ID, progress=False, timeout=DEADLINE_S, client_timeout=30
        )
    assert isinstance(error, WaitTimeout), repr(error)
    within_deadline(elapsed)


@CLIENTS
def test_wait_where_the_stream_and_the_status_both_drip_raises_wait_timeout_without_a_job(run_async):
    routes = {EVENTS: event_stream(b"data: {", DRIP_EVERY_S), STATUS: dripped_body(RUNNING, DRIP_EVERY_S)}
    with DripServer(routes) as server:
        error, elapsed = call(server.url, run_async, "wait", JOB_ID, progress=False, timeout=DEADLINE_S)
    assert isinstance(error, WaitTimeout), repr(error)
    within_deadline(elapsed)
    assert error.job is None and error.job_id == JOB_ID and JOB_ID in str(error)


@CLIENTS
def test_wait_does_not_pause_for_a_retry_past_its_timeout(run_async):
    """No stream (503) and a status that says 503 with ``Retry-After: 5``: the default policy would
    pause 5 s before each retry; the wait ends by its timeout."""
    busy = complete(503, {"title": "Service Unavailable", "status": 503}, Retry_After="5")
    with DripServer({EVENTS: busy, STATUS: busy}) as server:
        error, elapsed = call(server.url, run_async, "wait", JOB_ID, progress=False, timeout=DEADLINE_S)
    assert isinstance(error, WaitTimeout), repr(error)
    within_deadline(elapsed)


@CLIENTS
def test_a_request_timeout_while_polling_with_time_left_is_raised(run_async):
    """The client's own timeout (0.5 s) ends a dripped status read while ``wait`` has 20 s left."""
    routes = {EVENTS: complete(503, {"title": "Busy", "status": 503}), STATUS: dripped_body(RUNNING, 0.2)}
    with DripServer(routes) as server:
        error, elapsed = call(
            server.url, run_async, "wait", JOB_ID, progress=False, timeout=20, client_timeout=0.5
        )
    assert isinstance(error, RequestTimeout) and not isinstance(error, ServiceUnavailable), repr(error)
    within_deadline(elapsed, 0.5)


@CLIENTS
def test_a_stream_whose_events_come_slowly_still_ends_the_wait(run_async):
    """The chunked reading keeps what it should: events split anywhere, ``\\r\\n`` line ends."""
    done = dict(RUNNING, status="succeeded")
    progress = b'event: progress\r\ndata: {"status": "running"}\r\n\r\n'
    stream = progress + b"event: end\r\ndata: " + json.dumps(done).encode() + b"\r\n\r\n"
    routes = {EVENTS: event_stream(stream, 0.002), STATUS: complete(200, done)}
    with DripServer(routes) as server:
        start = time.monotonic()
        if run_async:
            job = asyncio.run(_async_wait(server.url, timeout=5))
        else:
            with Client(server.url) as c:
                job = c.wait(JOB_ID, progress=False, timeout=5)
    assert job.status == "succeeded" and time.monotonic() - start < 5
    assert server.seen == [EVENTS]


async def _async_wait(url: str, **kwargs):
    async with AsyncClient(url) as c:
        return await c.wait(JOB_ID, progress=False, **kwargs)


# --- the line reader ----------------------------------------------------------------------------------


def _lines(*chunks: bytes) -> list[str]:
    reader, lines = LineReader(), []
    for chunk in chunks:
        reader.feed(chunk)
        while (line := reader.pop()) is not None:
            lines.append(line)
    reader.end()
    while (line := reader.pop()) is not None:
        lines.append(line)
    return lines


def test_the_line_reader_splits_lines_across_chunks_at_every_line_end():
    assert _lines(b"a\r", b"\nb\n", b"\r", b"c\rd", b"\xc3", b"\xa9\n\n") == [
        "a",
        "b",
        "",
        "c",
        "d\u00e9",
        "",
    ]
    assert _lines(b"data: x") == ["data: x"] and _lines(b"a\r") == ["a"] and _lines() == []
    assert _lines(*[bytes([b]) for b in b"x\r\ny\r\n"]) == ["x", "y"]


def test_a_line_over_the_limit_is_refused():
    reader = LineReader(max_bytes=10)
    reader.feed(b"0123456789\n")
    with pytest.raises(LineTooLong):
        reader.feed(b"0123456789a")
