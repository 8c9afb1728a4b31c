"""The HTTP request of each endpoint, built as plain data (``Call``) that the sync and the async client
send alike.

Task requests take the forms the service reads (docs/guide/service.md#options-and-bodies;
``service.request_forms``):

- a JSON input goes in the *wrapped* JSON body with the options (``{"keyframes": {...}, "iterations":
  20}``, ``application/json``);
- a BVH file of the one motion of ``/v1/reconstruct`` or ``/v1/fit`` is the whole body (``text/plain``,
  UTF-8) and the options go in the query string (``?iterations=20&units=cm``);
- on ``/v1/interpolate`` and ``/v1/compose`` a BVH motion goes as the text of its field (centimetres),
  and so does ``/v1/sample``'s ``skeleton`` option.

Options whose value is None are left out (the server's default applies).
"""

from __future__ import annotations

import os
import uuid
from dataclasses import dataclass, field
from pathlib import PurePath
from typing import Any, Literal

from nemf_client.files import Input, read_input
from nemf_client.models import TASKS, Job

JSON_TYPE = "application/json"
BVH_TYPE = "text/plain; charset=utf-8"
ResultFormat = Literal["json", "bvh", "glb"]
Result = dict | str | bytes
"""A result: the JSON document (a dict), BVH text, or binary glTF bytes."""
RESULT_FORMATS = ("json", "bvh", "glb")
SUFFIX_FORMATS = {".json": "json", ".bvh": "bvh", ".glb": "glb"}

TASK_INPUTS: dict[str, tuple[str, ...]] = {
    "reconstruct": ("motion",),
    "fit": ("motion",),
    "inbetween": ("keyframes",),
    "sample": (),
    "interpolate": ("a", "b"),
    "compose": ("local", "global"),
}
"""The input fields of each task's request (``global``: ``global_`` in Python)."""
BVH_BODY_TASKS = frozenset({"reconstruct", "fit"})
"""The tasks whose BVH input is the whole body (``text/plain``)."""
MOTION_OPTIONS = frozenset({"skeleton"})
"""Options that are themselves motion inputs (sample's target rig)."""


@dataclass(frozen=True)
class Call:
    """One HTTP request: method, path (under the base URL), query, a JSON body or raw content, headers."""

    method: str
    path: str
    params: dict[str, str] = field(default_factory=dict)
    json: Any = None
    content: str | None = None
    headers: dict[str, str] = field(default_factory=dict)


def job_id(job: Job | str) -> str:
    """The id of a job (a ``Job`` or its id)."""
    return job.id if isinstance(job, Job) else str(job)


def task_call(
    task: str, inputs: dict[str, Input], options: dict[str, Any], idempotency_key: str | None = None
) -> Call:
    """``POST /v1/{task}`` with ``inputs`` (by field, ``TASK_INPUTS``) and ``options``; a fresh uuid4
    ``Idempotency-Key`` unless one is given (reused as is on every retry of this ``Call``)."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; the tasks are {', '.join(TASKS)}")
    _check_inputs(task, inputs)
    docs = {name: read_input(value) for name, value in inputs.items()}
    options = {k: v for k, v in options.items() if v is not None}
    options |= {k: read_input(v).value for k, v in options.items() if k in MOTION_OPTIONS}
    headers = {"Idempotency-Key": idempotency_key or uuid.uuid4().hex}
    path = f"/v1/{task}"
    if task in BVH_BODY_TASKS and docs["motion"].is_bvh:
        return Call("POST", path, _query(options), content=docs["motion"].value, headers=_bvh(headers))
    if task == "inbetween" and docs["keyframes"].is_bvh:
        raise ValueError("keyframes must be a keyframe JSON document, not a BVH file")
    body = {name: doc.value for name, doc in docs.items()} | options  # BVH text as a string field
    return Call("POST", path, json=body, headers=headers | {"Content-Type": JSON_TYPE})


def _check_inputs(task: str, inputs: dict[str, Input]) -> None:
    want = set(TASK_INPUTS[task])
    if set(inputs) != want:
        needs = ", ".join(sorted(want)) or "no input"
        raise TypeError(f"{task} takes {needs}; got {', '.join(sorted(inputs)) or 'none'}")


def _bvh(headers: dict[str, str]) -> dict[str, str]:
    return headers | {"Content-Type": BVH_TYPE}


def _query(options: dict[str, Any]) -> dict[str, str]:
    """Options as query parameters (booleans as true/false)."""
    query = {}
    for name, value in options.items():
        if isinstance(value, (dict, list)):
            raise ValueError(
                f"option {name!r} cannot go in the query string of a BVH upload; send the motion as JSON "
                "(a JSON motion document) to give it"
            )
        query[name] = ("true" if value else "false") if isinstance(value, bool) else str(value)
    return query


def job_call(job: Job | str) -> Call:
    return Call("GET", f"/v1/jobs/{job_id(job)}")


def jobs_call(limit: int) -> Call:
    return Call("GET", "/v1/jobs", {"limit": str(limit)})


def cancel_call(job: Job | str) -> Call:
    return Call("DELETE", f"/v1/jobs/{job_id(job)}")


def events_call(job: Job | str) -> Call:
    return Call("GET", f"/v1/jobs/{job_id(job)}/events", headers={"Accept": "text/event-stream"})


def result_call(job: Job | str, format: str = "json", index: int | None = None) -> Call:
    """``GET /v1/jobs/{id}/result`` as JSON, BVH (centimetres) or binary glTF; ``index`` picks one motion
    of a job that made several (BVH and glTF take one)."""
    if format not in RESULT_FORMATS:
        raise ValueError(f"format must be one of {', '.join(RESULT_FORMATS)}, got {format!r}")
    params = {"format": format} | ({} if index is None else {"index": str(index)})
    return Call("GET", f"/v1/jobs/{job_id(job)}/result", params)


def format_of_path(path: str | os.PathLike) -> str:
    """The result format a file name asks for, by its suffix (``.json``, ``.bvh``, ``.glb``)."""
    suffix = PurePath(path).suffix.lower()
    if suffix not in SUFFIX_FORMATS:
        raise ValueError(f"cannot tell the format of {path!r}: name it .json, .bvh or .glb, or give format=")
    return SUFFIX_FORMATS[suffix]
