"""A throwaway PostgreSQL server from the installed binaries (``initdb``, ``pg_ctl``: on PATH, or where
Debian's packages put them): a cluster in a temporary folder, on a free port of 127.0.0.1, trust auth,
without fsync. The job tests' ``postgres_url``
fixture and ``nemf bench service --backend postgres`` start one each; not for production.

The binaries refuse to run as root: as root they run as the ``postgres`` user (``runuser``).
``PostgresUnavailable`` says why none can start here (no binaries, no psycopg, root without a ``postgres``
user); the tests skip on it.
"""

from __future__ import annotations

import os
import pwd
import shutil
import socket
import subprocess
import tempfile
from pathlib import Path


class PostgresUnavailable(RuntimeError):
    """No local PostgreSQL server can be started on this machine."""


class LocalPostgres:
    """``LocalPostgres().start()``; ``url(dbname)``, ``create_database(name)``; ``remove()`` stops it and
    deletes its folder (also as a context manager)."""

    def __init__(self, max_connections: int = 200):
        self.bin = binaries_folder()
        if self.bin is None:
            raise PostgresUnavailable(
                "no PostgreSQL binaries (initdb, pg_ctl) on PATH or in /usr/lib/postgresql/*/bin"
                " (apt install postgresql)"
            )
        try:
            import psycopg  # noqa: F401
        except ImportError:
            raise PostgresUnavailable("psycopg is not installed (pip install 'psycopg[binary]')") from None
        self.as_user: list[str] = []
        self.max_connections = max_connections
        self.dir = Path(tempfile.mkdtemp(prefix="nemf-pg-"))
        if os.geteuid() == 0:
            try:
                user = pwd.getpwnam("postgres")
            except KeyError:
                shutil.rmtree(self.dir)
                raise PostgresUnavailable(
                    "running as root and there is no postgres user to run the PostgreSQL server"
                ) from None
            os.chown(self.dir, user.pw_uid, user.pw_gid)
            self.as_user = ["runuser", "-u", "postgres", "--"]
        self.data, self.port = self.dir / "data", free_port()

    def _run(self, program: str, *args: str) -> None:
        """Run ``program`` (``initdb``, ``pg_ctl``) of the server's binaries with ``args``."""
        command = [*self.as_user, str(self.bin / program), *args]
        done = subprocess.run(command, capture_output=True, text=True, timeout=120)
        if done.returncode != 0:
            log = self.dir / "log"
            tail = log.read_text()[-2000:] if log.exists() else ""
            raise RuntimeError(f"{program} failed: {done.stdout}{done.stderr}{tail}")

    def start(self) -> LocalPostgres:
        """Create the cluster (the first time) and start the server; returns once it takes connections."""
        if not self.data.exists():
            self._run(
                "initdb", "-D", str(self.data), "-A", "trust", "-U", "postgres", "-E", "UTF8", "--no-sync"
            )
        opts = (
            f"-c listen_addresses=127.0.0.1 -p {self.port} -k {self.dir} -c fsync=off"
            f" -c max_connections={self.max_connections}"
        )
        self._run("pg_ctl", "-D", str(self.data), "-l", str(self.dir / "log"), "-w", "-o", opts, "start")
        return self

    def url(self, dbname: str = "postgres") -> str:
        return f"postgresql://postgres@127.0.0.1:{self.port}/{dbname}"

    def create_database(self, name: str) -> str:
        """Create database ``name`` (a plain identifier); returns its URL."""
        import psycopg

        if not name.isidentifier():
            raise ValueError(f"not a plain database name: {name!r}")
        with psycopg.connect(self.url(), autocommit=True) as db:
            db.execute(f"CREATE DATABASE {name}")
        return self.url(name)

    def stop(self) -> None:
        if (self.data / "postmaster.pid").exists():
            self._run("pg_ctl", "-D", str(self.data), "-m", "immediate", "stop")

    def remove(self) -> None:
        self.stop()
        shutil.rmtree(self.dir, ignore_errors=True)

    def __enter__(self) -> LocalPostgres:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.remove()


def binaries_folder() -> Path | None:
    """The folder of ``initdb`` and ``pg_ctl``: the one on PATH, else the newest version that Debian's
    packages put in ``/usr/lib/postgresql/N/bin`` (not on PATH there); None if neither has both."""
    on_path = [shutil.which(b) for b in ("initdb", "pg_ctl")]
    if all(on_path) and Path(on_path[0]).parent == Path(on_path[1]).parent:
        return Path(on_path[0]).parent
    versions = sorted(
        (p for p in Path("/usr/lib/postgresql").glob("*/bin") if p.parent.name.isdigit()),
        key=lambda p: int(p.parent.name),
    )
    found = [p for p in versions if (p / "initdb").exists() and (p / "pg_ctl").exists()]
    return found[-1] if found else None


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
