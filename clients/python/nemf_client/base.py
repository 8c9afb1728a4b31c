"""What the sync and the async client share: their settings (base URL, API key, timeouts, retries,
polling) and the operations (``nemf_client.ops``) their methods run, built from the methods' arguments.
Each public method of ``Client`` and ``AsyncClient`` is one line that runs one of these.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import httpx

from nemf_client import deadlines, ops
from nemf_client.endpoints import TASK_INPUTS, Call
from nemf_client.files import Input
from nemf_client.models import Job
from nemf_client.progress import ProgressArg, Reporter
from nemf_client.retry import RetryPolicy

DEFAULT_URL = "http://127.0.0.1:8000"
DEFAULT_TIMEOUT_S = 60.0  # longer than the event stream's 15 s keep-alive
DEFAULT_POLL_S = 0.5
USER_AGENT = "nemf-client/0.1"


def split_fields(task: str, fields: dict[str, Any], options: dict | None) -> tuple[dict, dict]:
    """(inputs, options) of ``submit``'s keyword arguments: those named as the task's inputs
    (``global_`` for ``global``) are inputs, the rest options, ``options`` merged in."""
    if task not in TASK_INPUTS:
        raise ValueError(f"unknown task {task!r}; the tasks are {', '.join(TASK_INPUTS)}")
    fields = {("global" if k == "global_" else k): v for k, v in fields.items()}
    names = TASK_INPUTS[task]
    inputs = {k: v for k, v in fields.items() if k in names}
    missing = [n for n in names if n not in inputs]
    if missing:
        raise TypeError(f"{task} needs {', '.join(missing)}")
    return inputs, {**(options or {}), **{k: v for k, v in fields.items() if k not in names}}


class ClientBase:
    """Settings of a client and the operations its methods run.

    ``base_url``: the service (default ``$NEMF_URL`` or http://127.0.0.1:8000); ``api_key``: sent as
    ``X-API-Key`` (default ``$NEMF_API_KEY``; none when unset); ``timeout``: seconds for each request
    as a whole (connecting, sending, the headers and the complete body, however slowly the bytes come;
    past it ``RequestTimeout``, not retried), or an ``httpx.Timeout`` (its phases for httpx, its longest
    phase for the whole request, none if a phase has none), or None (no limit); an event stream is bounded by ``wait``'s timeout
    instead, each of its reads by the timeout; ``retry``: a ``RetryPolicy``; ``poll_s``: polling interval
    when the event stream is unavailable; other keyword arguments go to the httpx client
    (``transport``, ``verify``, ``proxy``, ``headers``...)."""

    _http_class: type = httpx.Client

    def __init__(
        self,
        base_url: str | None = None,
        *,
        api_key: str | None = None,
        timeout: float | httpx.Timeout | None = DEFAULT_TIMEOUT_S,
        retry: RetryPolicy | None = None,
        poll_s: float = DEFAULT_POLL_S,
        **httpx_options: Any,
    ) -> None:
        self.base_url = (base_url or os.environ.get("NEMF_URL") or DEFAULT_URL).rstrip("/")
        api_key = api_key if api_key is not None else os.environ.get("NEMF_API_KEY")
        self.retry, self.poll_s = retry or RetryPolicy(), poll_s
        self.timeout_s = deadlines.total_s(timeout)  # the most seconds a whole request may take
        headers = {"User-Agent": USER_AGENT, **httpx_options.pop("headers", {})}
        if api_key:
            headers["X-API-Key"] = api_key
        self._http = self._http_class(
            base_url=self.base_url, timeout=timeout, headers=headers, **httpx_options
        )
        self._setup_http()

    def _setup_http(self) -> None:
        """Prepare the httpx client once made (the sync client: deadline-obeying sockets)."""

    def _build(self, call: Call) -> httpx.Request:
        return self._http.build_request(
            call.method,
            call.path,
            params=call.params,
            json=call.json,
            content=call.content,
            headers=call.headers,
        )

    # --- the operations of the public methods --------------------------------------------------------

    def _submit_op(self, task: str, options: dict | None, idempotency_key: str | None, fields: dict):
        inputs, options = split_fields(task, fields, options)
        return ops.submit(task, inputs, options, self.retry, idempotency_key)

    def _wait_op(self, job: Job | str, progress: ProgressArg, timeout: float | None):
        return ops.wait(job, Reporter(progress, _description(job)), self.retry, self.poll_s, timeout)

    def _run_op(
        self, task: str, inputs: dict[str, Input], options: dict, progress, format: str, index, timeout
    ):
        return ops.run(task, inputs, options, progress, format, index, self.retry, self.poll_s, timeout)

    def _download_op(self, job: Job | str, path: str | Path, format: str | None, index: int | None):
        return ops.download(job, path, format, index, self.retry)


def _description(job: Job | str) -> str:
    return f"{job.kind} {job.id[:8]}" if isinstance(job, Job) else str(job)[:8]
