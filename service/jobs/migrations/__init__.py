"""Versioned schema migrations of the PostgreSQL job store (``service.jobs.store_postgres``).

Each migration is a file ``NNNN_name.sql`` in this package, applied once, in order of its number; the
``schema_version`` table records those applied (one row each). ``upgrade`` applies the pending ones in
one transaction, under an advisory lock, so that servers starting together (or ``nemf db upgrade`` beside
them) apply each exactly once and a failing migration leaves the schema as it was. A migration is never
edited once released: a change is a new file. Tables are created in the connection's first schema of
``search_path`` (``public`` unless the URL says ``?options=-csearch_path%3Dname``).

The SQLite store keeps its ``CREATE TABLE IF NOT EXISTS`` schema (``service.jobs.store.SCHEMA``), with the
same tables where a change adds one (``0004_downloads``: ``job_exports``).
"""

from __future__ import annotations

import re
import time
from functools import cache
from importlib import resources
from typing import NamedTuple

MIGRATION_LOCK = 0x6E656D66_0000_0001  # pg_advisory_xact_lock key ("nemf", 1) held while upgrading
FILE_NAME = re.compile(r"(\d{4})_(\w+)\.sql")


class Migration(NamedTuple):
    version: int
    name: str
    sql: str


@cache
def migrations() -> tuple[Migration, ...]:
    """The migrations of this package, by version (1, 2, ... without a gap)."""
    found = []
    for entry in resources.files(__package__).iterdir():
        match = FILE_NAME.fullmatch(entry.name)
        if match:
            found.append(Migration(int(match[1]), match[2], entry.read_text(encoding="utf-8")))
    found.sort()
    if [m.version for m in found] != list(range(1, len(found) + 1)):
        raise RuntimeError(f"migrations are numbered 1, 2, ... without a gap: {[m.version for m in found]}")
    return tuple(found)


def latest() -> int:
    """The version the newest migration brings a database to."""
    return len(migrations())


def current_version(db) -> int:
    """The schema version of the database behind psycopg connection ``db``: 0 before any migration."""
    from psycopg.rows import tuple_row

    cur = db.cursor(row_factory=tuple_row)  # whatever rows ``db`` gives
    (table,) = cur.execute("SELECT to_regclass('schema_version')").fetchone()
    if table is None:
        return 0
    (version,) = cur.execute("SELECT COALESCE(MAX(version), 0) FROM schema_version").fetchone()
    return version


def upgrade(db) -> tuple[int, int]:
    """Apply the pending migrations on psycopg connection ``db`` (autocommit, as the store's are);
    returns the version before and after. Idempotent: a database already current is left as it is."""
    with db.transaction():
        db.execute("SELECT pg_advisory_xact_lock(%s)", (MIGRATION_LOCK,))
        before = current_version(db)
        pending = [m for m in migrations() if m.version > before]
        if pending and before == 0:
            db.execute(
                "CREATE TABLE IF NOT EXISTS schema_version (version INTEGER PRIMARY KEY, name TEXT NOT NULL,"
                " applied_at DOUBLE PRECISION NOT NULL)"
            )
        for migration in pending:
            db.execute(migration.sql.encode())  # no parameters: sent as is, several statements at once
            db.execute(
                "INSERT INTO schema_version (version, name, applied_at) VALUES (%s, %s, %s)",
                (migration.version, migration.name, time.time()),
            )
    return before, max(before, latest())
