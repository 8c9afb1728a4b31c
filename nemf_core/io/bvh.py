"""BVH files for any skeleton: any Euler order per joint, 3 or 6 channels, End Sites, any frame time.

Reading conventions (stated here once):

- A joint's position channels, when present, *replace* its OFFSET as the translation from its parent
  (this is what exporters that write 6 channels everywhere mean: their values repeat the offsets).
- Position channels on non-root joints that stay constant over the file (within ``FOLD_TOLERANCE`` file
  units) are folded into the skeleton's offsets; animated ones are kept in ``Motion.joint_translations``
  and written back as position channels.
- The root's position channels are its world position; a root without them stays at its OFFSET.
- The frame rate is 1 / Frame Time, snapped to an integer when within 1e-4 of one (``0.0333333``).
- Rotation channels are intrinsic Euler angles in degrees, in the order listed (see ``nemf_core.rotations``).
- Lengths carry no unit in BVH; ``units`` (default centimetres) and ``up_axis`` (default y) label them.

A malformed file raises :class:`~nemf_core.errors.BVHError` with the 1-based line number; so do more than
``MAX_JOINTS`` joints or ``MAX_END_SITES`` End Sites (at the first one over the limit), a joint name that
``check_joint_name`` refuses and any number over ``MAX_ABS_VALUE`` in magnitude. Reading and writing take
time linear in the file and walk the hierarchy without recursion.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from nemf_core.errors import BVHError
from nemf_core.io.formats import FPS_RANGE, MAX_ABS_VALUE, MAX_END_SITES
from nemf_core.motion.motion import Motion
from nemf_core.motion.skeleton import FOLD_TOLERANCE, MAX_JOINTS, Skeleton, check_joint_name
from nemf_core.rotations import euler_to_matrix, matrix_to_euler, matrix_to_quat, quat_to_matrix

_AXES = "XYZ"
_FRAMES = re.compile(r"^\s*Frames\s*:\s*(\S+)\s*$", re.IGNORECASE)
_FRAME_TIME = re.compile(r"^\s*Frame\s+Time\s*:\s*(\S+)\s*$", re.IGNORECASE)


@dataclass
class _Joint:
    name: str
    parent: int
    line: int
    index: int
    offset: np.ndarray | None = None
    channels: list[str] = field(default_factory=list)


@dataclass
class _EndSite:
    parent: int
    line: int
    offset: np.ndarray | None = None


@dataclass
class _Hierarchy:
    joints: list[_Joint]
    end_sites: list[_EndSite]
    next_line: int  # 0-based index of the line after MOTION


def _number_problem(token: str) -> str | None:
    """Why a number of the file cannot be used (not a number, not finite, over ``MAX_ABS_VALUE`` in
    magnitude), or None."""
    try:
        value = float(token)
    except ValueError:
        return "not a number"
    if not math.isfinite(value):
        return "non-finite"
    if abs(value) > MAX_ABS_VALUE:
        return f"over {MAX_ABS_VALUE:g} in magnitude"
    return None


def _floats(tokens: list[str], count: int, line: int, what: str) -> np.ndarray:
    if len(tokens) != count:
        raise BVHError(f"{what} needs {count} numbers, got {len(tokens)}", line=line)
    for t in tokens:
        why = _number_problem(t)
        if why is not None:
            raise BVHError(f"{what} has a value that is {why}: {' '.join(tokens)!r}", line=line)
    return np.array([float(t) for t in tokens])


def _parse_channels(tokens: list[str], line: int) -> list[str]:
    if not tokens:
        raise BVHError("CHANNELS needs a count", line=line)
    try:
        n = int(tokens[0])
    except ValueError:
        raise BVHError(f"CHANNELS count {tokens[0]!r} is not an integer", line=line) from None
    names = tokens[1:]
    if len(names) != n:
        raise BVHError(f"CHANNELS says {n} channels but lists {len(names)}", line=line)
    out = []
    for name in names:
        axis, kind = name[:1].upper(), name[1:].lower()
        if axis not in _AXES or kind not in ("position", "rotation"):
            raise BVHError(f"unknown channel {name!r}", line=line)
        out.append(axis + kind)
    if len(set(out)) != len(out):
        raise BVHError(f"repeated channel in {' '.join(names)!r}", line=line)
    for kind in ("position", "rotation"):
        k = sum(c.endswith(kind) for c in out)
        if k not in (0, 3):
            raise BVHError(f"a joint needs 0 or 3 {kind} channels, got {k}", line=line)
    return out


def _joint_name(words: list[str], key: str, line: int) -> str:
    """The name of a ROOT or JOINT line (its words after the keyword), checked by ``check_joint_name``."""
    name = " ".join(words)
    if not name:
        raise BVHError(f"{key} needs a name", line=line)
    try:
        return check_joint_name(name)
    except ValueError as exc:
        raise BVHError(str(exc), line=line) from None


class _HierarchyReader:
    """The HIERARCHY block, one line at a time, in O(1) per line: joints and End Sites in file order,
    parents by index, the open blocks on a stack (no recursion, so any depth reads)."""

    def __init__(self) -> None:
        self.joints: list[_Joint] = []
        self.ends: list[_EndSite] = []
        self.names: set[str] = set()
        self.stack: list[_Joint | _EndSite] = []
        self.pending: _Joint | _EndSite | None = None  # a block whose '{' is still to come

    def read(self, tokens: list[str], line: int) -> bool:
        """Take one non-blank line after HIERARCHY (its words); True at MOTION, the hierarchy complete."""
        opens = tokens[-1] == "{" and len(tokens) > 1
        if opens:
            tokens = tokens[:-1]
        key = tokens[0].upper()
        if self.pending is not None and key not in ("{", "ROOT", "JOINT"):
            raise BVHError(f"expected '{{' after the block started at line {self.pending.line}", line=line)
        if key == "MOTION":
            self._finish(line)
            return True
        handler = self._HANDLERS.get(key)
        if handler is None:
            raise BVHError(f"unexpected {tokens[0]!r} in the hierarchy", line=line)
        handler(self, tokens, line)
        if opens:
            self._open(tokens, line)
        return False

    def _in_joint(self) -> bool:
        return bool(self.stack) and isinstance(self.stack[-1], _Joint)

    def _joint(self, tokens: list[str], line: int) -> None:
        key = tokens[0].upper()
        if self.pending is not None:
            raise BVHError("expected '{' before a new joint", line=line)
        if key == "ROOT" and (self.joints or self.stack):
            raise BVHError("only one ROOT is supported", line=line)
        if key == "JOINT" and not self._in_joint():
            raise BVHError("JOINT outside a joint block", line=line)
        if len(self.joints) == MAX_JOINTS:
            raise BVHError(f"more than {MAX_JOINTS} joints, the limit", line=line)
        name = _joint_name(tokens[1:], key, line)
        if name in self.names:
            raise BVHError(f"duplicate joint name {name!r}", line=line)
        self.names.add(name)
        parent = self.stack[-1].index if self.stack else -1
        self.pending = _Joint(name=name, parent=parent, line=line, index=len(self.joints))
        self.joints.append(self.pending)

    def _end_site(self, tokens: list[str], line: int) -> None:
        if not self._in_joint():
            raise BVHError("End Site outside a joint block", line=line)
        if len(self.ends) == MAX_END_SITES:
            raise BVHError(f"more than {MAX_END_SITES} End Sites, the limit", line=line)
        self.pending = _EndSite(parent=self.stack[-1].index, line=line)
        self.ends.append(self.pending)

    def _open(self, tokens: list[str], line: int) -> None:
        if self.pending is None:
            raise BVHError("'{' without a joint or End Site before it", line=line)
        self.stack.append(self.pending)
        self.pending = None

    def _close(self, tokens: list[str], line: int) -> None:
        if not self.stack:
            raise BVHError("'}' without a matching '{'", line=line)
        item = self.stack.pop()
        if item.offset is None:
            raise BVHError(f"block opened at line {item.line} has no OFFSET", line=line)

    def _offset(self, tokens: list[str], line: int) -> None:
        if not self.stack:
            raise BVHError("OFFSET outside a block", line=line)
        self.stack[-1].offset = _floats(tokens[1:], 3, line, "OFFSET")

    def _channels(self, tokens: list[str], line: int) -> None:
        if not self._in_joint():
            raise BVHError("CHANNELS outside a joint block", line=line)
        self.stack[-1].channels = _parse_channels(tokens[1:], line)

    def _finish(self, line: int) -> None:
        if self.stack or self.pending is not None:
            raise BVHError("MOTION before the hierarchy's blocks are closed", line=line)
        if not self.joints:
            raise BVHError("the hierarchy has no joints", line=line)

    _HANDLERS = {
        "ROOT": _joint,
        "JOINT": _joint,
        "END": _end_site,
        "{": _open,
        "}": _close,
        "OFFSET": _offset,
        "CHANNELS": _channels,
    }


def _parse_hierarchy(lines: list[str]) -> _Hierarchy:
    reader = _HierarchyReader()
    seen_header = False
    for i, raw in enumerate(lines):
        tokens = raw.split()
        if not tokens:
            continue
        if seen_header:
            if reader.read(tokens, i + 1):
                return _Hierarchy(reader.joints, reader.ends, i + 1)
        elif tokens[0].upper() == "HIERARCHY":
            seen_header = True
        else:
            raise BVHError(f"expected HIERARCHY, got {raw.strip()[:40]!r}", line=i + 1)
    raise BVHError("file ends before MOTION" if seen_header else "empty file", line=max(len(lines), 1))


def _header_value(lines: list[str], i: int, pattern: re.Pattern, what: str) -> tuple[str, int]:
    while i < len(lines) and not lines[i].strip():
        i += 1
    if i >= len(lines):
        raise BVHError(f"file ends before the {what} line", line=len(lines))
    m = pattern.match(lines[i])
    if not m:
        raise BVHError(f"expected '{what}: ...', got {lines[i].strip()[:40]!r}", line=i + 1)
    return m.group(1), i + 1


def _parse_motion_block(lines: list[str], start: int, num_channels: int) -> tuple[np.ndarray, float]:
    """(T, C) channel values and the frame time in seconds."""
    value, i = _header_value(lines, start, _FRAMES, "Frames")
    try:
        num_frames = int(value)
        if num_frames < 0:
            raise ValueError
    except ValueError:
        raise BVHError(f"Frames must be a non-negative integer, got {value!r}", line=i) from None
    value, i = _header_value(lines, i, _FRAME_TIME, "Frame Time")
    try:
        frame_time = float(value)
    except ValueError:
        frame_time = float("nan")
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise BVHError(f"Frame Time must be a positive number of seconds, got {value!r}", line=i)
    lo, hi = FPS_RANGE  # as JSON motions
    if not 1 / hi <= frame_time <= 1 / lo:
        raise BVHError(
            f"Frame Time must be between {1 / hi:g} and {1 / lo:g} seconds ({lo:g} to {hi:g} fps), "
            f"got {value!r}",
            line=i,
        )
    rows: list[list[str]] = []
    for k in range(i, len(lines)):
        tokens = lines[k].split()
        if not tokens:
            continue
        if len(rows) == num_frames:
            raise BVHError(f"more frame lines than Frames: {num_frames}", line=k + 1)
        if len(tokens) != num_channels:
            raise BVHError(
                f"frame has {len(tokens)} values, the hierarchy has {num_channels} channels", line=k + 1
            )
        rows.append(tokens)
    if len(rows) < num_frames:
        raise BVHError(f"file has {len(rows)} frame lines, Frames says {num_frames}", line=len(lines))
    if not rows:
        return np.zeros((0, num_channels)), frame_time
    try:
        data = np.array(rows, dtype=np.float64)
    except ValueError:
        data = None
    if data is None or not np.isfinite(data).all() or np.abs(data).max(initial=0.0) > MAX_ABS_VALUE:
        _raise_bad_value(lines, i)
    return data, frame_time


def _raise_bad_value(lines: list[str], first: int) -> None:
    """BVHError at the first frame value (from line ``first``, 0-based) that ``_number_problem`` refuses."""
    frame = 0
    for k in range(first, len(lines)):
        tokens = lines[k].split()
        if not tokens:
            continue
        for t in tokens:
            why = _number_problem(t)
            if why is not None:
                raise BVHError(f"frame {frame} has a bad value {t!r} ({why})", line=k + 1)
        frame += 1
    raise BVHError("bad value in the frame data", line=first + 1)  # pragma: no cover


def loads(text: str, units: str = "cm", up_axis: str = "y", source: str | None = None) -> Motion:
    """Parse BVH text into a Motion (see the module docstring for conventions)."""
    lines = text.removeprefix("\ufeff").splitlines()
    try:
        hier = _parse_hierarchy(lines)
        num_channels = sum(len(j.channels) for j in hier.joints)
        data, frame_time = _parse_motion_block(lines, hier.next_line, num_channels)
        return _build_motion(hier, data, frame_time, units, up_axis)
    except BVHError as err:
        if source and not err.source:
            raise BVHError(err.reason, line=err.line, source=source) from None
        raise


def load(path: str | Path, units: str = "cm", up_axis: str = "y") -> Motion:
    """Read a BVH file. Raises BVHError (with path and line) when it is malformed."""
    path = Path(path)
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise BVHError(
            f"not UTF-8 text ({exc.reason} at byte {exc.start})", line=line, source=str(path)
        ) from None
    return loads(text, units=units, up_axis=up_axis, source=str(path))


def _build_motion(hier: _Hierarchy, data: np.ndarray, frame_time: float, units: str, up_axis: str) -> Motion:
    T, J = data.shape[0], len(hier.joints)
    offsets = np.stack([j.offset for j in hier.joints])
    translations = np.broadcast_to(offsets, (T, J, 3)).copy()
    orders, rotation_columns = [], []
    col = 0
    for j, joint in enumerate(hier.joints):
        cols = {name: col + k for k, name in enumerate(joint.channels)}
        col += len(joint.channels)
        rot_names = [c for c in joint.channels if c.endswith("rotation")]
        orders.append("".join(c[0] for c in rot_names) or "ZXY")
        rotation_columns.append([cols[c] for c in rot_names])
        if "Xposition" in cols:
            translations[:, j] = data[:, [cols[a + "position"] for a in _AXES]]
    rotations = _local_rotations(data, rotation_columns, orders)
    root_positions = translations[:, 0].copy()
    animated = (
        np.ptp(translations[:, 1:], axis=0).max(axis=-1) > FOLD_TOLERANCE if T else np.zeros(J - 1, bool)
    )
    if T:
        offsets[1:][~animated] = translations[0, 1:][~animated]
    skeleton = Skeleton(
        names=tuple(j.name for j in hier.joints),
        parents=tuple(j.parent for j in hier.joints),
        offsets=offsets,
        end_site_parents=tuple(e.parent for e in hier.end_sites),
        end_sites=np.array([e.offset for e in hier.end_sites]).reshape(-1, 3),
        euler_orders=tuple(orders),
        units=units,
        up_axis=up_axis,
    )
    if not T:
        root_positions = np.zeros((0, 3))
    return Motion(
        skeleton=skeleton,
        rotations=rotations,
        root_positions=root_positions,
        fps=fps_from_frame_time(frame_time),
        joint_translations=translations if animated.any() else None,
    )


def _local_rotations(data: np.ndarray, columns: list[list[int]], orders: list[str]) -> np.ndarray:
    """(T, J, 4) wxyz quaternions from the (T, C) channel values: joint j's Euler angles in degrees are the
    channels ``columns[j]`` (none: the identity), in ``orders[j]``; one conversion per order."""
    T, J = data.shape[0], len(orders)
    quats = np.zeros((T, J, 4))
    quats[..., 0] = 1.0
    for order in sorted(set(orders)):
        joints = [j for j in range(J) if orders[j] == order and columns[j]]
        if joints:
            angles = torch.from_numpy(data[:, [columns[j] for j in joints]])  # (T, n, 3)
            quats[:, joints] = matrix_to_quat(euler_to_matrix(angles, order, degrees=True)).numpy()
    return quats


def fps_from_frame_time(frame_time: float) -> float:
    """1 / frame_time, snapped to the nearest integer when within 1e-4 of it relatively (files write
    ``0.0333333`` for 30 fps)."""
    fps = 1.0 / frame_time
    return float(round(fps)) if round(fps) > 0 and abs(fps - round(fps)) < 1e-4 * fps else fps


MAX_INDENT = 32
"""Nesting levels the writer indents (two spaces each); deeper blocks stay at this indent, so that the
text of a deep chain grows linearly with its joints."""


def dumps(motion: Motion, decimals: int = 6) -> str:
    """BVH text for a motion: the root with 6 channels, other joints with 3 (6 where translations animate).
    Joints are written depth first, each with its children and then its End Sites; any depth writes (no
    recursion)."""
    sk, fmt = motion.skeleton, f"{{:.{decimals}f}}"
    animated = _animated_joints(motion)
    ends: list[list[np.ndarray]] = [[] for _ in range(sk.num_joints)]
    for p, offset in zip(sk.end_site_parents, sk.end_sites):
        ends[p].append(offset)
    out, written = ["HIERARCHY"], []
    for kind, j, depth in _blocks(sk):
        pad = "  " * min(depth, MAX_INDENT)
        if kind == "open":
            written.append(j)
            out += _joint_header(sk, j, animated[j], pad, fmt)
        else:
            out += _joint_footer(ends[j], pad, fmt)
    out += ["MOTION", f"Frames: {motion.num_frames}", f"Frame Time: {1.0 / motion.fps:.10f}"]
    values = _channel_values(motion, animated, written)
    out += [" ".join(fmt.format(x) for x in row) for row in values]
    return "\n".join(out) + "\n"


def _blocks(sk: Skeleton) -> Iterator[tuple[str, int, int]]:
    """``("open", joint, depth)`` and ``("close", joint, depth)`` in the order a BVH file nests its joint
    blocks, from the root (depth 0), walked with a stack."""
    todo = [("open", 0, 0)]
    while todo:
        kind, j, depth = todo.pop()
        yield kind, j, depth
        if kind == "open":
            todo.append(("close", j, depth))
            todo += [("open", c, depth + 1) for c in reversed(sk.children(j))]


def _joint_header(sk: Skeleton, j: int, animated: bool, pad: str, fmt: str) -> list[str]:
    """The lines that open joint ``j``'s block: name, brace, OFFSET, CHANNELS."""
    rot = " ".join(f"{a}rotation" for a in sk.euler_orders[j])
    channels = f"CHANNELS 6 Xposition Yposition Zposition {rot}" if animated else f"CHANNELS 3 {rot}"
    return [
        f"{pad}{'ROOT' if j == 0 else 'JOINT'} {sk.names[j]}",
        pad + "{",
        f"{pad}  OFFSET {_vector(sk.offsets[j], fmt)}",
        f"{pad}  {channels}",
    ]


def _joint_footer(end_sites: list[np.ndarray], pad: str, fmt: str) -> list[str]:
    """The lines that close a joint's block: its End Sites (offsets (3,) each), then the brace."""
    out = []
    for offset in end_sites:
        out += [f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET {_vector(offset, fmt)}", f"{pad}  }}"]
    return out + [pad + "}"]


def _vector(v: np.ndarray, fmt: str) -> str:
    return " ".join(fmt.format(x) for x in v)


def save(motion: Motion, path: str | Path, decimals: int = 6) -> None:
    """Write a motion as a BVH file."""
    Path(path).write_text(dumps(motion, decimals=decimals), encoding="utf-8")


def _animated_joints(motion: Motion) -> list[bool]:
    J = motion.skeleton.num_joints
    if motion.joint_translations is None:
        return [True] + [False] * (J - 1)
    spread = np.ptp(motion.joint_translations, axis=0).max(axis=-1) > FOLD_TOLERANCE
    spread |= (
        np.abs(motion.joint_translations[:1] - motion.skeleton.offsets).max(axis=(0, 2)) > FOLD_TOLERANCE
    )
    return [True] + [bool(s) for s in spread[1:]]


def _channel_values(motion: Motion, animated: list[bool], joint_order: list[int]) -> np.ndarray:
    """(T, C) channel values in the order ``dumps`` declares them (joints in ``joint_order``)."""
    angles = _euler_angles(motion)
    columns = []
    for j in joint_order:
        if animated[j]:
            columns.append(motion.root_positions if j == 0 else motion.joint_translations[:, j])
        columns.append(angles[:, j])
    return np.concatenate(columns, axis=1) if columns else np.zeros((motion.num_frames, 0))


def _euler_angles(motion: Motion) -> np.ndarray:
    """(T, J, 3) each joint's rotation as Euler angles in degrees, in its own order (one conversion per
    order)."""
    orders = motion.skeleton.euler_orders
    R = quat_to_matrix(torch.from_numpy(motion.rotations))  # (T, J, 3, 3)
    angles = np.zeros((*motion.rotations.shape[:2], 3))
    for order in sorted(set(orders)):
        joints = [j for j, o in enumerate(orders) if o == order]
        angles[:, joints] = matrix_to_euler(R[:, joints], order, degrees=True).numpy()
    return angles
