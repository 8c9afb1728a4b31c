"""A Gaussian fitted to the training clips' latents, to sample from in place of N(0, I).

The VAE is trained with a small KL weight (1e-5), so its encodings of real clips sit far from the
standard normal, and decoding z ~ N(0, I) gives motions that mostly stand in place. Sampling instead from
N(mean, C), the mean and covariance of the posterior means (z_l and z_g separately) over the training
clips, draws from where real motion is. Stored in a checkpoint as the optional part ``latent_prior``.
"""

from __future__ import annotations

import torch
from torch import nn

RIDGE = 1e-4
"""Added to the covariance's diagonal, so that its Cholesky factor exists for any set of clips."""


class LatentGaussian(nn.Module):
    """N(mean, L L^T) for z_l (Zl) and z_g (Zg); ``draw`` maps standard normal draws into it."""

    def __init__(self, z_local: int, z_global: int):
        super().__init__()
        self.register_buffer("local_mean", torch.zeros(z_local))
        self.register_buffer("local_chol", torch.eye(z_local))
        self.register_buffer("global_mean", torch.zeros(z_global))
        self.register_buffer("global_chol", torch.eye(z_global))

    def draw(self, eps_local: torch.Tensor, eps_global: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Standard normal draws (B, Zl), (B, Zg) -> samples of the fitted Gaussians, (B, Zl), (B, Zg)."""
        return (
            self.local_mean + eps_local @ self.local_chol.T,
            self.global_mean + eps_global @ self.global_chol.T,
        )

    @classmethod
    def fit(cls, z_local: torch.Tensor, z_global: torch.Tensor) -> LatentGaussian:
        """The Gaussians of latents (N, Zl), (N, Zg) (N >= 2): their means and covariances (+ RIDGE I)."""
        out = cls(z_local.shape[1], z_global.shape[1])
        for name, z in (("local", z_local), ("global", z_global)):
            z = z.double()
            mean = z.mean(0)
            cov = torch.cov(z.T) + RIDGE * torch.eye(z.shape[1], dtype=z.dtype)
            getattr(out, f"{name}_mean").copy_(mean.float())
            getattr(out, f"{name}_chol").copy_(torch.linalg.cholesky(cov).float())
        return out


__all__ = ["RIDGE", "LatentGaussian"]
