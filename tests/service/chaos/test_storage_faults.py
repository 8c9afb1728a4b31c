"""Storage faults while serving: the database made read-only, and the disk full. Requests that need the
store answer 503 problem details with Retry-After (never 500), the server and its workers keep running,
a job that ends during the fault records its result once the store is back, and everything recovers
once the storage does.

How the faults are made, without root's powers over files:

* read-only: the database file is chmod 0444 and its folder 0555 after start-up. (Root ignores file
  permissions; ``conftest`` starts servers run by root without the capabilities that allow it.)
* disk full: a file-size limit (RLIMIT_FSIZE, set on the running server and workers with ``prlimit``)
  of ``FULL_BYTES``: any write beyond it fails as it would on a full disk (EFBIG, or a short write that
  SQLite reports as "database or disk is full"). Python ignores SIGXFSZ, so the processes get the error,
  not the signal. A tiny filesystem would need root to mount.
"""

from __future__ import annotations

import os
import resource
from contextlib import contextmanager

import pytest

from tests.service.chaos.conftest import (
    WORKERS,
    reconstruct_body,
    result,
    submit,
    wait_final,
    wait_iterating,
    wait_until,
)

pytestmark = pytest.mark.slow  # chaos: real servers killed, stopped and starved

FULL_BYTES = 1024
JOB_ITERATIONS = 60  # ends while the disk is full


@contextmanager
def read_only(database):
    """The database's folder read-only, then the database and its -wal and -shm files."""
    folder = database.parent
    modes = {folder: os.stat(folder).st_mode}
    os.chmod(folder, 0o555)
    for path in [database, *folder.glob(database.name + "-*")]:
        try:  # SQLite may still remove a -wal or -shm file between the glob and here (as root it can)
            mode = os.stat(path).st_mode
            os.chmod(path, 0o444)
        except FileNotFoundError:
            continue
        modes[path] = mode
    try:
        yield
    finally:
        for path, mode in modes.items():
            if path == folder or path.exists():
                os.chmod(path, mode)


@contextmanager
def disk_full(pids):
    limits = {pid: resource.prlimit(pid, resource.RLIMIT_FSIZE) for pid in pids}
    for pid, (_, hard) in limits.items():
        resource.prlimit(pid, resource.RLIMIT_FSIZE, (FULL_BYTES, hard))
    try:
        yield
    finally:
        for pid, limit in limits.items():
            resource.prlimit(pid, resource.RLIMIT_FSIZE, limit)


def _assert_unavailable(response) -> None:
    assert response.status_code == 503, response.text
    assert response.headers["content-type"].startswith("application/problem+json")
    assert response.json()["type"] == "urn:nemf:problem:store-unavailable"
    assert int(response.headers["retry-after"]) > 0


def _assert_fault_answers(server, finished: str) -> None:
    """During a fault: writes answer 503, reads 200 or 503, the process and its workers live on."""
    client, workers = server.client, server.worker_pids()
    _assert_unavailable(client.post("/v1/sample", json={"seed": 1}))
    _assert_unavailable(client.delete(f"/v1/jobs/{finished}"))
    for path in (f"/v1/jobs/{finished}", f"/v1/jobs/{finished}/result", "/v1/jobs", "/metrics"):
        r = client.get(path)
        assert r.status_code in (200, 503), (path, r.status_code, r.text)
        if r.status_code == 503:
            _assert_unavailable(r)
    assert client.get("/health/live").status_code == 200
    assert server.proc.poll() is None and server.worker_pids() == workers and len(workers) == WORKERS


def _assert_recovered(server, finished: str, kept: dict) -> None:
    client = server.client
    assert result(client, finished) == kept
    assert wait_final(client, submit(client, "/v1/sample", {"seed": 2}))["status"] == "succeeded"
    server.wait_ready(timeout=10)


def test_a_read_only_database_answers_503_until_it_is_writable(healthy):
    server, client = healthy, healthy.client
    finished = submit(client, "/v1/sample", {"seed": 5})
    wait_final(client, finished)
    kept = result(client, finished)
    with read_only(server.database):
        _assert_fault_answers(server, finished)
    _assert_recovered(server, finished, kept)


def test_a_full_disk_answers_503_and_a_job_ending_meanwhile_keeps_its_result(healthy):
    server, client = healthy, healthy.client
    reference = result(
        client, wait_final(client, submit(client, "/v1/reconstruct", reconstruct_body(JOB_ITERATIONS)))["id"]
    )
    finished = submit(client, "/v1/sample", {"seed": 5})
    wait_final(client, finished)
    kept = result(client, finished)
    running = submit(client, "/v1/reconstruct", reconstruct_body(JOB_ITERATIONS))
    wait_iterating(client, running)
    with disk_full([server.pid, *server.worker_pids()]):
        _assert_fault_answers(server, finished)
        wait_until(
            lambda: "job store unavailable, retrying" in server.log(),
            60,
            "the job's result to wait for the disk",
        )
    assert wait_final(client, running, timeout=30)["status"] == "succeeded"
    assert result(client, running)["motion"]["rotations"] == reference["motion"]["rotations"]
    _assert_recovered(server, finished, kept)
