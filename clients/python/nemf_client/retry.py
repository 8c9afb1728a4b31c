"""When to retry a request, and how long to wait first.

The service answers 429 (its job queue is full) and 503 (model or job store unavailable, too many open
connections) with a ``Retry-After`` header; both are worth retrying, as is a connection that failed. A
retried task submission carries the same ``Idempotency-Key``, so it can never queue a job twice.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import UTC, datetime
from email.utils import parsedate_to_datetime

import httpx


@dataclass(frozen=True)
class RetryPolicy:
    """Retries of one request.

    ``attempts``: tries in all (1: no retry); ``statuses``: the answers retried; ``max_wait_s``: the
    longest one wait may be, ``Retry-After`` included (a longer one is cut to it); ``backoff_s``: the
    first wait when the answer has no ``Retry-After`` (doubling each time); ``connection_errors``:
    whether a failed connection is retried too."""

    attempts: int = 5
    statuses: frozenset[int] = frozenset({429, 503})
    max_wait_s: float = 60.0
    backoff_s: float = 0.5
    connection_errors: bool = True

    def __post_init__(self) -> None:
        if self.attempts < 1:
            raise ValueError(f"attempts must be at least 1, got {self.attempts}")
        if self.max_wait_s < 0 or self.backoff_s < 0:
            raise ValueError("max_wait_s and backoff_s must not be negative")

    def retries(self, response: httpx.Response, attempt: int) -> bool:
        """Whether ``response`` to try number ``attempt`` (from 1) is retried."""
        return response.status_code in self.statuses and attempt < self.attempts

    def wait_s(self, attempt: int, response: httpx.Response | None = None) -> float:
        """Seconds to wait after try number ``attempt`` (from 1): the answer's ``Retry-After`` if it has
        one, else the backoff; at most ``max_wait_s``."""
        after = None if response is None else retry_after_s(response)
        if after is None:
            after = self.backoff_s * 2 ** (attempt - 1)
        return min(after, self.max_wait_s)


NO_RETRY = RetryPolicy(attempts=1)
"""A policy that sends each request once."""


def retry_after_s(response: httpx.Response) -> float | None:
    """A ``Retry-After`` header's delay in seconds (from delay-seconds or an HTTP date), or None when the
    response has none (or one that cannot be read)."""
    value = response.headers.get("retry-after", "").strip()
    if not value:
        return None
    try:
        seconds = float(value)
    except ValueError:
        return _seconds_until(value)
    return seconds if math.isfinite(seconds) and seconds >= 0 else None


def _seconds_until(http_date: str) -> float | None:
    try:
        when = parsedate_to_datetime(http_date)
    except (TypeError, ValueError):
        return None
    if when.tzinfo is None:
        when = when.replace(tzinfo=UTC)
    return max(0.0, (when - datetime.now(UTC)).total_seconds())
