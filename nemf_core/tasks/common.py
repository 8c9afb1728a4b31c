"""Shared steps of the tasks: bring a motion onto the model's skeleton and frame, encode, and back."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from nemf_core.errors import TaskInputError
from nemf_core.features.representation import compute_features
from nemf_core.model.checkpoint import NeMFModel
from nemf_core.motion.motion import Motion
from nemf_core.motion.ops import face_forward, resample
from nemf_core.rotations import matrix_to_quat, quat_multiply, quat_to_matrix


@dataclass
class Canonical:
    """A motion prepared for the model: metres, model fps, facing forward at frame 0.

    ``R`` (3, 3) and ``shift`` (3,) map world to canonical: ``canonical = R @ (world + shift)``.
    ``units`` is what the caller's motion used, to convert results back.
    """

    motion: Motion
    R: np.ndarray
    shift: np.ndarray
    units: str


def model_motion(model: NeMFModel, motion: Motion) -> Motion:
    """A motion on the model's skeleton in metres, as ``tasks.rigs.motion_on_model`` gives it (which maps
    any rig onto the model's and checks lengths and rigid bones); SkeletonMismatchError for another
    skeleton."""
    model.check_skeleton(motion.skeleton)
    return motion.to_units("m")


def canonicalize(model: NeMFModel, motion: Motion) -> Canonical:
    """The motion on the model's skeleton (:func:`model_motion`), at its frame rate, facing forward."""
    units = motion.skeleton.units
    m = resample(model_motion(model, motion), model.fps)
    canon, R, shift = face_forward(m, np.asarray(model.profile.root_forward))
    return Canonical(canon, R, shift, units)


def uncanonicalize(c: Canonical, motion: Motion) -> Motion:
    """A canonical-frame result back into the caller's world frame and units."""
    R = torch.from_numpy(c.R)
    q_inv = matrix_to_quat(R.T).expand(motion.num_frames, 4)
    rotations = motion.rotations.copy()
    rotations[:, 0] = quat_multiply(q_inv, torch.from_numpy(rotations[:, 0])).numpy()
    root = motion.root_positions @ c.R - c.shift
    return motion.replace(rotations=rotations, root_positions=root).to_units(c.units)


def motion_tensors(motion: Motion) -> tuple[torch.Tensor, torch.Tensor]:
    """(local rotmats (1, T, J, 3, 3), root positions (1, T, 3)) float32 of a metre-unit motion."""
    R = quat_to_matrix(torch.from_numpy(motion.rotations)).float()[None]
    return R, torch.from_numpy(motion.root_positions).float()[None]


def pad_to_clip(x: torch.Tensor, length: int) -> torch.Tensor:
    """Repeat the last frame (dim 1) so that T reaches ``length``; (B, T, ...) -> (B, length, ...)."""
    T = x.shape[1]
    if T > length:
        raise TaskInputError(f"the motion has {T} frames at the model's rate; at most {length} are supported")
    if T == length:
        return x
    return torch.cat([x, x[:, -1:].expand(-1, length - T, *x.shape[2:])], dim=1)


def encode(model: NeMFModel, local_R: torch.Tensor, root: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Latent means (z_l, z_g) of clips (B, L, J, 3, 3), (B, L, 3) of the model's clip length, one clip at
    a time: the encoder's products round differently over B clips than over one, and a clip's latents
    must not depend on the clips beside it."""
    sk = model.skeleton
    feats = compute_features(local_R, root, sk, model.profile, model.fps)
    parts = [feats.local, feats.root_orientation]
    if model.config.integrated:
        parts += [feats.root_velocity, feats.root_height]
    with torch.no_grad():
        clips = [model.prior.encode(*f) for f in zip(*(x.split(1) for x in parts))]
    return torch.cat([c[0] for c in clips]), torch.cat([c[2] for c in clips])  # the means of z_l, z_g
