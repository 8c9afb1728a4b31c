"""The foot-contact term of the test-time energy: feet that the GMP predicts on the floor should not slide.

For every contact joint c (the profile's ankles and toes) and every step between two frames, the
horizontal speed of the joint in the world (m/s, from the decoded pose and the GMP's root path) is
weighted by the probability that the joint is in contact at both frames, ``sigmoid(logit_t) *
sigmoid(logit_t+1)`` from the GMP's contact head. The probabilities are held fixed (no gradient), so
the optimization moves feet, not predictions. Each clip's term is the mean over its steps and contact
joints, times ``lambda_contact``; a batch sums (or averages) the clips' terms as the other terms do.
"""

from __future__ import annotations

import torch

from nemf_core.motion.ops import up_index

SPEED_EPS = 1e-8
"""(m/s)^2 under the square root, so the speed has a gradient at zero."""


def foot_world_positions(
    local_R: torch.Tensor, root: torch.Tensor, P: torch.Tensor, feet: list[int]
) -> torch.Tensor:
    """World positions (B, T, C, 3) of the joints ``feet`` from decoded local rotations (B, T, J, 3, 3)
    (joint 0: the root orientation), root positions (B, T, 3) and pelvis-frame positions (B, T, J, 3)."""
    return root[:, :, None] + (local_R[:, :, None, 0] @ P[:, :, feet, :, None])[..., 0]


def contact_clip_terms(
    local_R: torch.Tensor,
    root: torch.Tensor,
    P: torch.Tensor,
    logits: torch.Tensor,
    feet: list[int],
    up_axis: str,
    fps: float,
    weight: float,
) -> torch.Tensor:
    """Each clip's contact term (B,): ``weight`` times the contact-weighted mean horizontal foot speed
    (m/s); differentiable in the decoded tensors, not in ``logits`` (B, T, C)."""
    F = foot_world_positions(local_R, root, P, feet)
    if F.shape[1] < 2:
        return F.new_zeros(F.shape[0])
    step = F[:, 1:] - F[:, :-1]
    keep = torch.ones(3, dtype=F.dtype, device=F.device)
    keep[up_index(up_axis)] = 0.0
    speed = ((step * keep).square().sum(-1) + SPEED_EPS / fps**2).sqrt() * fps  # (B, T-1, C)
    p = torch.sigmoid(logits.detach())
    w = p[:, 1:] * p[:, :-1]
    return weight * (w * speed).mean(dim=(1, 2))


__all__ = ["contact_clip_terms", "foot_world_positions"]
