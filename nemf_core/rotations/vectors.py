"""Axis-angle vectors, skew-symmetric matrices and the geodesic distance between rotations."""

import roma
import torch


def axis_angle_to_matrix(v: torch.Tensor) -> torch.Tensor:
    """Rotation vectors (..., 3) (axis times angle in radians) -> rotation matrices (..., 3, 3)."""
    if v.shape[-1] != 3:
        raise ValueError(f"rotation vector must have shape (..., 3), got {tuple(v.shape)}")
    return roma.rotvec_to_rotmat(v)


def matrix_to_axis_angle(R: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) -> rotation vectors (..., 3), angle in [0, pi] radians."""
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"rotation matrix must have shape (..., 3, 3), got {tuple(R.shape)}")
    return roma.rotmat_to_rotvec(R)


def skew_to_vector(W: torch.Tensor) -> torch.Tensor:
    """The vector w of the skew-symmetric part of W (..., 3, 3), so that W ~ [w]x. Returns (..., 3)."""
    return 0.5 * torch.stack(
        [W[..., 2, 1] - W[..., 1, 2], W[..., 0, 2] - W[..., 2, 0], W[..., 1, 0] - W[..., 0, 1]], dim=-1
    )


GEODESIC_EPS = 1e-6
"""The default clamp of ``geodesic_distance``: cosines are kept in [-1 + eps, 1 - eps]."""


def geodesic_distance(R1: torch.Tensor, R2: torch.Tensor, eps: float = GEODESIC_EPS) -> torch.Tensor:
    """Angle in radians (...,) of R1 @ R2^T, for rotation matrices (..., 3, 3).

    ``acos((tr(R1 R2^T) - 1) / 2)`` with the argument clamped to ``[-1 + eps, 1 - eps]`` so that the
    gradient stays finite at zero distance (the cost: distances under about 2e-3 rad read as that floor).
    """
    trace = (R1 * R2).sum(dim=(-2, -1))
    return torch.acos(((trace - 1.0) / 2.0).clamp(-1.0 + eps, 1.0 - eps))
