"""The asyncio client against the real server: every task at once (the queue of one job makes most of
them retry 429 until there is room), progress, downloads, cancellation and errors."""

from __future__ import annotations

import asyncio
import json

import pytest

from nemf_client import AsyncClient, JobCancelled, NotFound, ValidationError
from nemf_core.io import bvh
from tests.client.conftest import API_KEY, FAST_RETRY, bvh_text, fit_doc, keyframe_doc
from tests.service.conftest import motion_doc


def _client(server) -> AsyncClient:
    return AsyncClient(server.url, api_key=API_KEY, retry=FAST_RETRY)


def test_every_task_at_once(server, tmp_path):
    keys = tmp_path / "keys.json"
    keys.write_text(json.dumps(keyframe_doc(30)))

    async def main():
        async with _client(server) as c:
            return await asyncio.gather(
                c.inbetween(keys, iterations=5, progress=False),
                c.reconstruct(bvh_text(24), iterations=3, progress=False, format="bvh"),
                c.sample(count=2, seed=4, progress=False),
                c.interpolate(motion_doc(20, 1), motion_doc(20, 2), steps=3, iterations=1, progress=False),
                c.compose(motion_doc(20, 1), bvh_text(20, 2), progress=False, format="glb"),
                c.fit(fit_doc(20), iterations=3, progress=False),
            )

    filled, rebuilt, samples, blend, mixed, fitted = asyncio.run(main())
    assert len(filled["motion"]["rotations"]) == 30
    assert bvh.loads(rebuilt, units="cm").num_frames == 24
    assert len(samples["motions"]) == 2 and len(blend["motions"]) == 3
    assert mixed[:4] == b"glTF" and len(fitted["motion"]["rotations"]) == 20


def test_wait_reports_progress_and_download_writes_the_suffix_format(server, tmp_path):
    seen = []

    async def main():
        async with _client(server) as c:
            job = await c.submit("inbetween", keyframes=keyframe_doc(30), iterations=10)
            await c.wait(job, progress=seen.append)
            return await c.download(job, tmp_path / "filled.bvh"), await c.download(job, tmp_path / "f.glb")

    as_bvh, as_glb = asyncio.run(main())
    assert seen[-1].iteration == 10 and seen[-1].status == "succeeded"
    assert bvh.loads(as_bvh.read_text(), units="cm").num_frames == 30
    assert as_glb.read_bytes()[:4] == b"glTF"


def test_a_running_job_is_cancelled(server):
    async def main():
        async with _client(server) as c:
            job = await c.submit("reconstruct", motion=motion_doc(40), iterations=2000)
            running = asyncio.Event()
            waiting = asyncio.create_task(c.wait(job, progress=lambda e: e.iteration and running.set()))
            await asyncio.wait_for(running.wait(), 30)
            await c.cancel(job)
            with pytest.raises(JobCancelled) as info:
                await waiting
            return info.value.job

    job = asyncio.run(main())
    assert job.status == "cancelled" and job.progress.iteration < 2000


def test_errors_are_typed_as_in_the_sync_client(server):
    async def main():
        async with _client(server) as c:
            with pytest.raises(NotFound):
                await c.get("no-such-job")
            with pytest.raises(ValidationError) as info:
                await c.submit("sample", count=99)
            return info.value

    assert asyncio.run(main()).fields == ["count"]
