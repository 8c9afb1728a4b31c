"""httpx transports for the client tests: one that records each exchange, and one whose event streams
drop after their first chunk (a proxy or network cutting the stream), both over the real server."""

from __future__ import annotations

from dataclasses import dataclass

import httpx


@dataclass(frozen=True)
class Exchange:
    method: str
    path: str
    status: int
    idempotency_key: str | None
    api_key: str | None


class Recording(httpx.HTTPTransport):
    """Sends each request for real and records it (``seen``)."""

    def __init__(self) -> None:
        super().__init__()
        self.seen: list[Exchange] = []

    def handle_request(self, request: httpx.Request) -> httpx.Response:
        response = super().handle_request(request)
        key, api = request.headers.get("idempotency-key"), request.headers.get("x-api-key")
        self.seen.append(Exchange(request.method, request.url.path, response.status_code, key, api))
        return response

    def paths(self, method: str, prefix: str) -> list[Exchange]:
        return [e for e in self.seen if e.method == method and e.path.startswith(prefix)]


class _DropAfterFirstChunk(httpx.SyncByteStream):
    def __init__(self, inner: httpx.SyncByteStream) -> None:
        self.inner = inner

    def __iter__(self):
        for chunk in self.inner:
            yield chunk
            raise httpx.ReadError("the event stream dropped")

    def close(self) -> None:
        self.inner.close()


class DroppingEvents(Recording):
    """Like ``Recording``, but every ``/events`` stream breaks after its first chunk."""

    def handle_request(self, request: httpx.Request) -> httpx.Response:
        response = super().handle_request(request)
        if not request.url.path.endswith("/events"):
            return response
        return httpx.Response(
            response.status_code,
            headers=response.headers,
            stream=_DropAfterFirstChunk(response.stream),
            extensions=response.extensions,
        )
