"""Total timeouts: a deadline (``time.monotonic()`` seconds) for a whole request or a whole ``wait``,
however slowly the server sends its bytes.

httpx's timeouts bound each read, write or connect on its own: a server that sends one byte a second
(of the headers, of the body, of an event stream without a newline) keeps a request alive forever. The
sync client enforces its deadlines without a thread per request, in three layers:

- ``install`` wraps the network backend of the client's httpcore connection pools, so that every
  connect, read and write on a socket waits at most the time left to the deadline of the step in
  progress (``DEADLINE``, a context variable the client sets around each step): a drip-feeding server
  is cut off at the deadline itself, during the headers as well as the body;
- ``bound_request`` lowers the request's httpx timeouts to the time left (for transports whose sockets
  cannot be reached: a custom transport, a mock);
- ``read_within`` reads a body in chunks with the deadline checked between them (those transports too).

The asyncio client needs none of these: ``asyncio.timeout_at`` cancels the step at its deadline.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from typing import Any

import httpcore
import httpx

DEADLINE: ContextVar[float | None] = ContextVar("nemf_client_deadline", default=None)
"""The deadline of the client step in progress in this context (None: none)."""

WRITE_PIECE_BYTES = 64 * 1024
"""A request body is written in pieces of this size, the time left checked before each."""

PASSED = "the deadline passed"

MIN_S = 0.001
"""The least timeout handed to httpx (0 would make a socket non-blocking, not time out)."""


def total_s(timeout: float | httpx.Timeout | None) -> float | None:
    """The seconds a whole request may take under a client's ``timeout``: the number itself, or the
    longest phase of an ``httpx.Timeout`` (None: no limit, as for a phase without one)."""
    if isinstance(timeout, httpx.Timeout):
        phases = (timeout.connect, timeout.read, timeout.write, timeout.pool)
        return None if None in phases else max(phases)
    return None if timeout is None else float(timeout)


def earliest(*deadlines: float | None) -> float | None:
    """The earliest of the deadlines given (None ones ignored; None if all are)."""
    given = [d for d in deadlines if d is not None]
    return min(given) if given else None


def after(seconds: float | None) -> float | None:
    """The deadline ``seconds`` from now (None for None)."""
    return None if seconds is None else time.monotonic() + seconds


def remaining(deadline: float | None) -> float | None:
    """Seconds left to ``deadline`` (negative once it passed; None for no deadline)."""
    return None if deadline is None else deadline - time.monotonic()


def passed(deadline: float | None) -> bool:
    """Whether ``deadline`` has passed (never, for None)."""
    return deadline is not None and time.monotonic() >= deadline


def check(deadline: float | None) -> None:
    """An ``httpx.TimeoutException`` once ``deadline`` has passed."""
    if passed(deadline):
        raise httpx.TimeoutException(PASSED)


@contextmanager
def bounded(deadline: float | None) -> Iterator[None]:
    """Run the block with ``DEADLINE`` set to ``deadline`` (the sockets of ``install`` obey it)."""
    token = DEADLINE.set(deadline)
    try:
        yield
    finally:
        DEADLINE.reset(token)


# --- the request's own timeouts, and its body in chunks ---------------------------------------------


def bound_request(request: httpx.Request, deadline: float | None) -> httpx.Request:
    """``request`` with each of its httpx timeouts (connect, read, write, pool) at most the time left."""
    left = remaining(deadline)
    if left is not None:
        phases = request.extensions.get("timeout", {})
        capped = {k: max(MIN_S, left if v is None else min(v, left)) for k, v in phases.items()}
        request.extensions["timeout"] = capped or dict.fromkeys(
            ("connect", "read", "write", "pool"), max(MIN_S, left)
        )
    return request


class _Checked(httpx.SyncByteStream):
    """A response body that raises ``httpx.TimeoutException`` once the deadline has passed."""

    def __init__(self, inner: httpx.SyncByteStream, deadline: float | None) -> None:
        self._inner, self._deadline = inner, deadline

    def __iter__(self) -> Iterator[bytes]:
        for chunk in self._inner:
            check(self._deadline)
            yield chunk

    def close(self) -> None:
        self._inner.close()


def read_within(response: httpx.Response, deadline: float | None) -> httpx.Response:
    """Read the body of a streamed ``response`` whole, by ``deadline`` (the response closed if not)."""
    response.stream = _Checked(response.stream, deadline)
    try:
        response.read()
    except BaseException:
        response.close()
        raise
    return response


# --- sockets that obey the deadline ------------------------------------------------------------------


def _capped(timeout: float | None, error: type[Exception]) -> float | None:
    """``timeout`` lowered to the time left to ``DEADLINE``; ``error`` when none is left."""
    left = remaining(DEADLINE.get())
    if left is None:
        return timeout
    if left <= 0:
        raise error(PASSED)
    return left if timeout is None else min(timeout, left)


class _DeadlineStream(httpcore.NetworkStream):
    """A socket stream whose every read and write ends by the deadline of the step in progress."""

    def __init__(self, inner: httpcore.NetworkStream) -> None:
        self._inner = inner

    def read(self, max_bytes: int, timeout: float | None = None) -> bytes:
        return self._inner.read(max_bytes, _capped(timeout, httpcore.ReadTimeout))

    def write(self, buffer: bytes, timeout: float | None = None) -> None:
        for start in range(0, len(buffer), WRITE_PIECE_BYTES):
            piece = buffer[start : start + WRITE_PIECE_BYTES]
            self._inner.write(piece, _capped(timeout, httpcore.WriteTimeout))

    def close(self) -> None:
        self._inner.close()

    def start_tls(self, ssl_context: Any, server_hostname: str | None = None, timeout: float | None = None):
        timeout = _capped(timeout, httpcore.ConnectTimeout)
        return _DeadlineStream(self._inner.start_tls(ssl_context, server_hostname, timeout))

    def get_extra_info(self, info: str) -> Any:
        return self._inner.get_extra_info(info)


class DeadlineBackend(httpcore.NetworkBackend):
    """An httpcore network backend whose connections obey ``DEADLINE`` (pass-through when it is None:
    outside a client step)."""

    def __init__(self, inner: httpcore.NetworkBackend) -> None:
        self.inner = inner

    def connect_tcp(
        self,
        host: str,
        port: int,
        timeout: float | None = None,
        local_address: str | None = None,
        socket_options: Any = None,
    ) -> httpcore.NetworkStream:
        timeout = _capped(timeout, httpcore.ConnectTimeout)
        return _DeadlineStream(self.inner.connect_tcp(host, port, timeout, local_address, socket_options))

    def connect_unix_socket(
        self, path: str, timeout: float | None = None, socket_options: Any = None
    ) -> httpcore.NetworkStream:
        timeout = _capped(timeout, httpcore.ConnectTimeout)
        return _DeadlineStream(self.inner.connect_unix_socket(path, timeout, socket_options))

    def sleep(self, seconds: float) -> None:
        self.inner.sleep(seconds)


def install(http: httpx.Client) -> int:
    """Make the sockets of ``http``'s transports obey ``DEADLINE``: the network backend of each httpcore
    pool (of an ``httpx.HTTPTransport``, proxies' included) wrapped in a ``DeadlineBackend``. httpx has
    no public way to give a transport its backend, so this reaches its pools' (``_pool``,
    ``_network_backend``); a transport without them (a mock, another kind) keeps the chunk checks only.
    Returns how many pools were wrapped."""
    mounts = getattr(http, "_mounts", None) or {}
    transports = [getattr(http, "_transport", None), *mounts.values()]
    wrapped = 0
    for transport in transports:
        pool = getattr(transport, "_pool", None)
        backend = getattr(pool, "_network_backend", None)
        if isinstance(backend, DeadlineBackend):
            wrapped += 1
        elif isinstance(backend, httpcore.NetworkBackend):
            pool._network_backend = DeadlineBackend(backend)
            wrapped += 1
    return wrapped
