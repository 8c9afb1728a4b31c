"""The generative NeMF: two encoders and the motion field, with the feature normalizer."""

from __future__ import annotations

import torch
from torch import nn

from nemf_core.model.config import ModelConfig
from nemf_core.model.encoders import LocalEncoder, RootEncoder
from nemf_core.model.field import MotionField, clip_times
from nemf_core.model.normalizer import Normalizer


class NeMFPrior(nn.Module):
    """VAE over clips of ``cfg.clip_length`` frames.

    encode: raw local features (B, L, J, 15) and root orientation (B, L, 6) -> (mu_l, logvar_l, mu_g, logvar_g).
    decode: z_l (B, Zl), z_g (B, Zg) at times t (B, T) -> 6D global rotations (B, T, J, 6), pelvis frame,
    and root orientation (B, T, 6).
    """

    def __init__(self, parents, cfg: ModelConfig, normalizer: Normalizer):
        super().__init__()
        self.cfg = cfg
        self.normalizer = normalizer
        self.local_encoder = LocalEncoder(parents, cfg)
        self.root_encoder = RootEncoder(cfg, 10 if cfg.integrated else 6)
        self.field = MotionField(len(parents), cfg)

    def forward(
        self,
        local: torch.Tensor,
        root_orientation: torch.Tensor,
        sample: bool = True,
        root_velocity: torch.Tensor | None = None,
        root_height: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, ...]:
        """Encode, draw z (the means when ``sample`` is False) and decode at the clip's frames.

        Returns (rot6 (B, L, J, 6), root6 (B, L, 6), mu_l, logvar_l, mu_g, logvar_g); an integrated
        model (which also encodes root velocity (B, L, 3) and height (B, L, 1)) returns its global
        output (B, L, 10) in place of root6.
        """
        mu_l, logvar_l, mu_g, logvar_g = self.encode(local, root_orientation, root_velocity, root_height)
        z_l, z_g = mu_l, mu_g
        if sample:
            z_l = mu_l + torch.randn_like(mu_l) * (0.5 * logvar_l).exp()
            z_g = mu_g + torch.randn_like(mu_g) * (0.5 * logvar_g).exp()
        rot6, root6 = self.decode(z_l, z_g)
        return rot6, root6, mu_l, logvar_l, mu_g, logvar_g

    def encode(
        self,
        local: torch.Tensor,
        root_orientation: torch.Tensor,
        root_velocity: torch.Tensor | None = None,
        root_height: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, ...]:
        """(mu_l, logvar_l, mu_g, logvar_g) of raw features; root velocity and height only for an
        integrated model (``cfg.integrated``), which needs them."""
        mu_l, logvar_l = self.local_encoder(self.normalizer.normalize("local", local))
        root = self.normalizer.normalize("root_orientation", root_orientation)
        if self.cfg.integrated:
            if root_velocity is None or root_height is None:
                raise ValueError("an integrated model encodes root velocity and height too")
            root = torch.cat(
                [
                    root,
                    self.normalizer.normalize("root_velocity", root_velocity),
                    self.normalizer.normalize("root_height", root_height),
                ],
                dim=-1,
            )
        mu_g, logvar_g = self.root_encoder(root)
        return mu_l, logvar_l, mu_g, logvar_g

    def decode(
        self, z_local: torch.Tensor, z_global: torch.Tensor, t: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        if t is None:
            t = clip_times(self.cfg.clip_length, self.cfg.clip_length, device=z_local.device)
        if t.ndim == 1:
            t = t.expand(z_local.shape[0], -1)
        return self.field(t, z_local, z_global)
