"""The PostgreSQL job store beyond the API tests both backends share (test_store, test_status, test_worker):
migrations and ``nemf db upgrade``, workers racing for jobs from their own connections, a server that
goes away and comes back, retention, and the service running its jobs from PostgreSQL end to end."""

from __future__ import annotations

import os
import threading
import time

import psycopg
import pytest
from fastapi.testclient import TestClient
from typer.testing import CliRunner

from nemf_apps.cli import app as cli
from service.jobs import migrations
from service.jobs.store import IdempotencyConflictError, JobStore, QueueFullError, StoreUnavailableError
from service.jobs.store_postgres import PostgresJobStore
from tests.service.conftest import Postgres
from tests.service.jobs.conftest import twin


def _together(n: int, work) -> list:
    """Run ``work(i)`` in ``n`` threads released at once; their results (or exceptions), by ``i``."""
    barrier, out = threading.Barrier(n), [None] * n

    def run(i):
        barrier.wait()
        try:
            out[i] = work(i)
        except Exception as exc:
            out[i] = exc

    threads = [threading.Thread(target=run, args=(i,)) for i in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    return out


def test_db_upgrade_applies_the_migrations_once_and_says_the_versions(postgres_schema_url):
    runner = CliRunner()
    first = runner.invoke(cli, ["db", "upgrade", "--database", postgres_schema_url])
    assert first.exit_code == 0, first.output
    assert f"schema version 0 -> {migrations.latest()}" in first.output
    again = runner.invoke(cli, ["db", "upgrade"], env={"NEMF_DATABASE": postgres_schema_url})
    assert again.exit_code == 0 and f"{migrations.latest()} -> {migrations.latest()}" in again.output
    assert "postgres@" not in first.output  # the store is named by host, port and database only
    with psycopg.connect(postgres_schema_url) as db:
        versions = db.execute("SELECT version FROM schema_version ORDER BY version").fetchall()
        assert versions == [(v,) for v in range(1, migrations.latest() + 1)]


def test_db_upgrade_on_sqlite_and_on_bad_settings(tmp_path):
    runner = CliRunner()
    done = runner.invoke(cli, ["db", "upgrade", "--database", str(tmp_path / "jobs.sqlite3")])
    assert done.exit_code == 0 and "SQLite" in done.output and (tmp_path / "jobs.sqlite3").exists()
    bad = runner.invoke(cli, ["db", "upgrade", "--database", "mysql://x"])
    assert bad.exit_code == 2 and "not supported" in bad.output
    down = runner.invoke(cli, ["db", "upgrade", "--database", "postgresql://nemf@127.0.0.1:1/x"])
    assert down.exit_code == 1 and "cannot connect" in down.output


def test_servers_starting_together_apply_each_migration_once(postgres_schema_url):
    results = _together(4, lambda i: PostgresJobStore(postgres_schema_url, migrate=False).upgrade())
    n = migrations.latest()
    assert sorted(results) == [(0, n)] + [(n, n)] * 3
    assert PostgresJobStore(postgres_schema_url).schema_version() == migrations.latest()


def test_workers_claiming_at_once_never_get_the_same_job(store):
    ids = {store.create("sample", {"group": i % 3}, queue_limit=100)[0].id for i in range(60)}

    def worker(i):
        mine, own = [], twin(store)
        while (job := own.claim(worker_pid=1000 + i)) is not None:
            mine.append(job)
            mine += own.claim_like(1000 + i, job, limit=2, key=lambda spec: spec["group"])
        return mine

    taken = [job for jobs in _together(6, worker) for job in jobs]
    assert sorted(j.id for j in taken) == sorted(ids)  # each job once, none left
    assert all(store.get(j.id).worker_pid == j.worker_pid and j.status == "running" for j in taken)


def test_creates_at_once_keep_the_idempotency_key_and_the_queue_limit(store):
    same = _together(6, lambda i: twin(store).create("sample", {}, 10, idempotency_key="k", body_hash="h"))
    assert len({job.id for job, _ in same}) == 1 and sorted(c for _, c in same) == [False] * 5 + [True]
    with pytest.raises(IdempotencyConflictError):
        store.create("sample", {}, 10, idempotency_key="k", body_hash="other")
    full = _together(6, lambda i: twin(store).create("sample", {"i": i}, queue_limit=4))
    assert sum(isinstance(r, tuple) for r in full) == 3  # one slot was taken by the keyed job
    assert sum(isinstance(r, QueueFullError) for r in full) == 3 and store.count("queued") == 4


def _finished_ago(store, job_id: str, seconds: float) -> None:
    if isinstance(store, JobStore):
        with store._connect() as db:
            db.execute("UPDATE jobs SET finished_at = ? WHERE id = ?", (time.time() - seconds, job_id))
    else:
        with store._connect() as db:
            db.execute("UPDATE jobs SET finished_at = %s WHERE id = %s", (time.time() - seconds, job_id))


def test_a_dead_workers_jobs_are_settled_by_host_and_pid_not_by_pid_alone(postgres_schema_url):
    """A server's pool fails (or re-queues) the job of its dead worker 77; worker 77 of another machine,
    on the same database, keeps running its own."""
    store = PostgresJobStore(postgres_schema_url)
    try:
        mine, theirs, drained = (store.create("sample", {"n": i}, queue_limit=10)[0] for i in range(3))
        assert {store.claim(77).id, store.claim(77).id} == {mine.id, theirs.id}
        assert store.claim(78).id == drained.id
        with psycopg.connect(postgres_schema_url) as db:
            db.execute("UPDATE jobs SET worker_host = 'elsewhere' WHERE id = %s", (theirs.id,))
        assert store.fail_running("worker died", worker_pid=77) == 1
        assert store.requeue_running(77) == 0
        assert store.get(mine.id).status == "failed" and store.get(theirs.id).status == "running"
        assert store.requeue_running(78) == 1 and store.get(drained.id).status == "queued"
    finally:
        store.close()


def test_retention_purges_only_jobs_finished_before_it(store):
    old, recent, waiting = (store.create("sample", {}, 8)[0] for _ in range(3))
    store.claim(1), store.claim(1)
    store.succeed(old.id, {"motions": []}), store.fail(recent.id, {"title": "x"})
    _finished_ago(store, old.id, 7200)
    _finished_ago(store, recent.id, 60)
    assert store.purge_finished(older_than_s=3600) == 1
    assert store.get(old.id) is None and store.get(recent.id).status == "failed"
    assert store.get(waiting.id).status == "queued"


def test_kept_connections_serve_the_calls(postgres_schema_url):
    store = PostgresJobStore(postgres_schema_url)
    for _ in range(20):
        store.count("queued")
    assert store.connections_opened == 1
    fresh = PostgresJobStore(postgres_schema_url, migrate=False, pool_size=0)
    fresh.count("queued"), fresh.count("queued")
    assert fresh.connections_opened == 2


def test_a_stopped_server_is_unavailable_and_a_restarted_one_serves_again():
    server = Postgres().start()
    try:
        store = PostgresJobStore(server.url())
        job, _ = store.create("sample", {}, 8)
        server.stop()
        for call in (lambda: store.get(job.id), lambda: store.claim(1), store.check_writable):
            with pytest.raises(StoreUnavailableError, match="job database"):
                call()
        with pytest.raises(StoreUnavailableError, match="cannot connect"):
            PostgresJobStore(server.url())
        server.start()
        assert store.get(job.id) == job  # no error left over from the connections the stop closed
        store.check_writable()
    finally:
        server.remove()


def test_a_job_runs_through_the_service_on_postgresql(tiny_checkpoint, postgres_schema_url):
    from service.app import create_app
    from service.settings import Settings
    from tests.service.conftest import wait_for, wait_ready

    settings = Settings(checkpoint=tiny_checkpoint, database=postgres_schema_url, workers=1)
    with TestClient(create_app(settings)) as client:
        wait_ready(client)
        job_id = client.post("/v1/sample", json={"seed": 3}).json()["id"]
        assert wait_for(client, job_id)["status"] == "succeeded"
    job = PostgresJobStore(postgres_schema_url).get(job_id)
    assert job.result is not None and job.worker_pid not in (None, os.getpid())  # a worker process ran it
