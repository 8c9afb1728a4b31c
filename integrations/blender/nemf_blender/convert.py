"""Armature keys to the service's documents and results back to bone values, without bpy.

Conventions. Blender keeps a bone's rest orientation in armature space (``bone.matrix_local``: rotation
R, head h) and poses it by a basis rotation Q and location l expressed in that rest frame
(``pose_bone.matrix_basis``); the posed armature-space rotation is G = G_parent R_parent^-1 R Q. The
service's rigs have rest frames aligned with the world and local rotations L relative to the parent:
W = G R^-1 and L = W_parent^-1 W. Both together give L = R Q R^-1 for every bone, root included: a
bone's service rotation is its basis rotation written in armature axes, whatever its parent. The root's
world position is h + R l. Lengths are armature units times ``metres_per_unit``. Quaternions are
wxyz, as in mathutils and the service. Only rotations and the root's location go to the service; other
channels stay in Blender.

Documents go Y up (``SENT_UP_AXIS``): a Z-up armature (Blender's way) is turned a quarter turn about X
on the way out and back on the way in (``rig_of`` turns the rest pose, which turns everything else). The
service takes Z-up documents too, but treats keyframes on a rig with its model's joint names and parents
as on the model's own skeleton, whose up axis is Y, whatever the document's ``skeleton`` block says.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

TASKS = {"inbetween": ("/v1/inbetween", "keyframes"), "reconstruct": ("/v1/reconstruct", "motion")}
"""Task name -> (endpoint, the request field of its document)."""
UNIT_METRES = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254, "ft": 0.3048}
SENT_UP_AXIS = "y"
TO_SENT_FRAME = {"y": (1.0, 0.0, 0.0, 0.0), "z": (math.sqrt(0.5), -math.sqrt(0.5), 0.0, 0.0)}
"""Armature up axis -> the rotation from armature space to the documents' Y-up world."""
UP_TOLERANCE = 0.999
"""Cosine between the world's up and an armature axis for that axis to count as up (2.6 degrees)."""


class ConversionError(ValueError):
    """An armature, a frame range, a rig map or a result that cannot be converted; the message says why."""


# -- quaternions (wxyz) -----------------------------------------------------------------------------


def quat_multiply(a: Quat, b: Quat) -> Quat:
    """The Hamilton product a b (b applied first)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_inverse(q: Quat) -> Quat:
    """The inverse of a unit quaternion (its conjugate)."""
    return (q[0], -q[1], -q[2], -q[3])


def quat_normalized(q: Iterable[float]) -> Quat:
    w, x, y, z = (float(c) for c in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if n < 1e-12:
        raise ConversionError("zero quaternion")
    return (w / n, x / n, y / n, z / n)


def quat_rotate(q: Quat, v: Vec3) -> Vec3:
    """The vector v rotated by the unit quaternion q."""
    _, x, y, z = quat_multiply(quat_multiply(q, (0.0, *v)), quat_inverse(q))
    return (x, y, z)


def service_rotation(rest: Quat, basis: Quat) -> Quat:
    """A bone's basis rotation Q -> its service (parent-relative, world-aligned rest) rotation R Q R^-1."""
    return quat_normalized(quat_multiply(quat_multiply(rest, basis), quat_inverse(rest)))


def basis_rotation(rest: Quat, rotation: Quat) -> Quat:
    """A service rotation L -> the bone's basis rotation R^-1 L R (the inverse of ``service_rotation``)."""
    return quat_normalized(quat_multiply(quat_multiply(quat_inverse(rest), rotation), rest))


def same_hemisphere(previous: Quat | None, q: Quat) -> Quat:
    """q or -q, whichever is nearer ``previous`` (the same rotation; curves between them stay short)."""
    if previous is not None and sum(a * b for a, b in zip(previous, q)) < 0:
        return (-q[0], -q[1], -q[2], -q[3])
    return q


# -- the rig ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RestBone:
    """One bone at rest, in armature space and armature units: head and tail positions, and the rest
    orientation (``bone.matrix_local``'s rotation, wxyz)."""

    name: str
    parent: str | None
    head: Vec3
    tail: Vec3
    rotation: Quat


@dataclass(frozen=True)
class Rig:
    """The bones sent to the service, parents first, ``bones[0]`` the root, at rest in the documents'
    Y-up world (``rig_of`` turns the armature's rest pose there); ``up_axis`` is the armature's."""

    bones: tuple[RestBone, ...]
    metres_per_unit: float = 1.0
    up_axis: str = "z"

    @property
    def names(self) -> list[str]:
        return [b.name for b in self.bones]

    @property
    def root(self) -> RestBone:
        return self.bones[0]


@dataclass(frozen=True)
class Pose:
    """A pose as Blender keys it: each bone's basis rotation (wxyz) and the root bone's basis location
    (armature units, in the root's rest frame)."""

    rotations: dict[str, Quat]
    root_location: Vec3


def rig_of(bones: Iterable[RestBone], metres_per_unit: float = 1.0, up_axis: str = "z") -> Rig:
    """The hierarchy under the armature's main root (the root bone with the most descendants; the first
    such), parents first in the armature's order, turned from the armature's ``up_axis`` to Y up. Other
    root bones and their children are not sent."""
    bones = list(bones)
    if not bones:
        raise ConversionError("the armature has no bones")
    if not metres_per_unit > 0:
        raise ConversionError(f"metres per armature unit must be positive, got {metres_per_unit!r}")
    if up_axis not in ("y", "z"):
        raise ConversionError(f"up axis must be 'y' or 'z', got {up_axis!r}")
    children: dict[str | None, list[RestBone]] = {}
    for bone in bones:
        children.setdefault(bone.parent, []).append(bone)
    roots = children.get(None, [])
    if not roots:
        raise ConversionError("the armature has no root bone (every bone has a parent)")
    subtrees = [_subtree(root, children) for root in roots]
    best = max(subtrees, key=len)
    turn = TO_SENT_FRAME[up_axis]
    turned = [_turned(b, turn) for b in best]
    return Rig(tuple(turned), float(metres_per_unit), up_axis)


def _turned(bone: RestBone, turn: Quat) -> RestBone:
    """``bone`` with its rest pose turned by ``turn`` (about the armature's origin)."""
    rotation = quat_normalized(quat_multiply(turn, bone.rotation))
    head, tail = quat_rotate(turn, bone.head), quat_rotate(turn, bone.tail)
    return RestBone(bone.name, bone.parent, head, tail, rotation)


def _subtree(root: RestBone, children: Mapping[str | None, list[RestBone]]) -> list[RestBone]:
    """``root`` and its descendants, depth first, each parent before its children."""
    order, stack = [], [root]
    while stack:
        bone = stack.pop()
        order.append(bone)
        stack.extend(reversed(children.get(bone.name, [])))
    return order


def up_axis_of(world_up: Vec3) -> str:
    """``"z"`` or ``"y"``: the armature axis along the world's up (given in armature axes)."""
    n = math.sqrt(sum(c * c for c in world_up))
    if n < 1e-12:
        raise ConversionError("the armature object has a zero scale")
    x, y, z = (c / n for c in world_up)
    if z > UP_TOLERANCE:
        return "z"
    if y > UP_TOLERANCE:
        return "y"
    raise ConversionError(
        f"the world's up is ({x:.3f}, {y:.3f}, {z:.3f}) in the armature's axes; the service takes rigs "
        "with their Z or Y axis up: rotate the armature object so that one of them points up"
    )


def _scaled(v: Iterable[float], k: float) -> list[float]:
    return [float(c) * k for c in v]


def _minus(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def skeleton_block(rig: Rig) -> dict:
    """The document's ``skeleton`` block: parents, offsets from the parent's head in metres (the root's
    from the armature's origin), an end site at each leaf bone's tail, and the up axis."""
    index = {name: i for i, name in enumerate(rig.names)}
    k = rig.metres_per_unit
    parents, offsets, end_sites = [], [], []
    for bone in rig.bones:
        parent = rig.bones[index[bone.parent]] if bone.parent is not None else None
        parents.append(-1 if parent is None else index[parent.name])
        offsets.append(_scaled(bone.head if parent is None else _minus(bone.head, parent.head), k))
    has_children = {p for p in parents if p >= 0}
    for i, bone in enumerate(rig.bones):
        if i not in has_children:
            end_sites.append({"joint": bone.name, "offset": _scaled(_minus(bone.tail, bone.head), k)})
    return {"parents": parents, "offsets": offsets, "end_sites": end_sites, "up_axis": SENT_UP_AXIS}


def root_position(rig: Rig, location: Vec3) -> list[float]:
    """The root bone's basis location -> its world position in metres: (h + R l) * metres_per_unit."""
    moved = quat_rotate(rig.root.rotation, location)
    return _scaled((rig.root.head[i] + moved[i] for i in range(3)), rig.metres_per_unit)


def root_location(rig: Rig, position: Iterable[float]) -> Vec3:
    """A world position in metres -> the root bone's basis location R^-1 (p / metres_per_unit - h)."""
    p = _scaled(position, 1.0 / rig.metres_per_unit)
    return quat_rotate(quat_inverse(rig.root.rotation), _minus(tuple(p), rig.root.head))


def service_pose(rig: Rig, pose: Pose) -> tuple[list[float], list[list[float]]]:
    """(root position in metres, one service rotation per bone in ``rig`` order) of a Blender pose."""
    missing = [b.name for b in rig.bones if b.name not in pose.rotations]
    if missing:
        raise ConversionError(f"the pose has no rotation for bones {missing}")
    rotations = [list(service_rotation(b.rotation, pose.rotations[b.name])) for b in rig.bones]
    return root_position(rig, pose.root_location), rotations


# -- documents --------------------------------------------------------------------------------------


def _document_head(rig: Rig, fps: float) -> dict:
    if not fps > 0:
        raise ConversionError(f"the frame rate must be positive, got {fps!r}")
    return {"fps": float(fps), "joints": rig.names, "units": "m", "rotation_format": "quat_wxyz"}


def keyframe_document(rig: Rig, fps: float, start: int, end: int, keys: Mapping[int, Pose]) -> dict:
    """The keyframe document of the keys at scene frames ``keys`` within [start, end]: every bone and the
    root at each, frame numbers counted from ``start``, with the rig's skeleton block."""
    frames = sorted(f for f in keys if start <= f <= end)
    if end < start:
        raise ConversionError(f"the frame range {start}-{end} is empty")
    if not frames:
        raise ConversionError(f"no keys in the frame range {start}-{end}")
    keyframes = []
    for f in frames:
        position, rotations = service_pose(rig, keys[f])
        keyframes.append({"frame": f - start, "root_position": position, "rotations": rotations})
    return {
        **_document_head(rig, fps),
        "length": end - start + 1,
        "skeleton": skeleton_block(rig),
        "keyframes": keyframes,
    }


def motion_document(rig: Rig, fps: float, poses: list[Pose]) -> dict:
    """The JSON motion of ``poses`` (one per frame), with the rig's skeleton block."""
    if not poses:
        raise ConversionError("no frames to send")
    converted = [service_pose(rig, p) for p in poses]
    return {
        **_document_head(rig, fps),
        "root_positions": [c[0] for c in converted],
        "rotations": [c[1] for c in converted],
        "skeleton": skeleton_block(rig),
    }


def request_body(task: str, document: dict, iterations: int | None, rig=None) -> dict:
    """The wrapped request of ``task`` (a name in ``TASKS``) on ``document``: results in metres, Y up,
    wxyz quaternions; ``iterations`` None leaves the service's default; ``rig``
    None is the service's ``"auto"``, else a preset name or a map {model joint: bone}."""
    if task not in TASKS:
        raise ConversionError(f"unknown task {task!r}; use one of {sorted(TASKS)}")
    body = {
        TASKS[task][1]: document,
        "rig": "auto" if rig is None else rig,
        "out_units": "m",
        "out_up_axis": SENT_UP_AXIS,
        "rotation_format": "quat_wxyz",
    }
    if iterations is not None:
        body["iterations"] = int(iterations)
    return body


def rig_option(preset: str, map_text: str | None) -> str | dict[str, str]:
    """The request's ``rig``: the map in ``map_text`` (a JSON object {model joint: bone}) where given,
    else ``preset`` (``auto`` or a preset name)."""
    if not map_text:
        return preset or "auto"
    try:
        rig_map = json.loads(map_text)
    except json.JSONDecodeError as exc:
        raise ConversionError(f"the rig map is not valid JSON: {exc.msg} (line {exc.lineno})") from None
    if not isinstance(rig_map, dict) or not rig_map:
        raise ConversionError('a rig map is a JSON object {model joint: bone}, e.g. {"Hips": "pelvis"}')
    bad = [k for k, v in rig_map.items() if not isinstance(v, str) or not v]
    if bad:
        raise ConversionError(f"the rig map's values must be bone names; not for {bad}")
    return rig_map


# -- results ----------------------------------------------------------------------------------------


def result_motion(result: dict) -> dict:
    """The motion document of a job's result (``{"motion": ...}``, or the document itself)."""
    motion = result.get("motion", result) if isinstance(result, dict) else None
    if not isinstance(motion, dict) or "rotations" not in motion or "root_positions" not in motion:
        raise ConversionError("the service's result holds no motion (root_positions and rotations)")
    return motion


def poses_of_result(rig: Rig, result: dict) -> list[Pose]:
    """The result's frames as Blender poses of ``rig``'s bones (basis rotations, root location); the
    quaternions of each bone kept in one hemisphere from frame to frame."""
    motion = result_motion(result)
    if motion.get("rotation_format", "quat_wxyz") != "quat_wxyz":
        raise ConversionError(f"the result's rotations are {motion.get('rotation_format')!r}, not quat_wxyz")
    units = motion.get("units", "m")
    if units not in UNIT_METRES:
        raise ConversionError(f"the result has unknown units {units!r}")
    up = (motion.get("skeleton") or {}).get("up_axis", SENT_UP_AXIS)
    if up != SENT_UP_AXIS:
        raise ConversionError(f"the result is {up!r} up; the add-on asked for {SENT_UP_AXIS!r}")
    joints = list(motion.get("joints", []))
    column = {name: i for i, name in enumerate(joints)}
    missing = [n for n in rig.names if n not in column]
    if missing:
        raise ConversionError(f"the result has no values for bones {missing}")
    k = UNIT_METRES[units]
    poses, previous = [], dict.fromkeys(rig.names)
    for position, rotations in zip(motion["root_positions"], motion["rotations"]):
        pose_rotations = {}
        for bone in rig.bones:
            q = basis_rotation(bone.rotation, quat_normalized(rotations[column[bone.name]]))
            pose_rotations[bone.name] = previous[bone.name] = same_hemisphere(previous[bone.name], q)
        poses.append(Pose(pose_rotations, root_location(rig, _scaled(position, k))))
    return poses


def key_frames(frames: Iterable[float], start: int, end: int) -> list[int]:
    """The scene frames of keys (``keyframe_points``' times, rounded to whole frames) within [start, end],
    sorted, each once."""
    return sorted({int(round(f)) for f in frames if start - 0.5 <= f < end + 0.5})


def action_name(original: str | None, task: str) -> str:
    """The name of the new action: ``<original>_nemf_<task>``."""
    return f"{original or 'Armature'}_nemf_{task}"
