"""Reading request bodies ourselves: a size limit (413) and strict JSON (422 for invalid JSON, NaN,
Infinity and numbers that overflow to infinity such as ``1e999``, with their line and column, and for
nesting deeper than ``MAX_JSON_DEPTH``). ``BodyParsing`` is the small thread pool where task bodies are
parsed and validated, apart from the one that serves every other plain route (health included)."""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable
from typing import TypeVar

import anyio.to_thread
from anyio import CapacityLimiter
from fastapi import Request

from service.problems import Problem, field_error

MAX_JSON_DEPTH = 16  # a request nests at most 6 deep: body, motion, rotations, frame, joint, matrix row
PARSE_THREADS = 2
"""Task bodies parsed and validated at once (JSON, BVH, the core's readers: CPU-bound, up to the body
limit each); more wait for a turn without holding a thread."""
_R = TypeVar("_R")


class BodyParsing:
    """The bounded pool that parses and validates task request bodies, created with the app's state.

    Its own ``CapacityLimiter`` of ``threads`` tokens keeps a burst of large or hostile bodies from taking
    the default thread pool's tokens, which serve ``/health/live``, job polls and every other plain
    route: those are never queued behind parsing."""

    def __init__(self, threads: int = PARSE_THREADS):
        self.limiter = CapacityLimiter(threads)

    async def run(self, fn: Callable[..., _R], *args) -> _R:
        """``fn(*args)`` in a worker thread once one of the pool's tokens is free."""
        return await anyio.to_thread.run_sync(fn, *args, limiter=self.limiter)


def _too_large(limit: int) -> Problem:
    return Problem(
        413, "Body too large", f"the request body is over the limit of {limit} bytes", slug="body-too-large"
    )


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
    def __init__(self, message: str, token: str):
        super().__init__(message)
        self.token = token


def _reject_constant(name: str):
    raise _NonFinite(f"{name} is not a valid number; numbers must be finite", name)


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise _NonFinite(f"{text} is out of range; numbers must be finite", text)
    return value


def _token_position(text: str, token: str) -> tuple[int, int] | None:
    """(line, column), 1-based, of the first bare ``token`` (a value after ``[``, ``:`` or ``,``)."""
    match = re.search(r"[\[:,]\s*(" + re.escape(token) + r")(?![\w.])", text)
    if match is None:
        return None
    at = match.start(1)
    return text.count("\n", 0, at) + 1, at - text.rfind("\n", 0, at)


def _nesting_exceeds(value, limit: int) -> bool:
    """Whether arrays and objects in ``value`` nest more than ``limit`` levels (walked level by level)."""
    level, depth = [value], 0
    while level:
        depth += 1
        if depth > limit:
            return True
        children = []
        for v in level:
            children.extend(
                c for c in (v.values() if isinstance(v, dict) else v) if isinstance(c, (dict, list))
            )
        level = children
    return False


def _too_deep() -> Problem:
    msg = f"the JSON is nested more than {MAX_JSON_DEPTH} levels deep"
    return Problem(422, "Invalid JSON", msg, [field_error("body", msg)], "invalid-json")


def decode_text(raw: bytes) -> str:
    try:
        return raw.decode("utf-8").removeprefix("\ufeff")
    except UnicodeDecodeError as exc:
        msg = f"the body is not UTF-8 text ({exc.reason} at byte {exc.start})"
        raise Problem(422, "Invalid body", msg, [field_error("body", msg)], "invalid-json") from None


def parse_json(raw: bytes):
    """The parsed JSON body; errors are 422 problems naming the line and column where known."""
    text = decode_text(raw)
    try:
        value = json.loads(text, parse_constant=_reject_constant, parse_float=_finite_float)
    except json.JSONDecodeError as exc:
        msg = f"invalid JSON: {exc.msg}"
        raise Problem(
            422,
            "Invalid JSON",
            f"{msg} at line {exc.lineno}, column {exc.colno}",
            [field_error("body", msg, exc.lineno, exc.colno)],
            "invalid-json",
        ) from None
    except _NonFinite as exc:
        where = _token_position(text, exc.token)
        detail = str(exc) + ("" if where is None else f" (line {where[0]}, column {where[1]})")
        error = field_error("body", str(exc), *(where or ()))
        raise Problem(422, "Invalid JSON", detail, [error], "invalid-json") from None
    except RecursionError:
        raise _too_deep() from None
    except ValueError as exc:  # an integer of more digits than Python converts (4,300 by default)
        msg = f"invalid JSON: {exc}"
        raise Problem(422, "Invalid JSON", msg, [field_error("body", msg)], "invalid-json") from None
    if isinstance(value, (dict, list)) and _nesting_exceeds(value, MAX_JSON_DEPTH):
        raise _too_deep()
    return value
