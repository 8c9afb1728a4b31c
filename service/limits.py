"""The limits the service holds a request and its answers to, beyond the readers' own, in one place.

A deployment changes the size limits through its settings (``service.settings.Settings``, defaults here);
the others are fixed:

| limit | default | refuses | setting |
|---|---|---|---|
| values in a result | ``MAX_RESULT_VALUES`` (4,000,000) | a job whose result would hold more frames x joints x motions x values per rotation (:func:`result_size`), at the door | ``NEMF_MAX_RESULT_VALUES`` |
| End Sites | ``MAX_END_SITES`` (1,024) | a BVH or JSON skeleton with more (``nemf_core.io.formats``) | - |
| rig-map entries | ``MAX_RIG_MAP_ENTRIES`` (1,024) | a ``rig`` map with more, before any entry is looked at | - |
| error entries | ``ERROR_ENTRIES`` (32) | the rest of a problem's ``errors``, counted in ``errors_left_out`` | - |
| error text | ``ERROR_DETAIL_BYTES``, ``ERROR_MESSAGE_BYTES``, ``ERROR_FIELD_BYTES`` | the rest of an echoed value, cut and counted (:func:`brief`) | - |

With these an error document (RFC 9457 problem details) stays under ``ERROR_DOCUMENT_BYTES`` as JSON,
whatever the request echoed: at most ``ERROR_ENTRIES`` entries of a field and a message, each cut to its
bytes, and a detail cut to its own.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

from nemf_core.io.formats import MAX_END_SITES, MAX_RIG_MAP_ENTRIES, ROTATION_FORMATS
from nemf_core.io.keyframes import Keyframes
from nemf_core.motion.motion import Motion
from nemf_core.motion.ops import is_static_root, resampled_frames
from nemf_core.motion.skeleton import Skeleton

__all__ = [
    "ERROR_DETAIL_BYTES",
    "ERROR_DOCUMENT_BYTES",
    "ERROR_ENTRIES",
    "ERROR_FIELD_BYTES",
    "ERROR_MESSAGE_BYTES",
    "MAX_END_SITES",
    "MAX_RESULT_VALUES",
    "MAX_RIG_MAP_ENTRIES",
    "ResultSize",
    "ResultTooLarge",
    "bounded_errors",
    "brief",
    "check_result_size",
    "result_size",
]

MAX_RESULT_VALUES = 4_000_000
"""Default of ``NEMF_MAX_RESULT_VALUES``: rotation values one job's result may hold (frames x joints x
motions x values per rotation). The largest result on the model's own rig (21 joints) fits: 16 motions
of a 128-frame clip at 240 fps as matrices is 1,024 x 21 x 16 x 9 = 3.1 M values, and in-betweening its
512 frames at 1,000 fps as matrices 3.2 M. A 1,024-joint rig sampled at 240 fps as matrices (9.4 M
values, a 57 MB result that ran 91 s) is refused."""

ERROR_ENTRIES = 32
"""Entries of a problem's ``errors`` kept (the rest are counted in ``errors_left_out``): a rig that maps
none of a 21-joint model's joints has 22."""
ERROR_DETAIL_BYTES = 4_000
"""Bytes of a problem's ``detail`` as JSON (UTF-8, escapes included)."""
ERROR_MESSAGE_BYTES = 1_200
"""Bytes of one entry's ``message`` as JSON."""
ERROR_FIELD_BYTES = 200
"""Bytes of one entry's ``field`` as JSON."""
_ENTRY_OVERHEAD = 64  # {"field":"","message":"","line":N,"column":N}, and the comma between entries
_DOCUMENT_OVERHEAD = 400  # type, title, status, errors_left_out and their keys
ERROR_DOCUMENT_BYTES = (
    ERROR_DETAIL_BYTES
    + ERROR_ENTRIES * (ERROR_MESSAGE_BYTES + ERROR_FIELD_BYTES + _ENTRY_OVERHEAD)
    + _DOCUMENT_OVERHEAD
)
"""The most bytes an error document takes (51,248), under the 64 kB an answer may have."""


# --- echoed text -------------------------------------------------------------------------------------


def _json_bytes(text: str) -> int:
    """Bytes of ``text`` as a JSON string's content (UTF-8, ``\\"``, ``\\\\`` and ``\\uXXXX`` escapes)."""
    return len(json.dumps(text, ensure_ascii=False).encode("utf-8")) - 2


def _encodable(text: str) -> str:
    """``text`` with each lone surrogate (which UTF-8 cannot encode, so no answer could carry it) replaced
    by U+FFFD, one character for one."""
    try:
        text.encode("utf-8")
        return text
    except UnicodeEncodeError:
        return "".join("\ufffd" if "\ud800" <= c <= "\udfff" else c for c in text)


def brief(text: str, most: int) -> str:
    """``text`` if it takes at most ``most`` bytes as JSON, else its start and how many characters were
    left out (``"... (3,999,950 more characters)"``), the whole within ``most`` bytes (at least 64). Work
    is linear in ``most``, not in the text: a 4 MB value costs what a 4 kB one does."""
    if len(text) <= most and _json_bytes(_encodable(text)) <= most:
        return _encodable(text)
    head = _encodable(text[:most])
    keep = min(len(head), most) - 48  # room for the note
    while keep > 0:
        shown = head[:keep] + f"... ({max(len(text) - keep, 1):,} more characters)"
        size = _json_bytes(shown)
        if size <= most:
            return shown
        keep = keep * most // (size + 1)  # escapes took more than a byte a character: shrink in proportion
    return f"({len(text):,} characters)"


def bounded_errors(errors: list[dict]) -> tuple[list[dict], int]:
    """(the first ``ERROR_ENTRIES`` entries, each ``field`` and ``message`` cut by :func:`brief`; how
    many entries were left out). Other keys (``line``, ``column``) are kept."""
    kept = [
        {
            **e,
            "field": brief(str(e.get("field", "body")), ERROR_FIELD_BYTES),
            "message": brief(str(e.get("message", "")), ERROR_MESSAGE_BYTES),
        }
        for e in errors[:ERROR_ENTRIES]
    ]
    return kept, max(0, len(errors) - ERROR_ENTRIES)


# --- the size of a result ----------------------------------------------------------------------------


class ResultTooLarge(ValueError):
    """A job's result would hold more values than the server's limit. ``errors``: (field, message) for
    each field of the request that sets a factor of its size (frames, joints, motions, values per
    rotation), what that factor is."""

    def __init__(self, message: str, errors: tuple[tuple[str, str], ...]):
        super().__init__(message)
        self.errors = errors


@dataclass(frozen=True)
class ResultSize:
    """The shape of a job's result: ``motions`` motions of ``frames`` frames on ``joints`` joints, each
    rotation ``values`` numbers (``rotation_format``). ``sources``: for frames, joints and motions, the
    request's field that sets it (None: nothing the request gave, such as the model's own skeleton);
    ``format_given``: whether ``rotation_format`` is an option of the request."""

    frames: int
    joints: int
    motions: int
    values: int
    rotation_format: str
    sources: tuple[str | None, str | None, str | None]
    format_given: bool = True  # whether the request has a rotation_format (a fit has none)

    @property
    def total(self) -> int:
        """Rotation values in the result: frames x joints x motions x values per rotation."""
        return self.frames * self.joints * self.motions * self.values

    def describe(self) -> str:
        noun = "motion" if self.motions == 1 else "motions"
        return (
            f"{self.frames:,} frames x {self.joints:,} joints x {self.motions:,} {noun} x {self.values} "
            f"values per rotation ({self.rotation_format}) = {self.total:,} values"
        )

    def factors(self) -> tuple[tuple[str, str], ...]:
        """(field, what it sets) for each factor a field of the request sets, in the order frames,
        joints, motions, values; a field that sets two factors (a motion's frames and joints) is named
        once, with both."""
        said: dict[str, list[str]] = {}
        whats = (f"{self.frames:,} frames", f"{self.joints:,} joints", f"{self.motions:,} motions")
        for source, what in zip(self.sources, whats):
            if source is not None:
                said.setdefault(source, []).append(what)
        if self.format_given:
            said.setdefault("rotation_format", []).append(
                f"{self.values} values per rotation ({self.rotation_format})"
            )
        return tuple(
            (field, "sets " + " and ".join(whats) + " of the result") for field, whats in said.items()
        )


def _rendered(motion: Motion, model_fps: float, fps: float | None) -> int:
    """Frames of a model task's rendering of ``motion``: its span at the model's rate, at ``fps``
    (default: the motion's own rate), as ``tasks.reconstruct.render`` gives it."""
    at_model = resampled_frames(motion.num_frames, motion.fps, model_fps)
    return resampled_frames(at_model, model_fps, fps or motion.fps)


def _decoded_frames(clip: int, model_fps: float, fps: float) -> int:
    """Frames of a whole clip decoded at ``fps``: times 0, step, 2 step, ... under ``clip`` model
    frames, step ``model_fps / fps`` (``model.field.clip_times``; 1,024 at 240 fps for a 128-frame
    clip at 30)."""
    return clip if fps == model_fps else len(np.arange(0, clip - 1e-9, model_fps / fps))


def _joints(motion: Motion) -> int:
    """Joints of a result on ``motion``'s rig: all of them, less a static root that the task drops
    (``tasks.rigs.motion_on_model``: a placeholder above the hips carrying only their positions)."""
    if motion.joint_translations is not None and is_static_root(motion):
        return motion.skeleton.num_joints - 1
    return motion.skeleton.num_joints


def _shape(kind: str, decoded: dict, options: dict, model: Skeleton, model_fps: float, clip: int) -> tuple:
    """(frames, joints, motions, their sources) of :func:`result_size`, kind by kind as its task makes
    them (``nemf_core.tasks``)."""
    fps = options.get("fps")
    rate = "fps" if fps is not None else None
    if kind == "inbetween":  # the keyframes' length at their rate, on their rig
        kf: Keyframes = decoded["keyframes"]
        rig = None if kf.skeleton.same_rig(model) else "keyframes.skeleton"
        return kf.length, kf.skeleton.num_joints, 1, ("keyframes.length", rig, None)
    if kind == "sample":  # whole clips, on the target rig or the model's
        target, count = decoded.get("skeleton"), options.get("count", 1)
        joints = model.num_joints if target is None else target.num_joints
        frames = _decoded_frames(clip, model_fps, fps or model_fps)
        return frames, joints, count, (rate, None if target is None else "skeleton", "count")
    if kind == "interpolate":  # steps motions on A's rig over A's span
        a, steps = decoded["a"], options.get("steps", 5)
        return _rendered(a, model_fps, fps), _joints(a), steps, (rate or "a", "a", "steps")
    if kind == "compose":  # on the local motion's rig, over the global one's span
        local, span = decoded["local"], decoded["global"]
        return _rendered(span, model_fps, fps), _joints(local), 1, (rate or "global", "local", None)
    m = decoded["motion"]
    if kind == "fit":  # the motion's span at fps, every joint (a fit needs no rig map)
        frames = resampled_frames(m.num_frames, m.fps, fps or m.fps)
        return frames, m.skeleton.num_joints, 1, (rate or "motion", "motion", None)
    return _rendered(m, model_fps, fps), _joints(m), 1, (rate or "motion", "motion", None)  # reconstruct


def result_size(
    kind: str, decoded: dict, options: dict, model: Skeleton, model_fps: float, clip: int
) -> ResultSize:
    """The shape of the result of a job of ``kind`` whose inputs decoded to ``decoded``
    (``service.jobs.spec.decode_inputs``), with ``options`` (the spec's), on a model of skeleton
    ``model``, rate ``model_fps`` and clip length ``clip`` frames: what its task will return
    (``nemf_core.tasks``), counted before it runs."""
    fmt = options.get("rotation_format", "quat_wxyz")
    frames, joints, motions, (rate, rig, many) = _shape(kind, decoded, options, model, model_fps, clip)
    sources = (rate, rig, many if motions > 1 else None)  # one motion is no factor a field could lower
    values = math.prod(ROTATION_FORMATS[fmt])
    return ResultSize(frames, joints, motions, values, fmt, sources, "rotation_format" in options)


def check_result_size(
    kind: str, decoded: dict, options: dict, model: Skeleton, model_fps: float, clip: int, limit: int
) -> ResultSize:
    """:func:`result_size`, or ``ResultTooLarge`` naming the fields that set its factors when it holds
    more than ``limit`` values (``NEMF_MAX_RESULT_VALUES``)."""
    size = result_size(kind, decoded, options, model, model_fps, clip)
    if size.total > limit:
        raise ResultTooLarge(
            f"the result would hold {size.describe()}, more than the limit of {limit:,} "
            "(NEMF_MAX_RESULT_VALUES): ask for a lower fps, fewer motions, a rig of fewer joints or a "
            "smaller rotation_format (quat_wxyz: 4 values, euler: 3)",
            size.factors(),
        )
    return size
