"""Turning latents into motions: decode the field, predict translation with the GMP, build a Motion.

This is the decoding half of every NeMF task (sampling, interpolation, composition, reconstruction).
The rotations and the GMP's input features go through the fused single nodes of ``model.fused``.
"""

from __future__ import annotations

from contextlib import AbstractContextManager, nullcontext

import torch

from nemf_core.features.representation import integrate_root_velocity, local_features, motion_from_tensors
from nemf_core.model import fused
from nemf_core.model.checkpoint import NeMFModel
from nemf_core.model.field import clip_times
from nemf_core.model.fused.kinematics import decoded_rotations, gmp_features
from nemf_core.motion.kinematics import positions_from_global_rotations
from nemf_core.motion.motion import Motion


def low_precision(module: torch.nn.Module, bf16: bool) -> AbstractContextManager:
    """Where ``module`` runs in bfloat16 (``bf16``): with frozen weights, the fused paths' bfloat16
    products (``fused.bf16_products``: large products only, the rest float32); while it trains, autocast.
    Without ``bf16``, float32."""
    if not bf16:
        return nullcontext()
    if fused.enabled() and not any(p.requires_grad for p in module.parameters()):
        return fused.bf16_products()
    return torch.autocast("cpu", dtype=torch.bfloat16)


def _local_rotations(model: NeMFModel, z_local, z_global, t) -> torch.Tensor:
    """Decoded local rotations (B, T, J, 3, 3) at times t (T,), the root's from the global head."""
    return _rotations(model, z_local, z_global, t)[0]


def _rotations(
    model: NeMFModel, z_local, z_global, t, bf16: bool = False
) -> tuple[torch.Tensor, torch.Tensor]:
    """Decoded (local rotations, pelvis-frame global rotations), each (B, T, J, 3, 3), at times t (T,)
    (``rotations_from_outputs`` as one autograd node, ``fused.kinematics``); ``bf16`` runs the field
    in bfloat16 (``low_precision``), the rotations are float32."""
    return _field_outputs(model, z_local, z_global, t, bf16)[:2]


def _field_outputs(
    model: NeMFModel, z_local, z_global, t, bf16: bool = False
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """(local rotations, global rotations) of :func:`_rotations`, and an integrated model's normalized
    root velocity and height (B, T, 4) from its global head (None for a model with a GMP)."""
    with low_precision(model.prior, bf16):
        rot6, glob = model.prior.decode(z_local, z_global, t)
    local_R, G = decoded_rotations(rot6.float(), glob[..., :6].float(), model.skeleton.parents)
    return local_R, G, (glob[..., 6:].float() if model.config.integrated else None)


def _integrated_path(model: NeMFModel, root_out: torch.Tensor, fps: float, start) -> torch.Tensor:
    """Root positions (B, T, 3) of an integrated model from its global head's normalized root velocity
    and height (B, T, 4), integrated as the GMP's are."""
    norm = model.normalizer
    vel = norm.denormalize("root_velocity", root_out[..., :3])
    height = norm.denormalize("root_height", root_out[..., 3:4])
    return integrate_root_velocity(vel, height, fps, model.skeleton.up_axis, start)


def _offsets(model: NeMFModel, like: torch.Tensor) -> torch.Tensor:
    return torch.as_tensor(model.skeleton.offsets, dtype=like.dtype, device=like.device)


def _gmp_translation(
    model: NeMFModel, local_R: torch.Tensor, fps: float, start, kinematics=None, bf16: bool = False
) -> torch.Tensor:
    """Root positions (B, T, 3) integrated from the GMP's output on local rotations (B, T, J, 3, 3);
    ``kinematics``: their pelvis-frame (global rotations, positions) if already known; ``bf16`` runs
    the GMP (not its input features) in bfloat16 (``low_precision``)."""
    return _gmp_outputs(model, local_R, fps, start, kinematics, bf16)[0]


def _gmp_outputs(
    model: NeMFModel, local_R: torch.Tensor, fps: float, start, kinematics=None, bf16: bool = False
) -> tuple[torch.Tensor, torch.Tensor]:
    """(root positions (B, T, 3), contact logits (B, T, C)) of :func:`_gmp_translation`."""
    sk = model.skeleton
    if kinematics is None:
        feats = local_features(local_R, _offsets(model, local_R), sk.parents, fps)
    else:
        feats = gmp_features(local_R, *kinematics, fps)  # features_from_kinematics as one autograd node
    with low_precision(model.gmp, bf16):
        g = model.gmp(feats)
    path = integrate_root_velocity(g["velocity"].float(), g["height"].float(), fps, sk.up_axis, start)
    return path, g["contact_logits"].float()


def decode_kinematics(
    model: NeMFModel,
    z_local: torch.Tensor,
    z_global: torch.Tensor,
    start: torch.Tensor | None = None,
    frames: int | None = None,
    bf16: bool = False,
    contacts: bool = False,
) -> tuple[torch.Tensor, ...]:
    """``decode_tensors`` at the model's rate, also returning the pelvis-frame global rotations
    (B, T, J, 3, 3) and joint positions (B, T, J, 3) (m) it computes on the way: (local rotations, root
    positions, global rotations, positions), float32, each computed once (what the TTO energy needs).
    ``bf16`` runs the field and the GMP in bfloat16 (``low_precision``); the kinematics stay float32.
    ``contacts`` also returns the GMP's contact logits (B, T, C), fifth."""
    n = frames or model.clip_length
    t = clip_times(n, model.clip_length, device=z_local.device)
    local_R, G, root_out = _field_outputs(model, z_local, z_global, t, bf16)
    P = positions_from_global_rotations(G, _offsets(model, G), model.skeleton.parents)
    if root_out is not None:  # an integrated model: no GMP, so no contact predictions either
        if contacts:
            raise ValueError("an integrated model has no GMP to predict foot contacts")
        return local_R, _integrated_path(model, root_out, model.fps, start), G, P
    root, logits = _gmp_outputs(model, local_R, model.fps, start, kinematics=(G, P), bf16=bf16)
    return (local_R, root, G, P, logits) if contacts else (local_R, root, G, P)


def decode_tensors(
    model: NeMFModel,
    z_local: torch.Tensor,
    z_global: torch.Tensor,
    fps: float | None = None,
    start: torch.Tensor | None = None,
    frames: int | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Local rotations (B, T, J, 3, 3) and root positions (B, T, 3) in metres for latents (B, Zl), (B, Zg).

    The clip's span is rendered at ``fps`` (default: the model's; 60, 120, 240 super-sample the field).
    Translation integrates the GMP's velocity from ``start`` (B, 3) (default: the origin), with the GMP's
    height. The GMP is a convolution trained at the model's rate, so at other rates it runs on the frames
    at the model's rate and its path is interpolated linearly. ``frames`` (at the model's rate, default
    the clip length) renders only the start of the clip: a short motion costs only its own frames.
    Differentiable with respect to the latents.
    """
    fps = fps or model.fps
    L = model.clip_length
    n = frames or L
    if fps == model.fps:
        return decode_kinematics(model, z_local, z_global, start, n)[:2]
    t = clip_times(n, L, step=model.fps / fps, device=z_local.device)
    local_R = _local_rotations(model, z_local, z_global, t)
    base, _, root_out = _field_outputs(model, z_local, z_global, clip_times(n, L, device=z_local.device))
    if root_out is not None:
        path = _integrated_path(model, root_out, model.fps, start)
    else:
        path = _gmp_translation(model, base, model.fps, start)  # (B, n, 3) at the model's rate
    src = torch.arange(t.shape[0], dtype=torch.float64, device=t.device) * (model.fps / fps)
    i0 = src.floor().long().clamp(min=0, max=max(n - 2, 0))
    w = (src - i0).to(path.dtype)[None, :, None]
    return local_R, path[:, i0] * (1 - w) + path[:, i0 + 1] * w


def decode_motions(
    model: NeMFModel, z_local: torch.Tensor, z_global: torch.Tensor, fps: float | None = None
) -> list[Motion]:
    """Motions (metres, the model's skeleton) for a batch of latents."""
    with torch.no_grad():
        local_R, root = decode_tensors(model, z_local, z_global, fps)
    fps = fps or model.fps
    return [motion_from_tensors(local_R[b], root[b], model.skeleton, fps) for b in range(local_R.shape[0])]
