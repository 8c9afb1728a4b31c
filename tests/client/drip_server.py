"""A misbehaving HTTP server on a real local socket for the client's timeout tests: each path answers a
scripted way, at once or dripping its bytes (one every ``every_s`` seconds: headers that never end, a
body slower than any timeout, an event stream without a newline) or saying nothing at all. Every drip
stops after ``DRIP_FOR_S`` (the connection closed), so that a client without total timeouts fails its
test in seconds instead of hanging it."""

from __future__ import annotations

import itertools
import json
import socket
import socketserver
import threading
import time
from dataclasses import dataclass

DRIP_FOR_S = 10.0
"""The longest any answer drips before the server closes the connection."""


@dataclass(frozen=True)
class Answer:
    """What the server sends for a path: ``head`` (status line and headers, or part of them) at once,
    then ``drip`` a byte at a time, one every ``every_s`` seconds (from its start again at its end),
    until ``DRIP_FOR_S``. ``every_s`` None: nothing after the head, the connection then held silent
    (``hold``) or closed at once."""

    head: bytes
    drip: bytes = b""
    every_s: float | None = None
    hold: bool = False


def complete(status: int, body: bytes | dict, content_type: str = "application/json", **headers) -> Answer:
    """A whole answer, sent at once (``Connection: close``)."""
    data = json.dumps(body).encode() if isinstance(body, dict) else body
    lines = [f"HTTP/1.1 {status} Status", f"Content-Type: {content_type}", f"Content-Length: {len(data)}"]
    lines += [f"{k.replace('_', '-')}: {v}" for k, v in headers.items()] + ["Connection: close", "", ""]
    return Answer("\r\n".join(lines).encode() + data)


def dripped_body(body: dict, every_s: float) -> Answer:
    """Headers at once (with ``Content-Length``), then the JSON of ``body`` a byte every ``every_s``
    seconds, padded with spaces to more than ``DRIP_FOR_S`` of dripping (it never completes)."""
    data = json.dumps(body).encode()
    data += b" " * max(0, int(DRIP_FOR_S / every_s) + 10 - len(data))
    head = f"HTTP/1.1 200 OK\r\nContent-Type: application/json\r\nContent-Length: {len(data)}\r\n\r\n"
    return Answer(head.encode(), data, every_s)


def dripped_headers(every_s: float) -> Answer:
    """A status line, then a header that never ends, a byte every ``every_s`` seconds."""
    return Answer(b"HTTP/1.1 200 OK\r\nX-Slow: ", b"abcdefgh", every_s)


def event_stream(drip: bytes = b"", every_s: float | None = None) -> Answer:
    """An event stream's headers (no length: the body runs until the connection closes), then ``drip``
    (without a newline it never completes a line), or silence."""
    head = b"HTTP/1.1 200 OK\r\nContent-Type: text/event-stream\r\nCache-Control: no-cache\r\n\r\n"
    return Answer(head, drip, every_s, hold=True)


class DripServer:
    """The server, on 127.0.0.1 and a free port, answering ``routes`` (path suffix -> ``Answer``; the
    longest matching suffix wins; 404 for others). ``seen``: the paths asked for, in order. A context
    manager: leaving it stops every drip and the server."""

    def __init__(self, routes: dict[str, Answer]) -> None:
        self.routes, self.seen, self.stop = routes, [], threading.Event()
        self._server = socketserver.ThreadingTCPServer(("127.0.0.1", 0), _handler(self))
        self._server.daemon_threads = True
        self._thread = threading.Thread(target=self._server.serve_forever, kwargs={"poll_interval": 0.05})

    @property
    def url(self) -> str:
        host, port = self._server.server_address[:2]
        return f"http://{host}:{port}"

    def answer(self, path: str) -> Answer:
        """The answer for ``path``."""
        matches = [suffix for suffix in self.routes if path.endswith(suffix)]
        return self.routes[max(matches, key=len)] if matches else complete(404, {"title": "Not Found"})

    def __enter__(self) -> DripServer:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop.set()
        self._server.shutdown()
        self._server.server_close()
        self._thread.join(5)


def _handler(server: DripServer) -> type[socketserver.BaseRequestHandler]:
    class Handler(socketserver.BaseRequestHandler):
        def handle(self) -> None:
            path = _request_path(self.request)
            if path is None:
                return
            server.seen.append(path)
            try:
                _send(self.request, server.answer(path), server.stop)
            except OSError:  # the client gave up: what the tests want
                pass

    return Handler


def _request_path(sock: socket.socket) -> str | None:
    """The path of the request on ``sock`` (its head read whole; a body is not expected)."""
    data = b""
    sock.settimeout(5)
    while b"\r\n\r\n" not in data:
        try:
            chunk = sock.recv(4096)
        except OSError:
            return None
        if not chunk:
            return None
        data += chunk
    parts = data.split(b" ", 2)
    return parts[1].split(b"?")[0].decode() if len(parts) > 2 else None


def _send(sock: socket.socket, answer: Answer, stop: threading.Event) -> None:
    """Send ``answer``: its head, then its drip (or silence) until ``DRIP_FOR_S`` or ``stop``."""
    sock.sendall(answer.head)
    if answer.every_s is None and not answer.hold:
        return
    until = time.monotonic() + DRIP_FOR_S
    drip = itertools.cycle(answer.drip) if answer.drip and answer.every_s else None
    while time.monotonic() < until and not stop.is_set():
        if stop.wait(answer.every_s if drip else 0.05):
            return
        if drip is not None:
            sock.sendall(bytes([next(drip)]))
