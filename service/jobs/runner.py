"""``run_job``: one job spec in, one JSON-ready result out. The only code that calls the model.

It is a pure function of (model, spec) apart from the two callbacks, so any worker (this service's
process pool, a Celery task, a Ray actor) can run it.
"""

from __future__ import annotations

from collections.abc import Callable

from nemf_core.io import json_motion
from nemf_core.model.checkpoint import NeMFModel
from nemf_core.motion.motion import Motion
from nemf_core.tasks.blend import compose, interpolate
from nemf_core.tasks.fit import fit_motion
from nemf_core.tasks.inbetween import inbetween
from nemf_core.tasks.reconstruct import reconstruct
from nemf_core.tasks.sample import sample_motions
from service.jobs.spec import decode_inputs

Progress = Callable[[int, int, float], None]  # (iteration, total, loss)
ShouldStop = Callable[[], bool]


def run_job(
    model: NeMFModel, spec: dict, progress: Progress | None = None, should_stop: ShouldStop | None = None
) -> dict:
    """Run the job ``spec`` (see ``service.jobs.spec``) and return ``{"motion": doc}`` or
    ``{"motions": [doc, ...]}`` with JSON motion documents (skeleton included, the input's units).

    Options a spec leaves out take the core's defaults (iterations: the task's ``TTOConfig``).
    Raises the core's errors (MotionFormatError, SkeletonMismatchError, TaskInputError, ValueError) for
    inputs it cannot use.
    """
    inputs = decode_inputs(spec, model.skeleton)
    opts = spec.get("options", {})
    kind = spec["kind"]
    if kind == "reconstruct":
        out = reconstruct(
            model,
            inputs["motion"],
            opts.get("iterations"),
            opts.get("fps"),
            callback=progress,
            should_stop=should_stop,
        )
    elif kind == "inbetween":
        out = inbetween(
            model,
            inputs["keyframes"],
            opts.get("iterations"),
            callback=progress,
            should_stop=should_stop,
            start=opts.get("start", "auto"),
            foot_lock=opts.get("foot_lock", False),
            contact_weight=opts.get("contact_weight"),
        )
    elif kind == "sample":
        out = sample_motions(model, opts.get("count", 1), opts.get("seed", 0), opts.get("fps"))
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
    return result_document(out)


def result_document(out: Motion | list[Motion]) -> dict:
    if isinstance(out, list):
        return {"motions": [json_motion.to_dict(m) for m in out]}
    return {"motion": json_motion.to_dict(out)}
