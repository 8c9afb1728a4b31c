"""Typed service settings, read from the environment with the ``NEMF_`` prefix (``NEMF_WORKERS=4``)."""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from nemf_core.optimization.iterations import MAX_ITERATIONS
from service.jobs.store import DEFAULT_STORE_RETRY_S
from service.jobs.stores import parse_database
from service.limits import MAX_RESULT_VALUES

API_KEY = re.compile(r"[!-~]+")  # what a NEMF_API_KEY may be (Settings._header_safe_key)
MAX_DEFAULT_WORKERS = 8  # each worker process holds the model once; more workers must be asked for
DEFAULT_THREADS_PER_WORKER = 1


def usable_cores() -> int:
    """The CPU cores this process may run on (its affinity where the platform tells, else all)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


class Settings(BaseSettings):
    """Limits, worker counts and deployment options of one service instance.

    Workers and threads default to one single-threaded worker per usable core, at most
    ``MAX_DEFAULT_WORKERS``. A test-time optimization at batch 1 gains nothing from a second torch thread
    on a quiet machine, and beside one busy core a two-thread worker ran 3.7-4.4x slower than a
    one-thread worker, while one-thread workers barely noticed the busy core (``nemf bench service`` and
    ``nemf bench --busy 1 ...``; docs/guide/service.md#threads-and-workers). ``cors_origins`` reads a
    comma-separated list from the environment.
    """

    # errors name the setting but never echo its value: the environment holds the API key
    model_config = SettingsConfigDict(env_prefix="NEMF_", extra="ignore", hide_input_in_errors=True)

    checkpoint: Path | None = None  # None: the bundled default model
    workers: int | None = Field(None, ge=1)  # None: one per usable core, at most MAX_DEFAULT_WORKERS
    threads_per_worker: int = Field(DEFAULT_THREADS_PER_WORKER, ge=1)
    queue_limit: int = Field(32, ge=1)  # queued (not yet running) jobs before 429
    max_frames: int = Field(128, ge=1)
    # reconstruction takes longer motions in overlapping windows (one batched optimization of all windows)
    max_reconstruct_frames: int = Field(512, ge=1)
    # in-betweening likewise takes keyframes longer than a clip, in overlapping windows
    max_inbetween_frames: int = Field(512, ge=1)
    max_keyframes: int = Field(128, ge=1)
    # rotation values of one job's result, frames x joints x motions x values per rotation, checked at the
    # door (service.limits: its default, and why; the other limits of a request and its answers)
    max_result_values: int = Field(MAX_RESULT_VALUES, ge=1)
    max_iterations: int = Field(MAX_ITERATIONS, ge=0)  # the core's documented limit
    # queued in-betweenings of one length and iteration count that a worker runs in one optimization
    batch_size: int = Field(8, ge=1, le=64)
    max_body_bytes: int = Field(5_000_000, ge=1)
    # hostile clients (service.http_limits, service.middleware): a request head must be complete within
    # header_timeout_s of the connection opening or of the previous response (else the connection is
    # closed), a body within body_timeout_s of its head (else 408: 5 MB in 30 s is 170 kB/s); while more
    # than max_connections connections are open a request gets 503 (past twice it, the connection is
    # closed at once). `nemf serve` lowers max_connections to fit the open-file limit.
    header_timeout_s: float = Field(10.0, gt=0)
    body_timeout_s: float = Field(30.0, gt=0)
    max_connections: int = Field(512, ge=1)
    job_timeout_s: float = Field(600.0, gt=0)
    # how long a worker retries writing a job's outcome while the store takes no write, then fails the job
    # ("the result (N MB) could not be stored") and takes the next (service.jobs.worker.Recorder)
    store_retry_s: float = Field(DEFAULT_STORE_RETRY_S, gt=0)
    # on SIGTERM: how long open requests and running jobs may take before they are cut (jobs re-queued);
    # under the 10 s that `docker stop` waits before SIGKILL
    drain_timeout_s: float = Field(8.0, ge=0)
    result_retention_s: float = Field(86400.0, gt=0)
    # False: an API replica that spawns no worker processes (`nemf serve --no-workers`); `nemf worker`s on
    # the same PostgreSQL database run the jobs (service.jobs.queue_procrastinate)
    local_workers: bool = True
    # `nemf worker`: jobs one worker process runs at once (threads sharing the model)
    worker_concurrency: int = Field(1, ge=1)
    # PostgreSQL: workers heartbeat the jobs they run every heartbeat_s; a running job without a heartbeat
    # for worker_lost_after_s (at least 3 heartbeats) is failed ("worker lost"; service.jobs.queue_procrastinate)
    heartbeat_s: float = Field(5.0, gt=0)
    worker_lost_after_s: float = Field(30.0, gt=0)
    # the job store (service.jobs.stores): a SQLite file (a path or sqlite:///abs/path, read as a Path) or a
    # PostgreSQL URL (postgresql://..., kept as text) that servers on several machines share
    database: Path | str = Field(default_factory=lambda: Path.cwd() / "nemf-jobs.sqlite3")
    api_key: str | None = None
    cors_origins: Annotated[list[str], NoDecode] = Field(default_factory=list)
    host: str = "127.0.0.1"
    port: int = Field(8000, ge=0, le=65535)
    # of the JSON logs create_app sets up when nothing else configured logging
    log_level: Literal["DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL"] = "INFO"

    @model_validator(mode="before")
    @classmethod
    def _split_origins(cls, data):
        if isinstance(data, dict) and isinstance(data.get("cors_origins"), str):
            data = {**data, "cors_origins": [o.strip() for o in data["cors_origins"].split(",") if o.strip()]}
        return data

    @field_validator("cors_origins")
    @classmethod
    def _explicit_origins(cls, origins: list[str]) -> list[str]:
        for origin in origins:
            scheme, sep, rest = origin.partition("://")
            if (
                origin == "*"
                or not sep
                or scheme not in ("http", "https")
                or not rest
                or "/" in rest
                or "*" in rest
            ):
                raise ValueError(
                    f"CORS origins are explicit origins such as https://tool.example.com:8080, got {origin!r}"
                )
        return origins

    @field_validator("database")
    @classmethod
    def _known_database(cls, database: Path | str) -> Path | str:
        try:
            return parse_database(database)
        except ValueError as exc:
            raise ValueError(f"NEMF_DATABASE: {exc}") from None

    @field_validator("log_level", mode="before")
    @classmethod
    def _upper_level(cls, value):
        return value.upper() if isinstance(value, str) else value

    @field_validator("api_key")
    @classmethod
    def _header_safe_key(cls, key: str | None) -> str | None:
        """An API key travels in a header: the server reads one as latin-1, clients encode characters
        beyond ASCII each their own way, and spaces at the ends are trimmed. Only a key of visible ASCII
        characters can match what every client sends; anything else is refused at start-up."""
        if key is not None and not API_KEY.fullmatch(key):
            at = next((i for i, c in enumerate(key) if not "!" <= c <= "~"), None)
            where = "is empty" if at is None else f"has a character other than visible ASCII at position {at}"
            raise ValueError(
                f"NEMF_API_KEY {where}: an API key is visible ASCII characters (! to ~, no spaces), one or "
                "more; leave NEMF_API_KEY unset to run without one"
            )
        return key

    @model_validator(mode="after")
    def _heartbeats_before_loss(self):
        if self.worker_lost_after_s < 3 * self.heartbeat_s:
            raise ValueError(
                "NEMF_WORKER_LOST_AFTER_S must be at least 3 x NEMF_HEARTBEAT_S, or a slow heartbeat fails a "
                "live worker's job"
            )
        return self

    @model_validator(mode="after")
    def _replica_needs_postgres(self):
        if not self.local_workers and not isinstance(self.database, str):
            raise ValueError(
                "NEMF_LOCAL_WORKERS=false (nemf serve --no-workers) needs a PostgreSQL NEMF_DATABASE: "
                "nothing else would run the jobs of a SQLite one"
            )
        return self

    @model_validator(mode="after")
    def _default_workers(self):
        if self.workers is None:
            self.workers = min(usable_cores(), MAX_DEFAULT_WORKERS)
        return self
