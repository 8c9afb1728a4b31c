"""Latent interpolation and composition of motions (docs/method.md section 4)."""

from __future__ import annotations

import torch

from nemf_core.model.checkpoint import NeMFModel
from nemf_core.motion.motion import Motion
from nemf_core.optimization.engine import ProgressCallback
from nemf_core.optimization.stopping import checked, stepper, stop_point
from nemf_core.tasks.reconstruct import fit_latents, render
from nemf_core.tasks.rigs import Rig, motion_on_model


def _two_fits(model: NeMFModel, a: Motion, b: Motion, iterations: int, callback, should_stop):
    """Latents of both motions; progress counts the two optimizations as one run of 2 x iterations."""

    def second(i: int, n: int, loss: float) -> None:
        if callback is not None:
            callback(iterations + i, 2 * iterations, loss)

    def first(i: int, n: int, loss: float) -> None:
        if callback is not None:
            callback(i, 2 * iterations, loss)

    fa = fit_latents(model, a, iterations, callback=first, should_stop=should_stop)
    stop_point(should_stop, "encoding")
    fb = fit_latents(model, b, iterations, callback=second, should_stop=should_stop)
    return fa, fb


def interpolate(
    model: NeMFModel,
    a: Motion,
    b: Motion,
    steps: int,
    iterations: int = 0,
    fps: float | None = None,
    callback: ProgressCallback | None = None,
    should_stop=None,
    rig: Rig = "auto",
) -> list[Motion]:
    """``steps`` motions decoded along the line from A's latents to B's (alpha = 0 .. 1), placed in A's
    world and spanning A's duration, at ``fps`` (default: A's rate), on A's rig (A and B may be on
    different rigs; ``rig`` maps both, ``tasks.rigs``). ``should_stop`` is checked through every stage
    (each fit's iterations, each step's rendering): TaskStopped once it says stop."""
    if steps < 2:
        raise ValueError(f"steps must be at least 2, got {steps}")
    a_model, bound, _ = motion_on_model(model, a, rig)
    stop_point(should_stop, "retargeting")
    b_model, _, _ = motion_on_model(model, b, rig)
    fa, fb = _two_fits(model, a_model, b_model, iterations, callback, should_stop)
    out = []
    for alpha in checked(torch.linspace(0.0, 1.0, steps), should_stop, "rendering"):
        z_l = torch.lerp(fa.z_local, fb.z_local, alpha)
        z_g = torch.lerp(fa.z_global, fb.z_global, alpha)
        motion = render(model, z_l, z_g, fa, fps or a.fps)
        stop_point(should_stop, "retargeting")
        out.append(bound.from_model(motion, step=stepper(should_stop, "retargeting")))
    return out


def compose(
    model: NeMFModel,
    local_motion: Motion,
    global_motion: Motion,
    iterations: int = 0,
    fps: float | None = None,
    callback: ProgressCallback | None = None,
    should_stop=None,
    rig: Rig = "auto",
) -> Motion:
    """Local motion of one motion with the root orientation of another (z_l of the first, z_g of the
    second), translation from the GMP; placed in the second motion's world, over its duration, at
    ``fps`` (default: the second's rate), on the first motion's rig (the body it keeps). ``should_stop``
    is checked through every stage: TaskStopped once it says stop."""
    local_model, bound, _ = motion_on_model(model, local_motion, rig)
    stop_point(should_stop, "retargeting")
    global_model, _, _ = motion_on_model(model, global_motion, rig)
    fl, fg = _two_fits(model, local_model, global_model, iterations, callback, should_stop)
    stop_point(should_stop, "rendering")
    out = render(model, fl.z_local, fg.z_global, fg, fps or global_motion.fps)
    stop_point(should_stop, "retargeting")
    return bound.from_model(out, step=stepper(should_stop, "retargeting"))
