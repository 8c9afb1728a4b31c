"""``GET /metrics`` on PostgreSQL: the queue depth, the running jobs and the worker counts come from the
database, so two API replicas on one database report the same figures."""

from __future__ import annotations

import psycopg
from fastapi.testclient import TestClient

from service.app import create_app
from service.settings import Settings


def gauges(client: TestClient) -> dict[str, float]:
    text = client.get("/metrics").text
    names = ("nemf_queue_depth", "nemf_jobs_running", "nemf_workers_alive", "nemf_workers_busy")
    found = {}
    for line in text.splitlines():
        name, _, value = line.partition(" ")
        if name in names:
            found[name] = float(value)
    return found


def test_two_replicas_report_the_databases_queue_and_workers(tiny_checkpoint, postgres_schema_url):
    settings = Settings(checkpoint=tiny_checkpoint, database=postgres_schema_url, local_workers=False)
    with TestClient(create_app(settings)) as a, TestClient(create_app(settings)) as b:
        empty = {
            "nemf_queue_depth": 0,
            "nemf_jobs_running": 0,
            "nemf_workers_alive": 0,
            "nemf_workers_busy": 0,
        }
        assert gauges(a) == gauges(b) == empty
        store = a.app.state.service.store
        jobs = [store.create("sample", {}, queue_limit=10)[0] for _ in range(3)]
        assert store.claim_id(jobs[0].id, worker_pid=4242) is not None
        with psycopg.connect(postgres_schema_url, autocommit=True) as db:
            fresh = [
                db.execute("INSERT INTO procrastinate_workers DEFAULT VALUES RETURNING id").fetchone()[0]
            ]
            fresh.append(
                db.execute("INSERT INTO procrastinate_workers DEFAULT VALUES RETURNING id").fetchone()[0]
            )
            db.execute(  # a worker that stopped heartbeating an hour ago: not alive, though its job is doing
                "INSERT INTO procrastinate_workers (last_heartbeat) VALUES (now() - interval '1 hour')"
                " RETURNING id"
            )
            stale = db.execute("SELECT max(id) FROM procrastinate_workers").fetchone()[0]
            for worker in (fresh[0], stale):
                db.execute(
                    "INSERT INTO procrastinate_jobs (queue_name, task_name, status, worker_id)"
                    " VALUES ('nemf', 'other', 'doing', %s)",
                    (worker,),
                )
        want = {
            "nemf_queue_depth": 2,
            "nemf_jobs_running": 1,
            "nemf_workers_alive": 2,
            "nemf_workers_busy": 1,
        }
        assert gauges(a) == gauges(b) == want
