"""Job resources: status, list, input, progress events (SSE), result (JSON, BVH or glTF) and cancellation.

Status, list, cancel and event routes read a job's summary (``BaseJobStore.summary``: no spec, no result),
the input route its spec alone. The JSON result is sent as stored, in pieces, never decoded; BVH and glTF
downloads are built once per job and motion by ``service.jobs.exports`` (in helper processes of their own,
a few at once) and sent as stored afterwards.
"""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import Iterator
from typing import Annotated, Literal

from fastapi import APIRouter, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response, StreamingResponse

from service.jobs import exports
from service.jobs.status import FINAL, JobStatus
from service.jobs.store import JobSummary, StoredResult, StoreUnavailableError
from service.problems import Problem, error_responses, invalid
from service.schemas import JobList, JobOut
from service.state import StateDep

router = APIRouter(tags=["jobs"])
GLB_MEDIA_TYPE = "model/gltf-binary"  # IANA's type for .glb
MEDIA_TYPES = {"glb": GLB_MEDIA_TYPE, "bvh": "text/plain"}
RESULT_PIECE_BYTES = 1 << 20  # the JSON result is sent in pieces of this size
EXPORT_RETRY_AFTER_S = 30


def _unknown(job_id: str) -> Problem:
    return Problem(
        404, "Unknown job", f"no job {job_id!r} (unknown, or its result expired)", slug="unknown-job"
    )


def _job(state, job_id: str) -> JobSummary:
    """The job without its spec or result; 404 if unknown."""
    job = state.store.summary(job_id)
    if job is None:
        raise _unknown(job_id)
    return job


@router.get("/jobs", response_model=JobList, responses=error_responses(401, 503))
def list_jobs(state: StateDep, limit: Annotated[int, Query(ge=1, le=500)] = 50) -> JobList:
    """The most recent jobs, newest first."""
    return JobList(jobs=[JobOut.of(j) for j in state.store.recent(limit)])


@router.get("/jobs/{job_id}", response_model=JobOut, responses=error_responses(401, 404, 503))
def get_job(job_id: str, state: StateDep) -> JobOut:
    return JobOut.of(_job(state, job_id))


@router.get("/jobs/{job_id}/input", responses=error_responses(401, 404, 503))
def get_input(job_id: str, state: StateDep) -> dict:
    """What the job was given, as queued: ``{"kind", "inputs", "options"}``. Motion inputs are motion
    sources (``{"format": "json", "document": ...}`` or ``{"format": "bvh", "text": ..., "units": ...}``),
    an in-betweening's ``keyframes`` is its keyframe document (the viewer draws both over the result)."""
    spec = state.store.spec(job_id)
    if spec is None:
        raise _unknown(job_id)
    return {"kind": spec.get("kind"), "inputs": spec.get("inputs", {}), "options": spec.get("options", {})}


EVENTS_POLL_S = 0.25  # how often the stream reads the job from the store
HEARTBEAT_S = 15.0  # a comment line this often keeps proxies from closing a quiet stream


def sse(event: str, data: dict) -> str:
    """One server-sent event."""
    return f"event: {event}\ndata: {json.dumps(data, separators=(',', ':'))}\n\n"


def _progress_data(job: JobSummary) -> dict:
    return {"status": job.status, "iteration": job.iteration, "total": job.total, "loss": job.loss}


@router.get(
    "/jobs/{job_id}/events",
    response_class=StreamingResponse,
    responses={
        200: {
            "content": {"text/event-stream": {}},
            "description": "`event: progress` (data: status, iteration, total, loss) on each "
            "change, then one `event: end` whose data is the job; then it closes",
        },
        **error_responses(401, 404),
    },
)
async def job_events(job_id: str, state: StateDep, request: Request) -> StreamingResponse:
    """Progress of a job as server-sent events until it ends: an ``event: progress`` each time its status
    or progress changes, then ``event: end`` with the job body (as ``GET /v1/jobs/{id}``)."""
    job = await run_in_threadpool(_job, state, job_id)

    async def stream():
        nonlocal job
        last, beat = None, time.monotonic()
        while True:
            data = _progress_data(job)
            if data != last:
                last, beat = data, time.monotonic()
                yield sse("progress", data)
            if job.status in FINAL:
                yield sse("end", JobOut.of(job).model_dump(mode="json"))
                return
            if time.monotonic() - beat >= HEARTBEAT_S:
                beat = time.monotonic()
                yield ": keep-alive\n\n"
            await asyncio.sleep(EVENTS_POLL_S)
            if await request.is_disconnected():
                return
            try:
                job = await run_in_threadpool(state.store.summary, job_id)
            except StoreUnavailableError:  # keep the stream open; the store may come back
                continue
            if job is None:  # purged while streaming
                return

    headers = {"Cache-Control": "no-cache", "X-Accel-Buffering": "no"}
    return StreamingResponse(stream(), media_type="text/event-stream", headers=headers)


@router.delete("/jobs/{job_id}", response_model=JobOut, responses=error_responses(401, 404, 503))
def cancel_job(job_id: str, state: StateDep) -> JobOut:
    """Cancel: a queued job is cancelled at once; a running one is flagged and its worker stops within a
    few iterations (``cancel_requested`` true until then). Finished jobs are unchanged."""
    job = state.store.request_cancel(job_id)
    if job is None:
        raise _unknown(job_id)
    if state.queue is not None and job.status == JobStatus.RUNNING:  # and through Procrastinate's abort
        state.queue.abort(job_id)
    return JobOut.of(job)


@router.get(
    "/jobs/{job_id}/result",
    responses={
        200: {"content": {"application/json": {}, "text/plain": {}, GLB_MEDIA_TYPE: {}}},
        **error_responses(401, 404, 409, 422, 503),
    },
)
async def get_result(
    job_id: str,
    state: StateDep,
    format: Literal["json", "bvh", "glb"] = "json",
    index: Annotated[
        int | None, Query(ge=0, description="which motion, for jobs with several (BVH, glTF)")
    ] = None,
):
    """``{"motion": doc}`` or ``{"motions": [doc, ...]}``; ``format=bvh`` gives one motion as BVH text in
    centimetres, ``format=glb`` one as binary glTF (metres, Y up, a skinned rig with one animation);
    ``index`` picks one of several. The JSON is sent as stored; a BVH or glTF is built on its first
    download (a few at once: others wait their turn) and sent as stored from then on."""
    job = await run_in_threadpool(_job, state, job_id)
    if job.status != JobStatus.SUCCEEDED:
        why = f": {job.error.get('detail')}" if job.error else ""
        raise Problem(
            409, "Result not available", f"job {job_id} is {job.status}{why}", slug="result-not-ready"
        )
    if format == "json":
        stored = await run_in_threadpool(state.store.open_result, job_id)
        if stored is None:  # purged since
            raise _unknown(job_id)
        headers = {"Content-Length": str(stored.size)}
        return StreamingResponse(_pieces(stored), media_type="application/json", headers=headers)
    return Response(await _download(state, job, format, index), media_type=MEDIA_TYPES[format])


def _pieces(stored: StoredResult) -> Iterator[bytes]:
    """The stored text in pieces of ``RESULT_PIECE_BYTES``; closes ``stored`` at the end."""
    with stored:
        while piece := stored.read(RESULT_PIECE_BYTES):
            yield piece


async def _download(state, job: JobSummary, fmt: str, index: int | None) -> bytes:
    """Download ``fmt`` of motion ``index`` of a succeeded job: as stored, or built now (and stored) by
    ``exports.EXPORTS``, waited for without a thread of the request pool. 422 naming ``index`` for a
    motion the result does not hold, 404 for a job purged meanwhile, 503 for a build that failed."""
    if job.motions is not None:
        try:
            index = exports.pick(index, job.motions)
        except exports.ExportRefused as exc:
            raise invalid(exc.field, exc.detail) from None
        data = await run_in_threadpool(state.store.export, job.id, exports.export_name(fmt, index))
        if data is not None:
            return data
    try:
        name = await asyncio.wrap_future(exports.EXPORTS.build(state.settings.database, job.id, fmt, index))
    except exports.ExportGone:
        raise _unknown(job.id) from None
    except exports.ExportRefused as exc:
        raise invalid(exc.field, exc.detail) from None
    except exports.ExportFailed as exc:
        retry = {"Retry-After": str(EXPORT_RETRY_AFTER_S)}
        raise Problem(503, "Download unavailable", str(exc), slug="export-failed", headers=retry) from None
    data = await run_in_threadpool(state.store.export, job.id, name)
    if data is None:  # purged since
        raise _unknown(job.id)
    return data
