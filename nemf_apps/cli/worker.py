"""``nemf worker``: a worker process on any machine that has the checkpoint and reaches the PostgreSQL job
database. It loads the model once and runs Procrastinate's worker (``service.jobs.queue_procrastinate``):
``--concurrency`` jobs at once in threads sharing the model, each optimization on ``--threads`` torch
threads. SIGTERM or Ctrl-C stops it: running jobs get ``NEMF_DRAIN_TIMEOUT_S``, then go back to the queue."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from nemf_apps.cli.errors import user_errors


def worker(
    database: Annotated[
        str | None, typer.Option(help="postgresql://user:password@host:port/dbname (default: $NEMF_DATABASE)")
    ] = None,
    concurrency: Annotated[
        int | None, typer.Option(min=1, help="jobs run at once (default: $NEMF_WORKER_CONCURRENCY or 1)")
    ] = None,
    threads: Annotated[
        int | None, typer.Option(min=1, help="torch threads (default: $NEMF_THREADS_PER_WORKER or 1)")
    ] = None,
    checkpoint: Annotated[
        Path | None, typer.Option(help="checkpoint (default: $NEMF_CHECKPOINT or the bundled model)")
    ] = None,
) -> None:
    """Run jobs from the PostgreSQL job database (Procrastinate) until stopped."""
    import logging

    from service.jobs.store import StoreUnavailableError
    from service.settings import Settings

    overrides = {
        "database": database,
        "worker_concurrency": concurrency,
        "threads_per_worker": threads,
        "checkpoint": checkpoint,
    }
    with user_errors():
        settings = Settings(**{k: v for k, v in overrides.items() if v is not None})
        if not isinstance(settings.database, str):
            raise ValueError("nemf worker needs a PostgreSQL job database (--database or NEMF_DATABASE)")
    import torch

    from nemf_core.model.checkpoint import load_checkpoint
    from service.jobs.queue_procrastinate import WorkerRuntime, run_worker
    from service.jobs.store_postgres import PostgresJobStore
    from service.logs import configure_logging

    configure_logging(settings.log_level)
    torch.set_num_threads(settings.threads_per_worker)
    with user_errors():
        model = load_checkpoint(settings.checkpoint)
    try:
        store = PostgresJobStore(settings.database)
    except StoreUnavailableError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(1) from None
    logging.getLogger(__name__).info(
        "nemf worker: %d job(s) at once, %d thread(s)",
        settings.worker_concurrency,
        settings.threads_per_worker,
    )
    runtime = WorkerRuntime(
        model, store, settings.job_timeout_s, settings.store_retry_s, settings.heartbeat_s
    )
    try:
        run_worker(
            runtime, settings.worker_concurrency, settings.drain_timeout_s, settings.worker_lost_after_s
        )
    except StoreUnavailableError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(1) from None
