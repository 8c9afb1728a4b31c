"""The add-on's settings: the service (preferences, kept out of .blend files since they hold the API key),
the task's options (``scene.nemf``) and the running job's progress (window manager, never saved)."""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty, StringProperty

DEFAULT_URL = "http://127.0.0.1:8000"
MAX_ITERATIONS = 2000  # the service's default NEMF_MAX_ITERATIONS; a server may allow fewer

RIG_PRESETS = ["auto", "model", "mixamo", "unreal", "cmu", "lafan1", "smpl"]
"""``auto`` and the service's rig presets (``GET /v1/rigs``; the Fetch Rigs button refreshes the list)."""
_rig_items: list[tuple[str, str, str, int]] = []


def set_rig_presets(names: list[str]) -> None:
    """Replace the presets offered (``auto`` stays first)."""
    RIG_PRESETS[:] = ["auto", *[n for n in names if n != "auto"]]
    _rig_items.clear()


def rig_items(_self, _context):
    """The items of ``rig_preset`` (kept alive in a module list, as Blender needs for dynamic enums)."""
    if not _rig_items:
        for i, name in enumerate(RIG_PRESETS):
            text = "recognised from the bone names" if name == "auto" else f"the service's {name} preset"
            _rig_items.append((name, name, text, i))
    return _rig_items


class NEMFPreferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    service_url: StringProperty(name="Service URL", default=DEFAULT_URL, description="the nemf service")
    api_key: StringProperty(
        name="API Key", subtype="PASSWORD", description="sent as X-API-Key; empty where the service has none"
    )

    def draw(self, _context):
        self.layout.prop(self, "service_url")
        self.layout.prop(self, "api_key")


class NEMFSettings(bpy.types.PropertyGroup):
    use_scene_range: BoolProperty(name="Scene Range", default=True, description="the scene's frame range")
    frame_start: IntProperty(name="Start", default=1, description="first frame sent")
    frame_end: IntProperty(name="End", default=100, description="last frame sent")
    custom_iterations: BoolProperty(
        name="Iterations",
        default=False,
        description="set the optimization steps (else the service's default)",
    )
    iterations: IntProperty(name="Iterations", default=200, min=0, max=MAX_ITERATIONS)
    rig_preset: EnumProperty(name="Rig", items=rig_items, description="how the bones map onto the model's")
    rig_map_path: StringProperty(
        name="Rig Map",
        subtype="FILE_PATH",
        description="a JSON file {model joint: bone} (nemf rigs shows the format); overrides the preset",
    )


def register() -> None:
    bpy.utils.register_class(NEMFPreferences)
    bpy.utils.register_class(NEMFSettings)
    bpy.types.Scene.nemf = PointerProperty(type=NEMFSettings)
    wm = bpy.types.WindowManager
    wm.nemf_progress = FloatProperty(name="Progress", subtype="PERCENTAGE", min=0, max=100, default=0)
    wm.nemf_status = StringProperty(name="Status", default="")


def unregister() -> None:
    for name in ("nemf_progress", "nemf_status"):
        delattr(bpy.types.WindowManager, name)
    del bpy.types.Scene.nemf
    bpy.utils.unregister_class(NEMFSettings)
    bpy.utils.unregister_class(NEMFPreferences)
