"""One error format for every response: RFC 9457 problem details (``application/problem+json``).

A body is ``{"type", "title", "status", "detail", "errors": [{"field", "message", "line"?}]}``, bounded
so that it stays under 64 kB whatever the request held (``service.limits``: at most 32 entries, with
``errors_left_out`` counting the rest, and every echoed value cut). Which exception is which problem is
decided in one place, ``service.errors`` (the core's exceptions, the job store's, ``Problem``); the
handlers here answer with it, and map request validation onto the same format.
"""

from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import ValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException

from service.errors import MAPPED, Problem, field_error, invalid, problem_of

__all__ = ["MEDIA_TYPE", "Problem", "error_responses", "field_error", "install_handlers", "invalid"]

MEDIA_TYPE = "application/problem+json"

log = logging.getLogger(__name__)

_ERROR_TEXT = {
    401: "missing or wrong API key (X-API-Key)",
    404: "no such job (or route)",
    409: "the job has not finished, or an Idempotency-Key was reused with another body",
    413: "request body over the size limit",
    415: "a body of another type than JSON (application/json) or, where taken, BVH (text/plain); also a BVH "
    "file sent as JSON",
    422: "invalid input: malformed JSON or BVH (with its line), non-finite numbers, unknown joints, "
    "frames out of range, bad quaternions, or over a frame, keyframe, iteration, End Site, rig-map or "
    "result-size limit",
    429: "the job queue is full; retry after the Retry-After header's seconds",
    503: "the model is not loaded or the job store is unavailable",
}
_PROBLEM_SCHEMA = {
    "type": "object",
    "required": ["type", "title", "status", "detail"],
    "properties": {
        "type": {"type": "string"},
        "title": {"type": "string"},
        "status": {"type": "integer"},
        "detail": {"type": "string"},
        "errors": {
            "type": "array",
            "items": {
                "type": "object",
                "properties": {
                    "field": {"type": "string"},
                    "message": {"type": "string"},
                    "line": {"type": "integer"},
                    "column": {"type": "integer"},
                },
            },
        },
        "errors_left_out": {
            "type": "integer",
            "description": "entries of errors left out (service.limits.ERROR_ENTRIES are kept)",
        },
    },
}


def error_responses(*codes: int) -> dict[int, dict]:
    """OpenAPI ``responses`` entries for error statuses, all in the problem-details format."""
    return {
        c: {"description": _ERROR_TEXT[c], "content": {MEDIA_TYPE: {"schema": _PROBLEM_SCHEMA}}}
        for c in codes
    }


def problem_response(problem: Problem) -> JSONResponse:
    body = {
        "type": problem.type,
        "title": problem.title,
        "status": problem.status,
        "detail": problem.detail,
        "errors": problem.errors,
    }
    if problem.errors_left_out:
        body["errors_left_out"] = problem.errors_left_out
    return JSONResponse(body, status_code=problem.status, media_type=MEDIA_TYPE, headers=problem.headers)


def _location(loc) -> str:
    parts = [str(p) for p in loc if p != "body"]
    return ".".join(parts) or "body"


def validation_errors(errors) -> list[dict]:
    return [field_error(_location(e.get("loc", ())), e.get("msg", "invalid")) for e in errors]


def _mapped(request: Request, exc: Exception) -> JSONResponse:
    """An exception of ``service.errors.MAPPED`` as its problem; unavailable services are logged."""
    problem = problem_of(exc)
    if problem.status >= 500:
        log.warning("%s on %s %s: %s", problem.title, request.method, request.url.path, exc)
    return problem_response(problem)


def _request_validation(request: Request, exc: RequestValidationError | ValidationError) -> JSONResponse:
    errors = validation_errors(exc.errors())
    detail = "; ".join(f"{e['field']}: {e['message']}" for e in errors)
    return problem_response(Problem(422, "Invalid request", detail, errors, "invalid-request"))


def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
    return problem_response(
        Problem(exc.status_code, "HTTP error", str(exc.detail), headers=dict(exc.headers or {}))
    )


def _unexpected(request: Request, exc: Exception) -> JSONResponse:
    # Starlette runs this sync handler in a thread, where sys.exc_info() is empty: pass the exception
    log.error("unhandled error on %s %s", request.method, request.url.path, exc_info=exc)
    return problem_response(
        Problem(500, "Internal error", "the server failed to handle this request", slug="internal")
    )


def _document_validation_as_problems(app: FastAPI) -> None:
    """Make the OpenAPI schema say what the handlers do: FastAPI documents a ``422`` of its own
    (``application/json``, ``HTTPValidationError``) on every route with parameters; replace it with the
    problem-details entry."""
    generate = app.openapi

    def openapi() -> dict:
        if app.openapi_schema is None:
            schema = generate()  # cached on app.openapi_schema, edited in place once
            for operation in (op for path in schema.get("paths", {}).values() for op in path.values()):
                response = operation.get("responses", {}).get("422")
                if response is not None and MEDIA_TYPE not in response.get("content", {}):
                    response.update(error_responses(422)[422])
            for name in ("HTTPValidationError", "ValidationError"):
                schema.get("components", {}).get("schemas", {}).pop(name, None)
        return app.openapi_schema

    app.openapi = openapi


def install_handlers(app: FastAPI) -> None:
    """Map every error onto a problem-details response, and document request validation's 422 so."""
    _document_validation_as_problems(app)
    for exc_class in MAPPED:  # BVHError too (a MotionFormatError), with its line
        app.add_exception_handler(exc_class, _mapped)
    app.add_exception_handler(Problem, lambda r, e: problem_response(e))
    app.add_exception_handler(RequestValidationError, _request_validation)
    app.add_exception_handler(ValidationError, _request_validation)
    app.add_exception_handler(StarletteHTTPException, _http)
    app.add_exception_handler(Exception, _unexpected)
