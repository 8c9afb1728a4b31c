"""Job specs: what a queued job carries, as plain JSON, and how its inputs become core objects.

A spec is ``{"kind": KIND, "inputs": {...}, "options": {...}}``. Each motion input is a *motion source*:
``{"format": "json", "document": <JSON motion>}`` or ``{"format": "bvh", "text": <BVH text>, "units": "cm"}``.

| kind        | inputs                               | options                          |
|-------------|--------------------------------------|----------------------------------|
| reconstruct | motion                               | iterations, fps                  |
| inbetween   | keyframes (keyframe JSON)            | iterations, start, foot_lock, contact_weight |
| sample      | (none)                               | count, seed, fps, skeleton (a target rig) |
| interpolate | a, b                                 | steps, iterations, fps           |
| compose     | local, global                        | iterations, fps                  |
| fit         | motion (any skeleton)                | iterations, fps                  |

Every kind but fit also takes ``rig`` (auto, a preset name or a map) and the output options
``out_units``, ``out_up_axis`` and ``rotation_format``.

The server decodes the inputs once to validate them before queuing; the worker decodes them again.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager

from nemf_core.errors import MotionFormatError
from nemf_core.io import bvh, json_motion
from nemf_core.io import keyframes as keyframes_io
from nemf_core.io.keyframes import Keyframes
from nemf_core.motion.motion import Motion
from nemf_core.motion.skeleton import Skeleton
from nemf_core.tasks.lengths import check_keyframe_lengths, check_motion_lengths

KINDS = ("reconstruct", "inbetween", "sample", "interpolate", "compose", "fit")
MOTION_INPUTS = {
    "reconstruct": ("motion",),
    "interpolate": ("a", "b"),
    "compose": ("local", "global"),
    "fit": ("motion",),
}


def batch_key(spec: dict) -> tuple | None:
    """Jobs with equal keys can run in one batched optimization; None: this job runs alone. Only
    in-betweenings batch: same keyframe length and rate, iteration count (None: the model's default),
    start, method, foot lock, contact weight and rig map (other kinds are one clip of their own length, or no
    optimization). Each job of a batch keeps its own skeleton and output options."""
    if spec.get("kind") != "inbetween":
        return None
    document = spec.get("inputs", {}).get("keyframes")
    length = document.get("length") if isinstance(document, dict) else None
    if not isinstance(length, int):
        return None
    opts = spec.get("options", {})
    fps = document.get("fps")
    return (
        "inbetween",
        length,
        fps if isinstance(fps, (int, float)) and not isinstance(fps, bool) else None,
        opts.get("iterations"),
        opts.get("start", "auto"),
        opts.get("method", "nemf"),
        bool(opts.get("foot_lock")),
        opts.get("contact_weight"),
        json.dumps(opts.get("rig", "auto"), sort_keys=True),
    )


def job_spec(kind: str, inputs: dict, options: dict) -> dict:
    """The JSON spec of one job (``options`` without None values)."""
    if kind not in KINDS:
        raise ValueError(f"unknown job kind {kind!r}; use one of {KINDS}")
    return {"kind": kind, "inputs": inputs, "options": {k: v for k, v in options.items() if v is not None}}


def json_source(document: dict) -> dict:
    return {"format": "json", "document": document}


def bvh_source(text: str, units: str = "cm") -> dict:
    return {"format": "bvh", "text": text, "units": units}


def decode_motion(source: dict, skeleton: Skeleton | None, field: str, check_lengths: bool = False) -> Motion:
    """A Motion from a motion source. JSON documents are matched to ``skeleton`` (None: the document's
    own ``skeleton`` block); ``check_lengths`` refuses lengths a model task would refuse for their units
    (``nemf_core.tasks.lengths``). Errors are MotionFormatError (BVHError for BVH, with its line;
    UnitsError) whose field starts with ``field``."""
    if source.get("format") == "bvh":
        motion = bvh.loads(source["text"], units=source.get("units", "cm"))
        declared = motion.skeleton.units
    else:
        with _fields_under(field):
            motion = json_motion.from_dict(source.get("document"), skeleton=skeleton)
        declared = source["document"].get("units", "m")  # converted to the skeleton's since
    if check_lengths:
        with _fields_under(field):
            check_motion_lengths(motion, declared)
    return motion


def on_own_rig(document, skeleton: Skeleton) -> bool:
    """Whether a JSON motion or keyframe document is read on its own ``skeleton`` block: it has one, and
    its joints are not just the model's (a document on the model's skeleton is read on the model's, in
    any joint order, as before rigs)."""
    if not isinstance(document, dict) or "skeleton" not in document:
        return False
    joints = document.get("joints")
    return not (isinstance(joints, list) and sorted(map(str, joints)) == sorted(skeleton.names))


def decode_keyframes(
    document: dict, skeleton: Skeleton, max_length: int | None, max_keyframes: int | None = None
) -> Keyframes:
    """Keyframes on the model's skeleton or, with a ``skeleton`` block of another rig, on their own
    (:func:`on_own_rig`), with lengths a model task takes for their units; errors name
    ``keyframes.<field>``. ``max_length`` counts frames at the document's rate."""
    with _fields_under("keyframes"):
        on = None if on_own_rig(document, skeleton) else skeleton
        kf = keyframes_io.from_dict(document, on, max_length=max_length, max_keyframes=max_keyframes)
        check_keyframe_lengths(kf)
    return kf


def decode_target(source, field: str = "skeleton") -> Skeleton | None:
    """The target rig of a sampling job: the skeleton of a JSON motion document (a dict) or of BVH text
    (centimetres); None when not given."""
    if source is None:
        return None
    if isinstance(source, str):
        return decode_motion(bvh_source(source), None, field).skeleton
    return decode_motion(json_source(source), None, field).skeleton


def decode_inputs(
    spec: dict, skeleton: Skeleton, max_length: int | None = None, max_keyframes: int | None = None
) -> dict:
    """The spec's inputs as Motions (by input name) or, for in-betweening, ``{"keyframes": Keyframes}``
    of at most ``max_length`` frames (None: any; longer than a clip runs in windows); for sampling,
    ``{"skeleton": Skeleton}`` where the options name a target rig.

    A JSON document with its own ``skeleton`` block of another rig is read on it (:func:`on_own_rig`;
    ``fit`` reads every document with a block on it); the tasks map it onto the model's skeleton.
    """
    kind, inputs = spec["kind"], spec["inputs"]
    if kind == "inbetween":
        return {"keyframes": decode_keyframes(inputs["keyframes"], skeleton, max_length, max_keyframes)}
    if kind == "sample":
        target = decode_target(spec.get("options", {}).get("skeleton"))
        return {} if target is None else {"skeleton": target}
    decoded = {}
    for name in MOTION_INPUTS.get(kind, ()):
        source = inputs[name]
        document = source.get("document")
        if kind == "fit":
            own = isinstance(document, dict) and "skeleton" in document
        else:
            own = on_own_rig(document, skeleton)
        decoded[name] = decode_motion(source, None if own else skeleton, name, check_lengths=kind != "fit")
    return decoded


@contextmanager
def _fields_under(prefix: str) -> Iterator[None]:
    """Re-raise a MotionFormatError (of the same class) with its field under ``prefix``."""
    try:
        yield
    except MotionFormatError as err:
        raise type(err)(err.reason, line=err.line, field=_join(prefix, err.field)) from None


def _join(prefix: str, field: str | None) -> str:
    if not field or field == "$":
        return prefix
    return f"{prefix}.{field}"
