"""``GET /v1/jobs/{id}/events``: server-sent progress events that end with the job."""

import itertools
import json

from tests.service.conftest import motion_doc, wait_for_progress


def read_events(client, job_id: str) -> list[tuple[str, dict]]:
    """The (event, data) pairs of a job's stream, read until the server closes it."""
    events, name = [], None
    with client.stream("GET", f"/v1/jobs/{job_id}/events") as r:
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/event-stream")
        for line in r.iter_lines():
            if line.startswith("event: "):
                name = line.removeprefix("event: ")
            elif line.startswith("data: "):
                events.append((name, json.loads(line.removeprefix("data: "))))
    return events


def test_a_short_job_streams_progress_and_ends_succeeded(client):
    job = client.post("/v1/reconstruct", json={"motion": motion_doc(30), "iterations": 3}).json()
    events = read_events(client, job["id"])
    names = [e for e, _ in events]
    assert names[-1] == "end" and names.count("end") == 1 and set(names[:-1]) == {"progress"}
    assert events[-1][1]["id"] == job["id"] and events[-1][1]["status"] == "succeeded"
    progress = [d for e, d in events if e == "progress"]
    assert set(progress[0]) == {"status", "iteration", "total", "loss"}
    assert progress[-1]["status"] == "succeeded" and progress[-1]["iteration"] == 3
    assert all(a != b for a, b in itertools.pairwise(progress))  # one event per change


def test_events_of_a_cancelled_job_end_cancelled(client):
    job = client.post("/v1/reconstruct", json={"motion": motion_doc(60), "iterations": 2000}).json()
    wait_for_progress(client, job["id"])
    client.delete(f"/v1/jobs/{job['id']}")
    events = read_events(client, job["id"])
    assert events[-1][0] == "end" and events[-1][1]["status"] == "cancelled"


def test_events_of_an_unknown_job_are_404(client):
    r = client.get("/v1/jobs/nope/events")
    assert r.status_code == 404 and r.headers["content-type"] == "application/problem+json"
