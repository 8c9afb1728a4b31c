"""The JSON motion format that the command line and the service speak.

```
{"fps": 30, "joints": [J names], "units": "m", "rotation_format": "quat_wxyz",
 "root_positions": [[x, y, z] x T], "rotations": [[[w, x, y, z] x J] x T],
 "skeleton": {"parents": [J], "offsets": [[x, y, z] x J], "end_sites": [{"joint": name, "offset": [x, y, z]}],
              "euler_orders": ["ZXY" x J], "up_axis": "y"},
 "joint_translations": [[[x, y, z] x J] x T]}
```

Rotations are local (parent-relative); the root position is in world space, in ``units``, with the
skeleton's up axis. ``skeleton`` is optional when the reader is given the skeleton (a model's); then
``joints`` may list the skeleton's joints in any order. ``joint_translations`` appears only for motions
whose non-root bones change length. Rotation formats: ``quat_wxyz`` (default), ``quat_xyzw``,
``matrix`` (3x3 rows), ``6d`` (first two matrix rows), ``euler`` (with ``"euler_order": "ZXY"`` and
``"angle_units": "deg"`` or ``"rad"``). Quaternions must have unit norm within ``QUAT_NORM_TOLERANCE``.
The service's results also carry ``contacts``, which the reader ignores; any other top-level field
(``MOTION_FIELDS``) is refused, naming it (``up_axis`` belongs in the ``skeleton`` block).
"""

from __future__ import annotations

import json
import math
import numbers
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import torch

from nemf_core.errors import MotionFormatError
from nemf_core.io.formats import FPS_RANGE, MAX_ABS_VALUE, MAX_END_SITES, ROTATION_FORMATS
from nemf_core.motion.motion import Motion
from nemf_core.motion.skeleton import MAX_JOINTS, Skeleton, check_joint_name, unit_factor
from nemf_core.rotations import (
    euler_to_matrix,
    matrix_to_quat,
    matrix_to_sixd,
    quat_to_matrix,
    sixd_to_matrix,
)
from nemf_core.rotations.euler import VALID_ORDERS

QUAT_NORM_TOLERANCE = 1e-3
INT64_MAX = 2**63 - 1
SKELETON_FIELDS = ("parents", "offsets", "end_sites", "euler_orders", "up_axis")
"""The fields of a document's ``skeleton`` block."""
MOTION_FIELDS = (
    "fps",
    "joints",
    "units",
    "rotation_format",
    "euler_order",
    "angle_units",
    "root_positions",
    "rotations",
    "skeleton",
    "joint_translations",
    "contacts",
)
"""The top-level fields of a JSON motion document (``contacts``: the service's results carry them; the
reader ignores them); any other is refused."""
IN_THE_SKELETON = {k: 'the skeleton block ({"skeleton": {"' + k + '": ...}})' for k in SKELETON_FIELDS}
"""Where a skeleton field found at a document's top level belongs, for the error message."""


def _error(msg: str, field: str | None = None) -> MotionFormatError:
    return MotionFormatError(msg, field=field)


def numeric_array(value, shape: tuple, field: str) -> np.ndarray:
    """A finite float64 array of ``shape`` (None entries match any size) from nested lists, or an error
    naming the first offending element by its path (``field[3][1]``)."""
    try:
        raw = np.asarray(value)
    except (ValueError, TypeError):
        raw = None
    if raw is None or raw.dtype.kind not in "iuf" or _has_bool(value):  # strings, booleans, ragged, objects
        raise _error(f"must be a nested list of numbers of shape {_shape_text(shape)}", field)
    arr = raw.astype(np.float64)
    if arr.ndim != len(shape) or any(s is not None and a != s for a, s in zip(arr.shape, shape)):
        raise _error(f"has shape {arr.shape}, expected {_shape_text(shape)}", field)
    if not np.isfinite(arr).all():
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise _error("must be finite (no NaN or Infinity)", field + "".join(f"[{i}]" for i in bad))
    if arr.size and np.abs(arr).max() > MAX_ABS_VALUE:
        bad = tuple(int(i) for i in np.argwhere(np.abs(arr) > MAX_ABS_VALUE)[0])
        raise _error(
            f"must be at most {MAX_ABS_VALUE:g} in magnitude", field + "".join(f"[{i}]" for i in bad)
        )
    return arr


def frame_rate(value, field: str = "fps") -> float:
    """A frame rate from a document: a number within ``FPS_RANGE``, or an error naming the field. An
    integer is compared as it is (one of any size is refused, never converted to a float first)."""
    lo, hi = FPS_RANGE
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or (isinstance(value, float) and not math.isfinite(value))
        or value <= 0
    ):
        raise _error(f"must be a positive number, got {shown(value)}", field)
    if not lo <= value <= hi:
        got = shown(value) if isinstance(value, int) else f"{value:.6g}"
        raise _error(f"must be between {lo:g} and {hi:g} frames per second, got {got}", field)
    return float(value)


def shown(value, most: int = 40) -> str:
    """``value`` for an error message, at most about ``most`` characters: an integer too long to show by
    its number of digits (never converted to text: Python refuses ints over 4,300 digits), anything else
    by its ``repr``, cut."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 3.3 * most:
        return f"an integer of about {int(value.bit_length() * math.log10(2)) + 1} digits"
    text = repr(value)
    return text if len(text) <= most else text[: most - 3] + "..."


def integer(value, field: str, lo: int, hi: int, what: str = "an integer") -> int:
    """``value`` when it is an integer (not a boolean, not a float) in ``[lo, hi]``; else an error
    naming ``field`` whose message shows the value briefly (``shown``). Checked before any conversion,
    so no integer of any size overflows (``hi`` at most ``INT64_MAX`` keeps it an int64)."""
    if (
        isinstance(value, (bool, np.bool_))
        or not isinstance(value, numbers.Integral)
        or not lo <= value <= hi
    ):
        raise _error(f"must be {what} in [{lo}, {hi}], got {shown(value)}", field)
    return int(value)


def check_fields(
    doc: dict, known: tuple[str, ...], what: str, elsewhere: dict[str, str] | None = None
) -> None:
    """Refuse a top-level key of ``doc`` not in ``known`` (a typo, or a field in the wrong place, which a
    reader would otherwise ignore): an error naming the first such key (``$`` for a key that cannot name
    a field: not a short printable string) and listing the known ones. ``elsewhere`` maps keys that
    belong in another place to where (``{"up_axis": "the skeleton block"}``) for the message."""
    unknown = [k for k in doc if k not in known]
    if not unknown:
        return
    first = unknown[0]
    field = first if isinstance(first, str) and 0 < len(first) <= 64 and first.isprintable() else "$"
    texts = [k if isinstance(k, str) else repr(k) for k in unknown]
    names = [t if len(t) <= 40 else t[:37] + "..." for t in texts]
    moved = [f"{k} belongs in {elsewhere[k]}" for k in unknown if elsewhere and k in elsewhere]
    hint = f" ({'; '.join(moved)})" if moved else ""
    noun = "field" if len(unknown) == 1 else "fields"
    raise _error(f"unknown {noun} {listed(names)}{hint}; {what} has the fields {list(known)}", field)


def joint_names(value, field: str = "joints", allow_empty: bool = False) -> list[str]:
    """A document's joint names: a list of at most ``MAX_JOINTS`` distinct names, each one that
    ``check_joint_name`` accepts, checked in time linear in their number. Errors name ``field`` (the
    list) or ``field[i]`` (one name)."""
    if not isinstance(value, list) or not all(isinstance(n, str) for n in value):
        raise _error("must be a list of joint names (strings)", field)
    if not value and not allow_empty:
        raise _error("must be a non-empty list of joint names", field)
    if len(value) > MAX_JOINTS:
        raise _error(f"{len(value)} joints is more than the limit of {MAX_JOINTS}", field)
    for i, name in enumerate(value):
        try:
            check_joint_name(name)
        except ValueError as exc:
            raise _error(str(exc), f"{field}[{i}]") from None
    if len(set(value)) != len(value):
        dupes = sorted(n for n, k in Counter(value).items() if k > 1)
        raise _error(f"duplicate joint names {listed(dupes)}", field)
    return value


def listed(names: list[str], most: int = 10) -> str:
    """``names`` for an error message, the first ``most`` of them and how many more."""
    shown = repr(list(names[:most]))
    return shown if len(names) <= most else f"{shown[:-1]}, ... and {len(names) - most} more]"


def text_option(doc: dict, key: str, default: str) -> str:
    """``doc[key]`` (``default`` when absent), which must be a string; else an error naming ``key``."""
    value = doc.get(key, default)
    if not isinstance(value, str):
        raise _error(f"must be a string, got {value!r}", key)
    return value


def euler_options(doc: dict, fmt: str) -> tuple[str, bool]:
    """``(euler_order, degrees)`` of a document, checked when ``fmt`` is ``euler``; errors name the field."""
    order, angle_units = doc.get("euler_order", "ZXY"), doc.get("angle_units", "deg")
    if fmt == "euler":
        if angle_units not in ("deg", "rad"):
            raise _error(f"must be 'deg' or 'rad', got {angle_units!r}", "angle_units")
        if not isinstance(order, str) or order.upper() not in VALID_ORDERS:
            raise _error(f"must be an Euler order like 'ZXY', got {order!r}", "euler_order")
    return order, angle_units == "deg"


def _has_bool(value) -> bool:
    """True if a nested list holds a boolean (numpy would silently read it as 0 or 1)."""
    if isinstance(value, bool):
        return True
    if isinstance(value, (list, tuple)):
        return (
            any(_has_bool(v) for v in value)
            if value and isinstance(value[0], (list, tuple))
            else any(isinstance(v, bool) for v in value)
        )
    return False


def _shape_text(shape: tuple) -> str:
    return "(" + ", ".join("T" if s is None else str(s) for s in shape) + ")"


def rotations_to_quat(
    values: np.ndarray, fmt: str, field: str, euler_order: str = "ZXY", degrees: bool = True
) -> np.ndarray:
    """Rotations (..., *format shape) in ``fmt`` -> unit wxyz quaternions (..., 4); errors name the element."""
    if fmt in ("quat_wxyz", "quat_xyzw"):
        q = values if fmt == "quat_wxyz" else values[..., [3, 0, 1, 2]]
        norms = np.linalg.norm(q, axis=-1)
        bad = np.argwhere(np.abs(norms - 1.0) > QUAT_NORM_TOLERANCE)
        if len(bad):
            idx = "".join(f"[{int(i)}]" for i in bad[0])
            n = float(norms[tuple(bad[0])])
            what = "zero quaternion" if n < 1e-8 else f"quaternion has norm {n:.6g}, expected 1"
            raise _error(what, field + idx)
        return q / norms[..., None]
    t = torch.from_numpy(values)
    if fmt == "matrix":
        R = t
    elif fmt == "6d":
        a, b = t[..., :3], t[..., 3:]
        parallel = torch.linalg.cross(a, b, dim=-1).norm(dim=-1) < 1e-6 * a.norm(dim=-1)
        bad = torch.nonzero((a.norm(dim=-1) < 1e-6) | parallel)
        if len(bad):
            idx = "".join(f"[{int(i)}]" for i in bad[0])
            raise _error("degenerate 6D rotation (a zero first half, or halves parallel)", field + idx)
        R = sixd_to_matrix(t)
    elif fmt == "euler":
        R = euler_to_matrix(t, euler_order, degrees=degrees)
    else:
        raise _error(
            f"unknown rotation_format {fmt!r}; use one of {sorted(ROTATION_FORMATS)}", "rotation_format"
        )
    if fmt == "matrix":
        err = (R @ R.transpose(-1, -2) - torch.eye(3, dtype=R.dtype)).abs().amax(dim=(-1, -2))
        det = torch.linalg.det(R)
        bad = torch.nonzero((err > 1e-3) | (det < 0))
        if len(bad):
            idx = "".join(f"[{int(i)}]" for i in bad[0])
            raise _error("not a rotation matrix (must be orthonormal with determinant +1)", field + idx)
    return matrix_to_quat(R).numpy()


def quat_to_format(q: np.ndarray, fmt: str, euler_order: str = "ZXY") -> np.ndarray:
    """Unit wxyz quaternions (..., 4) -> rotations in ``fmt`` (degrees for Euler)."""
    if fmt == "quat_wxyz":
        return q
    if fmt == "quat_xyzw":
        return q[..., [1, 2, 3, 0]]
    R = quat_to_matrix(torch.from_numpy(q))
    if fmt == "matrix":
        return R.numpy()
    if fmt == "6d":
        return matrix_to_sixd(R).numpy()
    if fmt == "euler":
        from nemf_core.rotations import matrix_to_euler

        return matrix_to_euler(R, euler_order, degrees=True).numpy()
    raise ValueError(f"unknown rotation_format {fmt!r}; use one of {sorted(ROTATION_FORMATS)}")


def skeleton_from_doc(doc: dict, units: str) -> Skeleton:
    """The skeleton of a document's ``joints`` and ``skeleton`` block, in ``units``; errors name the field."""
    names = doc["joints"]
    block = doc["skeleton"]
    if not isinstance(block, dict):
        raise _error("must be an object", "skeleton")
    J = len(names)
    for key in ("parents", "offsets"):
        if key not in block:
            raise _error("is required in the skeleton block", f"skeleton.{key}")
    parents = block["parents"]
    if not isinstance(parents, (list, tuple)) or len(parents) != J:
        raise _error(
            f"must be a list of {J} parent indices (one per joint, -1 for the root)", "skeleton.parents"
        )
    for j, p in enumerate(parents):
        integer(p, f"skeleton.parents[{j}]", -1, J - 1, "a joint index (-1 for the root)")
    offsets = numeric_array(block["offsets"], (J, 3), "skeleton.offsets")
    ends = block.get("end_sites", [])
    if isinstance(ends, list) and len(ends) > MAX_END_SITES:
        raise _error(f"{len(ends)} End Sites is more than the limit of {MAX_END_SITES}", "skeleton.end_sites")
    if not isinstance(ends, list) or not all(isinstance(e, dict) for e in ends):
        raise _error("must be a list of {joint, offset} objects", "skeleton.end_sites")
    up_axis = block.get("up_axis", "y")
    if not isinstance(up_axis, str):
        raise _error(f"must be a string, got {up_axis!r}", "skeleton.up_axis")
    end_offsets = [
        numeric_array(e.get("offset"), (3,), f"skeleton.end_sites[{i}].offset") for i, e in enumerate(ends)
    ]
    try:
        return Skeleton.from_dict(
            {
                "joints": names,
                "parents": parents,
                "offsets": offsets,
                "end_sites": [{"joint": e.get("joint"), "offset": o} for e, o in zip(ends, end_offsets)],
                "euler_orders": block.get("euler_orders", ()),
                "units": units,
                "up_axis": up_axis,
            }
        )
    except (ValueError, TypeError) as exc:
        raise _error(str(exc), "skeleton") from None


def from_dict(doc: dict, skeleton: Skeleton | None = None) -> Motion:
    """Build a Motion from a parsed JSON motion document.

    With ``skeleton`` given, the document's joints are matched to it by name (any order; all joints are
    required) and its lengths are converted to the skeleton's units; a ``skeleton`` block in the
    document is then ignored. Errors are MotionFormatError naming the field.
    """
    if not isinstance(doc, dict):
        raise _error("a JSON motion must be an object")
    check_fields(doc, MOTION_FIELDS, "a JSON motion document", IN_THE_SKELETON)
    for key in ("fps", "joints", "root_positions", "rotations"):
        if key not in doc:
            raise _error("is required", key)
    fps = frame_rate(doc["fps"])
    names = joint_names(doc["joints"])
    units = text_option(doc, "units", "m")
    try:
        unit_factor(units, "m")
    except ValueError as exc:
        raise _error(str(exc), "units") from None
    fmt = text_option(doc, "rotation_format", "quat_wxyz")
    if fmt not in ROTATION_FORMATS:
        raise _error(
            f"unknown rotation_format {fmt!r}; use one of {sorted(ROTATION_FORMATS)}", "rotation_format"
        )
    euler = euler_options(doc, fmt)
    J = len(names)
    root = numeric_array(doc["root_positions"], (None, 3), "root_positions")
    T = root.shape[0]
    raw = numeric_array(doc["rotations"], (T, J, *ROTATION_FORMATS[fmt]), "rotations")
    quats = rotations_to_quat(raw, fmt, "rotations", *euler)
    trans = None
    if doc.get("joint_translations") is not None:
        trans = numeric_array(doc["joint_translations"], (T, J, 3), "joint_translations")

    if skeleton is None:
        if "skeleton" not in doc:
            raise _error("is required when no skeleton is given (parents and offsets)", "skeleton")
        sk = skeleton_from_doc(doc, units)
        return Motion(
            skeleton=sk, rotations=quats, root_positions=root, fps=float(fps), joint_translations=trans
        )

    order = _order_on(names, skeleton)
    k = unit_factor(units, skeleton.units)
    return Motion(
        skeleton=skeleton,
        rotations=quats[:, order],
        root_positions=root * k,
        fps=float(fps),
        joint_translations=None if trans is None else trans[:, order] * k,
    )


def _order_on(names: list[str], skeleton: Skeleton) -> list[int]:
    """For each of the skeleton's joints, its index in the document's distinct ``names``, which must be
    the same joints; errors name ``joints``."""
    unknown = [n for n in names if n not in skeleton.index_of]
    if unknown:
        raise _error(f"unknown joints {listed(unknown)}; the skeleton has {list(skeleton.names)}", "joints")
    position = {n: i for i, n in enumerate(names)}
    missing = [n for n in skeleton.names if n not in position]
    if missing:
        raise _error(f"missing joints {listed(missing)}", "joints")
    return [position[n] for n in skeleton.names]


def to_dict(
    motion: Motion,
    rotation_format: str = "quat_wxyz",
    include_skeleton: bool = True,
    decimals: int | None = 7,
) -> dict:
    """JSON-ready document for a motion (rotations local, root in world space, the skeleton's units)."""
    sk = motion.skeleton

    def rounded(a: np.ndarray):
        return (np.round(a, decimals) if decimals is not None else a).tolist()

    doc = {
        "fps": motion.fps,
        "joints": list(sk.names),
        "units": sk.units,
        "rotation_format": rotation_format,
        "root_positions": rounded(motion.root_positions),
        "rotations": rounded(quat_to_format(motion.rotations, rotation_format)),
    }
    if rotation_format == "euler":
        doc["euler_order"], doc["angle_units"] = "ZXY", "deg"
    if include_skeleton:
        block = sk.to_dict()
        doc["skeleton"] = {
            k: block[k] for k in ("parents", "offsets", "end_sites", "euler_orders", "up_axis")
        }
    if motion.joint_translations is not None:
        doc["joint_translations"] = rounded(motion.joint_translations)
    return doc


def loads(text: str, skeleton: Skeleton | None = None) -> Motion:
    """Parse JSON motion text; invalid JSON names its line."""
    return from_dict(parse_json(text), skeleton=skeleton)


def parse_json(text: str):
    """JSON text parsed, NaN and Infinity refused; invalid JSON names its line, and an integer too long
    for Python to read (over ``sys.get_int_max_str_digits()`` digits) is a MotionFormatError too."""
    try:
        return json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise MotionFormatError(f"invalid JSON: {exc.msg} (column {exc.colno})", line=exc.lineno) from None
    except MotionFormatError:
        raise
    except ValueError:  # int("1" * 5000): Python's limit on the digits of an integer read from text
        raise MotionFormatError(
            f"invalid JSON: an integer of more than {sys.get_int_max_str_digits()} digits"
        ) from None


def _reject_constant(name: str):
    raise MotionFormatError(f"{name} is not a valid number (numbers must be finite)")


def load(path: str | Path, skeleton: Skeleton | None = None) -> Motion:
    """Read a JSON motion file."""
    try:
        return loads(Path(path).read_text(encoding="utf-8"), skeleton=skeleton)
    except UnicodeDecodeError as exc:
        raise MotionFormatError(
            f"not UTF-8 text ({exc.reason} at byte {exc.start})", source=str(path)
        ) from None
    except MotionFormatError as err:
        raise MotionFormatError(err.reason, line=err.line, field=err.field, source=str(path)) from None


def save(motion: Motion, path: str | Path, rotation_format: str = "quat_wxyz") -> None:
    """Write a JSON motion file (compact, with the skeleton block)."""
    Path(path).write_text(json.dumps(to_dict(motion, rotation_format)), encoding="utf-8")
