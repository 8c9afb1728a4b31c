"""Fixtures of the job tests: the tiny model loaded once per module, and a job store of its own per test,
of each backend: ``store`` runs a test against SQLite and against a throwaway PostgreSQL 15 server
(``postgres_url``: started once per session from the ``initdb``/``pg_ctl`` on PATH; skipped without them),
each test in a fresh schema of its own."""

from __future__ import annotations

import os
import pwd
import shutil
import socket
import subprocess
import tempfile
import uuid
from pathlib import Path

import pytest

from nemf_core.model.checkpoint import load_checkpoint
from service.jobs.store import JobStore


@pytest.fixture(scope="module")
def model(tiny_checkpoint):
    return load_checkpoint(tiny_checkpoint)


class Postgres:
    """A throwaway PostgreSQL server in a temporary folder, on a free port of 127.0.0.1, trust auth,
    without fsync. The binaries refuse to run as root: as root they run as the ``postgres`` user."""

    def __init__(self):
        missing = [b for b in ("initdb", "pg_ctl") if shutil.which(b) is None]
        if missing:
            pytest.skip(f"PostgreSQL binaries not on PATH: {', '.join(missing)} (apt install postgresql)")
        try:
            import psycopg  # noqa: F401
        except ImportError:
            pytest.skip("psycopg is not installed (pip install 'psycopg[binary]')")
        self.as_user: list[str] = []
        self.dir = Path(tempfile.mkdtemp(prefix="nemf-pg-"))
        if os.geteuid() == 0:
            try:
                user = pwd.getpwnam("postgres")
            except KeyError:
                shutil.rmtree(self.dir)
                pytest.skip("running as root and there is no postgres user to run the PostgreSQL server")
            os.chown(self.dir, user.pw_uid, user.pw_gid)
            self.as_user = ["runuser", "-u", "postgres", "--"]
        self.data, self.port = self.dir / "data", _free_port()

    def _run(self, *args: str) -> None:
        done = subprocess.run([*self.as_user, *args], capture_output=True, text=True, timeout=120)
        if done.returncode != 0:
            log = self.dir / "log"
            tail = log.read_text()[-2000:] if log.exists() else ""
            raise RuntimeError(f"{args[0]} failed: {done.stdout}{done.stderr}{tail}")

    def start(self) -> Postgres:
        """Create the cluster (the first time) and start the server; returns once it takes connections."""
        if not self.data.exists():
            self._run(
                "initdb", "-D", str(self.data), "-A", "trust", "-U", "postgres", "-E", "UTF8", "--no-sync"
            )
        opts = (
            f"-c listen_addresses=127.0.0.1 -p {self.port} -k {self.dir} -c fsync=off -c max_connections=200"
        )
        self._run("pg_ctl", "-D", str(self.data), "-l", str(self.dir / "log"), "-w", "-o", opts, "start")
        return self

    def url(self, dbname: str = "postgres") -> str:
        return f"postgresql://postgres@127.0.0.1:{self.port}/{dbname}"

    def stop(self) -> None:
        if (self.data / "postmaster.pid").exists():
            self._run("pg_ctl", "-D", str(self.data), "-m", "immediate", "stop")

    def remove(self) -> None:
        self.stop()
        shutil.rmtree(self.dir, ignore_errors=True)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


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
