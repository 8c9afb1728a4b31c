"""Task submission: ``POST /v1/{reconstruct,inbetween,sample,interpolate,compose,fit}``.

Each route reads its request in any of its forms (``service.request_forms``: a wrapped JSON body, a raw
keyframe or motion document, or a BVH file; every option in the query string or the JSON body), decodes
the inputs with the core's readers and applies the server's limits, then queues a job: ``202 Accepted``
with ``Location: /v1/jobs/{id}``. An ``Idempotency-Key`` header makes a retry return the same job.
"""

from __future__ import annotations

import hashlib
import inspect
import json
from typing import Annotated

from fastapi import APIRouter, Header, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse

from nemf_core.errors import MotionFormatError, TaskInputError
from nemf_core.io.json_motion import frame_rate
from nemf_core.io.keyframes import Keyframes, document_length
from nemf_core.motion.motion import Motion
from nemf_core.motion.ops import resampled_frames
from nemf_core.motion.skeleton import Skeleton
from nemf_core.rig import bind, resolve_rig
from nemf_core.tasks.fit import FitConfig
from nemf_core.tasks.keyframe_rate import model_length
from service import schemas
from service.jobs.spec import decode_inputs, job_spec
from service.limits import check_result_size
from service.problems import Problem, error_responses, field_error, invalid
from service.request_forms import TaskForm, openapi, read_task
from service.schemas import JobOut
from service.state import LoadedDep, ServiceState

router = APIRouter(tags=["tasks"])
IdempotencyKey = Annotated[
    schemas.IdempotencyKeyText | None,
    Header(description="same key + same body: the same job; 1 to 200 visible ASCII characters"),
]
ACCEPTED = {
    202: {"description": "job queued; its URL is in Location"},
    **error_responses(401, 409, 413, 415, 422, 429, 503),
}
FORMS = {
    form.kind: form
    for form in (
        TaskForm(
            "reconstruct", schemas.ReconstructRequest, ("motion",), raw="motion", bvh=schemas.ReconstructQuery
        ),
        TaskForm("inbetween", schemas.InbetweenRequest, ("keyframes",), raw="keyframes"),
        TaskForm("sample", schemas.SampleRequest),
        TaskForm("interpolate", schemas.InterpolateRequest, ("a", "b"), bvh_fields=("a", "b")),
        TaskForm("compose", schemas.ComposeRequest, ("local", "global_"), bvh_fields=("local", "global")),
        TaskForm("fit", schemas.FitRequest, ("motion",), raw="motion", bvh=schemas.FitQuery),
    )
}
OPTIONS_TEXT = (
    "\n\nEvery option may be given in the query string or in a wrapped JSON body; given in both, the values "
    "must be the same (else 422 naming it); an unknown or repeated query parameter is 422. JSON goes as "
    "`application/json` (a BVH file, where one is taken, as `text/plain`); other content types are 415."
)


def _check_limits(state: ServiceState, spec: dict) -> None:
    """Decode the inputs (422 on any error) and apply the server's limits to them and the options. A
    keyframe document's length is held to the limit before its keyframes are decoded; a rig is bound as
    the job will bind it (``_check_rig``); the result's size is held to ``max_result_values``
    (``service.limits.check_result_size``)."""
    s = state.settings
    if spec["kind"] == "inbetween":
        _check_keyframe_length(state, spec["inputs"].get("keyframes"))
    decoded = decode_inputs(spec, state.skeleton, None, s.max_keyframes)
    fps = float(state.metadata["fps"])
    limit = s.max_reconstruct_frames if spec["kind"] == "reconstruct" else s.max_frames
    opts = spec["options"]
    rig = opts.get("rig", "auto")
    for name, value in decoded.items():
        if isinstance(value, Keyframes):
            frames = _inbetween_frames(state, value.length, value.fps)
            if not value.skeleton.same_rig(state.skeleton):
                _check_rig(state, value.skeleton, rig, "keyframes.skeleton.offsets")
            _check_method(state, opts.get("method", "auto"), value, frames)
        elif isinstance(value, Skeleton):  # a sampling job's target rig
            target = opts.get("skeleton")
            _check_rig(
                state, value, rig, "skeleton" if isinstance(target, str) else "skeleton.skeleton.offsets"
            )
        elif isinstance(value, Motion):
            frames = resampled_frames(value.num_frames, value.fps, fps)
            if frames > limit:
                raise invalid(name, f"{frames} frames at {fps:g} fps is more than the limit of {limit}")
            if spec["kind"] != "fit":
                bvh = spec["inputs"][name].get("format") == "bvh"
                _check_rig(state, value.skeleton, rig, name if bvh else f"{name}.skeleton.offsets")
    clip = int(state.metadata["clip_length"])  # the result's size (service.limits), before the job is made
    check_result_size(spec["kind"], decoded, opts, state.skeleton, fps, clip, s.max_result_values)
    if spec["kind"] == "fit" and "iterations" not in opts:
        opts["iterations"] = min(FitConfig().iterations_for(decoded["motion"].num_frames), s.max_iterations)
    if opts.get("iterations", 0) > s.max_iterations:
        raise invalid("iterations", f"{opts['iterations']} is more than the limit of {s.max_iterations}")


def _inbetween_frames(state: ServiceState, length: int, rate: float) -> int:
    """The frames at the model's rate that ``length`` keyframe frames at ``rate`` span; 422 naming
    ``keyframes.length`` when they are more than the server's limit."""
    fps, most = float(state.metadata["fps"]), state.settings.max_inbetween_frames
    frames = model_length(length, rate, fps)
    if frames > most:
        raise invalid(
            "keyframes.length",
            f"{length} frames at {rate:g} fps are {frames} at the model's {fps:g} fps, more than the limit "
            f"of {most}",
        )
    return frames


def _check_keyframe_length(state: ServiceState, document) -> None:
    """A keyframe document's ``length`` (at its ``fps``) against the server's limit, before anything of it
    is decoded; a length or rate that is not valid is left to the reader to name."""
    if not isinstance(document, dict):
        return
    try:
        length, rate = document_length(document), frame_rate(document.get("fps"))
    except MotionFormatError:
        return
    _inbetween_frames(state, length, rate)


def _check_rig(state: ServiceState, skeleton: Skeleton, rig, field: str) -> None:
    """Map and bind ``skeleton`` (a user's rig) onto the model's as the job will (``nemf_core.rig``:
    ``resolve_rig``, then ``bind``), so that a rig the job would refuse is a 422 here: RigMapError names
    the unmapped joints; a binding refused (the rig's legs without length at rest) names ``field``."""
    rig_map = resolve_rig(skeleton, state.skeleton, rig)  # RigMapError -> 422
    try:
        bind(skeleton, state.skeleton, rig_map)
    except TaskInputError as exc:
        raise Problem(
            422, "Unusable input", f"{field}: {exc}", [field_error(field, str(exc))], "unusable-input"
        ) from None


def _check_method(state: ServiceState, method: str, keyframes: Keyframes, frames: int) -> None:
    """422 for a transition method (``tasks.inbetween.METHODS``) that this model or these keyframes
    cannot take: a model without a transition model, keys at another rate or longer than a clip."""
    if method in ("auto", "nemf"):  # auto runs nemf where the transition methods cannot
        return
    if "transition" not in state.metadata.get("parts", []):
        raise invalid("method", f"{method!r} needs a model with a transition model; this one has none")
    fps, clip = float(state.metadata["fps"]), int(state.metadata["clip_length"])
    if keyframes.fps != fps or frames > clip:
        raise invalid(
            "method",
            f"{method!r} takes keyframes at the model's {fps:g} fps of at most {clip} frames; these are "
            f"{keyframes.length} at {keyframes.fps:g} fps (method 'nemf' takes any rate and length)",
        )


def _checked_hash(state: ServiceState, spec: dict) -> str:
    """``_check_limits`` on the spec, then its hash (for Idempotency-Key): CPU-bound, up to the body
    size."""
    _check_limits(state, spec)
    return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()


async def _submit(
    state: ServiceState, kind: str, inputs: dict, options: dict, key: str | None
) -> JSONResponse:
    spec = job_spec(kind, inputs, options)
    body_hash = await state.parsing.run(_checked_hash, state, spec)  # not in the default thread pool
    # off the event loop too: a spec of up to the body limit, and SQLite may wait for its write lock
    job, created = await state.parsing.run(
        state.store.create, kind, spec, state.settings.queue_limit, key, body_hash
    )
    if created and state.queue is not None:  # PostgreSQL: the Procrastinate job, right after the record
        await run_in_threadpool(state.queue.try_defer, job.id)
    return JSONResponse(
        JobOut.of(job).model_dump(mode="json"), status_code=202, headers={"Location": f"/v1/jobs/{job.id}"}
    )


async def _task(request: Request, state: ServiceState, kind: str, key: str | None) -> JSONResponse:
    inputs, options = await read_task(request, FORMS[kind], state.settings.max_body_bytes, state.parsing)
    return await _submit(state, kind, inputs, options, key)


def _route(kind: str):
    """Register an endpoint as ``POST /v1/{kind}`` queuing a job (202), its OpenAPI description its
    docstring and the options rule, its request forms documented from ``FORMS[kind]``."""

    def register(endpoint):
        return router.post(
            f"/{kind}",
            status_code=202,
            responses=ACCEPTED,
            response_model=JobOut,
            description=inspect.cleandoc(endpoint.__doc__) + OPTIONS_TEXT,
            openapi_extra=openapi(FORMS[kind]),
        )(endpoint)

    return register


@_route("reconstruct")
async def reconstruct(request: Request, state: LoadedDep, idempotency_key: IdempotencyKey = None):
    """Re-express a motion through the prior (denoise, resample to ``fps``). The body:
    ``{"motion": <JSON motion>, "iterations": 200, "fps": 60}``, a JSON motion file as it is, or a BVH file
    as ``text/plain`` (its lengths in ``?units=``, default cm); the options of the last two in the query
    (``?iterations=200&fps=60``)."""
    return await _task(request, state, "reconstruct", idempotency_key)


@_route("fit")
async def fit(request: Request, state: LoadedDep, idempotency_key: IdempotencyKey = None):
    """Fit a single-motion NeMF to a motion of any skeleton and render it at ``fps``. The body:
    ``{"motion": <JSON motion with its skeleton block>, "fps": 120}``, a JSON motion file as it is, or a BVH
    file as ``text/plain`` (its lengths in ``?units=``, default cm); the options of the last two in the
    query."""
    return await _task(request, state, "fit", idempotency_key)


@_route("inbetween")
async def inbetween(request: Request, state: LoadedDep, idempotency_key: IdempotencyKey = None):
    """Fill the frames between keyframes (docs/guide/formats.md#keyframe-json); the keyframes are kept
    exactly. The body: ``{"keyframes": <keyframe JSON>, "iterations": 200}``, or the keyframe file as it
    is (its ``keyframes`` a list) with ``?iterations=200`` in the query."""
    return await _task(request, state, "inbetween", idempotency_key)


@_route("sample")
async def sample(request: Request, state: LoadedDep, idempotency_key: IdempotencyKey = None):
    """``count`` new motions from the prior (seeded). The body: the options as JSON (``{}``: all in the
    query, or the defaults)."""
    return await _task(request, state, "sample", idempotency_key)


@_route("interpolate")
async def interpolate(request: Request, state: LoadedDep, idempotency_key: IdempotencyKey = None):
    """``steps`` motions along the latent line from motion ``a`` to motion ``b``: ``{"a": <motion>, "b":
    <motion>, "steps": 5}``, each motion a JSON motion or the text of a BVH file (centimetres)."""
    return await _task(request, state, "interpolate", idempotency_key)


@_route("compose")
async def compose(request: Request, state: LoadedDep, idempotency_key: IdempotencyKey = None):
    """The body motion of ``local`` with the root orientation of ``global``: ``{"local": <motion>,
    "global": <motion>}``, each a JSON motion or the text of a BVH file (centimetres)."""
    return await _task(request, state, "compose", idempotency_key)
