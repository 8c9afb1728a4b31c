"""``NEMF_DATABASE`` names the job store: a file path or ``sqlite:///abs/path`` is SQLite, a
``postgresql://`` URL is PostgreSQL, anything else is refused at start-up without echoing the value."""

from __future__ import annotations

from pathlib import Path

import pytest
from pydantic import ValidationError

from service.jobs.store import JobStore, StoreUnavailableError
from service.jobs.stores import open_store, parse_database
from service.settings import Settings


@pytest.mark.parametrize(
    "database, path",
    [
        ("/var/lib/nemf/jobs.sqlite3", Path("/var/lib/nemf/jobs.sqlite3")),
        ("jobs.sqlite3", Path("jobs.sqlite3")),
        (Path("/srv/jobs.db"), Path("/srv/jobs.db")),
        ("sqlite:///srv/jobs.db", Path("/srv/jobs.db")),
        ("sqlite:////srv/jobs.db", Path("/srv/jobs.db")),  # SQLAlchemy's spelling
        ("sqlite:///srv/my%20jobs.db", Path("/srv/my jobs.db")),
    ],
)
def test_paths_and_sqlite_urls_name_a_sqlite_file(database, path):
    assert parse_database(database) == path
    assert Settings(database=database).database == path


@pytest.mark.parametrize(
    "url", ["postgresql://nemf:pw@db.internal:5432/nemf", "postgres:///nemf", "postgresql://h1,h2/nemf"]
)
def test_postgresql_urls_are_kept_as_text(url):
    assert parse_database(url) == url
    assert Settings(database=url).database == url


@pytest.mark.parametrize(
    "database, says",
    [
        ("mysql://nemf:hunter2@db/nemf", "scheme 'mysql' is not supported"),
        ("sqlite://host/jobs.db", "sqlite:///absolute/path"),
        ("sqlite:///", "sqlite:///absolute/path"),
        ("sqlite:///srv/jobs.db?mode=ro", "sqlite:///absolute/path"),
        ("postgresql://nemf:hunter2@db/nemf?bogus=1", "cannot be parsed"),
        ("postgresql://db/nemf?bogus=1", 'invalid URI query parameter: "bogus"'),
        ("  ", "empty"),
    ],
)
def test_other_databases_are_refused_without_echoing_a_password(database, says):
    with pytest.raises(ValueError) as err:
        parse_database(database)
    assert says in str(err.value)
    with pytest.raises(ValidationError) as err:
        Settings(database=database)
    assert "NEMF_DATABASE" in str(err.value) and says in str(err.value) and "hunter2" not in str(err.value)


def test_the_environment_names_the_database(monkeypatch):
    monkeypatch.setenv("NEMF_DATABASE", "postgresql://nemf@db/nemf")
    assert Settings().database == "postgresql://nemf@db/nemf"
    monkeypatch.setenv("NEMF_DATABASE", "ftp://x")
    with pytest.raises(ValidationError, match="NEMF_DATABASE"):
        Settings()


def test_open_store_opens_the_backend_the_setting_names(tmp_path, postgres_schema_url):
    from service.jobs.store_postgres import PostgresJobStore

    for database in (tmp_path / "a.sqlite3", str(tmp_path / "b.sqlite3"), f"sqlite://{tmp_path}/c.sqlite3"):
        store = open_store(database)
        assert type(store) is JobStore and store.path.exists()
    store = open_store(postgres_schema_url)
    assert type(store) is PostgresJobStore and store.schema_version() >= 1
    job, _ = store.create("sample", {}, queue_limit=1)
    assert open_store(postgres_schema_url).get(job.id) == job
    with pytest.raises(ValueError):
        open_store("redis://localhost")


def test_an_unreachable_postgresql_server_is_unavailable_not_a_crash():
    with pytest.raises(StoreUnavailableError, match="cannot connect"):
        open_store("postgresql://nemf@127.0.0.1:1/nemf?connect_timeout=2")
