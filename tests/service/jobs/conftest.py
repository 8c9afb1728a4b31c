"""Fixtures of the job tests: the tiny model loaded once per module, and a job store of its own per test,
of each backend: ``store`` runs a test against SQLite and against the session's throwaway PostgreSQL 15
server (``postgres_schema_url`` of tests/service/conftest.py), each test in a fresh schema of its own."""

from __future__ import annotations

import pytest

from nemf_core.model.checkpoint import load_checkpoint
from service.jobs.store import JobStore


@pytest.fixture(scope="module")
def model(tiny_checkpoint):
    return load_checkpoint(tiny_checkpoint)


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
