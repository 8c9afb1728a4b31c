"""The two VAE encoders: local motion (skeleton convolutions) and root orientation (1D convolutions)."""

from __future__ import annotations

import torch
from torch import nn

from nemf_core.features.channels import LOCAL_CHANNELS
from nemf_core.model.config import ModelConfig
from nemf_core.model.skeleton_conv import ConvResidual, SkeletonResidual


class LocalEncoder(nn.Module):
    """Normalized local features (B, T, J, 15) -> mean and log-variance of z_l, each (B, z_local).
    ``in_channels`` per joint other than 15 makes the same network for other inputs (the keyframe
    encoder's, ``model.keyframe_encoder``)."""

    def __init__(self, parents, cfg: ModelConfig, in_channels: int = LOCAL_CHANNELS):
        super().__init__()
        blocks, c_in, par = [], in_channels, tuple(parents)
        for c_out in cfg.encoder_channels:
            block = SkeletonResidual(
                par, c_in, c_out, cfg.encoder_kernel, 2, cfg.neighbour_distance, pool=True
            )
            blocks.append(block)
            c_in, par = c_out, block.parents_out
        self.blocks = nn.Sequential(*blocks)
        flat = len(par) * c_in * (cfg.clip_length // 2 ** len(blocks))
        self.head = nn.Sequential(
            nn.Linear(flat, cfg.z_local), nn.PReLU(), nn.Linear(cfg.z_local, 2 * cfg.z_local)
        )
        self.clip_length = cfg.clip_length

    def forward(self, local: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        B, T, J, C = local.shape
        if T != self.clip_length:
            raise ValueError(f"the encoder needs clips of {self.clip_length} frames, got {T}")
        x = local.reshape(B, T, J * C).transpose(1, 2)  # (B, J*C, T)
        h = self.blocks(x).flatten(1)
        return self.head(h).chunk(2, dim=-1)


class RootEncoder(nn.Module):
    """Normalized root orientation (B, T, 6) -> mean and log-variance of z_g, each (B, z_global)
    (``in_channels`` other than 6: the same network for other inputs)."""

    def __init__(self, cfg: ModelConfig, in_channels: int = 6):
        super().__init__()
        chans = (in_channels, *cfg.root_encoder_channels)
        self.blocks = nn.Sequential(
            *[ConvResidual(a, b, cfg.encoder_kernel, down=True) for a, b in zip(chans[:-1], chans[1:])]
        )
        flat = chans[-1] * (cfg.clip_length // 2 ** len(cfg.root_encoder_channels))
        self.head = nn.Sequential(
            nn.Linear(flat, cfg.z_global), nn.PReLU(), nn.Linear(cfg.z_global, 2 * cfg.z_global)
        )

    def forward(self, root_orientation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.blocks(root_orientation.transpose(1, 2)).flatten(1)  # (B, C_in, T) -> (B, C * T')
        return self.head(h).chunk(2, dim=-1)
