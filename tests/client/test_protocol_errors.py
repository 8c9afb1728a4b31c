"""Answers that are not what the service sends (issue 27, item 10): a proxy's HTML page with 200, a 202
whose job is malformed, a result that is not a result, an event stream of foreign events. Each is a typed
``NemfProtocolError`` (a ``NemfError``) carrying the status and the body's start, from the sync and the
async client alike; never a ``json.JSONDecodeError``, a pydantic error or a ``KeyError``. Servers faked with
``httpx.MockTransport``: no real server."""

from __future__ import annotations

import asyncio
import json

import httpx
import pytest

from nemf_client import (
    NO_RETRY,
    AsyncClient,
    Client,
    JobFailed,
    NemfError,
    NemfProtocolError,
    ServerError,
    ValidationError,
)

JOB_ID = "0123456789abcdef0123456789abcdef"
JOB = {"id": JOB_ID, "kind": "sample", "status": "succeeded", "created_at": "2024-01-01T00:00:00Z"}
PROXY_PAGE = "<html><head><title>Proxy login</title></head>\n<body>  Please sign in to continue " + "x" * 2000
SSE = {"content-type": "text/event-stream"}


def html(status: int = 200) -> httpx.Response:
    return httpx.Response(status, text=PROXY_PAGE, headers={"content-type": "text/html"})


def calls(transport: httpx.MockTransport, run_async: bool = False):
    """``call(name, *args, **kwargs)``: the client method ``name`` run against ``transport`` (sync, or
    the async client awaited), without retries."""

    def sync(name, *args, **kwargs):
        with Client("http://nemf.test", transport=transport, retry=NO_RETRY) as c:
            return getattr(c, name)(*args, **kwargs)

    def in_loop(name, *args, **kwargs):
        async def main():
            async with AsyncClient("http://nemf.test", transport=transport, retry=NO_RETRY) as c:
                return await getattr(c, name)(*args, **kwargs)

        return asyncio.run(main())

    return in_loop if run_async else sync


def protocol_error(call, *args, **kwargs) -> NemfProtocolError:
    with pytest.raises(NemfProtocolError) as info:
        call(*args, **kwargs)
    error = info.value
    assert isinstance(error, NemfError) and len(str(error)) < 600
    return error


CLIENTS = pytest.mark.parametrize("run_async", [False, True], ids=["sync", "async"])

# (method name, its arguments) and the path it asks for
METHODS = [
    (("get", JOB_ID), f"/v1/jobs/{JOB_ID}"),
    (("cancel", JOB_ID), f"/v1/jobs/{JOB_ID}"),
    (("jobs",), "/v1/jobs"),
    (("model",), "/v1/model"),
    (("result", JOB_ID), f"/v1/jobs/{JOB_ID}/result"),
    (("submit", "sample"), "/v1/sample"),
]


@CLIENTS
@pytest.mark.parametrize("method, path", METHODS, ids=[m[0][0] for m in METHODS])
def test_a_proxy_page_with_200_is_a_protocol_error_with_the_status_and_an_excerpt(run_async, method, path):
    transport = httpx.MockTransport(lambda request: html(202 if request.method == "POST" else 200))
    error = protocol_error(calls(transport, run_async), *method)
    assert error.status in (200, 202) and error.excerpt.startswith("<html><head><title>Proxy login")
    assert len(error.excerpt) <= 200 and "\n" not in error.excerpt and "not JSON" in str(error)
    assert path in str(error) and error.response is not None


MALFORMED_JOBS = [
    {"id": JOB_ID},  # no kind, status, created_at
    JOB | {"status": "exploded"},
    JOB | {"created_at": "yesterday"},
    [JOB],
    "queued",
    None,
]


@CLIENTS
@pytest.mark.parametrize(
    "body", MALFORMED_JOBS, ids=["fields-missing", "status", "date", "array", "string", "null"]
)
def test_a_malformed_202_is_a_protocol_error_naming_what_was_expected(run_async, body):
    sent = json.dumps(body)
    transport = httpx.MockTransport(lambda request: httpx.Response(202, content=sent))
    error = protocol_error(calls(transport, run_async), "submit", "sample", count=1)
    assert error.status == 202 and "is not a job" in str(error) and error.excerpt == sent[:200]


@CLIENTS
@pytest.mark.parametrize(
    "body", [{"jobs": "none"}, {"jobs": [{"id": 1}]}, {"items": []}, [], "jobs"], ids=lambda b: repr(b)[:20]
)
def test_a_malformed_job_list_is_a_protocol_error(run_async, body):
    transport = httpx.MockTransport(lambda request: httpx.Response(200, json=body))
    assert "is not a job list" in str(protocol_error(calls(transport, run_async), "jobs"))


@CLIENTS
@pytest.mark.parametrize(
    "format, content",
    [("json", b'{"motor": {}}'), ("json", b"[1, 2]"), ("bvh", PROXY_PAGE.encode()), ("glb", b"<html>")],
    ids=["json-other-object", "json-array", "bvh-html", "glb-html"],
)
def test_a_result_that_is_not_a_result_is_a_protocol_error_and_nothing_is_written(
    run_async, format, content, tmp_path
):
    transport = httpx.MockTransport(lambda request: httpx.Response(200, content=content))
    call = calls(transport, run_async)
    assert protocol_error(call, "result", JOB_ID, format=format).status == 200
    target = tmp_path / f"result.{format}"
    protocol_error(call, "download", JOB_ID, target)
    assert not target.exists()


def _events(*events: tuple[str, str]) -> str:
    return "".join(f"event: {name}\ndata: {data}\n\n" for name, data in events)


STREAMS = {
    "progress-not-json": _events(("progress", "<html>")),
    "progress-without-status": _events(("progress", '{"iteration": 1}')),
    "end-not-a-job": _events(
        ("progress", '{"status": "running", "iteration": 1, "total": 2}'), ("end", "{}")
    ),
}


@CLIENTS
@pytest.mark.parametrize("stream", list(STREAMS))
def test_a_foreign_event_on_the_stream_is_a_protocol_error_with_the_event_data(run_async, stream):
    def handler(request: httpx.Request) -> httpx.Response:
        if request.url.path.endswith("/events"):
            return httpx.Response(200, text=STREAMS[stream], headers=SSE)
        return httpx.Response(200, json=JOB)

    error = protocol_error(calls(httpx.MockTransport(handler), run_async), "wait", JOB_ID, progress=False)
    assert (
        error.status == 200
        and "event" in str(error)
        and error.excerpt == STREAMS[stream].split("data: ")[-1].strip()
    )


def test_a_well_formed_stream_and_job_still_read():
    def handler(request: httpx.Request) -> httpx.Response:
        if request.url.path.endswith("/events"):
            return httpx.Response(
                200, text=STREAMS["end-not-a-job"].replace("{}", json.dumps(JOB)), headers=SSE
            )
        if request.url.path.endswith("/result"):
            return httpx.Response(200, json={"motions": []})
        return httpx.Response(200, json=JOB)

    call = calls(httpx.MockTransport(handler))
    assert call("wait", JOB_ID, progress=False).id == JOB_ID and call("result", JOB_ID) == {"motions": []}


@CLIENTS
def test_a_problem_document_of_another_shape_is_still_the_status_error(run_async):
    """A 422 whose problem has a status that is no number (a pydantic error before): a ValidationError
    whose detail is the body's start."""
    body = {"title": "Invalid", "status": "unprocessable", "errors": "many"}
    transport = httpx.MockTransport(lambda request: httpx.Response(422, json=body))
    with pytest.raises(ValidationError) as info:
        calls(transport, run_async)("get", JOB_ID)
    assert info.value.status == 422 and "unprocessable" in info.value.detail


def test_an_html_error_page_is_the_status_error():
    with pytest.raises(ServerError) as info:
        calls(httpx.MockTransport(lambda request: html(502)))("get", JOB_ID)
    assert info.value.status == 502 and "Proxy login" in info.value.detail


def test_a_failed_job_with_an_error_of_another_shape_is_job_failed():
    failed = JOB | {"status": "failed", "error": {"title": "Job failed", "errors": "not a list"}}
    with pytest.raises(JobFailed) as info:
        calls(httpx.MockTransport(lambda request: httpx.Response(200, json=failed)))(
            "wait", JOB_ID, progress=False
        )
    assert info.value.problem.title == "Job failed" and "not a list" in info.value.problem.detail
