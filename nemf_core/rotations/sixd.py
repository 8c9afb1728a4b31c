"""The continuous 6D rotation representation (Zhou et al. 2019): the first two rows of the matrix."""

import torch


def matrix_to_sixd(R: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) -> 6D (..., 6) = [R[0, :], R[1, :]]."""
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"rotation matrix must have shape (..., 3, 3), got {tuple(R.shape)}")
    return R[..., :2, :].reshape(*R.shape[:-2], 6)


SIXD_EPS = 1e-8
"""The default norm floor of ``sixd_to_matrix``."""


def sixd_to_matrix(d6: torch.Tensor, eps: float = SIXD_EPS) -> torch.Tensor:
    """6D (..., 6) -> rotation matrices (..., 3, 3) by Gram-Schmidt on the two rows.

    Differentiable; any 6D vector whose halves are not parallel gives a proper rotation.
    """
    if d6.shape[-1] != 6:
        raise ValueError(f"6D rotation must have shape (..., 6), got {tuple(d6.shape)}")
    a, b = d6[..., :3], d6[..., 3:]
    r0 = a / a.norm(dim=-1, keepdim=True).clamp_min(eps)
    b = b - (r0 * b).sum(-1, keepdim=True) * r0
    r1 = b / b.norm(dim=-1, keepdim=True).clamp_min(eps)
    r2 = torch.linalg.cross(r0, r1, dim=-1)
    return torch.stack([r0, r1, r2], dim=-2)
