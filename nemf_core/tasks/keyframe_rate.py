"""Keyframes at another frame rate: what the model, which works at its own rate, is given to match.

A key at frame ``f`` of a document at ``fps`` lies at ``f / fps`` seconds, which at the model's rate is
frame ``f * model_fps / fps``: rarely a whole frame. Each frame ``k`` of the model's grid takes, per
joint and for the root,

1. the key at its exact time, where the document has one there;
2. else the interpolation (SLERP of rotations, LERP of positions) of the two keys on the document's
   consecutive frames around it, where both are given (a run of context frames at 120 fps gives every
   model frame it spans);
3. else the one key whose nearest model frame is ``k`` (the closest, if several): it moves by under
   half a model frame.

The in-betweening then renders the result at the document's rate and restores every key there, at
its own frame, exactly (``tasks.inbetween.Rendering``); this module only chooses what the model aims at.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from nemf_core.io.keyframes import Keyframes
from nemf_core.rotations import quat_slerp

_EXACT = 1e-6  # of a frame: a time this close to a frame is on it


def model_length(length: int, fps: float, model_fps: float) -> int:
    """Frames at ``model_fps`` whose span covers ``length`` frames at ``fps`` (the last one included)."""
    if length < 2 or abs(fps - model_fps) < 1e-9 * model_fps:
        return length
    return math.ceil((length - 1) * model_fps / fps - _EXACT) + 1


def keyframes_at_rate(kf: Keyframes, fps: float) -> Keyframes:
    """``kf`` on the grid of ``fps`` (see the module docstring): the same skeleton and units, the length
    of :func:`model_length`, a key on every frame that gets a value for any joint or the root."""
    if abs(kf.fps - fps) < 1e-9 * fps:
        return kf
    T, J = kf.length, kf.skeleton.num_joints
    n = model_length(T, kf.fps, fps)
    quats = np.zeros((T, J, 4))
    quats[..., 0] = 1.0
    root = np.zeros((T, 3))
    rot_mask = np.zeros((T, J), dtype=bool)
    root_mask = np.zeros(T, dtype=bool)
    quats[kf.frames], root[kf.frames] = kf.rotations, kf.root_positions
    rot_mask[kf.frames], root_mask[kf.frames] = kf.rotation_mask, kf.root_mask

    position = np.arange(n) * (kf.fps / fps)  # each model frame's place on the document's frames
    nearest = np.rint(kf.frames * (fps / kf.fps)).astype(int)  # each key's model frame

    out_q = np.zeros((n, J, 4))
    out_q[..., 0] = 1.0
    out_p = np.zeros((n, 3))
    out_rm = np.zeros((n, J), dtype=bool)
    out_pm = np.zeros(n, dtype=bool)
    for k, u in enumerate(position):
        lo = int(math.floor(u + _EXACT))
        w = u - lo
        on = abs(w) < _EXACT
        mine = kf.frames[nearest == k]
        if mine.size:
            mine = mine[np.argsort(np.abs(mine - u), kind="stable")]
        # rotations, joint by joint
        for j in range(J):
            if on and lo < T and rot_mask[lo, j]:
                out_q[k, j], out_rm[k, j] = quats[lo, j], True
            elif not on and lo + 1 < T and rot_mask[lo, j] and rot_mask[lo + 1, j]:
                q = quat_slerp(
                    torch.from_numpy(quats[lo, j]), torch.from_numpy(quats[lo + 1, j]), torch.tensor(w)
                )
                out_q[k, j], out_rm[k, j] = q.numpy(), True
            else:
                given = [f for f in mine if rot_mask[f, j]]
                if given:
                    out_q[k, j], out_rm[k, j] = quats[given[0], j], True
        # the root
        if on and lo < T and root_mask[lo]:
            out_p[k], out_pm[k] = root[lo], True
        elif not on and lo + 1 < T and root_mask[lo] and root_mask[lo + 1]:
            out_p[k], out_pm[k] = root[lo] * (1 - w) + root[lo + 1] * w, True
        else:
            given = [f for f in mine if root_mask[f]]
            if given:
                out_p[k], out_pm[k] = root[given[0]], True
    frames = np.flatnonzero(out_rm.any(axis=1) | out_pm)
    return Keyframes(
        kf.skeleton,
        float(fps),
        n,
        frames.astype(np.int64),
        out_q[frames],
        out_rm[frames],
        out_p[frames],
        out_pm[frames],
        kf.units,
    )
