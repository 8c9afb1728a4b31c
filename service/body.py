"""Reading request bodies ourselves: a size limit (413) and strict JSON (422 for invalid JSON, NaN,
Infinity and numbers that overflow to infinity such as ``1e999``, with their line and column, and for
nesting deeper than ``MAX_JSON_DEPTH``). Both checks run over the body's bytes with array operations, not
value by value, so that a 5 MB body is refused within a second. ``BodyParsing`` is the small thread pool
where task bodies are parsed and validated, apart from the one that serves every other plain route
(health included)."""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable
from typing import TypeVar

import anyio.to_thread
import numpy as np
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


def _token_position(text: str, token: str) -> tuple[int, int] | None:
    """(line, column), 1-based, of the first bare ``token`` (a value after ``[``, ``:`` or ``,``)."""
    match = re.search(r"[\[:,]\s*(" + re.escape(token) + r")(?![\w.])", text)
    if match is None:
        return None
    at = match.start(1)
    return text.count("\n", 0, at) + 1, at - text.rfind("\n", 0, at)


_DIGIT_LOW, _DIGIT_HIGH = ord("0"), ord("9")
_NUMBER_CHARS = frozenset(b"0123456789.eE+-")


def _outside_strings(raw: bytes) -> np.ndarray:
    """The bytes of valid JSON ``raw`` that lie outside its strings (brackets, numbers, literals,
    separators), as uint8. Escaped backslashes and then escaped quotes are dropped first (left to right,
    as a parser reads them), so that every quote left opens or closes a string."""
    plain = raw.replace(b"\\\\", b"").replace(b'\\"', b"")
    codes = np.frombuffer(plain, dtype=np.uint8)
    quote = codes == ord('"')
    inside = np.bitwise_xor.accumulate(quote.view(np.uint8)).view(bool) | quote
    return codes[~inside]


def _nesting_depth(bare: np.ndarray) -> int:
    """How deep arrays and objects nest: the running count of the brackets of ``_outside_strings``."""
    steps = (np.isin(bare, (ord("["), ord("{")))).astype(np.int32) - np.isin(bare, (ord("]"), ord("}")))
    return int(np.cumsum(steps, dtype=np.int32).max(initial=0))


def _number_at(bare: np.ndarray, at: int) -> str:
    """The number token of ``bare`` around position ``at``."""
    start, end = at, at
    while start > 0 and bare[start - 1] in _NUMBER_CHARS:
        start -= 1
    while end < len(bare) and bare[end] in _NUMBER_CHARS:
        end += 1
    return bare[start:end].tobytes().decode("ascii")


def _first_overflow(bare: np.ndarray) -> str | None:
    """The first float of ``_outside_strings`` too large for any float (``1e999``), or None. Only a
    float with a positive exponent of two digits or more, or 300 digits in a row, can be (with fewer and
    a one-digit exponent it stays under 1.8e308): those few are found with array operations, then read."""
    n = len(bare)
    digit = (bare >= _DIGIT_LOW) & (bare <= _DIGIT_HIGH)
    padded = np.concatenate([digit, np.zeros(3, dtype=bool)])
    d1, d2, d3 = padded[1 : n + 1], padded[2 : n + 2], padded[3 : n + 3]
    plus = np.concatenate([bare[1:] == ord("+"), [False]])
    exponent = np.isin(bare, (ord("e"), ord("E"))) & ((d1 & d2) | (plus & d2 & d3))
    edges = np.flatnonzero(np.diff(np.concatenate([[False], digit, [False]]).astype(np.int8)))
    starts, ends = edges[::2], edges[1::2]
    candidates = sorted([*np.flatnonzero(exponent).tolist(), *starts[ends - starts >= 300].tolist()])
    for at in candidates:
        token = _number_at(bare, at)
        if ("." in token or "e" in token.lower()) and not math.isfinite(float(token)):
            return token
    return None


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
    """The parsed JSON body; errors are 422 problems naming the line and column where known. Checks of
    the whole text (overflowing floats, nesting) run over it at C speed: a 5 MB body of 600,000 numbers
    is parsed and checked in a few tenths of a second."""
    text = decode_text(raw)
    try:
        value = json.loads(text, parse_constant=_reject_constant)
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
        raise _non_finite(text, exc) from None
    except RecursionError:
        raise _too_deep() from None
    except ValueError as exc:  # an integer of more digits than Python converts (4,300 by default)
        msg = f"invalid JSON: {exc}"
        raise Problem(422, "Invalid JSON", msg, [field_error("body", msg)], "invalid-json") from None
    if isinstance(value, (dict, list)):
        bare = _outside_strings(raw.removeprefix(b"\xef\xbb\xbf"))
        if (token := _first_overflow(bare)) is not None:
            raise _non_finite(text, _NonFinite(f"{token} is out of range; numbers must be finite", token))
        if _nesting_depth(bare) > MAX_JSON_DEPTH:
            raise _too_deep()
    return value


def _non_finite(text: str, exc: _NonFinite) -> Problem:
    """The 422 for a number that is not finite (``NaN``, ``Infinity``, ``1e999``), with its line and
    column where it can be found."""
    where = _token_position(text, exc.token)
    detail = str(exc) + ("" if where is None else f" (line {where[0]}, column {where[1]})")
    error = field_error("body", str(exc), *(where or ()))
    return Problem(422, "Invalid JSON", detail, [error], "invalid-json")
