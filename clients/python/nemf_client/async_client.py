"""``AsyncClient``: the asyncio client (httpx's async API; the same operations as ``Client``,
``nemf_client.ops``, each method awaited).

    async with AsyncClient("http://127.0.0.1:8000") as nemf:
        job = await nemf.submit("inbetween", keyframes="examples/keyframes_walk.json", iterations=50)
        await nemf.wait(job)
        await nemf.download(job, "filled.glb")
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any, TypeVar

import httpx

from nemf_client import deadlines, ops
from nemf_client.base import ClientBase
from nemf_client.endpoints import Result, ResultFormat
from nemf_client.events import LineReader, feed_checked
from nemf_client.files import Input
from nemf_client.models import Job
from nemf_client.progress import ProgressArg

T = TypeVar("T")


def _loop_time(deadline: float | None) -> float | None:
    """A ``time.monotonic()`` deadline on the running loop's clock (None: none)."""
    if deadline is None:
        return None
    return asyncio.get_running_loop().time() + (deadline - time.monotonic())


class _Stream:
    """The event stream an operation has open (at most one), read in chunks split into lines."""

    def __init__(self) -> None:
        self.response: httpx.Response | None = None
        self.chunks: AsyncIterator[bytes] | None = None
        self.lines = LineReader()

    async def open(self, response: httpx.Response) -> None:
        """Follow ``response``, the body of an error read."""
        await self.close()
        self.response, self.lines = response, LineReader()
        if response.status_code >= 400:
            await response.aread()
        else:
            self.chunks = response.aiter_bytes()

    async def read_line(self) -> str | None:
        """The next line (None at the stream's end)."""
        while (line := self.lines.pop()) is None and not self.lines.ended:
            chunk = await anext(self.chunks, None) if self.chunks is not None else None
            if chunk is None:
                self.lines.end()
            else:
                feed_checked(self.lines, chunk, self.response)
        return line

    async def close(self) -> None:
        if self.response is not None:
            await self.response.aclose()
        self.response, self.chunks = None, None


class AsyncClient(ClientBase):
    """The nemf service over HTTP, with asyncio (settings: ``ClientBase``); the methods of ``Client``,
    each a coroutine. A ``progress`` function is called (not awaited) with each ``ProgressEvent``.
    Timeouts are total: each step runs under ``asyncio.timeout_at`` its deadline."""

    _http_class = httpx.AsyncClient

    async def _run(self, op: ops.Op[T]) -> T:
        """Run an operation: its steps with httpx and ``asyncio.sleep``, a transport error thrown in."""
        stream, value, error = _Stream(), None, None
        try:
            while True:
                try:
                    step = op.send(value) if error is None else op.throw(error)
                except StopIteration as stop:
                    return stop.value
                value, error = None, None
                try:
                    value = await self._step(step, stream)
                except httpx.TransportError as exc:
                    error = ops.connection_failed(exc, step)
        finally:
            await stream.close()
            op.close()

    async def _step(self, step: ops.Step, stream: _Stream):
        """Do one step, cancelled at its deadline (``ops.deadline_of``): an ``httpx.TimeoutException``."""
        if isinstance(step, ops.Sleep):
            return await asyncio.sleep(step.seconds)
        if isinstance(step, ops.Close):
            return await stream.close()
        deadline = ops.deadline_of(step, self.timeout_s)
        try:
            async with asyncio.timeout_at(_loop_time(deadline)):
                return await self._io(step, stream)
        except TimeoutError as exc:  # asyncio's, at the deadline (httpx's own are TransportErrors)
            raise httpx.TimeoutException(deadlines.PASSED) from exc

    async def _io(self, step: ops.Send | ops.Open | ops.ReadLine, stream: _Stream):
        if isinstance(step, ops.Send):
            return await self._http.send(self._build(step.call))
        if isinstance(step, ops.Open):
            await stream.open(await self._http.send(self._build(step.call), stream=True))
            return stream.response
        return await stream.read_line()

    async def aclose(self) -> None:
        await self._http.aclose()

    async def __aenter__(self) -> AsyncClient:
        return self

    async def __aexit__(self, *exc) -> None:
        await self.aclose()

    # --- jobs ----------------------------------------------------------------------------------------

    async def submit(
        self, task: str, *, options: dict | None = None, idempotency_key: str | None = None, **fields: Any
    ) -> Job:
        """Queue a task (``reconstruct``, ``inbetween``, ``sample``, ``interpolate``, ``compose``,
        ``fit``): its inputs by field name (``keyframes=``, ``motion=``, ``a=``/``b=``, ``local=``/
        ``global_=``; each a path, the text or bytes of a BVH or JSON file, or a dict), the rest options.
        Retries send the same ``Idempotency-Key`` (a fresh uuid4 unless given)."""
        return await self._run(self._submit_op(task, options, idempotency_key, fields))

    async def get(self, job: Job | str) -> Job:
        """The job as the service shows it now."""
        return await self._run(ops.get_job(job, self.retry))

    async def jobs(self, limit: int = 50) -> list[Job]:
        """The most recent jobs, newest first."""
        return await self._run(ops.list_jobs(limit, self.retry))

    async def wait(self, job: Job | str, progress: ProgressArg = True, timeout: float | None = None) -> Job:
        """Follow a job to its end (its event stream; polling if that drops); ``progress``: True for a
        tqdm bar, a function called with each ``ProgressEvent``, or False. The succeeded job; else
        ``JobFailed``, ``JobCancelled``, or ``WaitTimeout`` after ``timeout`` seconds."""
        return await self._run(self._wait_op(job, progress, timeout))

    async def cancel(self, job: Job | str) -> Job:
        """Cancel a job (a running one stops within a few iterations: ``cancel_requested`` until then)."""
        return await self._run(ops.cancel(job, self.retry))

    async def result(self, job: Job | str, format: ResultFormat = "json", index: int | None = None) -> Result:
        """A succeeded job's result: ``json`` a dict, ``bvh`` the text (cm), ``glb`` bytes (metres, Y up);
        ``index`` picks one of several motions (needed for BVH and glTF of those)."""
        return await self._run(ops.result(job, format, index, self.retry))

    async def download(
        self, job: Job | str, path: str | Path, format: str | None = None, index: int | None = None
    ) -> Path:
        """Write a job's result to ``path``, its format by the suffix (.json, .bvh, .glb) unless given."""
        return await self._run(self._download_op(job, path, format, index))

    async def model(self) -> dict:
        """The model's metadata: skeleton, fps, clip length, configuration, provenance, license."""
        return await self._run(ops.get_json("/v1/model", self.retry))

    # --- tasks: submit, wait, result -----------------------------------------------------------------

    async def reconstruct(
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
        return await self._run(
            self._run_op("reconstruct", {"motion": motion}, options, progress, format, index, timeout)
        )

    async def inbetween(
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
        return await self._run(
            self._run_op("inbetween", {"keyframes": keyframes}, options, progress, format, index, timeout)
        )

    async def sample(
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
        return await self._run(self._run_op("sample", {}, options, progress, format, index, timeout))

    async def interpolate(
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
        return await self._run(
            self._run_op("interpolate", {"a": a, "b": b}, options, progress, format, index, timeout)
        )

    async def compose(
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
        return await self._run(
            self._run_op(
                "compose", {"local": local, "global": global_}, options, progress, format, index, timeout
            )
        )

    async def fit(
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
        return await self._run(
            self._run_op("fit", {"motion": motion}, options, progress, format, index, timeout)
        )
