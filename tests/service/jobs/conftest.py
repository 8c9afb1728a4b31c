"""Fixtures of the job tests: the tiny model loaded once per module, and a job store of its own per test,
of each backend: ``store`` runs a test against SQLite and against a throwaway PostgreSQL 15 server
(``postgres_url``: ``service.jobs.pg_local``, started once per session from the ``initdb``/``pg_ctl`` on
PATH; skipped without them), each test in a fresh schema of its own."""

from __future__ import annotations

import uuid

import pytest

from nemf_core.model.checkpoint import load_checkpoint
from service.jobs.pg_local import LocalPostgres, PostgresUnavailable
from service.jobs.store import JobStore


@pytest.fixture(scope="module")
def model(tiny_checkpoint):
    return load_checkpoint(tiny_checkpoint)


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


@pytest.fixture
def postgres_schema_url(postgres_url):
    """The URL of ``postgres_url`` in a fresh, empty schema of its own (``search_path``), dropped afterwards."""
    import psycopg

    schema = f"t_{uuid.uuid4().hex[:12]}"
    with psycopg.connect(postgres_url, autocommit=True) as db:
        db.execute(f"CREATE SCHEMA {schema}")
    yield f"{postgres_url}?options=-csearch_path%3D{schema}"
    with psycopg.connect(postgres_url, autocommit=True) as db:
        db.execute(f"DROP SCHEMA {schema} CASCADE")


@pytest.fixture(params=["sqlite", "postgres"])
def store(request, tmp_path):
    """A fresh job store of each backend."""
    if request.param == "sqlite":
        yield JobStore(tmp_path / "jobs.sqlite3")
        return
    from service.jobs.store_postgres import PostgresJobStore

    store = PostgresJobStore(request.getfixturevalue("postgres_schema_url"))
    yield store
    store.close()


def twin(store):
    """Another store object on ``store``'s database (its own connections: another worker's)."""
    if isinstance(store, JobStore):
        return JobStore(store.path)
    from service.jobs.store_postgres import PostgresJobStore

    return PostgresJobStore(store.url, migrate=False)
