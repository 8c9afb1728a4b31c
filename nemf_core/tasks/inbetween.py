"""In-betweening: fill the frames between keyframes with motion from the prior, keeping the keyframes.

1. Fill every frame by SLERP of each joint's given rotations and LERP of the given root positions
   (held before the first and after the last; joints never given take the training data's mean pose).
2. Encode that fill as the initial latents, and optimize them against the keyframes only.
3. Decode, then restore every given keyframe value exactly: the residual at each keyframe is spread
   over the frames to the neighbouring keyframes with smoothstep weights, so nothing pops.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch

from nemf_core.checkpoint import NeMFModel
from nemf_core.features import motion_from_tensors
from nemf_core.io.keyframes import Keyframes
from nemf_core.motion import Motion
from nemf_core.optimization import Targets, TTOConfig, optimize_latents
from nemf_core.optimization.engine import ProgressCallback
from nemf_core.rotations import quat_conjugate, quat_multiply, quat_slerp
from nemf_core.synthesis import decode_tensors
from nemf_core.tasks.common import TaskInputError, canonicalize, encode, mean_pose, motion_tensors, pad_to_clip, uncanonicalize


def _smoothstep(w: np.ndarray) -> np.ndarray:
    return w * w * (3.0 - 2.0 * w)


def _segments(frames: np.ndarray, length: int, smooth: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For every frame: the indices (into ``frames``) of the keyframes before and after, and the weight
    of the later one (held constant before the first and after the last keyframe)."""
    t = np.arange(length)
    hi = np.clip(np.searchsorted(frames, t, side="left"), 0, len(frames) - 1)
    lo = np.clip(hi - (frames[hi] > t), 0, len(frames) - 1)
    span = np.maximum(frames[hi] - frames[lo], 1)
    w = np.clip((t - frames[lo]) / span, 0.0, 1.0)
    return lo, hi, _smoothstep(w) if smooth else w


def interpolate_quats(frames: np.ndarray, quats: np.ndarray, length: int, smooth: bool = False) -> np.ndarray:
    """(length, 4) SLERP through (K, 4) quaternions at sorted frames, held at both ends."""
    lo, hi, w = _segments(frames, length, smooth)
    q = torch.from_numpy(quats)
    return quat_slerp(q[lo], q[hi], torch.from_numpy(w)).numpy()


def interpolate_points(frames: np.ndarray, points: np.ndarray, length: int, smooth: bool = False) -> np.ndarray:
    """(length, 3) LERP through (K, 3) points at sorted frames, held at both ends."""
    lo, hi, w = _segments(frames, length, smooth)
    return points[lo] * (1 - w[:, None]) + points[hi] * w[:, None]


def slerp_fill(model: NeMFModel, kf: Keyframes) -> Motion:
    """The paper's initialization: per-joint SLERP and root LERP between the given keyframe values."""
    J, T = kf.skeleton.num_joints, kf.length
    neutral = mean_pose(model)
    rotations = np.empty((T, J, 4))
    for j in range(J):
        given = kf.rotation_mask[:, j]
        if given.any():
            rotations[:, j] = interpolate_quats(kf.frames[given], kf.rotations[given, j], T)
        else:
            rotations[:, j] = neutral[j]
    if kf.root_mask.any():
        root = interpolate_points(kf.frames[kf.root_mask], kf.root_positions[kf.root_mask], T)
    else:
        root = np.zeros((T, 3))
        root[:, 1 if kf.skeleton.up_axis == "y" else 2] = float(model.normalizer.root_height_mean)
    return Motion(kf.skeleton, rotations, root, kf.fps)


def restore_keyframes(motion: Motion, kf: Keyframes) -> Motion:
    """The motion with every given keyframe value exact, residuals spread smoothly between keyframes."""
    T = motion.num_frames
    rotations = motion.rotations.copy()
    for j in range(kf.skeleton.num_joints):
        given = kf.rotation_mask[:, j]
        if not given.any():
            continue
        f = kf.frames[given]
        pred = torch.from_numpy(motion.rotations[f, j])
        residual = quat_multiply(torch.from_numpy(kf.rotations[given, j]), quat_conjugate(pred)).numpy()
        residual *= np.sign(residual[:, :1] + 1e-12)  # shortest arcs
        spread = interpolate_quats(f, residual, T, smooth=True)
        rotations[:, j] = quat_multiply(torch.from_numpy(spread), torch.from_numpy(rotations[:, j])).numpy()
    root = motion.root_positions.copy()
    if kf.root_mask.any():
        f = kf.frames[kf.root_mask]
        root += interpolate_points(f, kf.root_positions[kf.root_mask] - motion.root_positions[f], T, smooth=True)
    return motion.replace(rotations=rotations, root_positions=root)


def inbetween(
    model: NeMFModel,
    keyframes: Keyframes,
    iterations: int = 600,
    config: TTOConfig | None = None,
    callback: ProgressCallback | None = None,
    should_stop=None,
) -> Motion:
    """The full motion of ``keyframes.length`` frames through the keyframes, in the keyframes' units."""
    if keyframes.fps != model.fps:
        raise TaskInputError(f"keyframes are at {keyframes.fps:g} fps; this model works at {model.fps:g} fps")
    if keyframes.length > model.clip_length:
        raise TaskInputError(f"length {keyframes.length} is more than the model's clip of {model.clip_length} frames")
    cfg = replace(config or TTOConfig(), iterations=iterations)
    model.check_skeleton(keyframes.skeleton)
    fill = slerp_fill(model, keyframes)
    c = canonicalize(model, fill)
    T, L = keyframes.length, model.clip_length
    local_R, root = motion_tensors(c.motion)
    padded_R, padded_root = pad_to_clip(local_R, L), pad_to_clip(root, L)
    z_l, z_g = encode(model, padded_R, padded_root)
    if iterations > 0:
        targets = Targets.full(padded_R, padded_root)
        targets.joint_mask.zero_()
        targets.root_mask.zero_()
        f = torch.from_numpy(keyframes.frames)
        targets.joint_mask[0, f] = torch.from_numpy(keyframes.rotation_mask).float()
        targets.root_mask[0, f] = torch.from_numpy(keyframes.root_mask).float()
        res = optimize_latents(model, targets, z_l, z_g, cfg, callback, should_stop)
        z_l, z_g = res.z_local, res.z_global
    with torch.no_grad():
        R_out, root_out = decode_tensors(model, z_l, z_g, start=root[:, 0])
    decoded = motion_from_tensors(R_out[0, :T], root_out[0, :T], model.skeleton, model.fps)
    world = uncanonicalize(c, decoded).to_units("m")
    return restore_keyframes(world, keyframes).to_units(keyframes.units)
