"""Reconstruction: a motion re-expressed by the prior (denoise, clean up, resample to any frame rate)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from nemf_core.features.representation import motion_from_tensors
from nemf_core.model.checkpoint import NeMFModel
from nemf_core.model.decoding import decode_tensors
from nemf_core.motion.fill import smoothstep
from nemf_core.motion.motion import Motion
from nemf_core.motion.ops import resample, resampled_frames
from nemf_core.optimization import Targets, TTOConfig, optimize_latents
from nemf_core.optimization.engine import ProgressCallback, task_config
from nemf_core.optimization.stopping import checked, stepper, stop_if_cancelled, stop_point
from nemf_core.rotations import quat_slerp
from nemf_core.tasks.common import (
    Canonical,
    canonicalize,
    encode,
    model_motion,
    motion_tensors,
    pad_to_clip,
    uncanonicalize,
)
from nemf_core.tasks.rigs import Rig, motion_on_model

FIT_TTO = TTOConfig(lambda_local=1.0)
"""TTO settings for fitting a whole observed motion (reconstruction, interpolation's endpoints): the
training energy plus the local-rotation term at weight 1. With every joint observed, the training energy
leaves twists of the end joints weakly determined; the term took the local rotation error of 16 test
clips after 300 iterations from 6.17 to 4.93 degrees for 1.51 -> 1.62 cm of position error (`nemf bench
recon --iterations 300 --limit 16 --local-weights 0,1,3`; weight 3: 4.52 degrees, 1.84 cm)."""


@dataclass
class FittedLatents:
    """Latents (1, Z) of one motion, with the frame that maps them back to its world."""

    z_local: torch.Tensor
    z_global: torch.Tensor
    canonical: Canonical
    start: torch.Tensor  # (1, 3) canonical root position at frame 0
    num_frames: int  # at the model's rate


def fit_latents(
    model: NeMFModel,
    motion: Motion,
    iterations: int | None = None,
    config: TTOConfig | None = None,
    callback: ProgressCallback | None = None,
    should_stop=None,
) -> FittedLatents:
    """Encode a motion (up to the clip length) and refine its latents by TTO on all of its frames:
    ``iterations`` steps, or ``config.iterations`` (default ``FIT_TTO``; see ``engine.task_config``).
    TaskStopped once ``should_stop()`` says stop (``optimization.stopping``)."""
    cfg = task_config(config, iterations, FIT_TTO)
    c = canonicalize(model, motion)
    T, L = c.motion.num_frames, model.clip_length
    local_R, root = motion_tensors(c.motion)
    padded_R, padded_root = pad_to_clip(local_R, L), pad_to_clip(root, L)
    z_l, z_g = encode(model, padded_R, padded_root)
    if cfg.iterations > 0:
        targets = Targets.full(padded_R, padded_root)
        targets.joint_mask[:, T:] = 0
        targets.root_mask[:, T:] = 0
        res = optimize_latents(model, targets, z_l, z_g, cfg, callback, should_stop)
        stop_if_cancelled(res.cancelled)
        z_l, z_g = res.z_local, res.z_global
    return FittedLatents(z_l, z_g, c, root[:, 0], T)


def render(
    model: NeMFModel,
    z_local: torch.Tensor,
    z_global: torch.Tensor,
    frame: FittedLatents,
    fps: float | None = None,
) -> Motion:
    """Decode latents over ``frame``'s time span at ``fps`` and place the result in its world."""
    out_fps = fps or model.fps
    with torch.no_grad():
        R_out, root_out = decode_tensors(model, z_local, z_global, fps=out_fps, start=frame.start)
    frames = resampled_frames(frame.num_frames, model.fps, out_fps)  # the span, no extrapolation
    result = motion_from_tensors(R_out[0, :frames], root_out[0, :frames], model.skeleton, out_fps)
    return uncanonicalize(frame.canonical, result)


def window_starts(num_frames: int, length: int, hop: int) -> list[int]:
    """Starts of ``length``-frame windows every ``hop`` frames covering ``num_frames`` (> length), the last
    one ending at the last frame."""
    starts = list(range(0, num_frames - length, hop))
    return starts + [num_frames - length]


def blend_windows(pieces: list[Motion], starts: list[int], num_frames: int) -> Motion:
    """One motion of ``num_frames`` from overlapping pieces (same skeleton, units and fps) placed at
    ``starts`` (frames, increasing): in each overlap the later piece takes over with smoothstep weights,
    rotations by SLERP and root positions by LERP, so there is no seam."""
    J = pieces[0].skeleton.num_joints
    rotations = np.zeros((num_frames, J, 4))
    root = np.zeros((num_frames, 3))
    end = 0
    for piece, s in zip(pieces, starts):
        n = min(piece.num_frames, num_frames - s)
        q, p = piece.rotations[:n], piece.root_positions[:n]
        overlap = max(0, end - s)
        if overlap:
            w = smoothstep(torch.arange(1, overlap + 1, dtype=torch.float64) / (overlap + 1))
            old_q = torch.from_numpy(rotations[s : s + overlap])
            rotations[s : s + overlap] = quat_slerp(old_q, torch.from_numpy(q[:overlap]), w[:, None]).numpy()
            root[s : s + overlap] = (
                root[s : s + overlap] * (1 - w[:, None].numpy()) + p[:overlap] * w[:, None].numpy()
            )
        rotations[s + overlap : s + n] = q[overlap:n]
        root[s + overlap : s + n] = p[overlap:n]
        end = s + n
    return pieces[0].replace(rotations=rotations, root_positions=root)


def reconstruct_windows(
    model: NeMFModel,
    motion: Motion,
    iterations: int | None = None,
    fps: float | None = None,
    config: TTOConfig | None = None,
    callback: ProgressCallback | None = None,
    should_stop=None,
    hop: int | None = None,
) -> Motion:
    """Reconstruction of a motion longer than the model's clip: clips of the model's length every ``hop``
    frames (default half a clip) at the model's rate, each canonicalized on its own, encoded and refined
    in one batched optimization (each window as it is refined alone), decoded at ``fps`` and blended
    across their overlaps. ``should_stop`` is checked between windows (TaskStopped)."""
    cfg = task_config(config, iterations, FIT_TTO)
    L = model.clip_length
    m = resample(model_motion(model, motion), model.fps)
    T = m.num_frames
    starts = window_starts(T, L, hop or L // 2)
    canon = [canonicalize(model, m.frames(s, s + L)) for s in checked(starts, should_stop, "encoding")]
    tensors = [motion_tensors(c.motion) for c in canon]
    local_R = torch.cat([t[0] for t in tensors])
    root = torch.cat([t[1] for t in tensors])
    z_l, z_g = encode(model, local_R, root)
    if cfg.iterations > 0:
        res = optimize_latents(model, Targets.full(local_R, root), z_l, z_g, cfg, callback, should_stop)
        stop_if_cancelled(res.cancelled)
        z_l, z_g = res.z_local, res.z_global
    out_fps = fps or model.fps
    r = out_fps / model.fps
    pieces = []
    for k, c in checked(enumerate(canon), should_stop, "rendering"):
        frame = FittedLatents(z_l[k : k + 1], z_g[k : k + 1], c, root[k : k + 1, 0], L)
        pieces.append(render(model, frame.z_local, frame.z_global, frame, out_fps).to_units("m"))
    total = resampled_frames(T, model.fps, out_fps)
    out_starts = [min(int(round(s * r)), total - p.num_frames) for s, p in zip(starts, pieces)]
    out = blend_windows(pieces, out_starts, total)  # the last piece ends at the last frame
    return out.to_units(motion.skeleton.units)


def reconstruct(
    model: NeMFModel,
    motion: Motion,
    iterations: int | None = None,
    fps: float | None = None,
    config: TTOConfig | None = None,
    callback: ProgressCallback | None = None,
    should_stop=None,
    rig: Rig = "auto",
) -> Motion:
    """Encode the motion, refine the latents for ``iterations`` TTO steps (0: encoder alone; None:
    ``config.iterations``, default ``FIT_TTO``'s; both given must agree), decode.

    The motion may be on any humanoid rig that ``rig`` maps onto the model's skeleton
    (``tasks.rigs``), in any units, up axis, frame rate and length (longer than the model's clip:
    :func:`reconstruct_windows`). The result covers the same time span, rendered from the motion
    field at ``fps`` (default: the motion's own rate), on the motion's rig in its units; joints the
    model does not drive keep the motion's own animation. ``should_stop`` is checked through every
    stage (each iteration, rendering, resampling, retargeting): TaskStopped once it says stop.
    """
    on_model, bound, motion = motion_on_model(model, motion, rig)
    stop_point(should_stop, "retargeting")
    out_fps = fps or motion.fps
    if resampled_frames(on_model.num_frames, on_model.fps, model.fps) > model.clip_length:
        out = reconstruct_windows(model, on_model, iterations, out_fps, config, callback, should_stop)
    else:
        fit = fit_latents(model, on_model, iterations, config, callback, should_stop)
        stop_point(should_stop, "rendering")
        out = render(model, fit.z_local, fit.z_global, fit, out_fps)
    stop_point(should_stop, "resampling")
    source = input_at(motion, out_fps, out.num_frames)
    stop_point(should_stop, "retargeting")
    return bound.from_model(out, source=source, step=stepper(should_stop, "retargeting"))


def input_at(motion: Motion, fps: float, frames: int) -> Motion:
    """The first ``frames`` frames of ``motion`` resampled to ``fps`` (the user rig's own animation
    beside a result rendered at that rate)."""
    return resample(motion, fps).frames(0, frames)
