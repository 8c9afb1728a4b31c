"""Reconstruction: a motion re-expressed by the prior (denoise, clean up, resample to any frame rate)."""

from __future__ import annotations

import torch

from nemf_core.checkpoint import NeMFModel
from nemf_core.features import motion_from_tensors
from nemf_core.motion import Motion
from nemf_core.optimization import Targets, TTOConfig, optimize_latents
from nemf_core.optimization.engine import ProgressCallback
from nemf_core.synthesis import decode_tensors
from nemf_core.tasks.common import canonicalize, encode, motion_tensors, pad_to_clip, uncanonicalize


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
    cfg = config or TTOConfig()
    cfg = TTOConfig(**{**cfg.__dict__, "iterations": iterations})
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
    out_fps = fps or model.fps
    with torch.no_grad():
        R_out, root_out = decode_tensors(model, z_l, z_g, fps=out_fps, start=root[:, 0])
    frames = int(round((T - 1) * out_fps / model.fps)) + 1
    result = motion_from_tensors(R_out[0, :frames], root_out[0, :frames], model.skeleton, out_fps)
    return uncanonicalize(c, result)
