"""Which job store a database setting names, and opening it: ``open_store(NEMF_DATABASE)``.

``NEMF_DATABASE`` is a file path or ``sqlite:///absolute/path`` (the SQLite store, ``service.jobs.store``;
the default) or a ``postgresql://`` (``postgres://``) URL (``service.jobs.store_postgres``). The server,
its worker processes (which receive the setting as text) and ``nemf db upgrade`` all open their store
here.
"""

from __future__ import annotations

import re
from pathlib import Path
from urllib.parse import unquote, urlsplit

from service.jobs.store import BaseJobStore, JobStore

SCHEME = re.compile(r"([A-Za-z][A-Za-z0-9+.-]*)://")
POSTGRES_SCHEMES = ("postgresql", "postgres")
FORMS = "a file path, sqlite:///absolute/path or postgresql://user:password@host:port/dbname"


def parse_database(database: str | Path) -> Path | str:
    """The SQLite file (a Path) or the PostgreSQL URL (a str) that ``database`` names; ValueError, without
    echoing the value (it may hold a password), for anything else."""
    if isinstance(database, Path):
        return database
    text = database.strip()
    scheme = SCHEME.match(text)
    if scheme is None:
        if not text:
            raise ValueError(f"the job database is empty: give {FORMS}")
        return Path(text)
    name = scheme[1].lower()
    if name == "sqlite":
        parts = urlsplit(text)
        path = unquote(parts.path)
        if path.startswith("//"):  # sqlite:////abs/path, SQLAlchemy's spelling of an absolute path
            path = path[1:]
        if parts.netloc or not path.startswith("/") or path.endswith("/") or parts.query or parts.fragment:
            raise ValueError(f"a SQLite job database URL is sqlite:///absolute/path/file; {FORMS}")
        return Path(path)
    if name in POSTGRES_SCHEMES:
        check_postgres_url(text)
        return text
    raise ValueError(f"the job database URL scheme {name!r} is not supported: give {FORMS}")


def check_postgres_url(url: str) -> None:
    """ValueError unless libpq can parse ``url``; its reason is given only for a URL without a password."""
    from psycopg import ProgrammingError
    from psycopg.conninfo import conninfo_to_dict

    try:
        conninfo_to_dict(url)
    except ProgrammingError as exc:
        detail = "" if urlsplit(url).password else f": {' '.join(str(exc).split())}"  # never a password
        raise ValueError(f"the PostgreSQL job database URL cannot be parsed{detail}") from None


def is_postgres(database: str | Path) -> bool:
    return isinstance(parse_database(database), str)


def open_store(database: str | Path, migrate: bool = True) -> BaseJobStore:
    """The job store ``database`` names (see ``parse_database``), opened: a PostgreSQL one with its pending
    migrations applied (unless ``migrate`` is False: a helper process of a server that applied them), a
    SQLite one with its tables created. StoreUnavailableError when it cannot be reached, ValueError for a
    setting that names none."""
    target = parse_database(database)
    if isinstance(target, Path):
        return JobStore(target)
    from service.jobs.store_postgres import PostgresJobStore

    return PostgresJobStore(target, migrate=migrate)
