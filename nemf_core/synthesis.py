"""Turning latents into motions: decode the field, predict translation with the GMP, build a Motion.

This is the decoding half of every NeMF task (sampling, interpolation, composition, reconstruction).
"""

from __future__ import annotations

import torch

from nemf_core.checkpoint import NeMFModel
from nemf_core.features import integrate_root_velocity, local_features, motion_from_tensors, motion_tensors_from_outputs
from nemf_core.model.field import clip_times
from nemf_core.motion import Motion


def decode_tensors(
    model: NeMFModel, z_local: torch.Tensor, z_global: torch.Tensor, fps: float | None = None, start: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Local rotations (B, T, J, 3, 3) and root positions (B, T, 3) in metres for latents (B, Zl), (B, Zg).

    The clip's span is rendered at ``fps`` (default: the model's; 60, 120, 240 super-sample the field).
    Translation integrates the GMP's velocity from ``start`` (B, 3) (default: the origin), with the GMP's
    height. Differentiable with respect to the latents.
    """
    fps = fps or model.fps
    sk = model.skeleton
    t = clip_times(model.clip_length, model.clip_length, step=model.fps / fps, device=z_local.device)
    rot6, root6 = model.prior.decode(z_local, z_global, t)
    dummy = torch.zeros(rot6.shape[:2] + (3,), dtype=rot6.dtype, device=rot6.device)
    local_R, _ = motion_tensors_from_outputs(rot6, root6, dummy, sk.parents)
    offsets = torch.as_tensor(sk.offsets, dtype=local_R.dtype, device=local_R.device)
    g = model.gmp(local_features(local_R, offsets, sk.parents, fps))
    root = integrate_root_velocity(g["velocity"], g["height"], fps, sk.up_axis, start)
    return local_R, root


def decode_motions(model: NeMFModel, z_local: torch.Tensor, z_global: torch.Tensor, fps: float | None = None) -> list[Motion]:
    """Motions (metres, the model's skeleton) for a batch of latents."""
    with torch.no_grad():
        local_R, root = decode_tensors(model, z_local, z_global, fps)
    fps = fps or model.fps
    return [motion_from_tensors(local_R[b], root[b], model.skeleton, fps) for b in range(local_R.shape[0])]


def sample_latents(model: NeMFModel, count: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """z_l (count, Zl) and z_g (count, Zg) drawn from N(0, I) with a seeded generator."""
    gen = torch.Generator().manual_seed(seed)
    cfg = model.config
    return torch.randn(count, cfg.z_local, generator=gen), torch.randn(count, cfg.z_global, generator=gen)


def sample_motions(model: NeMFModel, count: int, seed: int = 0, fps: float | None = None) -> list[Motion]:
    """``count`` new motions from the prior, with translation from the GMP."""
    return decode_motions(model, *sample_latents(model, count, seed), fps=fps)
