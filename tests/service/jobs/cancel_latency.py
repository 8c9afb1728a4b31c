"""How long a running job takes to show ``cancelled`` after its DELETE, through a real ``nemf serve``
(issue 27, item 7): a measurement to run by hand, before and after a change, not a test.

    python -m tests.service.jobs.cancel_latency [--frames 17034] [--fps 1000] [--when first|last]
        [--extra-joints N]

It starts ``nemf serve`` on the bundled model (one worker of one thread, ``tests.serve_process``, with
``NEMF_MAX_INBETWEEN_FRAMES`` raised to fit the frames and ``NEMF_MAX_RESULT_VALUES`` out of the way),
submits an in-betweening of ``--frames`` frames at ``--fps`` with three full-pose keys, and sends DELETE
once the job reports its first optimization iteration (``--when first``) or its last (``--when last``:
the optimization is over, the rendering begins). It prints the seconds from the DELETE's answer to the
first status read that shows the job finished, and the status it finished with. ``--extra-joints N`` puts the keys on a user rig: the model's
skeleton with N more leaf joints under its head (a rig the job retargets its result to, joint by joint).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import httpx

from tests.serve_process import ServeProcess

ROOT = Path(__file__).resolve().parents[3]
CHECKPOINT = ROOT / "nemf_core" / "checkpoints" / "default.safetensors"
POLL_S = 0.02
FINAL = ("succeeded", "failed", "cancelled")


def user_rig(skeleton: dict, extra: int) -> dict:
    """A skeleton block: the model's (``GET /v1/model``'s ``skeleton``) with ``extra`` leaves under Head."""
    head = skeleton["joints"].index("Head")
    return {
        **skeleton,
        "joints": skeleton["joints"] + [f"Extra{i}" for i in range(extra)],
        "parents": skeleton["parents"] + [head] * extra,
        "offsets": skeleton["offsets"] + [[0.0, 0.01, 0.0]] * extra,
        "euler_orders": skeleton["euler_orders"] + ["ZXY"] * extra,
    }


def keyframe_document(skeleton: dict, frames: int, fps: float, extra: int = 0) -> dict:
    """Keys at the first, middle and last frame: the rest pose walking forward at 1.2 m/s, on the model's
    skeleton or (``extra`` > 0) on :func:`user_rig`."""
    rig = user_rig(skeleton, extra) if extra else None
    joints = (rig or skeleton)["joints"]
    rest = [[1.0, 0.0, 0.0, 0.0]] * len(joints)
    keys = [0, frames // 2, frames - 1]
    keyframes = [{"frame": f, "root_position": [0.0, 0.9, 1.2 * f / fps], "rotations": rest} for f in keys]
    doc = {"fps": fps, "length": frames, "joints": joints, "units": "m", "keyframes": keyframes}
    return doc if rig is None else {**doc, "units": rig["units"], "skeleton": rig}


def wait_for(client: httpx.Client, job_id: str, done, timeout: float = 600.0) -> dict:
    """Poll the job every ``POLL_S`` until ``done(body)``; returns that body."""
    deadline = time.monotonic() + timeout
    while not done(body := client.get(f"/v1/jobs/{job_id}").json()):
        if time.monotonic() > deadline:
            raise TimeoutError(f"job {job_id} still {body['status']} after {timeout} s")
        time.sleep(POLL_S)
    return body


def reached(when: str):
    """The status test that says it is time to send DELETE."""

    def done(body: dict) -> bool:
        if body["status"] in FINAL:
            raise RuntimeError(f"the job ended before its DELETE: {body['status']} {body.get('error')}")
        p = body["progress"]
        return p is not None and (when == "first" or p["iteration"] == p["total"])

    return done


def measure(url: str, frames: int, fps: float, iterations: int | None, when: str, extra: int = 0) -> dict:
    """Submit one in-betweening, DELETE it at ``when``, and time its end."""
    with httpx.Client(base_url=url, timeout=120, trust_env=False) as client:
        skeleton = client.get("/v1/model").json()["skeleton"]
        body = {"keyframes": keyframe_document(skeleton, frames, fps, extra)}
        if iterations is not None:
            body["iterations"] = iterations
        submitted = time.monotonic()
        answer = client.post("/v1/inbetween", json=body)
        answer.raise_for_status()
        job_id = answer.json()["id"]
        progress = wait_for(client, job_id, reached(when))["progress"]
        at = time.monotonic()
        client.delete(f"/v1/jobs/{job_id}").raise_for_status()
        deleted = time.monotonic()
        final = wait_for(client, job_id, lambda b: b["status"] in FINAL)
        ended = time.monotonic()
    return {
        "status": final["status"],
        "progress_at_delete": progress,
        "delete_after_submit_s": round(at - submitted, 2),
        "cancel_latency_s": round(ended - deleted, 2),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=17034)
    parser.add_argument("--fps", type=float, default=1000.0)
    parser.add_argument("--iterations", type=int, default=None)
    parser.add_argument("--when", choices=("first", "last"), default="first")
    parser.add_argument("--extra-joints", type=int, default=0)
    parser.add_argument("--repeat", type=int, default=1)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        env = {
            "NEMF_MAX_INBETWEEN_FRAMES": str(max(512, round(args.frames * 30 / args.fps) + 2)),
            "NEMF_MAX_RESULT_VALUES": str(10**9),  # the user rig's result may pass the default limit
        }
        server = ServeProcess(CHECKPOINT, Path(tmp), env)
        try:
            server.wait_ready()
            for _ in range(args.repeat):
                figures = measure(
                    server.url, args.frames, args.fps, args.iterations, args.when, args.extra_joints
                )
                print(figures, flush=True)
        finally:
            server.close()


if __name__ == "__main__":
    main()
