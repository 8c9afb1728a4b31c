"""Interpolation between sparse observations, batched: the in-betweening initialization (SLERP of
rotations, LERP of positions), the Interp baseline, and the spreading of keyframe corrections.

Observations are given as dense tensors over every frame plus a boolean mask of the observed frames.
Between two observed frames the value is interpolated; before the first and after the last it is held.
"""

from __future__ import annotations

import torch

from nemf_core.rotations import quat_conjugate, quat_multiply, quat_slerp


def smoothstep(w: torch.Tensor) -> torch.Tensor:
    """3w^2 - 2w^3: weights in [0, 1] that start and end with zero slope."""
    return w * w * (3.0 - 2.0 * w)


def brackets(mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """For every frame of (..., T) masks: the observed frame at or before it (lo), at or after it
    (hi), and the weight of hi, ``(t - lo) / (hi - lo)``; held at both ends. Rows without any
    observation get lo = hi = 0 (the caller decides what they mean)."""
    T = mask.shape[-1]
    t = torch.arange(T, device=mask.device).expand_as(mask)
    before = torch.where(mask, t, -1).cummax(dim=-1).values
    after = torch.where(mask, t, T).flip(-1).cummin(dim=-1).values.flip(-1)
    first, last = after[..., :1].expand_as(after), before[..., -1:].expand_as(before)
    lo = torch.where(before >= 0, before, first).clamp(0, T - 1)
    hi = torch.where(after < T, after, last).clamp(0, T - 1)
    span = (hi - lo).clamp_min(1)
    w = ((t - lo).float() / span).clamp(0.0, 1.0)
    return lo, hi, w


def fill_quats(
    quats: torch.Tensor, mask: torch.Tensor, smooth: bool = False, default: torch.Tensor | None = None
) -> torch.Tensor:
    """Every frame of (B, T, J, 4) wxyz quaternions by shortest-path SLERP between the frames where
    ``mask`` (B, T, J) is true. Joints never observed take ``default`` (J, 4) (identity if None).
    ``smooth`` eases the weights with smoothstep."""
    q = quats.transpose(1, 2)  # (B, J, T, 4)
    m = mask.transpose(1, 2)
    lo, hi, w = brackets(m)
    w = (smoothstep(w) if smooth else w).to(q.dtype)
    a = q.gather(2, lo[..., None].expand(-1, -1, -1, 4))
    b = q.gather(2, hi[..., None].expand(-1, -1, -1, 4))
    out = quat_slerp(a, b, w)
    fallback = (
        q.new_tensor([1.0, 0.0, 0.0, 0.0]).expand_as(q)
        if default is None
        else default.to(q)[None, :, None, :].expand_as(q)
    )
    out = torch.where(m.any(-1, keepdim=True)[..., None], out, fallback)
    return out.transpose(1, 2)


def fill_points(points: torch.Tensor, mask: torch.Tensor, smooth: bool = False) -> torch.Tensor:
    """Every frame of (B, T, D) points by LERP between the frames where ``mask`` (B, T) is true
    (held at both ends; a row never observed is returned as given)."""
    lo, hi, w = brackets(mask)
    w = (smoothstep(w) if smooth else w).to(points.dtype)[..., None]
    D = points.shape[-1]
    a = points.gather(1, lo[..., None].expand(-1, -1, D))
    b = points.gather(1, hi[..., None].expand(-1, -1, D))
    out = a * (1 - w) + b * w
    return torch.where(mask.any(-1)[:, None, None], out, points)


def restore_quats(pred: torch.Tensor, keys: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``pred`` (B, T, J, 4) corrected so that it equals ``keys`` where ``mask`` (B, T, J); the
    correction rotation at each key is spread towards the neighbouring keys with smoothstep weights,
    so no frame jumps. Keys come back as given, bit for bit (sign included)."""
    residual = quat_multiply(keys, quat_conjugate(pred))
    residual = torch.where(residual[..., :1] < 0, -residual, residual)  # shortest arcs
    identity = residual.new_tensor([1.0, 0.0, 0.0, 0.0]).expand_as(residual)
    residual = torch.where(mask[..., None], residual, identity)
    corrected = quat_multiply(fill_quats(residual, mask, smooth=True), pred)
    return torch.where(mask[..., None], keys.to(corrected), corrected)


def restore_points(pred: torch.Tensor, keys: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``pred`` (B, T, D) plus the smoothly spread residual, so that it equals ``keys`` where ``mask`` (B, T),
    bit for bit."""
    residual = torch.where(mask[..., None], keys - pred, torch.zeros_like(pred))
    corrected = pred + fill_points(residual, mask, smooth=True)
    return torch.where(mask[..., None], keys.to(corrected), corrected)
