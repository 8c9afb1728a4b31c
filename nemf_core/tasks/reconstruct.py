"""Reconstruction: a motion re-expressed by the prior (denoise, clean up, resample to any frame rate)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import torch

from nemf_core.checkpoint import NeMFModel
from nemf_core.features import motion_from_tensors
from nemf_core.motion import Motion
from nemf_core.optimization import Targets, TTOConfig, optimize_latents
from nemf_core.optimization.engine import ProgressCallback
from nemf_core.synthesis import decode_tensors
from nemf_core.tasks.common import Canonical, canonicalize, encode, motion_tensors, pad_to_clip, uncanonicalize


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
    iterations: int = 600,
    config: TTOConfig | None = None,
    callback: ProgressCallback | None = None,
    should_stop=None,
) -> FittedLatents:
    """Encode a motion (up to the clip length) and refine its latents by TTO on all of its frames."""
    cfg = replace(config or TTOConfig(), iterations=iterations)
    c = canonicalize(model, motion)
    T, L = c.motion.num_frames, model.clip_length
    local_R, root = motion_tensors(c.motion)
    padded_R, padded_root = pad_to_clip(local_R, L), pad_to_clip(root, L)
    z_l, z_g = encode(model, padded_R, padded_root)
    if iterations > 0:
        targets = Targets.full(padded_R, padded_root)
        targets.joint_mask[:, T:] = 0
        targets.root_mask[:, T:] = 0
        res = optimize_latents(model, targets, z_l, z_g, cfg, callback, should_stop)
        z_l, z_g = res.z_local, res.z_global
    return FittedLatents(z_l, z_g, c, root[:, 0], T)


def render(model: NeMFModel, z_local: torch.Tensor, z_global: torch.Tensor, frame: FittedLatents, fps: float | None = None) -> Motion:
    """Decode latents over ``frame``'s time span at ``fps`` and place the result in its world."""
    out_fps = fps or model.fps
    with torch.no_grad():
        R_out, root_out = decode_tensors(model, z_local, z_global, fps=out_fps, start=frame.start)
    frames = int(round((frame.num_frames - 1) * out_fps / model.fps)) + 1
    result = motion_from_tensors(R_out[0, :frames], root_out[0, :frames], model.skeleton, out_fps)
    return uncanonicalize(frame.canonical, result)


def reconstruct(
    model: NeMFModel,
    motion: Motion,
    iterations: int = 600,
    fps: float | None = None,
    config: TTOConfig | None = None,
    callback: ProgressCallback | None = None,
    should_stop=None,
) -> Motion:
    """Encode the motion, refine the latents for ``iterations`` TTO steps (0: encoder alone), decode.

    The motion may be on the model's skeleton or the raw skeleton of its training data, in any units and
    frame rate, up to the model's clip length once resampled. The result covers the same time span at
    ``fps`` (default: the model's), in the input's units, on the model's skeleton.
    """
    fit = fit_latents(model, motion, iterations, config, callback, should_stop)
    return render(model, fit.z_local, fit.z_global, fit, fps)
