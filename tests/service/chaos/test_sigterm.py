"""SIGTERM drains the server: it stops accepting connections and handing out jobs at once, an open event
stream is cut after the drain timeout, the job that can finish within the drain timeout finishes, the one
that cannot goes back to the queue beside the queued jobs, and the process exits with status 0 soon after
the drain timeout. A restart on the same database runs them."""

from __future__ import annotations

import os
import signal
import threading
import time

import httpx
import pytest

from service.jobs.store import JobStore
from tests.service.chaos.conftest import (
    DRAIN_S,
    alive,
    job,
    reconstruct_body,
    submit,
    wait_final,
    wait_iterating,
    wait_until,
)

pytestmark = pytest.mark.slow  # chaos: real servers killed, stopped and starved

SHORT, LONG = 40, 2000  # iterations: within the drain timeout, well beyond it


def _stream(client: httpx.Client, job_id: str, lines: list[str]) -> None:
    try:
        with client.stream("GET", f"/v1/jobs/{job_id}/events") as r:
            lines.extend(r.iter_lines())
    except httpx.HTTPError as exc:  # cut by the shutdown
        lines.append(f"closed: {type(exc).__name__}")


def test_sigterm_finishes_or_requeues_in_flight_jobs_and_exits_cleanly(shared, healthy):
    server, client = healthy, healthy.client
    long_job = submit(client, "/v1/reconstruct", reconstruct_body(LONG))
    wait_iterating(client, long_job)
    lines: list[str] = []
    stream_client = httpx.Client(base_url=str(client.base_url))
    streamer = threading.Thread(target=_stream, args=(stream_client, long_job, lines))
    streamer.start()
    wait_until(lambda: lines, 10, "the event stream to start")
    workers = server.worker_pids()
    # the short job must still run when SIGTERM comes, or its worker takes a queued job first: the
    # stream is set up before it starts, so only two submissions lie between its start and the signal
    short_job = submit(client, "/v1/reconstruct", reconstruct_body(SHORT, seed=1))
    wait_iterating(client, short_job)
    queued = [submit(client, "/v1/sample", {"seed": s}) for s in (1, 2)]

    sent = time.monotonic()
    server.proc.send_signal(signal.SIGTERM)
    wait_until(lambda: _refused(client), 5, "the server to stop accepting connections")
    assert server.proc.wait(timeout=DRAIN_S + 15) == 0
    took = time.monotonic() - sent
    streamer.join(timeout=5)
    stream_client.close()

    assert not streamer.is_alive() and took < DRAIN_S + 8
    store = JobStore(server.database)
    assert store.get(short_job).status == "succeeded"
    requeued = store.get(long_job)
    assert (requeued.status, requeued.worker_pid, requeued.iteration) == ("queued", None, None)
    assert [store.get(j).status for j in queued] == ["queued", "queued"]
    assert not any(alive(p) for p in workers)

    client = shared.restart().client
    for job_id in queued:
        assert wait_final(client, job_id)["status"] == "succeeded"
    assert wait_iterating(client, long_job)["progress"]["total"] == LONG  # it runs again
    client.delete(f"/v1/jobs/{long_job}")
    assert wait_final(client, long_job)["status"] == "cancelled"
    assert job(client, short_job)["status"] == "succeeded"


def _refused(client: httpx.Client) -> bool:
    try:
        httpx.get(client.base_url.copy_with(path="/health/live"), timeout=1)
    except httpx.ConnectError:
        return True
    return False


def test_sigterm_to_the_whole_process_group_drains_as_it_does_sent_to_the_server(shared, healthy):
    """``kill -TERM -PGID`` (and systemd's default stop) reaches the workers too, the idle and the busy:
    the server still drains and exits with status 0, and the running job goes back to the queue. (A
    worker killed while it waited on a multiprocessing Event used to block the drain for good.)"""
    server, client = healthy, healthy.client
    long_job = submit(client, "/v1/reconstruct", reconstruct_body(LONG))
    wait_iterating(client, long_job)
    workers = server.worker_pids()
    assert len(workers) >= 2  # one busy, at least one idle

    sent = time.monotonic()
    os.killpg(server.proc.pid, signal.SIGTERM)
    assert server.proc.wait(timeout=DRAIN_S + 15) == 0
    assert time.monotonic() - sent < DRAIN_S + 8
    wait_until(lambda: not any(alive(p) for p in workers), 10, "the workers to exit")
    requeued = JobStore(server.database).get(long_job)
    assert (requeued.status, requeued.worker_pid, requeued.iteration) == ("queued", None, None)

    client = shared.restart().client
    assert wait_iterating(client, long_job)["progress"]["total"] == LONG  # it runs again
    client.delete(f"/v1/jobs/{long_job}")
    assert wait_final(client, long_job)["status"] == "cancelled"
