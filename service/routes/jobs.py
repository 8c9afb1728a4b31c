"""Job resources: status, list, input, progress events (SSE), result (JSON, BVH or glTF) and cancellation."""

from __future__ import annotations

import asyncio
import json
import time
from typing import Annotated, Literal

from fastapi import APIRouter, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse, PlainTextResponse, Response, StreamingResponse

from nemf_core.io import bvh, gltf, json_motion
from service.jobs.status import FINAL, JobStatus
from service.jobs.store import Job, StoreUnavailableError
from service.problems import Problem, error_responses, invalid
from service.schemas import JobList, JobOut
from service.state import StateDep

router = APIRouter(tags=["jobs"])
GLB_MEDIA_TYPE = "model/gltf-binary"  # IANA's type for .glb


def _unknown(job_id: str) -> Problem:
    return Problem(
        404, "Unknown job", f"no job {job_id!r} (unknown, or its result expired)", slug="unknown-job"
    )


def _job(state, job_id: str) -> Job:
    job = state.store.get(job_id)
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
    spec = _job(state, job_id).spec
    return {"kind": spec.get("kind"), "inputs": spec.get("inputs", {}), "options": spec.get("options", {})}


EVENTS_POLL_S = 0.25  # how often the stream reads the job from the store
HEARTBEAT_S = 15.0  # a comment line this often keeps proxies from closing a quiet stream


def sse(event: str, data: dict) -> str:
    """One server-sent event."""
    return f"event: {event}\ndata: {json.dumps(data, separators=(',', ':'))}\n\n"


def _progress_data(job: Job) -> dict:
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
                job = await run_in_threadpool(state.store.get, job_id)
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
        200: {"content": {"text/plain": {}, GLB_MEDIA_TYPE: {}}},
        **error_responses(401, 404, 409, 422, 503),
    },
)
def get_result(
    job_id: str,
    state: StateDep,
    format: Literal["json", "bvh", "glb"] = "json",
    index: Annotated[
        int | None, Query(ge=0, description="which motion, for jobs with several (BVH, glTF)")
    ] = None,
):
    """``{"motion": doc}`` or ``{"motions": [doc, ...]}``; ``format=bvh`` gives one motion as BVH text in
    centimetres, ``format=glb`` one as binary glTF (metres, Y up, a skinned rig with one animation);
    ``index`` picks one of several."""
    job = _job(state, job_id)
    if job.status != JobStatus.SUCCEEDED:
        why = f": {job.error.get('detail')}" if job.error else ""
        raise Problem(
            409, "Result not available", f"job {job_id} is {job.status}{why}", slug="result-not-ready"
        )
    if format == "json":
        return JSONResponse(job.result)
    docs = job.result["motions"] if "motions" in job.result else [job.result["motion"]]
    if index is None and len(docs) > 1:
        raise invalid("index", f"this job has {len(docs)} motions; pick one with index=0..{len(docs) - 1}")
    i = index or 0
    if i >= len(docs):
        raise invalid("index", f"this job has {len(docs)} motion(s)")
    motion = json_motion.from_dict(docs[i])
    if format == "glb":
        return Response(gltf.to_glb(motion), media_type=GLB_MEDIA_TYPE)
    return PlainTextResponse(bvh.dumps(motion.to_units("cm")), media_type="text/plain")
