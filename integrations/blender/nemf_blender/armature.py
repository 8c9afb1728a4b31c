"""The armature's side (bpy): its rest pose as a ``convert.Rig``, its keys as poses, and a new action.

Poses are read by evaluating the scene at each frame (``scene.frame_set``) and taking each pose bone's
``matrix_basis``, so any rotation mode and any interpolation reads right. Results are written into a
copy of the armature's action: the channels the service returned (each sent bone's rotation, in the
bone's own rotation mode, and the root bone's location) are replaced within the frame range, everything
else (other bones, scale, keys outside the range) stays as it was.
"""

from __future__ import annotations

import bpy
from mathutils import Euler, Quaternion, Vector

from . import convert


def check_armature(obj) -> None:
    if obj is None or obj.type != "ARMATURE":
        raise convert.ConversionError("select an armature (the active object is not one)")


def metres_per_unit(scene, obj) -> float:
    """Metres of one armature unit: the scene's unit scale times the object's (uniform) scale."""
    sx, sy, sz = obj.matrix_world.to_scale()
    if max(sx, sy, sz) - min(sx, sy, sz) > 1e-4 * max(abs(sx), abs(sy), abs(sz), 1e-12):
        raise convert.ConversionError(
            f"the armature object's scale ({sx:g}, {sy:g}, {sz:g}) is not uniform: apply it first"
        )
    return float(scene.unit_settings.scale_length) * float(sx)


def armature_up_axis(obj) -> str:
    """``"z"`` or ``"y"``: the armature axis that the object's transform turns up in the world."""
    world_up = obj.matrix_world.to_3x3().inverted_safe() @ Vector((0.0, 0.0, 1.0))
    return convert.up_axis_of(tuple(world_up))


def read_rig(scene, obj) -> convert.Rig:
    """The armature's rest pose as sent to the service."""
    check_armature(obj)
    bones = [
        convert.RestBone(
            b.name,
            b.parent.name if b.parent else None,
            tuple(b.head_local),
            tuple(b.tail_local),
            tuple(b.matrix_local.to_quaternion().normalized()),
        )
        for b in obj.data.bones
    ]
    return convert.rig_of(bones, metres_per_unit(scene, obj), armature_up_axis(obj))


def active_action(obj):
    anim = obj.animation_data
    if anim is None or anim.action is None:
        raise convert.ConversionError(f"the armature {obj.name!r} has no action to read keys from")
    return anim.action


def key_frames(obj, start: int, end: int) -> list[int]:
    """The frames in [start, end] where the action keys a pose bone."""
    frames = []
    for fc in active_action(obj).fcurves:
        if fc.data_path.startswith("pose.bones["):
            frames.extend(kp.co[0] for kp in fc.keyframe_points)
    return convert.key_frames(frames, start, end)


def sample_poses(scene, obj, rig: convert.Rig, frames: list[int]) -> dict[int, convert.Pose]:
    """The armature's pose at each frame (basis rotations of the rig's bones, the root's location)."""
    current = scene.frame_current
    poses = {}
    try:
        for f in frames:
            scene.frame_set(f)
            rotations = {}
            for bone in rig.bones:
                _, rotation, _ = obj.pose.bones[bone.name].matrix_basis.decompose()
                rotations[bone.name] = tuple(rotation.normalized())
            location, _, _ = obj.pose.bones[rig.root.name].matrix_basis.decompose()
            poses[f] = convert.Pose(rotations, tuple(location))
    finally:
        scene.frame_set(current)
    return poses


def _channels(pbone, q: Quaternion, previous):
    """(property, values) of a basis rotation in the bone's rotation mode; Euler angles kept near
    ``previous`` (the bone's last Euler, or None)."""
    mode = pbone.rotation_mode
    if mode == "QUATERNION":
        return "rotation_quaternion", tuple(q)
    if mode == "AXIS_ANGLE":
        axis, angle = q.to_axis_angle()
        return "rotation_axis_angle", (angle, *axis)
    euler = q.to_euler(mode, previous) if previous is not None else q.to_euler(mode)
    return "rotation_euler", tuple(euler)


def _fcurve(action, data_path: str, index: int, group: str):
    fc = action.fcurves.find(data_path, index=index)
    if fc is None:
        fc = action.fcurves.new(data_path, index=index, action_group=group)
    return fc


def _clear_range(fc, start: int, end: int) -> None:
    points = fc.keyframe_points
    inside = [i for i, kp in enumerate(points) if start - 0.5 <= kp.co[0] < end + 0.5]
    for i in reversed(inside):  # from the last, so that the earlier indices stay valid
        points.remove(points[i], fast=True)


def _write(fc, frames: list[int], values: list[float]) -> None:
    """Key ``values`` at ``frames`` (all at once where the curve has no other keys)."""
    points = fc.keyframe_points
    if len(points) == 0:
        points.add(len(frames))
        points.foreach_set("co", [c for f, v in zip(frames, values) for c in (float(f), v)])
    else:
        for f, v in zip(frames, values):
            points.insert(f, v, options={"FAST"})
    fc.update()


def bone_curves(obj, rig: convert.Rig, poses: list[convert.Pose]) -> dict[tuple[str, int], list[float]]:
    """(data path, index) -> one value per pose, for each sent bone's rotation and the root's location."""
    curves: dict[tuple[str, int], list[float]] = {}
    for bone in rig.bones:
        pbone = obj.pose.bones[bone.name]
        previous = None
        for pose in poses:
            prop, values = _channels(pbone, Quaternion(pose.rotations[bone.name]), previous)
            if prop == "rotation_euler":
                previous = Euler(values, pbone.rotation_mode)
            for i, v in enumerate(values):
                curves.setdefault((pbone.path_from_id(prop), i), []).append(v)
    root = obj.pose.bones[rig.root.name]
    for pose in poses:
        for i, v in enumerate(pose.root_location):
            curves.setdefault((root.path_from_id("location"), i), []).append(v)
    return curves


def _replace_curves(action, obj, rig: convert.Rig, poses: list[convert.Pose], start: int) -> None:
    frames = [start + i for i in range(len(poses))]
    group_of = {obj.pose.bones[b.name].path_from_id(): b.name for b in rig.bones}
    for (path, index), values in bone_curves(obj, rig, poses).items():
        fc = _fcurve(action, path, index, group_of[path.rsplit(".", 1)[0]])
        _clear_range(fc, frames[0], frames[-1])
        _write(fc, frames, values)


def write_action(obj, rig: convert.Rig, poses: list[convert.Pose], start: int, name: str):
    """A new action, a copy of the armature's with the result's channels at frames start, start + 1,
    ... replaced, assigned to the armature; the original action is left as it was."""
    original = obj.animation_data.action if obj.animation_data else None
    action = original.copy() if original is not None else bpy.data.actions.new(name)
    action.name = name
    try:
        _replace_curves(action, obj, rig, poses, start)
    except Exception:
        bpy.data.actions.remove(action)
        raise
    if obj.animation_data is None:
        obj.animation_data_create()
    obj.animation_data.action = action
    return action
