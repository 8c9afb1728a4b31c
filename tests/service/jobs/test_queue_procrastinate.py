"""The PostgreSQL backend's queue and workers (``service.jobs.queue_procrastinate``): an API replica
(``nemf serve --no-workers``, in-process) and ``nemf worker`` subprocesses on one throwaway PostgreSQL."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import psycopg
import pytest
from fastapi.testclient import TestClient
from typer.testing import CliRunner

from nemf_apps.cli import app as cli
from service.app import create_app
from service.jobs import migrations
from service.jobs.queue_procrastinate import QueueClient, Sweeper, upgrade_schema
from service.jobs.runner import run_job
from service.jobs.store_postgres import PostgresJobStore
from service.settings import Settings
from tests.service.conftest import motion_doc, wait_for, wait_for_progress

HEARTBEAT_S, LOST_AFTER_S = 0.5, 3.0
WORKER_ENV = {"NEMF_HEARTBEAT_S": str(HEARTBEAT_S), "NEMF_WORKER_LOST_AFTER_S": str(LOST_AFTER_S)}


def replica_settings(url: str, checkpoint) -> Settings:
    return Settings(
        checkpoint=checkpoint,
        database=url,
        local_workers=False,
        heartbeat_s=HEARTBEAT_S,
        worker_lost_after_s=LOST_AFTER_S,
        max_body_bytes=200_000,
    )


def start_worker(url: str, checkpoint, concurrency: int = 1) -> subprocess.Popen:
    """``nemf worker`` in a subprocess; returns once it has loaded the model and listens."""
    env = {**os.environ, **WORKER_ENV, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-c", "from nemf_apps.cli import main; main()", "worker"]
    cmd += ["--database", url, "--checkpoint", str(checkpoint), "--threads", "1"]
    cmd += ["--concurrency", str(concurrency)]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 120
    while True:  # Procrastinate registers the worker once it runs
        assert proc.poll() is None, proc.stdout.read()
        with psycopg.connect(url) as db:
            (workers,) = db.execute("SELECT to_regclass('procrastinate_workers')").fetchone()
            if workers is not None and db.execute(f"SELECT COUNT(*) FROM {workers}").fetchone()[0] > 0:
                return proc
        assert time.monotonic() < deadline, "nemf worker did not start"
        time.sleep(0.2)


def stop_worker(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def reconstruct_body(iterations: int) -> dict:
    return {"motion": motion_doc(40), "iterations": iterations}


@pytest.fixture(scope="module")
def cluster(tiny_checkpoint, postgres_url):
    """A fresh schema with an API replica (TestClient) and one ``nemf worker`` (two jobs at once) on it."""
    schema = "queue_module"
    with psycopg.connect(postgres_url, autocommit=True) as db:
        db.execute(f"DROP SCHEMA IF EXISTS {schema} CASCADE")
        db.execute(f"CREATE SCHEMA {schema}")
    url = f"{postgres_url}?options=-csearch_path%3D{schema}"
    with TestClient(create_app(replica_settings(url, tiny_checkpoint))) as client:
        assert client.get("/health/ready").json()["workers"] == 0
        proc = start_worker(url, tiny_checkpoint, concurrency=2)
        try:
            yield client, url, proc
        finally:
            stop_worker(proc)
    with psycopg.connect(postgres_url, autocommit=True) as db:
        db.execute(f"DROP SCHEMA {schema} CASCADE")


def test_db_upgrade_applies_our_schema_and_procrastinates_once(postgres_schema_url):
    runner = CliRunner()
    first = runner.invoke(cli, ["db", "upgrade", "--database", postgres_schema_url])
    assert first.exit_code == 0, first.output
    assert f"0 -> {migrations.latest()}" in first.output and "queue schema: applied" in first.output
    again = runner.invoke(cli, ["db", "upgrade", "--database", postgres_schema_url])
    assert again.exit_code == 0, again.output
    assert "queue schema: present" in again.output
    with psycopg.connect(postgres_schema_url) as db:
        assert db.execute("SELECT to_regclass('procrastinate_jobs')").fetchone()[0] is not None
        assert db.execute("SELECT name FROM queue_schema").fetchall() == [("procrastinate",)]
    assert upgrade_schema(PostgresJobStore(postgres_schema_url)) is False


def _on_one_thread(call, *args):
    """``call(*args)`` with torch on one thread, as the worker runs (``--threads 1``): on two, products
    split differently and round differently, so the bits depended on what earlier tests had set."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return call(*args)
    finally:
        torch.set_num_threads(before)


def test_a_job_through_a_replica_and_a_worker_gives_the_local_pools_result(cluster, model):
    client, url, _ = cluster
    created = client.post("/v1/reconstruct", json=reconstruct_body(6))
    assert created.status_code == 202, created.text
    done = wait_for(client, created.json()["id"], timeout=60)
    assert done["status"] == "succeeded", done
    stored = PostgresJobStore(url, migrate=False).get(done["id"])
    assert stored.result == _on_one_thread(run_job, model, stored.spec)  # what a local pool worker computes
    assert stored.result is not None and _queue_rows(url, done["id"]) == 0  # Procrastinate's job: deleted


def test_the_replicas_metrics_count_the_live_worker_from_the_database(cluster):
    client, _, _ = cluster
    text = client.get("/metrics").text
    assert "nemf_workers_alive 1.0" in text and "nemf_workers_busy 0.0" in text, text


def test_cancelling_a_running_job_stops_it_within_a_few_iterations(cluster):
    client, _, _ = cluster
    job = client.post("/v1/reconstruct", json=reconstruct_body(2000)).json()
    wait_for_progress(client, job["id"], timeout=60)
    assert client.delete(f"/v1/jobs/{job['id']}").status_code == 200
    done = wait_for(client, job["id"], timeout=20)
    assert done["status"] == "cancelled", done
    assert done["progress"]["iteration"] < 2000


def test_a_worker_with_concurrency_two_runs_two_jobs_at_once(cluster):
    client, _, _ = cluster
    jobs = [client.post("/v1/reconstruct", json=reconstruct_body(2000)).json() for _ in range(2)]
    for job in jobs:
        wait_for_progress(client, job["id"], timeout=60)
    assert [client.get(f"/v1/jobs/{j['id']}").json()["status"] for j in jobs] == ["running"] * 2
    for job in jobs:
        client.delete(f"/v1/jobs/{job['id']}")
    assert [wait_for(client, j["id"], timeout=20)["status"] for j in jobs] == ["cancelled"] * 2


def test_procrastinates_abort_alone_cancels_a_running_job(cluster):
    client, url, _ = cluster
    job = client.post("/v1/reconstruct", json=reconstruct_body(2000)).json()
    wait_for_progress(client, job["id"], timeout=60)
    queue = client.app.state.service.queue
    assert queue.abort(job["id"])  # no cancel flag in the store: Procrastinate's abort only
    done = wait_for(client, job["id"], timeout=20)
    assert done["status"] == "cancelled", done


def test_a_job_deferred_twice_runs_once_and_an_undeferred_one_is_deferred_by_the_sweeper(cluster):
    client, url, _ = cluster
    posted = client.post("/v1/reconstruct", json=reconstruct_body(2)).json()
    assert wait_for(client, posted["id"], timeout=60)["status"] == "succeeded"
    store = PostgresJobStore(url, migrate=False)
    job, _ = store.create("reconstruct", store.get(posted["id"]).spec, 32)  # queued, not deferred
    queue = QueueClient(store)
    try:
        queue.defer(job.id)
        queue.defer(job.id)
        assert wait_for(client, job.id, timeout=60)["status"] == "succeeded"
        deadline = time.monotonic() + 10
        while _queue_rows(url, job.id):  # the second Procrastinate job finds it taken and ends
            assert time.monotonic() < deadline
            time.sleep(0.1)
        late, _ = store.create("reconstruct", store.get(posted["id"]).spec, 32)
        with psycopg.connect(url, autocommit=True) as db:
            db.execute("UPDATE jobs SET created_at = created_at - 60 WHERE id = %s", (late.id,))
        lost, deferred = Sweeper(store, queue, LOST_AFTER_S).sweep()
        assert deferred == [late.id] and lost == []
        assert wait_for(client, late.id, timeout=60)["status"] == "succeeded"
    finally:
        queue.close()


def test_a_queued_job_whose_procrastinate_job_ended_without_it_is_deferred_again(cluster):
    """The database failing between Procrastinate handing a job to a worker and the worker's claim ends
    the Procrastinate job (failed, deleted) while ours stays queued: the sweeper defers it again."""
    client, url, _ = cluster
    posted = client.post("/v1/reconstruct", json=reconstruct_body(2)).json()
    assert wait_for(client, posted["id"], timeout=60)["status"] == "succeeded"
    store = PostgresJobStore(url, migrate=False)
    job, _ = store.create("reconstruct", store.get(posted["id"]).spec, 32)  # queued, not deferred
    queue = QueueClient(store)
    try:
        with psycopg.connect(url, autocommit=True) as db:  # as the lost claim leaves it
            db.execute(
                "UPDATE jobs SET queue_job_id = 987654, created_at = created_at - 60 WHERE id = %s", (job.id,)
            )
        lost, deferred = Sweeper(store, queue, LOST_AFTER_S).sweep()
        assert deferred == [job.id] and lost == []
        assert wait_for(client, job.id, timeout=60)["status"] == "succeeded"
    finally:
        queue.close()


def _queue_rows(url: str, job_id: str) -> int:
    """Procrastinate jobs (todo or doing: the workers delete finished ones) of job ``job_id``."""
    with psycopg.connect(url) as db:
        sql = "SELECT COUNT(*) FROM procrastinate_jobs WHERE args->>'job_id' = %s"
        return db.execute(sql, (job_id,)).fetchone()[0]


def test_a_starting_replica_fails_no_running_job_and_a_stale_one_fails_as_worker_lost(
    tiny_checkpoint, postgres_schema_url
):
    store = PostgresJobStore(postgres_schema_url)
    upgrade_schema(store)
    live, _ = store.create("inbetween", {"kind": "inbetween"}, 32)
    stale, _ = store.create("inbetween", {"kind": "inbetween"}, 32)
    assert store.claim_id(live.id, 1) and store.claim_id(stale.id, 2)  # held by workers elsewhere
    with TestClient(create_app(replica_settings(postgres_schema_url, tiny_checkpoint))) as client:
        assert client.get(f"/v1/jobs/{live.id}").json()["status"] == "running"
        with psycopg.connect(postgres_schema_url, autocommit=True) as db:
            db.execute("UPDATE jobs SET heartbeat_at = heartbeat_at - 60 WHERE id = %s", (stale.id,))
        deadline = time.monotonic() + 10
        while client.get(f"/v1/jobs/{stale.id}").json()["status"] != "failed":
            store.heartbeat([live.id])
            assert time.monotonic() < deadline, "the stale job was not failed"
            time.sleep(0.2)
        failed = client.get(f"/v1/jobs/{stale.id}").json()
        assert "worker lost" in str(failed["error"])
        assert client.get(f"/v1/jobs/{live.id}").json()["status"] == "running"


@pytest.mark.slow  # two worker starts and the heartbeat timeout: about 12 s
def test_a_worker_killed_mid_job_fails_it_as_worker_lost_and_nothing_else_breaks(
    tiny_checkpoint, postgres_schema_url
):
    with TestClient(create_app(replica_settings(postgres_schema_url, tiny_checkpoint))) as client:
        worker = start_worker(postgres_schema_url, tiny_checkpoint)
        try:
            job = client.post("/v1/reconstruct", json=reconstruct_body(2000)).json()
            wait_for_progress(client, job["id"], timeout=60)
            worker.kill()  # SIGKILL: no chance to record anything
            worker.wait()
            killed_at = time.monotonic()
            done = wait_for(client, job["id"], timeout=LOST_AFTER_S + 10)
            assert done["status"] == "failed" and "worker lost" in str(done["error"]), done
            assert time.monotonic() - killed_at < LOST_AFTER_S + 5
            assert _queue_rows(postgres_schema_url, job["id"]) == 0  # its Procrastinate job too
            worker = start_worker(postgres_schema_url, tiny_checkpoint)  # the next worker runs the next job
            after = client.post("/v1/reconstruct", json=reconstruct_body(4)).json()
            assert wait_for(client, after["id"], timeout=60)["status"] == "succeeded"
            assert client.get(f"/v1/jobs/{job['id']}").json()["status"] == "failed"  # still final
        finally:
            stop_worker(worker)


def test_serve_no_workers_needs_postgres(tmp_path):
    with pytest.raises(ValueError, match="PostgreSQL"):
        Settings(database=tmp_path / "jobs.sqlite3", local_workers=False)
    with pytest.raises(ValueError, match="3 x NEMF_HEARTBEAT_S"):
        Settings(heartbeat_s=5, worker_lost_after_s=10)


def test_worker_and_replica_commands_refuse_a_sqlite_database(tmp_path):
    runner = CliRunner()
    db = str(tmp_path / "jobs.sqlite3")
    worker = runner.invoke(cli, ["worker", "--database", db])
    assert worker.exit_code == 2 and "PostgreSQL" in worker.output
    serve = runner.invoke(cli, ["serve", "--no-workers"], env={"NEMF_DATABASE": db})
    assert serve.exit_code == 2 and "PostgreSQL" in serve.output


def test_a_local_pool_on_postgres_heartbeats_its_job(tiny_checkpoint, postgres_schema_url):
    """...and the sweeper deletes the Procrastinate job no worker will need, once the pool took the job."""
    settings = replica_settings(postgres_schema_url, tiny_checkpoint).model_copy(
        update={"local_workers": True, "workers": 1}
    )

    def waiting() -> int:
        with psycopg.connect(postgres_schema_url) as db:
            return db.execute("SELECT COUNT(*) FROM procrastinate_jobs WHERE status = 'todo'").fetchone()[0]

    with TestClient(create_app(settings)) as client:
        job = client.post("/v1/reconstruct", json=reconstruct_body(2000)).json()
        wait_for_progress(client, job["id"], timeout=60)
        time.sleep(LOST_AFTER_S + 1)  # longer than the timeout: alive by its heartbeats
        assert client.get(f"/v1/jobs/{job['id']}").json()["status"] == "running"
        assert waiting() == 0  # swept while it ran
        client.delete(f"/v1/jobs/{job['id']}")
        assert wait_for(client, job["id"], timeout=20)["status"] == "cancelled"


@pytest.mark.slow  # two worker starts: about 12 s
def test_a_worker_stopped_mid_job_puts_it_back_and_the_next_worker_runs_it(
    tiny_checkpoint, postgres_schema_url, monkeypatch
):
    monkeypatch.setitem(WORKER_ENV, "NEMF_DRAIN_TIMEOUT_S", "0.5")
    with TestClient(create_app(replica_settings(postgres_schema_url, tiny_checkpoint))) as client:
        worker = start_worker(postgres_schema_url, tiny_checkpoint)
        try:
            job = client.post("/v1/reconstruct", json=reconstruct_body(2000)).json()
            wait_for_progress(client, job["id"], timeout=60)
            worker.send_signal(signal.SIGTERM)
            assert worker.wait(30) == 0
            back = client.get(f"/v1/jobs/{job['id']}").json()
            assert back["status"] == "queued" and back["progress"] is None, back
            worker = start_worker(postgres_schema_url, tiny_checkpoint)  # the sweeper deferred it again
            wait_for_progress(client, job["id"], timeout=60)
            client.delete(f"/v1/jobs/{job['id']}")
            assert wait_for(client, job["id"], timeout=20)["status"] == "cancelled"
        finally:
            stop_worker(worker)
