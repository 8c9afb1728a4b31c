"""Retries against the real server's full queue (limit 1, one worker): a 429 is retried with the same
``Idempotency-Key`` until the job is accepted; without retries it is a ``TooManyRequests`` carrying the
``Retry-After``."""

from __future__ import annotations

import threading

import pytest

from nemf_client import NO_RETRY, Client, TooManyRequests
from tests.client.conftest import API_KEY, FAST_RETRY
from tests.client.transports import Recording
from tests.service.conftest import motion_doc

LONG = 2000


def _wait_running(client: Client, job) -> None:
    while (current := client.get(job)).progress is None:
        assert current.status in ("queued", "running"), current


def test_a_full_queue_is_retried_until_the_job_is_accepted(server, client):
    running = client.submit("reconstruct", motion=motion_doc(40), iterations=LONG)
    _wait_running(client, running)
    queued = client.submit("reconstruct", motion=motion_doc(40), iterations=LONG)  # the queue is full
    with Client(server.url, api_key=API_KEY, retry=NO_RETRY) as once, pytest.raises(TooManyRequests) as full:
        once.submit("sample", count=1)
    assert full.value.retry_after_s == 5 and full.value.problem.type.endswith("queue-full")

    transport = Recording()
    cancel = threading.Timer(1.0, client.cancel, args=(running,))  # then `queued` runs: room in the queue
    cancel.start()
    try:
        with Client(server.url, api_key=API_KEY, retry=FAST_RETRY, transport=transport) as retrying:
            accepted = retrying.submit("sample", count=1)
            client.cancel(queued)
            assert retrying.wait(accepted, progress=False).status == "succeeded"
    finally:
        cancel.join()
        client.cancel(queued)
    posts = transport.paths("POST", "/v1/sample")
    assert [p.status for p in posts[:-1]] == [429] * (len(posts) - 1) and posts[-1].status == 202
    assert len(posts) >= 2 and len({p.idempotency_key for p in posts}) == 1 and posts[0].idempotency_key
    assert {p.api_key for p in posts} == {API_KEY}


def test_each_submit_has_a_fresh_idempotency_key(server):
    transport = Recording()
    with Client(server.url, api_key=API_KEY, retry=FAST_RETRY, transport=transport) as c:
        jobs = [c.submit("sample", count=1, seed=9) for _ in range(2)]
        for job in jobs:
            c.wait(job, progress=False)
    keys = [e.idempotency_key for e in transport.paths("POST", "/v1/sample") if e.status == 202]
    assert len(keys) == 2 and len(set(keys)) == 2 and jobs[0].id != jobs[1].id
