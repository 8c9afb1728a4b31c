"""The motion field: an MLP f(t; z_l, z_g) that returns the pose at any time t.

Per frame: positional encoding PE(t) = [sin(2^k t), cos(2^k t)], k < pe_bands. Layer 1 reads
[PE(t), z_l]; every later layer reads [h, PE(t), z_l], and the last ``global_layers`` also z_g. Each is
Linear -> LayerNorm -> ReLU. The local head (J x 6D global rotations, pelvis frame) reads layer
``local_head_after``; the global head (root orientation, 6D) reads the last layer.

Because z_l and z_g are constant over a sequence, each layer's Linear is split into a per-frame part
(h, PE) and a per-sequence part (z): the latter is computed once per sequence and broadcast over
frames. This is exact and removes the latent multiply-adds from every frame.
"""

from __future__ import annotations

import torch
from torch import nn

from nemf_core.model.config import ModelConfig
from nemf_core.model.fused import field as fused_field


def positional_encoding(t: torch.Tensor, bands: int) -> torch.Tensor:
    """(..., T) times -> (..., T, 2 * bands): [sin(2^k t)]_k then [cos(2^k t)]_k (no pi factor)."""
    freqs = 2.0 ** torch.arange(bands, dtype=t.dtype, device=t.device)
    x = t[..., None] * freqs
    return torch.cat([torch.sin(x), torch.cos(x)], dim=-1)


def clip_times(
    num_frames: int, clip_length: int, step: float = 1.0, dtype=torch.float32, device=None
) -> torch.Tensor:
    """Times t = 2 i / L - 1 of frames i = 0, step, 2 step, ... < num_frames, for a model trained on
    clips of L frames (so a training clip spans [-1, 1)). step 1/2 gives twice the frame rate."""
    i = torch.arange(0, num_frames - 1e-9, step, dtype=torch.float64, device=device)
    return (2.0 * i / clip_length - 1.0).to(dtype)


GLOBAL_OUTPUTS_INTEGRATED = 10
"""Global head outputs of an integrated model: root orientation (6D), then the normalized root velocity
(3) and height (1)."""


class FieldLayer(nn.Module):
    """LayerNorm(ReLU) of per-frame Linear plus a per-sequence latent term."""

    def __init__(self, frame_in: int, latent_in: int, width: int):
        super().__init__()
        self.frame = nn.Linear(frame_in, width)
        self.latent = nn.Linear(latent_in, width, bias=False)
        self.norm = nn.LayerNorm(width)

    def forward(self, frame_input: torch.Tensor, latent_term: torch.Tensor) -> torch.Tensor:
        """frame_input (B, T, F), latent_term (B, W) from ``self.latent(z)`` -> (B, T, W)."""
        return torch.relu(self.norm(self.frame(frame_input) + latent_term[:, None, :]))

    def plain(self, frame_input: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """The same layer as one Linear over the concatenated [frame input, z] of every frame."""
        W = torch.cat([self.frame.weight, self.latent.weight], dim=1)
        x = torch.cat([frame_input, z[:, None, :].expand(-1, frame_input.shape[1], -1)], dim=-1)
        return torch.relu(self.norm(x @ W.T + self.frame.bias))


class MotionField(nn.Module):
    """Decoder: times (B, T) and latents z_l (B, Zl), z_g (B, Zg) -> 6D global rotations (B, T, J, 6)
    in the pelvis frame and root orientation (B, T, 6) (an integrated model's: (B, T, 10), the
    orientation then the normalized root velocity and height).

    With frozen weights (TTO, decoding) the forward goes through ``fused.field``: the same function as
    one autograd node (``nemf_core.model.fused`` says when, and how to turn it off)."""

    def __init__(self, num_joints: int, cfg: ModelConfig):
        super().__init__()
        pe, W, L = 2 * cfg.pe_bands, cfg.decoder_width, cfg.decoder_layers
        self.bands, self.num_joints, self.z_local_size = cfg.pe_bands, num_joints, cfg.z_local
        self.first_global = L - cfg.global_layers
        self.local_after = cfg.local_head_after
        layers = []
        for k in range(L):
            frame_in = pe if k == 0 else W + pe
            latent_in = cfg.z_local + (cfg.z_global if k >= self.first_global else 0)
            layers.append(FieldLayer(frame_in, latent_in, W))
        self.layers = nn.ModuleList(layers)
        self.local_head = nn.Linear(W, num_joints * 6)
        self.global_head = nn.Linear(W, GLOBAL_OUTPUTS_INTEGRATED if cfg.integrated else 6)

    def latent_inputs(self, z_local: torch.Tensor, z_global: torch.Tensor) -> list[torch.Tensor]:
        both = torch.cat([z_local, z_global], dim=-1)
        return [both if k >= self.first_global else z_local for k in range(len(self.layers))]

    def forward(
        self, t: torch.Tensor, z_local: torch.Tensor, z_global: torch.Tensor, plain: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``plain=True`` computes every layer on concatenated per-frame inputs (the reference path)."""
        B, T = t.shape
        enc = positional_encoding(t, self.bands).to(z_local.dtype)  # (B, T, 2 * bands)
        if not plain and fused_field.applies(self, z_local, z_global):
            return fused_field.forward(self, enc, z_local, z_global)
        h = enc
        local = None
        for k, (layer, z) in enumerate(zip(self.layers, self.latent_inputs(z_local, z_global)), start=1):
            h = layer.plain(h, z) if plain else layer(h, layer.latent(z))
            if k == self.local_after:
                local = self.local_head(h).reshape(B, T, self.num_joints, 6)
            if k < len(self.layers):
                h = torch.cat([h, enc], dim=-1)
        return local, self.global_head(h)
