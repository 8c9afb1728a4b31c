"""``Client``: the synchronous client (httpx's sync API; the operations are ``nemf_client.ops``).

with Client("http://127.0.0.1:8000") as nemf:
    job = nemf.submit("inbetween", keyframes="examples/keyframes_walk.json", iterations=50)
    nemf.wait(job)                      # a progress bar (with tqdm installed)
    nemf.download(job, "filled.bvh")    # or .json, .glb
    motion = nemf.inbetween("examples/keyframes_walk.json")["motion"]  # submit, wait, result
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, TypeVar

import httpx

from nemf_client import deadlines, ops
from nemf_client.base import ClientBase
from nemf_client.endpoints import Call, Result, ResultFormat
from nemf_client.events import LineReader, feed_checked
from nemf_client.files import Input
from nemf_client.models import Job
from nemf_client.progress import ProgressArg

T = TypeVar("T")


class _Stream:
    """The event stream an operation has open (at most one), read in chunks split into lines."""

    def __init__(self) -> None:
        self.response: httpx.Response | None = None
        self.chunks: Iterator[bytes] | None = None
        self.lines = LineReader()

    def open(self, response: httpx.Response) -> None:
        """Follow ``response`` (its body already read when it is an error)."""
        self.close()
        self.response, self.lines = response, LineReader()
        if response.status_code < 400:
            self.chunks = response.iter_bytes()

    def read_line(self, deadline: float | None) -> str | None:
        """The next line (None at the stream's end); ``httpx.TimeoutException`` once ``deadline`` has
        passed, checked between chunks (each socket read also ends by it: ``deadlines.install``)."""
        while (line := self.lines.pop()) is None and not self.lines.ended:
            deadlines.check(deadline)
            chunk = next(self.chunks, None) if self.chunks is not None else None
            if chunk is None:
                self.lines.end()
            else:
                feed_checked(self.lines, chunk, self.response)
        return line

    def close(self) -> None:
        if self.response is not None:
            self.response.close()
        self.response, self.chunks = None, None


class Client(ClientBase):
    """The nemf service over HTTP, synchronously (settings: ``ClientBase``). Jobs are ``Job``s or their
    ids; task options are keyword arguments (``iterations=50``, ``fps=60``, ``foot_lock=True``...), as
    the service's endpoints name them. Timeouts are total (see ``deadlines``): no thread is started."""

    _http_class = httpx.Client

    def _setup_http(self) -> None:
        deadlines.install(self._http)  # its sockets end each read, write, connect by the deadline

    def _run(self, op: ops.Op[T]) -> T:
        """Run an operation: its steps with httpx and ``time.sleep``, a transport error thrown into it."""
        stream, value, error = _Stream(), None, None
        try:
            while True:
                try:
                    step = op.send(value) if error is None else op.throw(error)
                except StopIteration as stop:
                    return stop.value
                value, error = None, None
                try:
                    value = self._step(step, stream)
                except httpx.TransportError as exc:
                    error = ops.connection_failed(exc, step)
        finally:
            stream.close()
            op.close()

    def _step(self, step: ops.Step, stream: _Stream):
        """Do one step, its socket I/O ending by the step's deadline (``ops.deadline_of``)."""
        if isinstance(step, ops.Sleep):
            return time.sleep(step.seconds)
        if isinstance(step, ops.Close):
            return stream.close()
        deadline = ops.deadline_of(step, self.timeout_s)
        with deadlines.bounded(deadline):
            if isinstance(step, ops.ReadLine):
                return stream.read_line(deadline)
            response = self._send(step.call, deadline, whole=isinstance(step, ops.Send))
            if isinstance(step, ops.Open):
                stream.open(response)
            return response

    def _send(self, call: Call, deadline: float | None, whole: bool) -> httpx.Response:
        """Send ``call`` by ``deadline``; the response with its body read (``whole``, or an error)."""
        request = deadlines.bound_request(self._build(call), deadline)
        response = self._http.send(request, stream=True)
        if whole or response.status_code >= 400:
            deadlines.read_within(response, deadline)
        return response

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- jobs ----------------------------------------------------------------------------------------

    def submit(
        self, task: str, *, options: dict | None = None, idempotency_key: str | None = None, **fields: Any
    ) -> Job:
        """Queue a task (``reconstruct``, ``inbetween``, ``sample``, ``interpolate``, ``compose``,
        ``fit``): its inputs by field name (``keyframes=``, ``motion=``, ``a=``/``b=``, ``local=``/
        ``global_=``; each a path, the text or bytes of a BVH or JSON file, or a dict), the rest options.
        Retries send the same ``Idempotency-Key`` (a fresh uuid4 unless given)."""
        return self._run(self._submit_op(task, options, idempotency_key, fields))

    def get(self, job: Job | str) -> Job:
        """The job as the service shows it now."""
        return self._run(ops.get_job(job, self.retry))

    def jobs(self, limit: int = 50) -> list[Job]:
        """The most recent jobs, newest first."""
        return self._run(ops.list_jobs(limit, self.retry))

    def wait(self, job: Job | str, progress: ProgressArg = True, timeout: float | None = None) -> Job:
        """Follow a job to its end (its event stream; polling if that drops); ``progress``: True for a
        tqdm bar, a function called with each ``ProgressEvent``, or False. The succeeded job; else
        ``JobFailed``, ``JobCancelled``, or ``WaitTimeout`` after ``timeout`` seconds."""
        return self._run(self._wait_op(job, progress, timeout))

    def cancel(self, job: Job | str) -> Job:
        """Cancel a job (a running one stops within a few iterations: ``cancel_requested`` until then)."""
        return self._run(ops.cancel(job, self.retry))

    def result(self, job: Job | str, format: ResultFormat = "json", index: int | None = None) -> Result:
        """A succeeded job's result: ``json`` a dict, ``bvh`` the text (cm), ``glb`` bytes (metres, Y up);
        ``index`` picks one of several motions (needed for BVH and glTF of those)."""
        return self._run(ops.result(job, format, index, self.retry))

    def download(
        self, job: Job | str, path: str | Path, format: str | None = None, index: int | None = None
    ) -> Path:
        """Write a job's result to ``path``, its format by the suffix (.json, .bvh, .glb) unless given."""
        return self._run(self._download_op(job, path, format, index))

    def model(self) -> dict:
        """The model's metadata: skeleton, fps, clip length, configuration, provenance, license."""
        return self._run(ops.get_json("/v1/model", self.retry))

    # --- tasks: submit, wait, result -----------------------------------------------------------------

    def reconstruct(
        self,
        motion: Input,
        *,
        progress: ProgressArg = True,
        format: ResultFormat = "json",
        index: int | None = None,
        timeout: float | None = None,
        **options: Any,
    ) -> Result:
        """Re-express a motion (BVH or JSON) through the prior; options ``iterations``, ``fps``, ``units``
        (of a BVH file), ``rig``, ``out_units``, ``out_up_axis``, ``rotation_format``."""
        return self._run(
            self._run_op("reconstruct", {"motion": motion}, options, progress, format, index, timeout)
        )

    def inbetween(
        self,
        keyframes: Input,
        *,
        progress: ProgressArg = True,
        format: ResultFormat = "json",
        index: int | None = None,
        timeout: float | None = None,
        **options: Any,
    ) -> Result:
        """Fill the frames between keyframes (keyframe JSON); options ``iterations``, ``start``, ``method``,
        ``contact_weight``, ``foot_lock``, and the output options."""
        return self._run(
            self._run_op("inbetween", {"keyframes": keyframes}, options, progress, format, index, timeout)
        )

    def sample(
        self,
        *,
        progress: ProgressArg = True,
        format: ResultFormat = "json",
        index: int | None = None,
        timeout: float | None = None,
        **options: Any,
    ) -> Result:
        """``count`` motions from the prior; options ``count``, ``seed``, ``fps``, ``skeleton`` (a motion
        input of the target rig)."""
        return self._run(self._run_op("sample", {}, options, progress, format, index, timeout))

    def interpolate(
        self,
        a: Input,
        b: Input,
        *,
        progress: ProgressArg = True,
        format: ResultFormat = "json",
        index: int | None = None,
        timeout: float | None = None,
        **options: Any,
    ) -> Result:
        """``steps`` motions from ``a`` to ``b`` along the latent line; options ``steps``,
        ``iterations``, ``fps``."""
        return self._run(
            self._run_op("interpolate", {"a": a, "b": b}, options, progress, format, index, timeout)
        )

    def compose(
        self,
        local: Input,
        global_: Input,
        *,
        progress: ProgressArg = True,
        format: ResultFormat = "json",
        index: int | None = None,
        timeout: float | None = None,
        **options: Any,
    ) -> Result:
        """The body motion of ``local`` with the root orientation of ``global_``."""
        return self._run(
            self._run_op(
                "compose", {"local": local, "global": global_}, options, progress, format, index, timeout
            )
        )

    def fit(
        self,
        motion: Input,
        *,
        progress: ProgressArg = True,
        format: ResultFormat = "json",
        index: int | None = None,
        timeout: float | None = None,
        **options: Any,
    ) -> Result:
        """Fit a single-motion NeMF to a motion of any skeleton; options ``iterations``, ``fps``, ``units``."""
        return self._run(self._run_op("fit", {"motion": motion}, options, progress, format, index, timeout))
