"""The service's HTTP API with the standard library only (Blender's Python has no httpx).

``Client`` submits a task, polls its job and fetches the result; every error is a ``ServiceError`` whose
message is the service's problem document (RFC 9457: title, detail and the fields named in ``errors``),
or says that the service cannot be reached. ``BackgroundJob`` runs one task in a thread so that
Blender's interface stays live; the operators read its ``progress`` from a timer.
"""

from __future__ import annotations

import json
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass

RUNNING = ("queued", "running")
POLL_S = 0.25
TIMEOUT_S = 30.0
"""Seconds one HTTP request may take (a job may run for longer: it is polled)."""


class ServiceError(RuntimeError):
    """A request the service refused, a job that failed or was cancelled, or no service at the URL."""

    def __init__(self, message: str, status: int | None = None, problem: dict | None = None):
        super().__init__(message)
        self.status, self.problem = status, problem


def problem_message(problem: dict, status: int | None = None) -> str:
    """One line from a problem document: ``422 Rig not mapped: <detail>; rig.Hips: <message>``."""
    head = " ".join(str(p) for p in (status or problem.get("status"), problem.get("title")) if p)
    detail = problem.get("detail") or ""
    parts = [detail]
    for err in problem.get("errors") or []:
        message = str(err.get("message", ""))
        if message and message in detail:  # already said
            continue
        where = err.get("field") or ""
        if err.get("line") is not None:
            where = f"{where} line {err['line']}".strip()
        parts.append(f"{where}: {message}" if where else message)
    text = "; ".join(p for p in parts if p)
    return f"{head}: {text}" if head and text else head or text or "unknown error"


@dataclass
class Progress:
    """What a job has reported: its status and the optimization's iteration of total."""

    status: str = "submitting"
    iteration: int = 0
    total: int = 0

    @property
    def fraction(self) -> float:
        if self.status == "succeeded":
            return 1.0
        return self.iteration / self.total if self.total else 0.0

    def text(self) -> str:
        if self.total and self.status == "running":
            return f"running: iteration {self.iteration} of {self.total}"
        return self.status


class Client:
    """One service at ``url`` (e.g. ``http://127.0.0.1:8000``), with its API key where it needs one."""

    def __init__(self, url: str, api_key: str | None = None, timeout: float = TIMEOUT_S):
        url = (url or "").strip().rstrip("/")
        if not url.startswith(("http://", "https://")):
            raise ServiceError(f"the service URL must start with http:// or https://, got {url!r}")
        self.url, self.api_key, self.timeout = url, (api_key or "").strip() or None, timeout

    def request(self, method: str, path: str, body: dict | None = None) -> dict:
        """The JSON answer of ``method path`` (with ``body`` as JSON); a ServiceError for any error."""
        headers = {"Accept": "application/json"}
        data = None
        if body is not None:
            data = json.dumps(body, allow_nan=False).encode("utf-8")
            headers["Content-Type"] = "application/json"
        if self.api_key:
            headers["X-API-Key"] = self.api_key
        req = urllib.request.Request(self.url + path, data=data, headers=headers, method=method)
        try:
            with urllib.request.urlopen(req, timeout=self.timeout) as resp:
                return _json(resp.read(), resp.status)
        except urllib.error.HTTPError as exc:
            raise _http_error(exc) from None
        except (urllib.error.URLError, OSError) as exc:
            reason = getattr(exc, "reason", exc)
            raise ServiceError(f"cannot reach the service at {self.url}: {reason}") from None

    def submit(self, task_path: str, body: dict) -> dict:
        """POST a task (``/v1/inbetween``, ``/v1/reconstruct``); returns the queued job."""
        return self.request("POST", task_path, body)

    def job(self, job_id: str) -> dict:
        return self.request("GET", f"/v1/jobs/{job_id}")

    def result(self, job_id: str) -> dict:
        return self.request("GET", f"/v1/jobs/{job_id}/result")

    def cancel(self, job_id: str) -> dict:
        return self.request("DELETE", f"/v1/jobs/{job_id}")

    def rigs(self) -> dict:
        """``GET /v1/rigs``: the model's joints and the rig presets."""
        return self.request("GET", "/v1/rigs")

    def wait(
        self,
        job: dict,
        on_progress: Callable[[Progress], None] | None = None,
        should_stop: Callable[[], bool] | None = None,
        poll_s: float = POLL_S,
    ) -> dict:
        """Poll ``job`` until it ends; returns its final record, or raises ServiceError when it failed or
        was cancelled. ``should_stop`` returning True cancels it (DELETE) and keeps polling to its end."""
        cancel_sent = False
        while True:
            _report(job, on_progress)
            if job["status"] not in RUNNING:
                break
            if should_stop is not None and should_stop() and not cancel_sent:
                self.cancel(job["id"])
                cancel_sent = True
            time.sleep(poll_s)
            job = self.job(job["id"])
        if job["status"] == "succeeded":
            return job
        if job["status"] == "cancelled":
            raise ServiceError("the job was cancelled")
        error = job.get("error") or {}
        raise ServiceError("the job failed: " + problem_message(error), error.get("status"), error)

    def run(
        self,
        task_path: str,
        body: dict,
        on_progress: Callable[[Progress], None] | None = None,
        should_stop: Callable[[], bool] | None = None,
    ) -> dict:
        """Submit, wait and fetch: the result document of a task."""
        job = self.wait(self.submit(task_path, body), on_progress, should_stop)
        return self.result(job["id"])


def _report(job: dict, on_progress: Callable[[Progress], None] | None) -> None:
    if on_progress is None:
        return
    progress = job.get("progress") or {}
    on_progress(Progress(job["status"], int(progress.get("iteration") or 0), int(progress.get("total") or 0)))


def _json(raw: bytes, status: int) -> dict:
    if not raw.strip():
        return {}
    try:
        return json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise ServiceError(f"the service answered {status} with a body that is not JSON", status) from None


def _http_error(exc: urllib.error.HTTPError) -> ServiceError:
    raw = exc.read()
    try:
        problem = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError):
        problem = None
    if not isinstance(problem, dict):
        text = raw.decode("utf-8", "replace").strip()[:200]
        return ServiceError(f"{exc.code} {exc.reason}" + (f": {text}" if text else ""), exc.code)
    message = problem_message(problem, exc.code)
    retry = exc.headers.get("Retry-After") if exc.headers else None
    if retry:
        message += f" (retry after {retry} s)"
    return ServiceError(message, exc.code, problem)


class BackgroundJob:
    """One task run in a daemon thread: ``progress`` while it runs, then ``result`` or ``error``.

    The thread touches no Blender data; the caller reads ``done`` and ``progress`` from its own timer
    and may ``cancel``."""

    def __init__(self, client: Client, task_path: str, body: dict):
        self.client, self.task_path, self.body = client, task_path, body
        self.progress = Progress()
        self.result: dict | None = None
        self.error: Exception | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="nemf-job", daemon=True)

    def start(self) -> BackgroundJob:
        self._thread.start()
        return self

    @property
    def done(self) -> bool:
        return not self._thread.is_alive() and (self.result is not None or self.error is not None)

    def cancel(self) -> None:
        self._stop.set()

    def join(self, timeout: float | None = None) -> None:
        self._thread.join(timeout)

    def _run(self) -> None:
        try:
            self.result = self.client.run(self.task_path, self.body, self._update, self._stop.is_set)
        except Exception as exc:  # reported to the user by the operator
            self.error = exc

    def _update(self, progress: Progress) -> None:
        self.progress = progress
