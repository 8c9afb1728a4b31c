"""Scale-out under faults (issue 15, "Tests"): two API replicas (``nemf serve --no-workers``) and three
``nemf worker``s, all subprocesses, on one throwaway PostgreSQL of the test's own. While a dozen
in-betweening jobs run, a worker is killed (SIGKILL) mid-optimization, one replica is killed while the
other is polled, and PostgreSQL is restarted (``pg_ctl stop -m fast``, then started again). Every job must
end; none is lost, none runs twice (a trigger records every status change of ``jobs``), and the surviving
replica's event stream follows a job submitted to the killed one to its end."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time

import httpx
import psycopg
import pytest

from service.jobs.pg_local import free_port
from service.jobs.queue_procrastinate import upgrade_schema
from service.jobs.status import FINAL
from service.jobs.store_postgres import PostgresJobStore
from tests.service.conftest import Postgres, motion_doc

pytestmark = pytest.mark.slow

HEARTBEAT_S, LOST_AFTER_S = 1.0, 4.0
JOBS, ITERATIONS = 12, 150
ENV = {
    "NEMF_HEARTBEAT_S": str(HEARTBEAT_S),
    "NEMF_WORKER_LOST_AFTER_S": str(LOST_AFTER_S),
    "NEMF_MAX_BODY_BYTES": "200000",
    "OMP_NUM_THREADS": "1",
}
AUDIT = """
CREATE TABLE job_audit (
    n BIGSERIAL PRIMARY KEY, job_id TEXT, old_status TEXT, new_status TEXT, worker_pid INTEGER
);
CREATE FUNCTION job_audit() RETURNS trigger LANGUAGE plpgsql AS $$ BEGIN
    IF TG_OP = 'INSERT' THEN
        INSERT INTO job_audit (job_id, new_status, worker_pid) VALUES (NEW.id, NEW.status, NEW.worker_pid);
    ELSIF NEW.status IS DISTINCT FROM OLD.status THEN
        INSERT INTO job_audit (job_id, old_status, new_status, worker_pid)
        VALUES (NEW.id, OLD.status, NEW.status, NEW.worker_pid);
    END IF;
    RETURN NEW;
END $$;
CREATE TRIGGER job_audit AFTER INSERT OR UPDATE ON jobs FOR EACH ROW EXECUTE FUNCTION job_audit();
"""


def keyframes(length: int = 40, seed: int = 0) -> dict:
    """A keyframe document on the tiny model's skeleton: full poses of a walk at three frames."""
    doc = motion_doc(length, seed=seed)
    keys = [
        {"frame": f, "root_position": doc["root_positions"][f], "rotations": doc["rotations"][f]}
        for f in (0, length // 2, length - 1)
    ]
    return {k: doc[k] for k in ("fps", "joints", "units")} | {"length": length, "keyframes": keys}


class Nodes:
    """The subprocesses of the test (logs in files), all killed at its end."""

    def __init__(self, tmp_path, url: str, checkpoint):
        self.tmp_path, self.url, self.checkpoint = tmp_path, url, checkpoint
        self.procs: list[tuple[str, subprocess.Popen]] = []

    def _start(self, name: str, args: list[str]) -> subprocess.Popen:
        env = {**os.environ, **ENV, "NEMF_DATABASE": self.url, "NEMF_CHECKPOINT": str(self.checkpoint)}
        log = open(self.tmp_path / f"{name}.log", "w")  # noqa: SIM115 - closed with the process
        cmd = [sys.executable, "-c", "from nemf_apps.cli import main; main()", *args]
        proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT, text=True)
        log.close()
        self.procs.append((name, proc))
        return proc

    def replica(self, name: str, port: int) -> subprocess.Popen:
        return self._start(name, ["serve", "--no-workers", "--port", str(port), "--threads-per-worker", "1"])

    def worker(self, name: str) -> subprocess.Popen:
        return self._start(name, ["worker", "--threads", "1", "--concurrency", "1"])

    def log(self, name: str) -> str:
        return (self.tmp_path / f"{name}.log").read_text()[-3000:]

    def check_alive(self, *names: str) -> None:
        for name, proc in self.procs:
            if name in names:
                assert proc.poll() is None, f"{name} exited ({proc.returncode}):\n{self.log(name)}"

    def kill_all(self) -> None:
        for _, proc in self.procs:
            if proc.poll() is None:
                proc.kill()
        for _, proc in self.procs:
            proc.wait(10)


def wait_until(what: str, check, timeout: float, every: float = 0.1):
    deadline = time.monotonic() + timeout
    while not (value := check()):
        assert time.monotonic() < deadline, f"{what}: not after {timeout} s"
        time.sleep(every)
    return value


def query(url: str, sql: str, params=()) -> list[tuple]:
    with psycopg.connect(url, connect_timeout=2) as db:
        return db.execute(sql, params).fetchall()


def read_events(base: str, job_id: str, out: list, timeout: float = 50.0) -> None:
    """Collect ``(event, data)`` of the job's SSE stream until it closes (or ``timeout``)."""
    deadline = time.monotonic() + timeout
    try:
        with (
            httpx.Client(timeout=httpx.Timeout(10.0, read=30.0)) as http,
            http.stream("GET", f"{base}/v1/jobs/{job_id}/events") as r,
        ):
            r.raise_for_status()
            event = None
            for line in r.iter_lines():
                if line.startswith("event: "):
                    event = line[7:]
                elif line.startswith("data: "):
                    out.append((event, json.loads(line[6:])))
                if time.monotonic() > deadline:
                    return
    except Exception as exc:  # the assertions below say what was missing
        out.append(("error", repr(exc)))


def test_replicas_and_workers_survive_a_killed_worker_a_killed_replica_and_a_database_restart(
    tiny_checkpoint, tmp_path
):
    server = Postgres()
    server.start()
    nodes = None
    try:
        url = server.create_database("nemf_chaos")
        store = PostgresJobStore(url)
        upgrade_schema(store)
        store.close()
        with psycopg.connect(url, autocommit=True) as db:
            db.execute(AUDIT)

        nodes = Nodes(tmp_path, url, tiny_checkpoint)
        ports = {"a": free_port(), "b": free_port()}
        for name, port in ports.items():
            nodes.replica(name, port)
        workers = [nodes.worker(f"w{i}") for i in range(3)]
        base = {name: f"http://127.0.0.1:{port}" for name, port in ports.items()}
        http = httpx.Client(timeout=5.0)

        def up(name: str) -> bool:
            nodes.check_alive(name)
            try:
                return http.get(f"{base[name]}/health/live").status_code == 200
            except httpx.TransportError:
                return False

        for name in base:
            wait_until(f"replica {name} up", lambda n=name: up(n), 90)
        wait_until(
            "three workers registered",
            lambda: query(url, "SELECT COUNT(*) FROM procrastinate_workers")[0][0] == 3,
            90,
        )

        # a dozen jobs, alternately to each replica
        ids, via = [], {}
        for i in range(JOBS):
            name = "ab"[i % 2]
            r = http.post(
                f"{base[name]}/v1/inbetween", json={"keyframes": keyframes(seed=i), "iterations": ITERATIONS}
            )
            assert r.status_code == 202, r.text
            ids.append(r.json()["id"])
            via[r.json()["id"]] = name
        followed = ids[-1]  # submitted to b, the replica killed below; streamed from a
        events: list = []
        reader = threading.Thread(target=read_events, args=(base["a"], followed, events), daemon=True)
        reader.start()

        def job(job_id: str) -> dict:
            r = http.get(f"{base['a']}/v1/jobs/{job_id}")
            assert r.status_code in (200, 503), r.text  # 503: the database restarting
            return r.json() if r.status_code == 200 else {"status": "?"}

        # 1. kill -9 a worker in the middle of an optimization
        def early_running() -> list[tuple]:
            return query(
                url,
                "SELECT id, worker_pid FROM jobs WHERE status = 'running' AND iteration > 0"
                " AND iteration < total / 2 ORDER BY iteration LIMIT 1",
            )

        victim_job, victim_pid = wait_until("a job optimizing", early_running, 40, every=0.02)[0]
        victim = next(w for w in workers if w.pid == victim_pid)
        victim.kill()
        victim.wait()
        lost = [
            r[0]
            for r in query(
                url, "SELECT id FROM jobs WHERE status = 'running' AND worker_pid = %s", (victim_pid,)
            )
        ]
        assert lost == [victim_job]

        # 2. kill replica b while a is polled
        replica_b = next(p for n, p in nodes.procs if n == "b")
        replica_b.kill()
        replica_b.wait()
        for job_id in ids:
            assert job(job_id)["status"] != "?"

        # 3. restart PostgreSQL while jobs run
        wait_until("jobs running", lambda: query(url, "SELECT 1 FROM jobs WHERE status = 'running'"), 20)
        server._run("pg_ctl", "-D", str(server.data), "-m", "fast", "-w", "stop")
        time.sleep(1.0)
        server.start()
        restarted_at = time.monotonic()

        # every job ends, polled on replica a
        def all_final() -> bool:
            nodes.check_alive("a")
            return all(job(job_id)["status"] in FINAL for job_id in ids)

        wait_until("every job final", all_final, 40, every=0.25)
        ended_after = time.monotonic() - restarted_at
        reader.join(20)

        nodes.check_alive("a", *[f"w{i}" for i, w in enumerate(workers) if w is not victim])
        final = {job_id: job(job_id) for job_id in ids}
        listed = http.get(f"{base['a']}/v1/jobs", params={"limit": 500}).json()["jobs"]
        assert {j["id"] for j in listed} == set(ids)  # none lost, none made up
        killed = final[victim_job]
        assert killed["status"] == "failed" and "worker lost" in json.dumps(killed["error"]), killed
        # the others all succeed: the database is down about 1 s, well under LOST_AFTER_S, so no heartbeat
        # goes stale (a longer outage would fail the jobs then running as "worker lost" too)
        others = {job_id: body["status"] for job_id, body in final.items() if job_id != victim_job}
        assert set(others.values()) == {"succeeded"}, {
            j: final[j] for j in others if others[j] != "succeeded"
        }

        # none ran twice: each claimed once (queued -> running) and ended once, nothing after the end
        audit = query(url, "SELECT job_id, old_status, new_status, worker_pid FROM job_audit ORDER BY n")
        for job_id in ids:
            changes = [(old, new) for j, old, new, _ in audit if j == job_id]
            expected = "failed" if job_id == victim_job else "succeeded"
            assert changes == [(None, "queued"), ("queued", "running"), ("running", expected)], (
                job_id,
                changes,
            )
        rows = query(url, "SELECT id, started_at, finished_at FROM jobs")
        assert all(started <= finished for _, started, finished in rows)
        leftover = query(url, "SELECT args->>'job_id', status FROM procrastinate_jobs")
        assert leftover == [], leftover  # the workers delete the jobs they finish; the sweeper the lost one

        # replica a streamed the job submitted to b: progress while it ran, then the end
        assert via[followed] == "b"
        kinds = [e for e, _ in events]
        assert "error" not in kinds and kinds[-1] == "end", events
        running = [d for e, d in events if e == "progress" and d["status"] == "running" and d["iteration"]]
        assert len(running) >= 2, events
        assert events[-1][1]["id"] == followed and events[-1][1]["status"] == "succeeded"
        print(f"all final {ended_after:.1f} s after the restart; {len(events)} events streamed")
    finally:
        if nodes is not None:
            nodes.kill_all()
        server.remove()
