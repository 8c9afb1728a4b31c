"""``nemf serve``: run the HTTP service with uvicorn (the ``service`` package is imported only here).

SIGTERM (or Ctrl-C) drains: uvicorn stops accepting connections, workers take no more jobs, and open
requests and running jobs get ``NEMF_DRAIN_TIMEOUT_S``; then requests are cut, unfinished jobs go back
to the queue, and after SIGTERM the process exits with status 0.

Hostile clients (``service.http_limits``): a request head must arrive within ``NEMF_HEADER_TIMEOUT_S``,
a body within ``NEMF_BODY_TIMEOUT_S`` (408), and past ``NEMF_MAX_CONNECTIONS`` open connections requests
get 503. The open-file limit is raised to its hard limit and the connection limit lowered to fit it, and
messages a client can repeat at will (accepts failing for want of descriptors, malformed request heads,
cut connections) are logged at most once per ``REPEAT_LOG_S`` seconds with a count.
"""

from __future__ import annotations

import logging
import signal
import sys
from pathlib import Path
from typing import Annotated

import typer

from nemf_apps.cli.errors import user_errors

REPEAT_LOG_S = 10.0


def serve(
    checkpoint: Annotated[
        Path | None, typer.Option(help="checkpoint (default: $NEMF_CHECKPOINT or the bundled model)")
    ] = None,
    host: Annotated[
        str | None, typer.Option(help="address to bind (default: $NEMF_HOST or 127.0.0.1)")
    ] = None,
    port: Annotated[int | None, typer.Option(help="port (default: $NEMF_PORT or 8000)")] = None,
    workers: Annotated[
        int | None,
        typer.Option(
            min=1, help="worker processes (default: $NEMF_WORKERS, else one per usable core, at most 8)"
        ),
    ] = None,
    threads_per_worker: Annotated[
        int | None,
        typer.Option(
            min=1,
            help="torch threads in each worker (default: $NEMF_THREADS_PER_WORKER, else 1: a second thread "
            "gains nothing at batch 1 and runs 2-4x slower beside a busy core)",
        ),
    ] = None,
    no_workers: Annotated[
        bool,
        typer.Option(
            "--no-workers",
            help="an API replica: spawn no worker processes; `nemf worker`s on the same PostgreSQL "
            "NEMF_DATABASE run the jobs",
        ),
    ] = False,
) -> None:
    """Serve the motion tasks over HTTP; other settings come from NEMF_* environment variables
    (docs/guide/service.md). Each worker process holds the model and runs one job (or one batch) at a
    time."""
    import uvicorn

    from service.app import begin_drain, create_app
    from service.settings import Settings

    overrides = {
        "checkpoint": checkpoint,
        "host": host,
        "port": port,
        "workers": workers,
        "threads_per_worker": threads_per_worker,
    }
    if no_workers:
        overrides["local_workers"] = False
    with user_errors():
        settings = Settings(**{k: v for k, v in overrides.items() if v is not None})
    app = create_app(settings)

    class DrainingServer(uvicorn.Server):
        """uvicorn's server, which also starts the job pool's drain when a shutdown signal arrives."""

        def handle_exit(self, sig, frame) -> None:
            begin_drain(app)
            super().handle_exit(sig, frame)

    config = _uvicorn_config(app, settings)
    # uvicorn restores this handler after its graceful shutdown and raises the captured SIGTERM again
    signal.signal(signal.SIGTERM, _exit_cleanly)
    try:
        DrainingServer(config).run()
    except KeyboardInterrupt:  # Ctrl-C, raised again by uvicorn once it has shut down
        pass


def _exit_cleanly(signum, frame) -> None:
    """SIGTERM outside uvicorn's own handling (before start-up, after a graceful shutdown): exit 0."""
    sys.exit(0)


def _uvicorn_config(app, settings):
    """uvicorn's configuration: the limited h11 protocol, logs through the app's JSON lines.

    The app logs JSON lines (one per request, one per job change): uvicorn's own messages go to the same
    root logger (log_config=None) and its plain access log is off."""
    import uvicorn

    from service.http_limits import MAX_BACKLOG, limited_protocol

    _limit_repeated_logs()
    connections = _connection_limit(settings)
    return uvicorn.Config(
        app,
        host=settings.host,
        port=settings.port,
        http=limited_protocol(settings.header_timeout_s, connections),
        backlog=min(connections, MAX_BACKLOG),  # also the most connections accepted in one go
        log_level=settings.log_level.lower(),
        log_config=None,
        access_log=False,
        timeout_graceful_shutdown=settings.drain_timeout_s,
    )


def _connection_limit(settings) -> int:
    """``settings.max_connections``, lowered (with a warning) to fit the raised open-file limit."""
    from service.http_limits import connection_budget, raise_open_file_limit

    files = raise_open_file_limit()
    limit = connection_budget(settings.max_connections, files, settings.workers)
    if limit < settings.max_connections:
        logging.getLogger("service.connections").warning(
            "NEMF_MAX_CONNECTIONS lowered from %d to %d to fit the open-file limit of %d",
            settings.max_connections,
            limit,
            files,
        )
    return limit


def _limit_repeated_logs() -> None:
    """At most one line per ``REPEAT_LOG_S`` for each message a hostile client can repeat at will."""
    from service.http_limits import REPEATED
    from service.logs import limit_repeats

    limits = {
        "asyncio": ("socket.accept() out of system resource",),
        "uvicorn.error": ("Invalid HTTP request received.", "Exceeded concurrency limit."),
        "service.connections": REPEATED,
    }
    limit_repeats(limits, REPEAT_LOG_S)
