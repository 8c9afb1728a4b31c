"""The sidebar panel (3D view, N panel, tab "NeMF"): the service, the task's options, its progress."""

from __future__ import annotations

import bpy

from . import operators


class NEMF_PT_panel(bpy.types.Panel):
    bl_label = "NeMF Motion"
    bl_idname = "NEMF_PT_panel"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "NeMF"

    def draw(self, context):
        layout = self.layout
        addon = context.preferences.addons.get(__package__)
        if addon is not None:
            box = layout.box()
            box.prop(addon.preferences, "service_url", text="URL")
            box.prop(addon.preferences, "api_key", text="Key")
        settings = context.scene.nemf
        col = layout.column(align=True)
        col.prop(settings, "use_scene_range")
        if not settings.use_scene_range:
            row = col.row(align=True)
            row.prop(settings, "frame_start")
            row.prop(settings, "frame_end")
        row = layout.row(align=True)
        row.prop(settings, "custom_iterations", text="")
        sub = row.row()
        sub.enabled = settings.custom_iterations
        sub.prop(settings, "iterations")
        row = layout.row(align=True)
        row.prop(settings, "rig_preset")
        row.operator("nemf.fetch_rigs", text="", icon="FILE_REFRESH")
        layout.prop(settings, "rig_map_path")
        row = layout.row(align=True)
        row.operator("nemf.inbetween", icon="IPO_EASE_IN_OUT")
        row.operator("nemf.cleanup", icon="BRUSH_DATA")
        self._progress(context, layout)

    def _progress(self, context, layout) -> None:
        wm = context.window_manager
        if operators.running_job() is not None:
            row = layout.row(align=True)
            row.prop(wm, "nemf_progress", slider=True, text="")
            row.operator("nemf.cancel", text="", icon="CANCEL")
        if wm.nemf_status:
            layout.label(text=wm.nemf_status)


def register() -> None:
    bpy.utils.register_class(NEMF_PT_panel)


def unregister() -> None:
    bpy.utils.unregister_class(NEMF_PT_panel)
