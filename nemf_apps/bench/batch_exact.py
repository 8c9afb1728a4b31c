"""Whether a request's answer depends on what else the server does: rounds of in-betweenings posted
together to a running ``nemf serve``, each compared with the same request run alone.

The requests (:func:`request_pool`) are 41- and 31-frame in-betweenings of the bundled model's sampled
motions: whole-pose keys, partial keys by joint and root-only keys, half of them on the CMU-style rig
(retargeted, in centimetres) and half on the model's own. Each is first run alone (posted, then waited
for before the next is posted); then each round posts ``jobs`` of them at once, a different choice and
order each round, so that the server batches those of one length and rig options together (on any of
its workers) and runs the others beside them. A job's answer is its JSON result document (what a client
reads: every value to the document's 7 decimals; any rounding that differs in a batch grows to far
more than that over the iterations): it must equal its answer alone, byte for byte.
"""

from __future__ import annotations

import json
import random
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import httpx
import numpy as np

LENGTHS = (41, 31)


def _keyframe_document(
    motion, frames: list[int], partial: dict[int, list[str]], root_only: list[int]
) -> dict:
    """A keyframe document of ``motion`` (any rig, its own units, with its skeleton block) at ``frames``:
    whole poses, except the joints named in ``partial`` (frame -> joints) and no rotation at all at the
    ``root_only`` frames."""
    from nemf_core.io.keyframes import document_of

    doc = document_of(motion, frames)
    names = doc["joints"]
    for key in doc["keyframes"]:
        f = key["frame"]
        if f in partial:
            key["rotations"] = {n: key["rotations"][names.index(n)] for n in partial[f]}
        elif f in root_only:
            del key["rotations"]
    return doc


def request_pool(count: int, seed: int = 0, iterations: int | None = None) -> list[dict]:
    """``count`` in-betweening request bodies (``{"keyframes": doc}``, with ``iterations`` where given;
    None: the model's default) on the bundled model, of the module docstring's mix: lengths alternate
    between ``LENGTHS``, rigs (in pairs) between the model's and CMU's."""
    from nemf_core.model.checkpoint import load_checkpoint
    from nemf_core.rig.stock import stock_skeleton
    from nemf_core.tasks.rigs import binding
    from nemf_core.tasks.sample import sample_motions

    model = load_checkpoint()
    rng = random.Random(seed)
    motions = sample_motions(model, count, seed=seed)
    cmu = binding(model, stock_skeleton(model.skeleton, "cmu"))
    bodies = []
    for i, motion in enumerate(motions):
        length = LENGTHS[i % len(LENGTHS)]
        m = motion.frames(0, length)
        inner = sorted(rng.sample(range(2, length - 2), 2 + i % 3))
        frames = [0, 1, *inner, length - 1]
        names = list(model.skeleton.names)
        partial = {inner[0]: rng.sample(names, 6)}
        root_only = inner[1:2]
        if (i // len(LENGTHS)) % 2:
            m = cmu.from_model(m)
            partial = {inner[0]: rng.sample(list(m.skeleton.names), 6)}
        body = {"keyframes": _keyframe_document(m, frames, partial, root_only)}
        bodies.append(body if iterations is None else {**body, "iterations": iterations})
    return bodies


def _post(http: httpx.Client, body: dict) -> str:
    r = http.post("/v1/inbetween", json=body)
    r.raise_for_status()
    return r.json()["id"]


def _results(http: httpx.Client, ids: list[str], timeout_s: float) -> list[str]:
    """Each job's JSON result document, canonical (sorted keys), once all have succeeded."""
    deadline, done = time.monotonic() + timeout_s, {}
    while len(done) < len(ids):
        for job_id in ids:
            if job_id in done:
                continue
            job = http.get(f"/v1/jobs/{job_id}").json()
            if job["status"] in ("failed", "cancelled"):
                raise RuntimeError(f"job {job_id} {job['status']}: {job.get('error')}")
            if job["status"] == "succeeded":
                result = http.get(f"/v1/jobs/{job_id}/result").json()
                done[job_id] = json.dumps(result, sort_keys=True)
        if len(done) < len(ids):
            if time.monotonic() > deadline:
                raise TimeoutError(f"{len(ids) - len(done)} jobs unfinished after {timeout_s:g} s")
            time.sleep(0.05)
    return [done[i] for i in ids]


def _difference(a: str, b: str) -> tuple[float, float]:
    """(largest root distance (cm, in the document's units times 100 for metres), largest rotation
    component difference) between two result documents."""
    ma, mb = json.loads(a)["motion"], json.loads(b)["motion"]
    scale = 100.0 if ma.get("units") == "m" else 1.0
    pa, pb = np.asarray(ma["root_positions"]), np.asarray(mb["root_positions"])
    ra, rb = np.asarray(ma["rotations"]), np.asarray(mb["rotations"])
    return float(np.abs(pa - pb).max() * scale), float(np.abs(ra - rb).max())


@dataclass
class Round:
    """One round: the pool indices posted together (in that order) and, for each, whether its answer
    was its answer alone, and how far off the root (cm) and rotation components (quaternion units) were."""

    requests: list[int]
    equal: list[bool]
    root_cm: list[float] = field(default_factory=list)
    rotation: list[float] = field(default_factory=list)
    seconds: float = 0.0


def exactness_rounds(
    base_url: str,
    rounds: int = 20,
    jobs: int = 4,
    pool_size: int = 8,
    seed: int = 0,
    api_key: str | None = None,
    timeout_s: float = 600.0,
    log: Callable[[str], None] | None = None,
    iterations: int | None = None,
) -> tuple[list[Round], float]:
    """Run the module docstring's check against the server at ``base_url``: (the rounds, seconds per
    request alone). ``iterations``: each request's (None: the model's default)."""
    bodies = request_pool(pool_size, seed, iterations)
    headers = {"X-API-Key": api_key} if api_key else {}
    rng = random.Random(seed + 1)
    with httpx.Client(base_url=base_url, headers=headers, timeout=60.0) as http:
        t0 = time.perf_counter()
        alone = [_results(http, [_post(http, b)], timeout_s)[0] for b in bodies]
        alone_s = (time.perf_counter() - t0) / len(bodies)
        if log:
            log(f"{len(bodies)} requests alone: {alone_s:.2f} s each")
        out = []
        for k in range(rounds):
            chosen = rng.sample(range(len(bodies)), min(jobs, len(bodies)))
            t0 = time.perf_counter()
            ids = [_post(http, bodies[i]) for i in chosen]
            got = _results(http, ids, timeout_s)
            r = Round(chosen, [g == alone[i] for g, i in zip(got, chosen)], seconds=time.perf_counter() - t0)
            for g, i in zip(got, chosen):
                root, rot = _difference(g, alone[i])
                r.root_cm.append(root)
                r.rotation.append(rot)
            out.append(r)
            if log:
                log(
                    f"round {k + 1}: requests {chosen}: {sum(r.equal)}/{len(chosen)} equal to alone, "
                    f"largest root difference {max(r.root_cm):.2e} cm, {r.seconds:.1f} s"
                )
    return out, alone_s
