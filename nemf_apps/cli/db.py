"""``nemf db upgrade``: bring the job database's schema to this version's (PostgreSQL: apply the pending
migrations of ``service.jobs.migrations``, then Procrastinate's queue schema if its tables are missing;
SQLite: create the table if missing). Idempotent: a current
database is left as it is. The servers apply pending migrations on start too; this runs them ahead of a
rollout, or with a role the servers do not have."""

from __future__ import annotations

from typing import Annotated

import typer

from nemf_apps.cli.errors import user_errors

app = typer.Typer(help="The job database (NEMF_DATABASE): its schema.", no_args_is_help=True)


@app.command("upgrade")
def upgrade(
    database: Annotated[
        str | None,
        typer.Option(help="a file path, sqlite:///abs/path or postgresql://... (default: $NEMF_DATABASE)"),
    ] = None,
) -> None:
    """Apply the pending schema migrations and print the schema version before and after."""
    from service.jobs.store import JobStore, StoreUnavailableError
    from service.jobs.stores import parse_database

    with user_errors():
        if database is None:
            from service.settings import Settings

            target = Settings().database
        else:
            target = parse_database(database)
    try:
        if isinstance(target, str):
            from service.jobs.store_postgres import PostgresJobStore

            store = PostgresJobStore(target, migrate=False)
            before, after = store.upgrade()
            typer.echo(f"PostgreSQL job database {store!r}: schema version {before} -> {after}")
            from procrastinate import __version__ as procrastinate_version

            from service.jobs.queue_procrastinate import upgrade_schema

            done = "applied" if upgrade_schema(store) else "present"
            typer.echo(f"Procrastinate {procrastinate_version} queue schema: {done}")
        else:
            JobStore(target)
            typer.echo(f"SQLite job database {target}: schema current (created if missing; not versioned)")
    except StoreUnavailableError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(1) from None
