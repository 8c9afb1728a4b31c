"""Waiting on a job: progress from the event stream (a function of yours, or a tqdm bar), polling once
the stream drops, a deadline, and cancelling a running job."""

from __future__ import annotations

import pytest

from nemf_client import Client, Conflict, JobCancelled, WaitTimeout
from tests.client.conftest import API_KEY, FAST_RETRY, keyframe_doc
from tests.client.transports import DroppingEvents
from tests.service.conftest import motion_doc

LONG = 2000  # iterations of a job that runs for a minute unless cancelled
PROGRESS = 100  # iterations of a job long enough to be seen running


def test_wait_reports_the_iterations_to_a_progress_function(client):
    """Long enough (a second or so on the tiny model) that the stream, opened after the submit, sees the
    job running: a 20-iteration job could end before it connects and show only its last iteration."""
    seen = []
    job = client.submit("reconstruct", motion=motion_doc(40), iterations=PROGRESS)
    done = client.wait(job, progress=seen.append)
    assert done.status == "succeeded"
    iterations = [e.iteration for e in seen if e.total]
    assert iterations == sorted(iterations) and iterations[-1] == PROGRESS and len(set(iterations)) >= 2
    assert {e.total for e in seen if e.total} == {PROGRESS} and seen[-1].status == "succeeded"
    assert seen[-1].loss is not None


def test_wait_shows_a_tqdm_bar_of_iterations_by_default(client, capsys):
    client.wait(client.submit("inbetween", keyframes=keyframe_doc(30), iterations=12))
    err = capsys.readouterr().err
    assert "12/12" in err and "inbetween" in err


def test_wait_polls_when_the_event_stream_drops(server):
    transport = DroppingEvents()
    with Client(server.url, api_key=API_KEY, retry=FAST_RETRY, transport=transport, poll_s=0.05) as c:
        seen = []
        done = c.wait(c.submit("reconstruct", motion=motion_doc(40), iterations=20), progress=seen.append)
    assert done.status == "succeeded" and seen[-1].iteration == 20
    gets = transport.paths("GET", "/v1/jobs/")
    assert gets[0].path.endswith("/events")  # the stream first; it dropped: then polls of the job
    assert len([e for e in gets if not e.path.endswith("/events")]) >= 1


def test_a_running_job_is_cancelled_and_wait_raises_job_cancelled(client):
    job = client.submit("reconstruct", motion=motion_doc(40), iterations=LONG)
    with pytest.raises(WaitTimeout) as timeout:
        client.wait(job, progress=False, timeout=0.5)
    assert timeout.value.job.status in ("queued", "running")
    seen, cancels = [], []

    def cancel_once_running(event):
        seen.append(event)
        if event.iteration > 0 and not cancels:
            cancels.append(client.cancel(job))

    with pytest.raises(JobCancelled) as cancelled:
        client.wait(job, progress=cancel_once_running)
    assert cancels[0].cancel_requested and cancels[0].status == "running"
    assert cancelled.value.job.status == "cancelled" and seen[-1].iteration < LONG
    with pytest.raises(Conflict) as not_ready:
        client.result(job)
    assert not_ready.value.problem.type.endswith("result-not-ready")
