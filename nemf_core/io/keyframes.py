"""The keyframe JSON format for in-betweening.

```
{"fps": 30, "length": T, "joints": [J names], "units": "m", "rotation_format": "quat_wxyz",
 "keyframes": [{"frame": i, "root_position": [x, y, z], "rotations": [[w, x, y, z] x J]}, ...]}
```

Rotations are local (parent-relative) as in the JSON motion format; root positions are world space in
``units``. A keyframe may give ``rotations`` as an object keyed by joint name with only some joints, or
omit ``rotations`` (root only) or ``root_position`` (pose only). Frames are 0-based, strictly increasing
and inside ``[0, length)``. ``rotation_format`` may be any of the JSON motion format's. ``fps`` may be
any rate (the in-betweening renders at it). A ``skeleton`` block, as in the JSON motion format, puts the
keyframes on the document's own rig (with ``joints`` naming its joints in order); the reader then needs
no skeleton, and a model task maps the rig onto its own (``nemf_core.rig``). Any other top-level field is
refused, naming it (``up_axis`` belongs in the ``skeleton`` block). ``length`` and every ``frame`` are
checked as integers before anything is converted: ``length`` at most ``MAX_LENGTH`` (int64), so no frame
overflows.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nemf_core.errors import MotionFormatError
from nemf_core.io import json_motion
from nemf_core.io.json_motion import (
    IN_THE_SKELETON,
    INT64_MAX,
    ROTATION_FORMATS,
    check_fields,
    euler_options,
    frame_rate,
    joint_names,
    listed,
    numeric_array,
    parse_json,
    rotations_to_quat,
    shown,
    skeleton_from_doc,
    text_option,
)
from nemf_core.motion.motion import Motion
from nemf_core.motion.skeleton import Skeleton, unit_factor


@dataclass(frozen=True)
class Keyframes:
    """Keyframes on a skeleton, in its units (``units`` remembers the document's, for the result).

    frames: (K,) strictly increasing frame indices. rotations: (K, J, 4) wxyz local quaternions where
    given; rotation_mask: (K, J) True where given. root_positions: (K, 3); root_mask: (K,).
    """

    skeleton: Skeleton
    fps: float
    length: int
    frames: np.ndarray
    rotations: np.ndarray
    rotation_mask: np.ndarray
    root_positions: np.ndarray
    root_mask: np.ndarray
    units: str = "m"


KEYFRAME_FIELDS = (
    "fps",
    "length",
    "joints",
    "units",
    "rotation_format",
    "euler_order",
    "angle_units",
    "skeleton",
    "keyframes",
)
"""The top-level fields of a keyframe document; any other is refused (``from_dict``)."""
ELSEWHERE = {
    **IN_THE_SKELETON,
    **{
        k: 'each keyframe ({"keyframes": [{"' + k + '": ...}]})'
        for k in ("frame", "root_position", "rotations")
    },
    "root_positions": 'each keyframe, as root_position ({"keyframes": [{"root_position": [x, y, z]}]})',
}
"""Where a field found at a keyframe document's top level belongs, for the error message."""
MAX_LENGTH = INT64_MAX
"""The most frames any keyframe document may span (frame indices are int64); callers bound it further
(``max_length``; the service, by its frame limit at the model's rate)."""


def _err(msg: str, field: str) -> MotionFormatError:
    return MotionFormatError(msg, field=field)


def document_length(doc: dict, max_length: int | None = None) -> int:
    """A keyframe document's ``length``: an integer in ``[1, MAX_LENGTH]``, at most ``max_length`` where
    given, checked before anything is converted; else an error naming ``length``."""
    length = doc.get("length")
    if isinstance(length, bool) or not isinstance(length, int) or length < 1:
        raise _err(f"must be a positive integer number of frames, got {shown(length)}", "length")
    if max_length is not None and length > max_length:
        raise _err(
            f"must be at most the {max_length} frames this model supports, got {shown(length)}", "length"
        )
    if length > MAX_LENGTH:
        raise _err(
            f"must be at most {MAX_LENGTH} frames (frame numbers are int64), got {shown(length)}", "length"
        )
    return length


def _frames(kfs: list, length: int) -> list[int]:
    """The keyframes' ``frame``s, each an integer in ``[0, length)`` after the one before; errors name
    ``keyframes[i]`` or ``keyframes[i].frame``. Only integers are compared: nothing converts them."""
    frames: list[int] = []
    for i, kf in enumerate(kfs):
        where = f"keyframes[{i}]"
        if not isinstance(kf, dict):
            raise _err("must be an object", where)
        frame = kf.get("frame")
        if isinstance(frame, bool) or not isinstance(frame, int) or not 0 <= frame < length:
            raise _err(f"must be an integer frame in [0, {length}), got {shown(frame)}", f"{where}.frame")
        if frames and frame <= frames[-1]:
            raise _err(
                f"frame {frame} does not come after the previous keyframe's {frames[-1]}; keyframes must be sorted and unique",
                f"{where}.frame",
            )
        frames.append(frame)
    return frames


def from_dict(
    doc: dict,
    skeleton: Skeleton | None = None,
    max_length: int | None = None,
    max_keyframes: int | None = None,
) -> Keyframes:
    """Validate a keyframe document against ``skeleton`` (a model's) or, with None, the document's own
    ``skeleton`` block; errors name the field. ``max_length`` bounds ``length`` (frames at the
    document's rate; any length is at most ``MAX_LENGTH``). Its fields, rate, length, keyframe count and
    every keyframe's frame are checked before anything is allocated or converted; an unknown top-level
    field is refused."""
    if not isinstance(doc, dict):
        raise _err("a keyframe document must be an object", "$")
    check_fields(doc, KEYFRAME_FIELDS, "a keyframe document", ELSEWHERE)
    fps = frame_rate(doc.get("fps"))
    length = document_length(doc, max_length)
    kfs = doc.get("keyframes")
    if not isinstance(kfs, list) or not kfs:
        raise _err("must be a non-empty list of keyframes", "keyframes")
    if max_keyframes is not None and len(kfs) > max_keyframes:
        raise _err(f"{len(kfs)} keyframes is more than the limit of {max_keyframes}", "keyframes")
    checked_frames = _frames(kfs, length)
    units = text_option(doc, "units", "m")
    try:
        unit_factor(units, "m")
    except ValueError as exc:
        raise _err(str(exc), "units") from None
    if skeleton is None:
        if "skeleton" not in doc or "joints" not in doc:
            raise _err("is required when no skeleton is given (joints, parents and offsets)", "skeleton")
        skeleton = skeleton_from_doc({**doc, "joints": joint_names(doc["joints"])}, units)
    names = joint_names(doc.get("joints", list(skeleton.names)), allow_empty=True)
    unknown = [n for n in names if n not in skeleton.index_of]
    if unknown:
        raise _err(f"unknown joints {listed(unknown)}; the skeleton has {list(skeleton.names)}", "joints")
    k = unit_factor(units, skeleton.units)
    fmt = text_option(doc, "rotation_format", "quat_wxyz")
    if fmt not in ROTATION_FORMATS:
        raise _err(
            f"unknown rotation_format {fmt!r}; use one of {sorted(ROTATION_FORMATS)}", "rotation_format"
        )
    shape = ROTATION_FORMATS[fmt]
    J = skeleton.num_joints
    K = len(kfs)
    frames = np.asarray(checked_frames, dtype=np.int64)
    rotations = np.zeros((K, J, 4))
    rotations[..., 0] = 1.0
    rot_mask = np.zeros((K, J), dtype=bool)
    roots = np.zeros((K, 3))
    root_mask = np.zeros(K, dtype=bool)
    euler = euler_options(doc, fmt)
    for i, kf in enumerate(kfs):
        where = f"keyframes[{i}]"
        if "root_position" in kf:
            roots[i] = numeric_array(kf["root_position"], (3,), f"{where}.root_position") * k
            root_mask[i] = True
        if "rotations" in kf:
            rots = kf["rotations"]
            if isinstance(rots, dict):
                bad = [n for n in rots if n not in skeleton.index_of]
                if bad:
                    raise _err(f"unknown joints {listed(bad)}", f"{where}.rotations")
                given = list(rots)
                values = [numeric_array(rots[n], shape, f"{where}.rotations.{n}") for n in given]
                raw = np.stack(values) if values else np.zeros((0, *shape))
            else:
                given = names
                raw = numeric_array(rots, (len(names), *shape), f"{where}.rotations")
            if len(given):
                q = rotations_to_quat(raw, fmt, f"{where}.rotations", *euler)
                idx = [skeleton.index_of[n] for n in given]
                rotations[i, idx] = q
                rot_mask[i, idx] = True
        if "root_position" not in kf and "rotations" not in kf:
            raise _err("needs root_position, rotations or both", where)
    return Keyframes(skeleton, fps, length, frames, rotations, rot_mask, roots, root_mask, units)


def document_of(motion: Motion, frames: list[int], include_skeleton: bool = True) -> dict:
    """A keyframe document of ``motion`` at ``frames`` (every joint and the root at each), in its units,
    rotations as quaternions wxyz; with its ``skeleton`` block unless ``include_skeleton`` is False (then
    it is on the model's skeleton). What a tool exporting keys from its own rig would write."""
    doc = json_motion.to_dict(motion, include_skeleton=include_skeleton)
    keys = {k: doc[k] for k in ("fps", "joints", "units", "rotation_format")}
    if include_skeleton:
        keys["skeleton"] = doc["skeleton"]
    keys["length"] = motion.num_frames
    keys["keyframes"] = [
        {"frame": int(f), "root_position": doc["root_positions"][f], "rotations": doc["rotations"][f]}
        for f in frames
    ]
    return keys


def loads(text: str, skeleton: Skeleton | None = None, **limits) -> Keyframes:
    return from_dict(parse_json(text), skeleton, **limits)


def load(path: str | Path, skeleton: Skeleton | None = None, **limits) -> Keyframes:
    try:
        return loads(Path(path).read_text(encoding="utf-8"), skeleton, **limits)
    except UnicodeDecodeError as exc:
        raise MotionFormatError(
            f"not UTF-8 text ({exc.reason} at byte {exc.start})", source=str(path)
        ) from None
    except MotionFormatError as err:
        raise MotionFormatError(err.reason, line=err.line, field=err.field, source=str(path)) from None
