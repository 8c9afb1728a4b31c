"""Run inside Blender (``blender -b --factory-startup --python-exit-code 1 --python blender_session.py --
--zip Z --url U --key K --out OUT.json``): install and enable the add-on from its zip, build a test armature
with keys, in-between and clean it up through the add-on's operators, and write what came back to OUT.

The armature is the tiny test model's skeleton, Z up as Blender has it, plus a ``Jaw`` bone under the
head (so the service maps it as a rig of its own), with bone rolls that give every bone a rest
orientation of its own, and two bones in Euler rotation modes. Keys at five frames at 24 fps.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import addon_utils
import bpy
from mathutils import Quaternion, Vector

# the tiny model's skeleton (tests/data/corpus.py without joint_Root), metres, Y up, plus a jaw
BONES = [  # name, parent, offset from the parent's head (Y up)
    ("Hips", None, (0.0, 0.9, 0.0)),
    ("Spine", "Hips", (0.0, 0.15, 0.0)),
    ("Head", "Spine", (0.0, 0.45, 0.0)),
    ("Jaw", "Head", (0.0, 0.05, 0.05)),
    ("UpperLeg_L", "Hips", (0.09, -0.05, 0.0)),
    ("LowerLeg_L", "UpperLeg_L", (0.0, -0.4, 0.0)),
    ("Foot_L", "LowerLeg_L", (0.0, -0.38, 0.0)),
    ("Toes_L", "Foot_L", (0.0, -0.05, 0.12)),
    ("UpperLeg_R", "Hips", (-0.09, -0.05, 0.0)),
    ("LowerLeg_R", "UpperLeg_R", (0.0, -0.4, 0.0)),
    ("Foot_R", "LowerLeg_R", (0.0, -0.38, 0.0)),
    ("Toes_R", "Foot_R", (0.0, -0.05, 0.12)),
]
EULER_BONES = {"LowerLeg_L": "XYZ", "Foot_R": "YZX"}
KEY_FRAMES = (1, 9, 17, 25, 33)
FPS = 24
CLEANUP_END = 25  # the clean-up's range ends before the last key
ITERATIONS = 10


def args() -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    for name in ("--zip", "--url", "--key", "--out", "--workdir"):
        parser.add_argument(name, required=True)
    return parser.parse_args(sys.argv[sys.argv.index("--") + 1 :])


def install(zip_path: str, url: str, key: str) -> dict:
    bpy.ops.preferences.addon_install(filepath=zip_path, overwrite=True)
    addon_utils.enable("nemf_blender", default_set=True, handle_error=None)
    prefs = bpy.context.preferences.addons["nemf_blender"].preferences
    prefs.service_url, prefs.api_key = url, key
    module = sys.modules["nemf_blender"]
    return {"installed_from": str(Path(module.__file__).parent), "bl_info": module.bl_info["name"]}


def z_up(v) -> Vector:
    return Vector((v[0], -v[2], v[1]))


def build_armature():
    data = bpy.data.armatures.new("Rig")
    obj = bpy.data.objects.new("Rig", data)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    bpy.ops.object.mode_set(mode="EDIT")
    heads = {}
    for name, parent, offset in BONES:
        heads[name] = z_up(offset) + (heads[parent] if parent else Vector())
    for i, (name, parent, _) in enumerate(BONES):
        bone = data.edit_bones.new(name)
        bone.head = heads[name]
        child = next((c for c, p, _ in BONES if p == name), None)
        bone.tail = heads[child] if child else heads[name] + Vector((0.0, -0.06, 0.0))
        bone.roll = 0.7 * i - 2.0
        if parent:
            bone.parent = data.edit_bones[parent]
    bpy.ops.object.mode_set(mode="OBJECT")
    for name, mode in EULER_BONES.items():
        obj.pose.bones[name].rotation_mode = mode
    return obj


def key_pose(obj, frame: int) -> None:
    t = frame / FPS
    for i, pbone in enumerate(obj.pose.bones):
        angle = 0.3 * math.sin(2.0 * t + i)
        q = Quaternion(Vector((math.sin(i), math.cos(i), 0.5)).normalized(), angle)
        if pbone.rotation_mode == "QUATERNION":
            pbone.rotation_quaternion = q
            pbone.keyframe_insert("rotation_quaternion", frame=frame)
        else:
            pbone.rotation_euler = q.to_euler(pbone.rotation_mode)
            pbone.keyframe_insert("rotation_euler", frame=frame)
    root = obj.pose.bones["Hips"]
    walk = Vector((0.05 * math.sin(t), -1.0 * t, 0.02 * math.cos(3 * t)))  # armature axes, forward -Y
    root.location = root.bone.matrix_local.to_3x3().inverted() @ walk  # in the root's rest frame
    root.keyframe_insert("location", frame=frame)


def animate(obj):
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = FPS, 1.0
    scene.frame_start, scene.frame_end = KEY_FRAMES[0], KEY_FRAMES[-1]
    obj.animation_data_create()
    obj.animation_data.action = bpy.data.actions.new("Walk")
    for f in KEY_FRAMES:
        key_pose(obj, f)
    return obj.animation_data.action


def pose_at(obj, frame: int) -> dict:
    bpy.context.scene.frame_set(frame)
    out = {}
    for pbone in obj.pose.bones:
        loc, rot, _ = pbone.matrix_basis.decompose()
        out[pbone.name] = (list(rot.normalized()), list(loc))
    return out


def snapshot(action) -> list:
    return sorted(
        (fc.data_path, fc.array_index, [tuple(kp.co) for kp in fc.keyframe_points]) for fc in action.fcurves
    )


def differences(before: dict, after: dict) -> tuple[float, float]:
    """(largest quaternion component difference modulo sign, largest location difference)."""
    dq = dl = 0.0
    for name, (q, loc) in before.items():
        q2, loc2 = after[name]
        dq = max(dq, min(max(abs(a - b) for a, b in zip(q, q2)), max(abs(a + b) for a, b in zip(q, q2))))
        dl = max(dl, max(abs(a - b) for a, b in zip(loc, loc2)))
    return dq, dl


def keyed_frames(action, path: str) -> list[float]:
    fc = action.fcurves.find(path, index=0)
    return [] if fc is None else [kp.co[0] for kp in fc.keyframe_points]


def run(op, obj, original) -> dict:
    """Run an operator as a script does; an operator's error report comes as a RuntimeError."""
    obj.animation_data.action = original
    try:
        outcome, raised = sorted(op()), None
    except RuntimeError as exc:
        outcome, raised = None, str(exc)
    wm = bpy.context.window_manager
    action = obj.animation_data.action
    return {
        "outcome": outcome,
        "raised": raised,
        "status": wm.nemf_status,
        "progress": wm.nemf_progress,
        "action": action.name,
        "original_is_active": action == original,
    }


def inbetween(obj, original, keys: dict, workdir: Path) -> dict:
    """In-betweening with a user rig map (one that names a joint the preset would find anyway)."""
    rig_map = workdir / "rig_map.json"
    rig_map.write_text(json.dumps({"Head": "Head"}))
    bpy.context.scene.nemf.rig_map_path = str(rig_map)
    found = run(bpy.ops.nemf.inbetween, obj, original)
    bpy.context.scene.nemf.rig_map_path = ""
    action = obj.animation_data.action
    worst_q = worst_l = 0.0
    for f, pose in keys.items():
        dq, dl = differences(pose, pose_at(obj, f))
        worst_q, worst_l = max(worst_q, dq), max(worst_l, dl)
    between = pose_at(obj, 5)
    found.update(
        max_key_quat_error=worst_q,
        max_key_location_error=worst_l,
        hips_frames=keyed_frames(action, 'pose.bones["Hips"].rotation_quaternion'),
        euler_frames=keyed_frames(action, 'pose.bones["LowerLeg_L"].rotation_euler'),
        between_is_unit=all(abs(Quaternion(q).magnitude - 1) < 1e-4 for q, _ in between.values()),
    )
    return found


def document_fk_error(obj, original, frame: int) -> float:
    """Largest distance (m) between a bone's head as Blender poses it at ``frame`` and as the forward
    kinematics of the add-on's motion document of that frame puts it (Y up, as the document is)."""
    addon = sys.modules["nemf_blender"]
    scene = bpy.context.scene
    obj.animation_data.action = original
    rig = addon.armature.read_rig(scene, obj)
    doc = addon.convert.motion_document(
        rig, FPS, [addon.armature.sample_poses(scene, obj, rig, [frame])[frame]]
    )
    block, world, heads = doc["skeleton"], [], []
    for j, parent in enumerate(block["parents"]):
        local = Quaternion(doc["rotations"][0][j])
        if parent < 0:
            world.append(local)
            heads.append(Vector(doc["root_positions"][0]))
        else:
            world.append(world[parent] @ local)
            heads.append(heads[parent] + world[parent] @ Vector(block["offsets"][j]))
    scene.frame_set(frame)
    worst = 0.0
    for name, head in zip(doc["joints"], heads):
        x, y, z = obj.pose.bones[name].head  # armature space, Z up
        worst = max(worst, (Vector((x, z, -y)) - head).length)
    return worst


def tick_until_done(watch, timeout: float = 60.0):
    """Tick a ``JobWatch`` as the panel's timer does; (its result, the statuses shown meanwhile)."""
    shown, deadline = [], time.monotonic() + timeout
    while (action := watch.tick(bpy.context)) is None:
        shown.append(bpy.context.window_manager.nemf_status)
        if time.monotonic() > deadline:
            raise TimeoutError(f"the job still runs after {timeout} s")
        time.sleep(0.02)
    return action, shown


def watched(obj, original, keys: dict) -> dict:
    """The panel's way: the job in a thread, watched by ticks; then a job cancelled as Esc does."""
    operators, settings = sys.modules["nemf_blender.operators"], bpy.context.scene.nemf
    obj.animation_data.action = original
    action, shown = tick_until_done(operators.JobWatch(bpy.context, "inbetween"))
    worst = max(max(differences(pose, pose_at(obj, f))) for f, pose in keys.items())
    found = {"action": action.name, "active": obj.animation_data.action.name, "shown": sorted(set(shown))}
    found["max_key_error"] = worst
    obj.animation_data.action = original
    settings.iterations = 2000
    watch = operators.JobWatch(bpy.context, "inbetween")
    watch.job.cancel()
    try:
        tick_until_done(watch)
    except Exception as exc:  # the job's end, as the operator reports it
        found["cancelled"] = f"{type(exc).__name__}: {exc}"
    settings.iterations = ITERATIONS
    return found


def cleanup(obj, original, keys: dict) -> dict:
    """Clean-up with the service's rig detection ("auto") over frames 1-25 of the keys' 1-33."""
    settings = bpy.context.scene.nemf
    settings.use_scene_range, settings.frame_start, settings.frame_end = False, 1, CLEANUP_END
    found = run(bpy.ops.nemf.cleanup, obj, original)
    settings.use_scene_range = True
    action = obj.animation_data.action
    values = [v for q, loc in pose_at(obj, 13).values() for v in (*q, *loc)]
    found.update(
        hips_frames=keyed_frames(action, 'pose.bones["Hips"].rotation_quaternion'),
        finite=all(math.isfinite(v) for v in values),
        last_key_error=max(differences(keys[KEY_FRAMES[-1]], pose_at(obj, KEY_FRAMES[-1]))),
    )
    return found


def errors(obj, original, workdir: Path) -> dict:
    settings, wm = bpy.context.scene.nemf, bpy.context.window_manager
    prefs = bpy.context.preferences.addons["nemf_blender"].preferences
    key, found = prefs.api_key, {}
    prefs.api_key = "wrong-key"
    found["wrong_key"] = run(bpy.ops.nemf.inbetween, obj, original)
    prefs.api_key = key
    rig_map = workdir / "bad_map.json"
    rig_map.write_text(json.dumps({"Hips": "NoSuchBone"}))
    settings.rig_map_path = str(rig_map)
    found["bad_map"] = run(bpy.ops.nemf.inbetween, obj, original)
    settings.rig_map_path = ""
    found["actions_after_errors"] = sorted(a.name for a in bpy.data.actions)
    wm.nemf_status = ""
    return found


class Layout:
    """A stand-in for a panel's layout that records what ``draw`` puts in it, and whether each property
    and operator it names exists."""

    def __init__(self, log: list):
        self.log, self.enabled = log, True

    def row(self, **_kw):
        return Layout(self.log)

    column = box = row

    def prop(self, data, name, **_kw):
        self.log.append(["prop", name, name in data.bl_rna.properties])

    def operator(self, idname, **_kw):
        category, name = idname.split(".")
        self.log.append(["operator", idname, hasattr(getattr(bpy.ops, category), name)])

    def label(self, text="", **_kw):
        self.log.append(["label", text])


def panel_contents(job_running: bool) -> list:
    """What the panel draws, idle or while a job runs."""
    panel = sys.modules["nemf_blender.panel"].NEMF_PT_panel
    running = sys.modules["nemf_blender.operators"]._running
    log: list = []
    this = type("Drawn", (), {"layout": Layout(log), "_progress": panel._progress})()
    if job_running:
        running["job"] = object()
    try:
        panel.draw(this, bpy.context)
    finally:
        running.pop("job", None)
    return log


def registered() -> list[str]:
    """The add-on's panel, operators and settings that Blender knows."""
    names = ["NEMF_PT_panel", "NEMF_OT_inbetween", "NEMF_OT_cleanup", "NEMF_OT_cancel", "NEMF_OT_fetch_rigs"]
    found = [n for n in names if hasattr(bpy.types, n)]
    return found + [f"Scene.{p}" for p in ("nemf",) if hasattr(bpy.types.Scene, p)]


def main() -> None:
    opts = args()
    findings = {"blender": bpy.app.version_string, **install(opts.zip, opts.url, opts.key)}
    obj = build_armature()
    original = animate(obj)
    before = snapshot(original)
    keys = {f: pose_at(obj, f) for f in KEY_FRAMES}
    settings = bpy.context.scene.nemf
    settings.custom_iterations, settings.iterations = True, ITERATIONS
    findings["rigs"] = sorted(bpy.ops.nemf.fetch_rigs())
    findings["rig_presets"] = list(sys.modules["nemf_blender.properties"].RIG_PRESETS)
    findings["document_fk_error"] = document_fk_error(obj, original, 5)
    findings["errors"] = errors(obj, original, Path(opts.workdir))
    findings["inbetween"] = inbetween(obj, original, keys, Path(opts.workdir))
    findings["cleanup"] = cleanup(obj, original, keys)
    findings["watched"] = watched(obj, original, keys)
    findings["original_unchanged"] = snapshot(bpy.data.actions["Walk"]) == before
    findings["actions"] = sorted(a.name for a in bpy.data.actions)
    bpy.context.window_manager.nemf_status = "running: iteration 3 of 10"
    findings["panel_idle"], findings["panel_running"] = panel_contents(False), panel_contents(True)
    findings["registered"] = registered()
    addon_utils.disable("nemf_blender", default_set=True, handle_error=None)
    findings["registered_after_disable"] = registered()
    Path(opts.out).write_text(json.dumps(findings, indent=1))


main()
