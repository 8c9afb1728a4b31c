"""Server-sent events (the ``text/event-stream`` format of the HTML standard), parsed line by line.

``/v1/jobs/{id}/events`` sends ``event: progress`` (data: status, iteration, total, loss) on each change,
comment lines (``: keep-alive``) while quiet, and one ``event: end`` whose data is the job; then it closes.
``EventParser`` takes the stream's lines (without their line ends) and gives each complete event.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any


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
