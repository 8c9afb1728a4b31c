"""Server-sent events (the ``text/event-stream`` format of the HTML standard), parsed line by line.

``/v1/jobs/{id}/events`` sends ``event: progress`` (data: status, iteration, total, loss) on each change,
comment lines (``: keep-alive``) while quiet, and one ``event: end`` whose data is the job; then it closes.
``LineReader`` splits the stream's bytes into lines as its chunks come (so that the client can check its
deadline between chunks, however slowly they come); ``EventParser`` takes the lines (without their line
ends) and gives each complete event.
"""

from __future__ import annotations

import json
import re
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from nemf_client.errors import NemfProtocolError

if TYPE_CHECKING:
    import httpx

MAX_LINE_BYTES = 1 << 20
"""The longest line of an event stream the client takes (the service's are well under 64 kB)."""

_LINE_END = re.compile(rb"\r\n|\r|\n")


class LineTooLong(ValueError):
    """An event-stream line over ``MAX_LINE_BYTES`` (``start``: its first bytes)."""

    def __init__(self, start: bytes, limit: int):
        super().__init__(f"a line over {limit} bytes")
        self.start = start


class LineReader:
    """The lines of a byte stream fed chunk by chunk: each ended by ``\\n``, ``\\r\\n`` or ``\\r``
    (the line end removed), decoded as UTF-8 (replacement characters for bad bytes); the unended rest
    is a last line when the stream ends. A line over ``max_bytes`` raises ``LineTooLong``."""

    def __init__(self, max_bytes: int = MAX_LINE_BYTES) -> None:
        self._buffer, self._scanned, self._max = bytearray(), 0, max_bytes
        self._lines: deque[str] = deque()
        self.ended = False

    def feed(self, chunk: bytes) -> None:
        """Take the next chunk of the stream."""
        buffer, start, pos = self._buffer, 0, self._scanned
        buffer += chunk
        while (end := _LINE_END.search(buffer, pos)) is not None:
            if end.end() == len(buffer) and buffer.endswith(b"\r"):
                break  # a \r that may be the first half of \r\n: wait for the next chunk
            self._lines.append(_text(buffer[start : end.start()]))
            start = pos = end.end()
        del buffer[:start]
        self._scanned = len(buffer) - buffer.endswith(b"\r")
        if len(buffer) > self._max:
            raise LineTooLong(bytes(buffer[:800]), self._max)

    def end(self) -> None:
        """The stream ended: its unended rest (if any) is its last line."""
        if self._buffer:
            self._lines.append(_text(self._buffer.removesuffix(b"\r")))
        self._buffer.clear()
        self.ended = True

    def pop(self) -> str | None:
        """The next complete line, or None while there is none (yet)."""
        return self._lines.popleft() if self._lines else None


def _text(line: bytes | bytearray) -> str:
    return bytes(line).decode("utf-8", errors="replace")


def feed_checked(lines: LineReader, chunk: bytes, response: httpx.Response | None) -> None:
    """Feed ``chunk`` of ``response``'s event stream to ``lines``; a line over the limit is a
    ``NemfProtocolError``."""
    try:
        lines.feed(chunk)
    except LineTooLong as exc:
        raise NemfProtocolError(f"has an event-stream {exc}", response, exc.start) from None


@dataclass(frozen=True)
class Event:
    """One server-sent event: its type (``message`` when the stream named none), data and id."""

    event: str
    data: str
    id: str | None = None

    def json(self) -> Any:
        """The data parsed as JSON."""
        return json.loads(self.data)


class EventParser:
    """Accumulates the fields of one event until the blank line that ends it."""

    def __init__(self) -> None:
        self._event, self._data, self._id = "", [], None

    def feed(self, line: str) -> Event | None:
        """Take one line (its ``\\n``/``\\r\\n`` removed); returns the event a blank line completes."""
        if not line:
            return self._dispatch()
        if line.startswith(":"):  # a comment: keep-alive
            return None
        name, _, value = line.partition(":")
        value = value.removeprefix(" ")
        if name == "event":
            self._event = value
        elif name == "data":
            self._data.append(value)
        elif name == "id" and "\0" not in value:
            self._id = value
        return None  # "retry" and unknown fields are ignored

    def _dispatch(self) -> Event | None:
        event, data = self._event or "message", self._data
        self._event, self._data = "", []
        if not data:  # an event without data is not dispatched
            return None
        return Event(event, "\n".join(data), self._id)


def parse_events(lines) -> list[Event]:
    """All complete events of an iterable of lines (a whole stream read at once; tests, replays)."""
    parser = EventParser()
    return [e for e in map(parser.feed, lines) if e is not None]
