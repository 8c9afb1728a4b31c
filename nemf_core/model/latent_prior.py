"""Where sampling draws latents from, in place of N(0, I): a Gaussian fitted to the training clips'
latents, or a kernel density around them.

The VAE is trained with a small KL weight (1e-5), so its encodings of real clips sit far from the
standard normal, and decoding z ~ N(0, I) gives motions that mostly stand in place. The Gaussian
N(mean, C), the mean and covariance of the posterior means (z_l and z_g separately) over the training
clips, draws from where real motion is on average, but not from where it is: its draws fall between
the clips' encodings, and the decoder turns such blends into motions that barely move (0.17 m/s of root
speed against the test clips' 0.38, ``nemf bench sample``; a higher temperature makes it worse), while
the encodings themselves decode to motions that move. So a checkpoint may also hold the encodings as ``centres``: then a draw picks one at random and
adds Gaussian noise of the fitted covariance scaled by ``bandwidth`` (a kernel density estimate, a
mixture of N Gaussians N(z_i, h^2 C)): near real motion, and new for h > 0. Stored in a checkpoint as the
optional part ``latent_prior``.
"""

from __future__ import annotations

import torch
from torch import nn

RIDGE = 1e-4
"""Added to the covariance's diagonal, so that its Cholesky factor exists for any set of clips."""

DEFAULT_BANDWIDTH = 0.45
"""The kernel density's noise scale h. On the bundled model (``nemf bench sample --count 100 --seeds 3``,
AMD EPYC AVX2, 2026-12-22) the samples move at 1.27x / 1.20x / 1.05x of the test clips' root speed at
h = 0.2 / 0.3 / 0.45 (the Gaussian: 0.51x), with FID against training clips 133-145 (the Gaussian: 328;
two halves of the training clips: 98) and the test clips' diversity (41 against 40; the Gaussian: 33)."""


class LatentGaussian(nn.Module):
    """N(mean, L L^T) for z_l (Zl) and z_g (Zg), or with ``centres`` N > 0 the kernel density
    (1/N) sum_i N(c_i, h^2 L L^T) over stored latents c_i (``local_centres`` (N, Zl), ``global_centres``
    (N, Zg); one pick i for both halves, so a draw keeps the clip's pairing of z_l and z_g); ``draw`` maps
    standard normal draws (and picks) into it."""

    def __init__(self, z_local: int, z_global: int, centres: int = 0):
        super().__init__()
        self.register_buffer("local_mean", torch.zeros(z_local))
        self.register_buffer("local_chol", torch.eye(z_local))
        self.register_buffer("global_mean", torch.zeros(z_global))
        self.register_buffer("global_chol", torch.eye(z_global))
        if centres:
            self.register_buffer("local_centres", torch.zeros(centres, z_local))
            self.register_buffer("global_centres", torch.zeros(centres, z_global))
            self.register_buffer("bandwidth", torch.tensor(DEFAULT_BANDWIDTH))

    @property
    def centres(self) -> int:
        """The number of stored latents (0: the plain Gaussian)."""
        return int(self.local_centres.shape[0]) if hasattr(self, "local_centres") else 0

    def draw(
        self, eps_local: torch.Tensor, eps_global: torch.Tensor, picks: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Standard normal draws (B, Zl), (B, Zg) -> samples (B, Zl), (B, Zg): of the Gaussian, or, given
        ``picks`` (B,) indices into the centres, of the kernel density around those centres."""
        noise_l, noise_g = eps_local @ self.local_chol.T, eps_global @ self.global_chol.T
        if picks is None:
            return self.local_mean + noise_l, self.global_mean + noise_g
        if not self.centres:
            raise ValueError("this latent prior stores no centres to pick from")
        h = self.bandwidth
        return self.local_centres[picks] + h * noise_l, self.global_centres[picks] + h * noise_g

    @classmethod
    def fit(
        cls,
        z_local: torch.Tensor,
        z_global: torch.Tensor,
        centres: bool = False,
        bandwidth: float = DEFAULT_BANDWIDTH,
    ) -> LatentGaussian:
        """The Gaussians of latents (N, Zl), (N, Zg) (N >= 2): their means and covariances (+ RIDGE I);
        with ``centres``, the latents themselves too, for the kernel density of ``bandwidth``."""
        if bandwidth < 0:
            raise ValueError(f"bandwidth {bandwidth}: must be at least 0")
        out = cls(z_local.shape[1], z_global.shape[1], centres=z_local.shape[0] if centres else 0)
        for name, z in (("local", z_local), ("global", z_global)):
            z = z.double()
            mean = z.mean(0)
            cov = torch.cov(z.T) + RIDGE * torch.eye(z.shape[1], dtype=z.dtype)
            getattr(out, f"{name}_mean").copy_(mean.float())
            getattr(out, f"{name}_chol").copy_(torch.linalg.cholesky(cov).float())
            if centres:
                getattr(out, f"{name}_centres").copy_(z.float())
        if centres:
            out.bandwidth.fill_(bandwidth)
        return out


__all__ = ["DEFAULT_BANDWIDTH", "RIDGE", "LatentGaussian"]
