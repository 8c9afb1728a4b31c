"""Request and response schemas (pydantic). Requests carry motions as the core's JSON documents, which
the routes validate with the core's readers; responses describe jobs.

The bounds of every numeric option live here, one set for every endpoint, and hold wherever the option is
given (the wrapped JSON body, or the query string, whose options ``service.request_forms`` derives from
these fields): ``FPS_RANGE``, ``SEED_RANGE``, ``COUNT_RANGE``, ``STEPS_RANGE``, ``ITERATIONS_MIN`` (the
most iterations is the server's ``NEMF_MAX_ITERATIONS``, applied by ``service.routes.tasks``). A value
outside them is a 422 naming the option, never a job that fails (or succeeds unreadably) later.
"""

from __future__ import annotations

import re
from datetime import UTC, datetime
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, PlainValidator, WithJsonSchema

from nemf_core.io.formats import FPS_RANGE as MOTION_FPS_RANGE
from nemf_core.io.formats import MAX_RIG_MAP_ENTRIES
from nemf_core.io.json_motion import ROTATION_FORMATS
from nemf_core.motion.skeleton import UNIT_SCALE
from nemf_core.optimization.iterations import DEFAULT_ITERATIONS
from service.jobs.status import JobStatus
from service.jobs.store import Job

FPS_RANGE = (MOTION_FPS_RANGE[0], 240.0)
"""Output frame rates an option may ask for, inclusive: from the lowest rate a motion document may have
(so that every result reads back, as JSON or as BVH) to 240."""
SEED_RANGE = (0, 2**63 - 1)
"""Seeds of the prior's sampling: what a torch generator takes without aliasing (a negative seed is
mapped onto a positive one)."""
COUNT_RANGE = (1, 16)
"""Motions one sampling job draws."""
STEPS_RANGE = (2, 16)
"""Motions one interpolation gives, A and B included."""
ITERATIONS_MIN = 0
"""Fewest test-time optimization iterations (0: the encoder alone); a fit needs ``FIT_ITERATIONS_MIN``."""
FIT_ITERATIONS_MIN = 1
"""Fewest iterations of a single-motion fit: with none, its field is untrained noise."""

Fps = Field(
    None,
    ge=FPS_RANGE[0],
    le=FPS_RANGE[1],
    description=f"output frame rate (30, 60, 120, 240 or any rate from {FPS_RANGE[0]:g} to {FPS_RANGE[1]:g})",
)

_NUMBER3 = {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}
_OPTIONS = {  # the options shared by motion and keyframe documents
    "fps": {"type": "number", "minimum": MOTION_FPS_RANGE[0], "maximum": MOTION_FPS_RANGE[1]},
    "joints": {"type": "array", "items": {"type": "string"}, "minItems": 1, "uniqueItems": True},
    "units": {"enum": sorted(UNIT_SCALE), "default": "m"},
    "rotation_format": {"enum": list(ROTATION_FORMATS), "default": "quat_wxyz"},
    "euler_order": {"type": "string", "default": "ZXY", "description": "with rotation_format euler"},
    "angle_units": {"enum": ["deg", "rad"], "default": "deg", "description": "with rotation_format euler"},
}
MOTION_DOCUMENT = {
    "type": "object",
    "description": "a JSON motion document (docs/guide/formats.md#json-motion-format): root_positions "
    "(T, 3) in units, rotations (T, J, *format shape) local, in the order of joints",
    "required": ["fps", "joints", "root_positions", "rotations"],
    "properties": {
        **_OPTIONS,
        "root_positions": {"type": "array", "items": _NUMBER3},
        "rotations": {"type": "array", "items": {"type": "array"}},
        "skeleton": {"type": "object", "description": "parents, offsets, end_sites, euler_orders, up_axis"},
        "joint_translations": {"type": ["array", "null"]},
    },
}
KEYFRAME_DOCUMENT = {
    "type": "object",
    "description": "a keyframe document (docs/guide/formats.md#keyframe-json): keyframes at strictly "
    "increasing frames in [0, length), each with root_position, rotations (all joints, or an object of "
    "some), or both",
    "required": ["fps", "length", "keyframes"],
    "properties": {
        **_OPTIONS,
        "length": {"type": "integer", "minimum": 1},
        "skeleton": {
            "type": "object",
            "description": "the keyframes' own rig, as in the JSON motion format (parents, offsets, end_sites, "
            "euler_orders, up_axis; joints names its joints in order); without it, the model's skeleton",
        },
        "keyframes": {
            "type": "array",
            "minItems": 1,
            "items": {
                "type": "object",
                "required": ["frame"],
                "properties": {
                    "frame": {"type": "integer", "minimum": 0},
                    "root_position": _NUMBER3,
                    "rotations": {"type": ["array", "object"]},
                },
            },
        },
    },
}
# validated in full by the core's readers (errors name the field); the schema documents the shape
MotionDocument = Annotated[dict[str, Any], WithJsonSchema(MOTION_DOCUMENT)]
KeyframeDocument = Annotated[dict[str, Any], WithJsonSchema(KEYFRAME_DOCUMENT)]
MotionDoc = Field(
    ...,
    description="a JSON motion document (docs/guide/formats.md#json-motion-format) on the model's skeleton",
)


class RequestModel(BaseModel):
    model_config = ConfigDict(extra="forbid", populate_by_name=True)


def _rig(value: Any) -> str | dict[str, str]:
    """A rig option: a preset name, or a map of at most ``MAX_RIG_MAP_ENTRIES`` model joint -> user joint
    names (refused by its size before its entries are looked at: a model has no more joints)."""
    if isinstance(value, str):
        return value
    if isinstance(value, dict) and len(value) > MAX_RIG_MAP_ENTRIES:
        raise ValueError(
            f"a rig map has at most {MAX_RIG_MAP_ENTRIES:,} entries (one per model joint), this one "
            f"{len(value):,}"
        )
    if isinstance(value, dict) and all(isinstance(k, str) and isinstance(v, str) for k, v in value.items()):
        return value
    raise ValueError("must be auto, a rig preset name (GET /v1/rigs) or an object {model joint: your joint}")


RigOption = Annotated[
    Any,
    PlainValidator(_rig),
    WithJsonSchema(
        {
            "anyOf": [
                {"type": "string", "description": "auto or a preset name (GET /v1/rigs)"},
                {
                    "type": "object",
                    "additionalProperties": {"type": "string"},
                    "maxProperties": MAX_RIG_MAP_ENTRIES,
                },
            ],
            "default": "auto",
        }
    ),
]
Rig = Field(
    "auto",
    description="how the input's skeleton maps onto the model's: auto (a preset recognised from the joint "
    "names), a preset name (GET /v1/rigs), or an object {model joint: your joint} over the recognised one",
)
OutUnits = Field(None, description="length unit of the result (default: the input's)")
OutUpAxis = Field(None, description="up axis of the result (default: the input's)")
RotationFormat = Field("quat_wxyz", description="rotation format of the result's JSON documents")


class OutputOptions(RequestModel):
    """How results come back: on the input's rig and conventions unless asked otherwise."""

    rig: RigOption = Rig
    out_units: Literal["m", "cm", "mm", "in", "ft"] | None = OutUnits
    out_up_axis: Literal["y", "z"] | None = OutUpAxis
    rotation_format: Literal["quat_wxyz", "quat_xyzw", "matrix", "6d", "euler"] = RotationFormat


class ReconstructRequest(OutputOptions):
    motion: MotionDocument = MotionDoc
    iterations: int = Field(
        DEFAULT_ITERATIONS,
        ge=ITERATIONS_MIN,
        description="test-time optimization steps (0: the encoder alone)",
    )
    fps: float | None = Fps


class ReconstructQuery(OutputOptions):
    """Options of a BVH upload (``text/plain`` or ``application/octet-stream`` body)."""

    iterations: int = Field(DEFAULT_ITERATIONS, ge=ITERATIONS_MIN)
    fps: float | None = Fps
    units: Literal["cm", "m", "mm", "in"] = "cm"


class InbetweenRequest(OutputOptions):
    keyframes: KeyframeDocument = Field(
        ..., description="a keyframe document (docs/guide/formats.md#keyframe-json)"
    )
    iterations: int | None = Field(
        None,
        ge=ITERATIONS_MIN,
        description="test-time optimization steps (default: the model's; the bundled model's keyframe "
        f"encoder needs few, a model without one {DEFAULT_ITERATIONS})",
    )
    start: Literal["auto", "encoder", "slerp"] = Field(
        "auto",
        description="where the optimization starts: the keyframe encoder's latents (auto, where the model "
        "has one) or the prior's encoding of the SLERP fill (slerp, the paper's start)",
    )
    method: Literal["auto", "nemf", "transition", "transition+nemf"] = Field(
        "auto",
        description="how the frames between keys are made: auto (the model's chosen method where the "
        "keys allow it, GET /v1/model: inbetween.method, else nemf), nemf (the NeMF field's latents optimized "
        "against the keys), transition (the model's transition model alone: a learned correction of "
        "SLERP/LERP in pose space, no optimization) or transition+nemf (the transition model's result "
        "refined by the optimization); the transition methods need a model with a transition model "
        "(GET /v1/model: parts) and keyframes at the model's rate of at most its clip length",
    )
    contact_weight: float | None = Field(
        None,
        ge=0,
        le=100,
        description="weight of the foot-contact term (horizontal foot speed where the model predicts "
        "contact); default: the model's",
    )
    foot_lock: bool = Field(
        False,
        description="after the optimization, pin feet that the model predicts planted (two-bone IK); "
        "given keyframe values are kept exactly",
    )


def _target(value: Any) -> dict | str | None:
    if value is None or isinstance(value, (dict, str)):
        return value
    raise ValueError("must be a JSON motion document (an object) or the text of a BVH file (a string)")


TargetSkeleton = Annotated[
    Any,
    PlainValidator(_target),
    WithJsonSchema({"anyOf": [MOTION_DOCUMENT, {"type": "string"}, {"type": "null"}]}),
]


class SampleRequest(OutputOptions):
    count: int = Field(1, ge=COUNT_RANGE[0], le=COUNT_RANGE[1])
    seed: int = Field(0, ge=SEED_RANGE[0], le=SEED_RANGE[1])
    fps: float | None = Fps
    skeleton: TargetSkeleton = Field(
        None,
        description="the rig to sample on: a JSON motion document (its skeleton is used; rotations and root "
        "positions may be one frame) or the text of a BVH file (centimetres); default: the model's skeleton",
    )


IDEMPOTENCY_KEY_LENGTH = (1, 200)
"""Characters of an ``Idempotency-Key`` header, each visible ASCII (``!`` to ``~``: no spaces, nothing that
HTTP clients encode differently from one another)."""
_IDEMPOTENCY_KEY = re.compile(rf"[!-~]{{{IDEMPOTENCY_KEY_LENGTH[0]},{IDEMPOTENCY_KEY_LENGTH[1]}}}")


def _idempotency_key(value: str) -> str:
    """The key as sent, or a ValueError saying what is wrong with it (an empty key is refused, not
    stored: two requests with empty keys and different bodies would conflict)."""
    lo, hi = IDEMPOTENCY_KEY_LENGTH
    if _IDEMPOTENCY_KEY.fullmatch(value):
        return value
    if not value:
        raise ValueError("is empty: give a key of visible ASCII characters, or leave the header out")
    if len(value) > hi:
        raise ValueError(f"is {len(value)} characters long; a key has {lo} to {hi}")
    at = next(i for i, c in enumerate(value) if not "!" <= c <= "~")
    raise ValueError(f"has a character other than visible ASCII (! to ~) at position {at}")


IdempotencyKeyText = Annotated[
    str,
    AfterValidator(_idempotency_key),
    WithJsonSchema({"type": "string", "pattern": _IDEMPOTENCY_KEY.pattern.join("^$")}),
]
"""The value of an ``Idempotency-Key`` header (routes declare it with ``Header``)."""

MotionOrBvh = Field(
    ..., description="a JSON motion document on the model's skeleton, or the text of a BVH file (centimetres)"
)


def _motion_or_bvh(value: Any) -> dict | str:
    if not isinstance(value, (dict, str)):
        raise ValueError("must be a JSON motion document (an object) or the text of a BVH file (a string)")
    return value


# one error naming the field, where a union would give one per member (``a.dict[str,any]``, ``a.str``)
MotionOrBvhDocument = Annotated[
    Any, PlainValidator(_motion_or_bvh), WithJsonSchema({"anyOf": [MOTION_DOCUMENT, {"type": "string"}]})
]


class InterpolateRequest(OutputOptions):
    a: MotionOrBvhDocument = MotionOrBvh
    b: MotionOrBvhDocument = MotionOrBvh
    steps: int = Field(
        5, ge=STEPS_RANGE[0], le=STEPS_RANGE[1], description="motions from A (first) to B (last)"
    )
    iterations: int = Field(0, ge=ITERATIONS_MIN)
    fps: float | None = Fps


class ComposeRequest(OutputOptions):
    local: MotionOrBvhDocument = Field(
        ..., description="JSON motion (or BVH text) whose body (local) motion is kept"
    )
    global_: MotionOrBvhDocument = Field(
        ..., alias="global", description="JSON motion (or BVH text) whose root orientation is used"
    )
    iterations: int = Field(0, ge=ITERATIONS_MIN)
    fps: float | None = Fps


class FitRequest(RequestModel):
    motion: MotionDocument = Field(..., description="a JSON motion on any skeleton (with its skeleton block)")
    iterations: int | None = Field(
        None, ge=FIT_ITERATIONS_MIN, description="default: 500 per 32 frames, capped by the server limit"
    )
    fps: float | None = Fps


class FitQuery(RequestModel):
    iterations: int | None = Field(None, ge=FIT_ITERATIONS_MIN)
    fps: float | None = Fps
    units: Literal["cm", "m", "mm", "in"] = "cm"


class Progress(BaseModel):
    iteration: int
    total: int
    loss: float | None


class JobOut(BaseModel):
    """A job as the API shows it (its result is at ``links.result``)."""

    id: str
    kind: str
    status: JobStatus
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    progress: Progress | None
    cancel_requested: bool
    error: dict | None
    links: dict[str, str]

    @classmethod
    def of(cls, job: Job) -> JobOut:
        def when(t):
            return None if t is None else datetime.fromtimestamp(t, UTC)

        progress = (
            None
            if job.iteration is None
            else Progress(iteration=job.iteration, total=job.total, loss=job.loss)
        )
        return cls(
            id=job.id, kind=job.kind, status=job.status, created_at=when(job.created_at), started_at=when(job.started_at),
            finished_at=when(job.finished_at), progress=progress, cancel_requested=job.cancel_requested, error=job.error,
            links={"self": f"/v1/jobs/{job.id}", "result": f"/v1/jobs/{job.id}/result"},
        )  # fmt: skip


class JobList(BaseModel):
    jobs: list[JobOut]
