"""The operators: in-betweening and clean-up (reconstruction) of the active armature, Fetch Rigs, Cancel.

From the panel (``invoke``) a task runs in a ``client.BackgroundJob`` while a modal timer shows its
progress in the panel and the status bar (``JobWatch``; Esc or Cancel stops it); from a script or ``blender -b``
(``execute``) it runs to its end before returning. Either way the result becomes a new action
``<action>_nemf_<task>`` assigned to the armature, the original left as it was.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import bpy

from . import armature, convert, properties
from .client import BackgroundJob, Client, Progress, ServiceError

TIMER_S = 0.2
_running: dict[str, BackgroundJob] = {}  # the one job the panel runs, under "job"


@dataclass
class Request:
    """A task ready to send, and what is needed to put its result back."""

    task: str
    object_name: str
    action_name: str
    rig: convert.Rig
    start: int
    body: dict

    @property
    def path(self) -> str:
        return convert.TASKS[self.task][0]


def running_job() -> BackgroundJob | None:
    """The job the panel started, while it runs."""
    return _running.get("job")


def frame_range(scene) -> tuple[int, int]:
    settings = scene.nemf
    if settings.use_scene_range:
        return scene.frame_start, scene.frame_end
    return settings.frame_start, settings.frame_end


def rig_map_text(path: str) -> str | None:
    """The rig map file's text, or None where no file is set."""
    if not path.strip():
        return None
    file = Path(bpy.path.abspath(path))
    try:
        return file.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise convert.ConversionError(f"cannot read the rig map {file}: {exc}") from None


def _document(scene, obj, rig: convert.Rig, task: str, start: int, end: int) -> dict:
    fps = scene.render.fps / scene.render.fps_base
    if task == "inbetween":
        keys = armature.sample_poses(scene, obj, rig, armature.key_frames(obj, start, end))
        return convert.keyframe_document(rig, fps, start, end, keys)
    frames = list(range(start, end + 1))
    poses = armature.sample_poses(scene, obj, rig, frames)
    return convert.motion_document(rig, fps, [poses[f] for f in frames])


def prepare(context, task: str) -> Request:
    """The request of ``task`` on the active armature's keys in the frame range."""
    scene, obj = context.scene, context.active_object
    armature.check_armature(obj)
    action = armature.active_action(obj)
    start, end = frame_range(scene)
    if end < start:
        raise convert.ConversionError(f"the frame range {start}-{end} is empty")
    rig = armature.read_rig(scene, obj)
    settings = scene.nemf
    iterations = settings.iterations if settings.custom_iterations else None
    rig_choice = convert.rig_option(settings.rig_preset, rig_map_text(settings.rig_map_path))
    body = convert.request_body(task, _document(scene, obj, rig, task, start, end), iterations, rig_choice)
    label = "cleanup" if task == "reconstruct" else task
    return Request(task, obj.name, convert.action_name(action.name, label), rig, start, body)


def finish(request: Request, result: dict):
    """Insert the result as a new action on the request's armature; returns the action."""
    obj = bpy.data.objects.get(request.object_name)
    if obj is None:
        raise convert.ConversionError(f"the armature {request.object_name!r} is gone")
    poses = convert.poses_of_result(request.rig, result)
    return armature.write_action(obj, request.rig, poses, request.start, request.action_name)


def client_of(context) -> Client:
    """A client of the service the preferences name (the default URL where the add-on was registered
    without being enabled as one)."""
    addon = context.preferences.addons.get(__package__)
    if addon is None:
        return Client(properties.DEFAULT_URL)
    return Client(addon.preferences.service_url, addon.preferences.api_key)


def show_progress(context, progress: Progress) -> None:
    wm = context.window_manager
    wm.nemf_progress = 100.0 * progress.fraction
    wm.nemf_status = progress.text()
    for window in wm.windows:
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()


class JobWatch:
    """A task running in a ``BackgroundJob``, watched from the interface's timer: each ``tick`` shows its
    progress; once the job has ended, ``tick`` puts its result in as a new action, or raises its error."""

    def __init__(self, context, task: str):
        self.request = prepare(context, task)
        self.job = BackgroundJob(client_of(context), self.request.path, self.request.body).start()

    def tick(self, context):
        """None while the job runs; then the new action (ServiceError or ConversionError if it failed)."""
        show_progress(context, self.job.progress)
        if not self.job.done:
            return None
        if self.job.error is not None:
            raise self.job.error
        return finish(self.request, self.job.result)


class _TaskOperator(bpy.types.Operator):
    bl_options = {"REGISTER", "UNDO"}
    task = ""

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        return obj is not None and obj.type == "ARMATURE" and "job" not in _running

    def execute(self, context):
        try:
            request = prepare(context, self.task)
            result = client_of(context).run(request.path, request.body, lambda p: show_progress(context, p))
            return self._done(context, finish(request, result))
        except (convert.ConversionError, ServiceError) as exc:
            return self._failed(context, exc)

    def invoke(self, context, event):
        if bpy.app.background:
            return self.execute(context)
        try:
            self._watch = JobWatch(context, self.task)
        except (convert.ConversionError, ServiceError) as exc:
            return self._failed(context, exc)
        _running["job"] = self._watch.job
        self._timer = context.window_manager.event_timer_add(TIMER_S, window=context.window)
        context.window_manager.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type == "ESC":
            self._watch.job.cancel()
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        try:
            action = self._watch.tick(context)
        except (convert.ConversionError, ServiceError) as exc:
            self._stop_watching(context)
            return self._failed(context, exc)
        if action is None:
            text = f"NeMF {self.task}: {self._watch.job.progress.text()} (Esc cancels)"
            context.workspace.status_text_set(text)
            return {"RUNNING_MODAL"}
        self._stop_watching(context)
        return self._done(context, action)

    def _stop_watching(self, context) -> None:
        context.window_manager.event_timer_remove(self._timer)
        context.workspace.status_text_set(None)
        _running.pop("job", None)

    def _done(self, context, action):
        context.window_manager.nemf_progress = 100.0
        context.window_manager.nemf_status = f"done: new action {action.name}"
        self.report({"INFO"}, f"NeMF: new action {action.name!r}")
        return {"FINISHED"}

    def _failed(self, context, exc: Exception):
        context.window_manager.nemf_status = f"error: {exc}"
        self.report({"ERROR"}, f"NeMF {self.task}: {exc}")
        return {"CANCELLED"}


class NEMF_OT_inbetween(_TaskOperator):
    """Fill the frames between the armature's keys in the frame range; the keys are kept"""

    bl_idname = "nemf.inbetween"
    bl_label = "In-between"
    task = "inbetween"


class NEMF_OT_cleanup(_TaskOperator):
    """Clean up the armature's motion in the frame range by reconstructing it through the motion prior"""

    bl_idname = "nemf.cleanup"
    bl_label = "Clean Up"
    task = "reconstruct"


class NEMF_OT_cancel(bpy.types.Operator):
    """Cancel the running job"""

    bl_idname = "nemf.cancel"
    bl_label = "Cancel"

    @classmethod
    def poll(cls, _context):
        return "job" in _running

    def execute(self, _context):
        _running["job"].cancel()
        return {"FINISHED"}


class NEMF_OT_fetch_rigs(bpy.types.Operator):
    """Ask the service for its rig presets (GET /v1/rigs)"""

    bl_idname = "nemf.fetch_rigs"
    bl_label = "Fetch Rigs"

    def execute(self, context):
        try:
            rigs = client_of(context).rigs()
        except ServiceError as exc:
            self.report({"ERROR"}, f"NeMF: {exc}")
            return {"CANCELLED"}
        names = [p["name"] for p in rigs.get("presets", [])]
        properties.set_rig_presets(names)
        self.report({"INFO"}, "NeMF rig presets: " + ", ".join(names))
        return {"FINISHED"}


CLASSES = (NEMF_OT_inbetween, NEMF_OT_cleanup, NEMF_OT_cancel, NEMF_OT_fetch_rigs)


def register() -> None:
    for cls in CLASSES:
        bpy.utils.register_class(cls)


def unregister() -> None:
    job = _running.pop("job", None)
    if job is not None:
        job.cancel()
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
