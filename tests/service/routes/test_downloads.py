"""Status reads and downloads of a job's result (#27, items 4 and 6), through the service on both backends:
status, list, cancel and event routes answer from the job's summary (its stored spec and result may be
unreadable: they are not read); the JSON result is sent byte for byte as stored; a glTF or BVH is built
once per job and motion, in helper processes of their own (a few at once), and kept."""

from __future__ import annotations

import json
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from service.jobs import exports
from tests.service.conftest import wait_for
from tests.service.jobs.test_light_reads import corrupt, execute

GATE = """
import json, os, sys, time
from service.jobs import exports

gate = sys.argv[1]
exports._exit_with_parent(os.getppid())
for line in sys.stdin:
    request = json.loads(line)
    open(os.path.join(gate, "started-" + request["job_id"]), "w").close()
    while not os.path.exists(os.path.join(gate, "open")):
        time.sleep(0.02)
    print(json.dumps(exports.answer(request)), flush=True)
"""
"""A helper that builds only once the file ``open`` exists in its gate folder, leaving a mark as it starts."""


def sampled(client, count: int = 2, seed: int = 5) -> dict:
    job = wait_for(client, client.post("/v1/sample", json={"count": count, "seed": seed}).json()["id"])
    assert job["status"] == "succeeded", job
    return job


def _end_event(stream: str) -> dict:
    """The data of the ``end`` event of an event stream."""
    (block,) = [b for b in stream.split("\n\n") if b.startswith("event: end\n")]
    return json.loads(block.split("data: ", 1)[1])


def restore(store, job) -> None:
    """Write back the spec and result of ``job`` (a ``Job`` read before ``corrupt``)."""
    spec, result = json.dumps(job.spec), json.dumps(job.result)
    execute(
        store,
        "UPDATE jobs SET spec = ? WHERE id = ?",
        "UPDATE jobs SET spec = %s WHERE id = %s",
        (spec, job.id),
    )
    sql = ("UPDATE job_results SET result = ? WHERE job_id = ?", "UPDATE jobs SET result = %s WHERE id = %s")
    execute(store, *sql, (result, job.id))


def test_status_list_cancel_and_events_answer_without_reading_the_spec_or_result(client):
    job = sampled(client, count=1, seed=21)
    store = client.app.state.service.store
    stored = store.get(job["id"])
    corrupt(store, job["id"])
    try:
        status = client.get(f"/v1/jobs/{job['id']}")
        assert status.status_code == 200 and status.json() == job
        listed = client.get("/v1/jobs", params={"limit": 500})
        assert listed.status_code == 200 and job in listed.json()["jobs"]
        cancelled = client.delete(f"/v1/jobs/{job['id']}")
        assert cancelled.status_code == 200 and cancelled.json() == job  # finished: left as it is
        events = client.get(f"/v1/jobs/{job['id']}/events")
        assert events.status_code == 200 and _end_event(events.text) == job
    finally:  # as it was, for the other tests of the session
        restore(store, stored)
    assert client.get(f"/v1/jobs/{job['id']}/input").json()["options"] == stored.spec["options"]


def test_the_json_result_is_sent_byte_for_byte_as_stored(client):
    job = sampled(client, count=2, seed=22)
    text = json.dumps(client.app.state.service.store.get(job["id"]).result).encode()  # as the store wrote it
    r = client.get(f"/v1/jobs/{job['id']}/result")
    assert r.status_code == 200 and r.headers["content-type"] == "application/json"
    assert r.content == text and int(r.headers["content-length"]) == len(text)
    assert len(r.json()["motions"]) == 2


def test_a_glb_and_a_bvh_are_built_once_and_kept(client):
    job = sampled(client, count=2, seed=23)
    store, exporter = client.app.state.service.store, exports.EXPORTS
    asked, built = exporter.asked, exporter.built
    url = f"/v1/jobs/{job['id']}/result"
    with ThreadPoolExecutor(6) as downloads:
        answers = list(
            downloads.map(lambda _: client.get(url, params={"format": "glb", "index": 1}), range(6))
        )
    again = client.get(url, params={"format": "glb", "index": 1})
    assert {r.status_code for r in [*answers, again]} == {200} and again.headers[
        "content-type"
    ] == "model/gltf-binary"
    assert len({r.content for r in [*answers, again]}) == 1 and again.content[:4] == b"glTF"
    assert exporter.built == built + 1  # one build for seven downloads
    assert store.export(job["id"], "glb/1") == again.content
    bvh = [client.get(url, params={"format": "bvh", "index": 0}) for _ in range(2)]
    assert bvh[0].text.startswith("HIERARCHY") and bvh[0].content == bvh[1].content
    assert bvh[0].headers["content-type"].startswith("text/plain")
    assert exporter.built == built + 2
    asked = exporter.asked
    for params in ({"format": "glb"}, {"format": "glb", "index": 2}):  # which one? / out of range
        refused = client.get(url, params=params)
        assert refused.status_code == 422 and refused.json()["errors"][0]["field"] == "index"
    assert exporter.asked == asked  # refused from the motion count, without asking a helper


@pytest.fixture
def gated(monkeypatch, tmp_path):
    """``exports.EXPORTS`` replaced by one of 2 helpers that wait for ``tmp_path / "open"``; yields the gate
    folder."""
    script = tmp_path / "gate.py"
    script.write_text(GATE)
    exporter = exports.Exporter(processes=2, command=[sys.executable, str(script), str(tmp_path)])
    monkeypatch.setattr(exports, "EXPORTS", exporter)
    yield tmp_path
    (tmp_path / "open").touch()
    exporter.close()


def _marks(gate: Path) -> int:
    return len(list(gate.glob("started-*")))


def test_builds_run_two_at_once_apart_from_the_request_pool(client, gated):
    jobs = [sampled(client, count=1, seed=30 + i)["id"] for i in range(3)]
    with ThreadPoolExecutor(3 * 4) as downloads:
        waiting = [
            downloads.submit(client.get, f"/v1/jobs/{job_id}/result", params={"format": "glb"})
            for job_id in jobs
            for _ in range(4)
        ]
        deadline = time.monotonic() + 60
        while _marks(gated) < 2:
            assert time.monotonic() < deadline, "no build started"
            time.sleep(0.05)
        time.sleep(0.5)
        assert _marks(gated) == 2  # the third job's build waits for a helper
        assert not any(w.done() for w in waiting)
        assert client.get("/health/live").status_code == 200  # twelve downloads waiting hold no thread
        assert client.get(f"/v1/jobs/{jobs[0]}").json()["status"] == "succeeded"
        (gated / "open").touch()
        answers = [w.result(timeout=120) for w in waiting]
    assert {r.status_code for r in answers} == {200} and _marks(gated) == 3
    assert exports.EXPORTS.built == 3  # one build per job for its four downloads


def test_a_build_that_fails_is_a_503_and_the_next_download_builds_again(client, monkeypatch, tmp_path):
    job = sampled(client, count=1, seed=40)
    crash = tmp_path / "crash.py"
    crash.write_text("import sys\nsys.stdin.readline()\nsys.exit(3)\n")
    monkeypatch.setattr(exports, "EXPORTS", exports.Exporter(command=[sys.executable, str(crash)]))
    url = f"/v1/jobs/{job['id']}/result"
    failed = client.get(url, params={"format": "glb"})
    assert failed.status_code == 503 and "export helper" in failed.json()["detail"]
    assert failed.headers["retry-after"]
    monkeypatch.undo()  # the service's exporter again
    assert client.get(url, params={"format": "glb"}).content[:4] == b"glTF"


def test_downloads_of_an_unfinished_or_unknown_job_are_refused_without_a_build(client):
    asked = exports.EXPORTS.asked
    assert client.get("/v1/jobs/nope/result", params={"format": "glb"}).status_code == 404
    assert client.get("/v1/jobs/nope/input").status_code == 404
    cancelled = client.post("/v1/sample", json={"seed": 41}).json()
    client.delete(f"/v1/jobs/{cancelled['id']}")
    final = wait_for(client, cancelled["id"])
    if final["status"] != "succeeded":  # cancelled before it ran (or while it ran)
        assert client.get(f"/v1/jobs/{cancelled['id']}/result", params={"format": "bvh"}).status_code == 409
    assert exports.EXPORTS.asked == asked
