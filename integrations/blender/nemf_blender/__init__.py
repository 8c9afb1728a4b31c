"""NeMF motion for Blender: in-betweening and clean-up of the active armature's keys by the nemf service.

The panel (3D view sidebar, tab "NeMF") sends the armature's keys in a frame range to the service with
its rest pose as the rig (``convert``), shows the job's progress, and inserts the result as a new action
(``armature``). Only the standard library talks HTTP (``client``); ``convert`` and ``client`` import no
bpy, so they run and are tested outside Blender too.
"""

bl_info = {
    "name": "NeMF Motion",
    "author": "nemf",
    "version": (0, 1, 0),
    "blender": (3, 4, 0),
    "location": "View3D > Sidebar > NeMF",
    "description": "In-betweening and clean-up of armature keys with a nemf service",
    "category": "Animation",
}

_MODULES = ("properties", "operators", "panel")


def register() -> None:
    import importlib

    for name in _MODULES:
        importlib.import_module(f"{__name__}.{name}").register()


def unregister() -> None:
    import importlib

    for name in reversed(_MODULES):
        importlib.import_module(f"{__name__}.{name}").unregister()
