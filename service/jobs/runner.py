"""``run_job``: one job spec in, one JSON-ready result out. The only code that calls the model.

It is a pure function of (model, spec) apart from the two callbacks, so any worker (this service's
process pool, a Celery task, a Ray actor) can run it. ``should_stop`` is the job's one stop check: the
task polls it through every stage (``nemf_core.optimization.stopping``), and so does the building of
the result document, motion by motion and step by step; once it says stop, ``TaskStopped`` is raised
and there is no result.
"""

from __future__ import annotations

from collections.abc import Callable

from nemf_core.io import json_motion
from nemf_core.model.checkpoint import NeMFModel
from nemf_core.motion.axes import to_up_axis
from nemf_core.motion.motion import Motion
from nemf_core.optimization.stopping import ShouldStop, checked, stop_point
from nemf_core.tasks.blend import compose, interpolate
from nemf_core.tasks.contacts import Contacts, predicted_contacts
from nemf_core.tasks.fit import fit_motion
from nemf_core.tasks.inbetween import inbetween
from nemf_core.tasks.reconstruct import reconstruct
from nemf_core.tasks.sample import sample_motions
from service.jobs.spec import decode_inputs

Progress = Callable[[int, int, float], None]  # (iteration, total, loss)


def run_job(
    model: NeMFModel, spec: dict, progress: Progress | None = None, should_stop: ShouldStop | None = None
) -> dict:
    """Run the job ``spec`` (see ``service.jobs.spec``) and return ``{"motion": doc}`` or
    ``{"motions": [doc, ...]}`` with JSON motion documents (skeleton included, the input's units). The
    model's tasks (all but ``fit``) add to each document the GMP's foot contacts on its rig
    (``"contacts"``: ``tasks.contacts.Contacts.to_dict``), which readers of motions ignore.

    Options a spec leaves out take the core's defaults (iterations: the task's ``TTOConfig``).
    Raises the core's errors (MotionFormatError, SkeletonMismatchError, TaskInputError, ValueError) for
    inputs it cannot use, and TaskStopped once ``should_stop()`` says stop, at any stage.
    """
    inputs = decode_inputs(spec, model.skeleton)
    stop_point(should_stop, "reading the inputs")
    opts = spec.get("options", {})
    kind = spec["kind"]
    rig = opts.get("rig", "auto")
    if kind == "reconstruct":
        out = reconstruct(
            model,
            inputs["motion"],
            opts.get("iterations"),
            opts.get("fps"),
            callback=progress,
            should_stop=should_stop,
            rig=rig,
        )
    elif kind == "inbetween":
        out = inbetween(
            model,
            inputs["keyframes"],
            opts.get("iterations"),
            callback=progress,
            should_stop=should_stop,
            start=opts.get("start", "auto"),
            method=opts.get("method", "nemf"),
            foot_lock=opts.get("foot_lock", False),
            contact_weight=opts.get("contact_weight"),
            rig=rig,
        )
    elif kind == "sample":
        out = sample_motions(
            model,
            opts.get("count", 1),
            opts.get("seed", 0),
            opts.get("fps"),
            skeleton=inputs.get("skeleton"),
            rig=rig,
            should_stop=should_stop,
        )
    elif kind == "interpolate":
        out = interpolate(
            model,
            inputs["a"],
            inputs["b"],
            opts.get("steps", 5),
            opts.get("iterations", 0),
            opts.get("fps"),
            callback=progress,
            should_stop=should_stop,
            rig=rig,
        )
    elif kind == "compose":
        out = compose(
            model,
            inputs["local"],
            inputs["global"],
            opts.get("iterations", 0),
            opts.get("fps"),
            callback=progress,
            should_stop=should_stop,
            rig=rig,
        )
    elif kind == "fit":
        out = fit_motion(
            inputs["motion"],
            fps=opts.get("fps"),
            iterations=opts.get("iterations"),
            callback=progress,
            should_stop=should_stop,
        )
    else:
        raise ValueError(f"unknown job kind {kind!r}")
    return job_result(model, kind, out, opts, should_stop)


def job_result(
    model: NeMFModel,
    kind: str,
    out: Motion | list[Motion],
    options: dict,
    should_stop: ShouldStop | None = None,
) -> dict:
    """The result of a job of ``kind`` whose task returned ``out``: ``result_document`` with the GMP's
    contacts of each motion (not for ``fit``, which does not use the model). TaskStopped once
    ``should_stop()`` says stop (checked before and inside each motion's contacts and document)."""
    if kind == "fit":
        return result_document(out, options, should_stop=should_stop)
    motions = out if isinstance(out, list) else [out]
    rig = options.get("rig", "auto")
    contacts = [
        predicted_contacts(model, m, rig, should_stop) for m in checked(motions, should_stop, "contacts")
    ]
    return result_document(out, options, contacts, should_stop)


def result_document(
    out: Motion | list[Motion],
    options: dict | None = None,
    contacts: list[Contacts] | None = None,
    should_stop: ShouldStop | None = None,
) -> dict:
    """``{"motion": doc}`` or ``{"motions": [...]}`` of JSON motion documents in the spec's output
    conventions (``out_units``, ``out_up_axis``, ``rotation_format``; unset: the result's, which are the
    input's), each with its ``contacts`` (one per motion) where given. ``should_stop`` is checked
    between the steps of each document (TaskStopped)."""
    options = options or {}

    def document(m: Motion, c: Contacts | None) -> dict:
        if options.get("out_units"):
            m = m.to_units(options["out_units"])
        if options.get("out_up_axis"):
            stop_point(should_stop, "encoding the result")
            m = to_up_axis(m, options["out_up_axis"])
        stop_point(should_stop, "encoding the result")
        doc = json_motion.to_dict(m, options.get("rotation_format", "quat_wxyz"))
        return doc if c is None else {**doc, "contacts": c.to_dict()}

    motions = out if isinstance(out, list) else [out]
    pairs = zip(motions, contacts or [None] * len(motions))
    docs = [document(m, c) for m, c in checked(pairs, should_stop, "encoding the result")]
    return {"motions": docs} if isinstance(out, list) else {"motion": docs[0]}
