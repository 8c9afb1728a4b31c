"""Structured logs: one JSON object per line, through the stdlib ``logging`` module.

Fields given with ``extra={...}`` become top-level keys next to ``time``, ``level``, ``logger`` and
``message``. ``create_app`` installs this formatter on the root logger only when the root logger has no
handlers, so tests and applications that embed the service keep control of logging; worker processes
then log JSON too (``service.jobs.pool`` passes them the level).

Loggers: ``service.access`` (one line per request: method, path, route, status, duration_ms,
request_id), ``service.jobs`` (one line per job state change: job_id, kind, status, duration_s).
"""

from __future__ import annotations

import json
import logging
import sys
from datetime import UTC, datetime

# attributes every LogRecord has; anything else on a record came from ``extra``
_STANDARD = set(vars(logging.LogRecord("", 0, "", 0, "", None, None))) | {"message", "asctime", "taskName"}
_STANDARD.add("color_message")  # uvicorn's copy of the message with terminal colours


class JsonFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        entry = {
            "time": datetime.fromtimestamp(record.created, UTC).isoformat(timespec="milliseconds"),
            "level": record.levelname,
            "logger": record.name,
            "message": record.getMessage(),
        }
        for key, value in vars(record).items():
            if key not in _STANDARD and not key.startswith("_"):
                entry[key] = value
        if record.exc_info:
            entry["exception"] = self.formatException(record.exc_info)
        return json.dumps(entry, default=str)


def configure_logging(level: str = "INFO") -> bool:
    """JSON lines on stderr for the root logger, unless it has handlers already; returns whether it did."""
    root = logging.getLogger()
    if root.handlers:
        return False
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(JsonFormatter())
    root.addHandler(handler)
    root.setLevel(level.upper())
    return True


def json_logging() -> bool:
    """Whether the root logger writes through this module's formatter (workers then do the same)."""
    return any(isinstance(h.formatter, JsonFormatter) for h in logging.getLogger().handlers)
