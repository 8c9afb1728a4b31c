"""Reading request bodies ourselves: a size limit (413) and strict JSON (422 for invalid JSON, NaN,
Infinity and numbers that overflow to infinity such as ``1e999``)."""

from __future__ import annotations

import json
import math

from fastapi import Request

from service.problems import Problem, field_error


def _too_large(limit: int) -> Problem:
    return Problem(413, "Body too large", f"the request body is over the limit of {limit} bytes", slug="body-too-large")


async def read_body(request: Request, limit: int) -> bytes:
    """The raw body, refused with 413 as soon as it is known to exceed ``limit`` bytes."""
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > limit:
        raise _too_large(limit)
    chunks, size = [], 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise _too_large(limit)
        chunks.append(chunk)
    return b"".join(chunks)


class _NonFinite(ValueError):
    pass


def _reject_constant(name: str):
    raise _NonFinite(f"{name} is not a valid number; numbers must be finite")


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise _NonFinite(f"{text} is out of range; numbers must be finite")
    return value


def decode_text(raw: bytes) -> str:
    try:
        return raw.decode("utf-8").removeprefix("\ufeff")
    except UnicodeDecodeError as exc:
        msg = f"the body is not UTF-8 text ({exc.reason} at byte {exc.start})"
        raise Problem(422, "Invalid body", msg, [field_error("body", msg)], "invalid-json") from None


def parse_json(raw: bytes):
    """The parsed JSON body; errors are 422 problems naming the line and column."""
    text = decode_text(raw)
    try:
        return json.loads(text, parse_constant=_reject_constant, parse_float=_finite_float)
    except json.JSONDecodeError as exc:
        msg = f"invalid JSON: {exc.msg}"
        raise Problem(422, "Invalid JSON", f"{msg} at line {exc.lineno}, column {exc.colno}",
                      [field_error("body", msg, exc.lineno, exc.colno)], "invalid-json") from None
    except _NonFinite as exc:
        raise Problem(422, "Invalid JSON", str(exc), [field_error("body", str(exc))], "invalid-json") from None
