"""The LAFAN1 in-betweening protocol retargeted to a stock rig at another frame rate (``nemf bench
inbetween --rig cmu --rig-fps 120``).

Each window of the plain protocol (``bench.inbetween.lafan_windows``: the model's skeleton at its rate,
canonicalized) is resampled to the rig's rate on the model's skeleton (``motion.ops.resample``: SLERP)
and retargeted to the rig (``tasks.rigs.binding(model, rig).from_model``): the rig's ground truth.
Context and transition last as many seconds as the plain protocol's (10 and n frames at 30 fps: 40 and
4n at 120 fps), then one target frame. Interp and Zero-Vel work on the rig's own local rotations and
root; NeMF is the library's ``inbetween_batch`` of the keys on the rig at its rate (mapped to the model
and back, every key restored exactly: :func:`rig_nemf_completion` checks it). Metrics are
``bench.inbetween.transition_scores`` on the rig's own joints (no foot skating).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from nemf_apps.bench.inbetween import Completion, Scoring, Windows
from nemf_core.io.keyframes import Keyframes
from nemf_core.model.checkpoint import NeMFModel
from nemf_core.motion.motion import Motion
from nemf_core.motion.ops import resample
from nemf_core.motion.skeleton import Skeleton, unit_factor
from nemf_core.optimization import TTOConfig
from nemf_core.rig.stock import stock_skeleton
from nemf_core.tasks.inbetween import inbetween_batch
from nemf_core.tasks.rigs import binding

RIG_FPS = 120.0
"""The rig's frame rate unless one is given."""

KEY_TOLERANCE = 1e-9
"""How far a key may come back from a NeMF in-betweening on the rig (quaternion components; metres)."""


def stock_rig(model: NeMFModel, name: str) -> Skeleton:
    """The stock rig ``name`` (``nemf_core.rig.stock``: "cmu" is the 31-joint CMU-style rig) on the
    model's bone lengths: T pose, centimetres, Y up, ZXY Euler orders. ValueError for an unknown name."""
    return stock_skeleton(model.skeleton, name, pose="T", units="cm", up_axis="y", euler_order="ZXY")


def rig_windows(model: NeMFModel, rig: Skeleton, fps: float) -> Callable[[Windows], Windows]:
    """A function of model windows (the model's skeleton and rate, metres) -> the same windows
    resampled to ``fps`` on the model's skeleton and retargeted to ``rig`` (root in metres)."""
    bound = binding(model, rig)
    to_m = unit_factor(rig.units, "m")

    def prepare(windows: Windows) -> Windows:
        N = len(windows)
        if N == 0:
            return Windows(windows.quats.new_zeros(0, 0, rig.num_joints, 4), windows.root.new_zeros(0, 0, 3))
        dense = [
            resample(Motion(model.skeleton, q, p, model.fps), fps)
            for q, p in zip(windows.quats.numpy(), windows.root.numpy(), strict=True)
        ]
        T = dense[0].num_frames
        # retargeting is frame by frame: one motion of every window's frames in a row
        joined = Motion(
            model.skeleton,
            np.concatenate([m.rotations for m in dense]),
            np.concatenate([m.root_positions for m in dense]),
            fps,
        )
        on_rig = bound.from_model(joined)
        quats = torch.from_numpy(on_rig.rotations.reshape(N, T, rig.num_joints, 4))
        root = torch.from_numpy(on_rig.root_positions.reshape(N, T, 3) * to_m)
        return Windows(quats, root)

    return prepare


def keyframe_sets(
    rig: Skeleton, fps: float, quats: torch.Tensor, root: torch.Tensor, rotation_mask, root_mask
) -> list[Keyframes]:
    """The keys of windows on ``rig`` (quats (B, T, J, 4), root (B, T, 3) in metres, masks (B, T, J) and
    (B, T)) as one keyframe set each: every frame with a given value, root positions in the rig's units."""
    to_rig = unit_factor("m", rig.units)
    T = quats.shape[1]
    out = []
    for q, p, rm, pm in zip(
        quats.numpy(), root.numpy(), rotation_mask.numpy(), root_mask.numpy(), strict=True
    ):
        frames = np.flatnonzero(rm.any(axis=1) | pm)
        out.append(
            Keyframes(rig, fps, T, frames, q[frames], rm[frames], p[frames] * to_rig, pm[frames], rig.units)
        )
    return out


def check_keys(quats, root, pred_quats, pred_root, rotation_mask, root_mask) -> None:
    """AssertionError unless every given local rotation and root position (metres) came back within
    :data:`KEY_TOLERANCE`."""
    dq = (pred_quats - quats)[rotation_mask].abs().max().item() if rotation_mask.any() else 0.0
    dp = (pred_root - root)[root_mask].abs().max().item() if root_mask.any() else 0.0
    if not (dq <= KEY_TOLERANCE and dp <= KEY_TOLERANCE):
        raise AssertionError(
            f"NeMF on the rig moved its keys: rotations by up to {dq:.3g}, root by up to {dp:.3g} m"
        )


def rig_nemf_completion(
    model: NeMFModel,
    config: TTOConfig,
    batch_size: int = 64,
    progress: Callable[[int], None] | None = None,
    start: str = "auto",
    foot_lock: bool = False,
    method: str = "nemf",
    *,
    rig: Skeleton,
    fps: float,
) -> Completion:
    """NeMF in-betweening of windows on ``rig`` at ``fps`` (root in metres) as a user would run it:
    :func:`inbetween_batch` of their keys on the rig in batches of ``batch_size`` (``config``, ``start``
    ``foot_lock`` and ``method`` as in ``bench.inbetween.nemf_completion``); every key is checked to
    come back exactly (:func:`check_keys`)."""
    to_m = unit_factor(rig.units, "m")

    def complete(quats, root, rotation_mask, root_mask):
        sets = keyframe_sets(rig, fps, quats, root, rotation_mask, root_mask)
        q_out, p_out = [], []
        for i in range(0, len(sets), batch_size):
            motions = inbetween_batch(
                model,
                sets[i : i + batch_size],
                config=config,
                start=start,
                foot_lock=foot_lock,
                method=method,
            )
            q_out += [torch.from_numpy(m.rotations) for m in motions]
            p_out += [torch.from_numpy(m.root_positions * to_m) for m in motions]
            if progress is not None:
                progress(min(i + batch_size, len(sets)))
        q, p = torch.stack(q_out).to(quats.dtype), torch.stack(p_out).to(root.dtype)
        check_keys(quats, root, q, p, rotation_mask, root_mask)
        return q, p

    return complete


def rig_scoring(model: NeMFModel, name: str, fps: float = RIG_FPS) -> Scoring:
    """The LAFAN1 protocol's scoring on the stock rig ``name`` (:func:`stock_rig`) at ``fps``."""
    if not (fps > 0 and np.isfinite(fps)):
        raise ValueError(f"the rig's frame rate must be a positive number, got {fps}")
    rig = stock_rig(model, name)

    def nemf(m, config, batch_size=64, progress=None, start="auto", foot_lock=False, method="nemf"):
        return rig_nemf_completion(
            m, config, batch_size, progress, start, foot_lock, method, rig=rig, fps=fps
        )

    return Scoring(
        rig,
        fps,
        steps=fps / model.fps,
        prepare=rig_windows(model, rig, fps),
        chunk=32,
        nemf=nemf,
        rig=name,
    )
