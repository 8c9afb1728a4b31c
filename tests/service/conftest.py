"""Service fixtures: an in-process app (TestClient runs its lifespan, so one worker process really runs
jobs) on the tiny trained checkpoint, and JSON motion documents on that model's skeleton.

Every test that takes ``client``, ``service_settings`` or ``new_database`` runs once per job-store backend
(``backend``: ``sqlite``, then ``postgres``): the same tests against an SQLite file and against a throwaway
PostgreSQL 15 server (``service.jobs.pg_local``, started once per session from the ``initdb``/``pg_ctl``
on PATH; the ``postgres`` runs skip where none can start), each app in a fresh schema of its own."""

from __future__ import annotations

import time
import uuid
from collections.abc import Callable
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from nemf_core.io import json_motion
from nemf_core.motion.ops import drop_root
from service.app import create_app
from service.jobs.pg_local import LocalPostgres, PostgresUnavailable
from service.jobs.status import FINAL
from service.settings import Settings
from tests.data.corpus import walker

FINISHED = FINAL  # the statuses a job never leaves


def wait_for(client: TestClient, job_id: str, statuses=FINISHED, timeout: float = 30.0) -> dict:
    """Poll a job until its status is one of ``statuses``; returns its body."""
    deadline = time.monotonic() + timeout
    while True:
        body = client.get(f"/v1/jobs/{job_id}").json()
        if body["status"] in statuses:
            return body
        assert time.monotonic() < deadline, f"job {job_id} still {body['status']} after {timeout} s"
        time.sleep(0.05)


def wait_for_progress(client: TestClient, job_id: str, timeout: float = 30.0) -> dict:
    """Poll a job until it has reported an optimization iteration."""
    deadline = time.monotonic() + timeout
    while (body := client.get(f"/v1/jobs/{job_id}").json())["progress"] is None:
        assert body["status"] in ("queued", "running"), body
        assert time.monotonic() < deadline, f"job {job_id} reported no progress in {timeout} s"
        time.sleep(0.05)
    return body


def wait_ready(client: TestClient, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while client.get("/health/ready").status_code != 200:
        assert time.monotonic() < deadline, "service not ready"
        time.sleep(0.1)


def motion_doc(frames: int = 40, seed: int = 0) -> dict:
    """A JSON motion (centimetres) on the tiny model's skeleton, without a skeleton block."""
    return json_motion.to_dict(drop_root(walker(frames, seed=seed)), include_skeleton=False)


BACKENDS = ("sqlite", "postgres")


class Postgres(LocalPostgres):
    """``service.jobs.pg_local.LocalPostgres``, skipping the test where none can start here."""

    def __init__(self):
        try:
            super().__init__()
        except PostgresUnavailable as exc:
            pytest.skip(str(exc))


@pytest.fixture(scope="session")
def postgres_server():
    """A PostgreSQL server for the session (stopped at its end)."""
    server = Postgres()
    try:
        server.start()
        yield server
    finally:
        server.remove()


@pytest.fixture(scope="session")
def postgres_url(postgres_server) -> str:
    """``postgresql://postgres@127.0.0.1:PORT/nemf_test``: a database of the session's server."""
    import psycopg

    with psycopg.connect(postgres_server.url(), autocommit=True) as db:
        db.execute("CREATE DATABASE nemf_test")
    return postgres_server.url("nemf_test")


def new_schema(postgres_url: str) -> str:
    """The URL of ``postgres_url`` in a fresh, empty schema of its own (its ``search_path``)."""
    import psycopg

    schema = f"t_{uuid.uuid4().hex[:12]}"
    with psycopg.connect(postgres_url, autocommit=True) as db:
        db.execute(f"CREATE SCHEMA {schema}")
    return f"{postgres_url}?options=-csearch_path%3D{schema}"


@pytest.fixture
def postgres_schema_url(postgres_url):
    """``new_schema(postgres_url)``, dropped after the test."""
    import psycopg

    url = new_schema(postgres_url)
    yield url
    with psycopg.connect(postgres_url, autocommit=True) as db:
        db.execute(f"DROP SCHEMA {url.rsplit('%3D', 1)[1]} CASCADE")


@pytest.fixture(scope="session", params=BACKENDS)
def backend(request) -> str:
    """The job store backend of the tests that take it (each runs once per backend)."""
    return request.param


@pytest.fixture(scope="session")
def new_database(request, backend, tmp_path_factory) -> Callable[[str], Path | str]:
    """``new_database(name)``: a fresh, empty job database of ``backend`` for one app (``NEMF_DATABASE``):
    an SQLite file in a new folder, or a new schema of the session's PostgreSQL database."""
    if backend == "sqlite":
        return lambda name: tmp_path_factory.mktemp(name) / "jobs.sqlite3"
    url = request.getfixturevalue("postgres_url")
    return lambda name: new_schema(url)


@pytest.fixture(scope="session")
def service_settings(tiny_checkpoint, new_database) -> Settings:
    return Settings(
        checkpoint=tiny_checkpoint,
        database=new_database("service"),
        workers=1,
        threads_per_worker=1,
        max_body_bytes=200_000,
    )


@pytest.fixture(scope="session")
def client(service_settings):
    with TestClient(create_app(service_settings)) as c:
        wait_ready(c)
        yield c


@pytest.fixture
def api_key(client):
    """Turn the API key on for one test."""
    settings = client.app.state.service.settings
    settings.api_key = "s3cret"
    yield settings.api_key
    settings.api_key = None
