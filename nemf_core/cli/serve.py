"""``nemf serve``: run the HTTP service with uvicorn (the ``service`` package is imported only here)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def serve(
    checkpoint: Annotated[
        Path | None, typer.Option(help="checkpoint (default: $NEMF_CHECKPOINT or the bundled model)")
    ] = None,
    host: Annotated[str | None, typer.Option(help="address to bind (default: $NEMF_HOST or 127.0.0.1)")] = None,
    port: Annotated[int | None, typer.Option(help="port (default: $NEMF_PORT or 8000)")] = None,
    workers: Annotated[int | None, typer.Option(min=1, help="worker processes (default: $NEMF_WORKERS or 1)")] = None,
) -> None:
    """Serve the motion tasks over HTTP; other settings come from NEMF_* environment variables."""
    import uvicorn

    from service.app import create_app
    from service.settings import Settings

    overrides = {"checkpoint": checkpoint, "host": host, "port": port, "workers": workers}
    settings = Settings(**{k: v for k, v in overrides.items() if v is not None})
    # the app logs JSON lines (one per request, one per job change): uvicorn's own messages go to the same
    # root logger (log_config=None) and its plain access log is off
    uvicorn.run(create_app(settings), host=settings.host, port=settings.port, log_level=settings.log_level.lower(),
                log_config=None, access_log=False)
