"""The keyframe encoder: amortized inference from what a user gives to the latents of the frozen prior.

Input, for a clip padded to the model's clip length L (the in-betweening fill: SLERP of the given
rotations, LERP of the given root positions, the training data's mean pose for joints never given):

- per joint and frame: the fill's normalized local features (15), whether the joint's rotation is
  given there (1), whether the frame is inside the request rather than padding (1), and the fill's
  normalized root velocity (3), root height (1) and whether the root position is given (1), the same
  for every joint: ``LOCAL_EXTRA`` = 7 channels besides the 15;
- per frame for the root encoder: the fill's normalized root orientation (6), whether it is given and
  whether the frame is inside the request: ``ROOT_EXTRA`` = 2.

The two networks are the prior's encoders with those extra input channels (``LocalEncoder``,
``RootEncoder``), and output the means (z_l, z_g) the decoder and the GMP take. :meth:`from_prior`
starts them as copies of the prior's encoders that ignore the extra channels (their weights zero), so an
untrained keyframe encoder gives the paper's SLERP-encoded start; training (``training.keyframes``)
teaches it to read the masks.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import nn

from nemf_core.features.channels import LOCAL_CHANNELS
from nemf_core.features.representation import compute_features
from nemf_core.model.config import ModelConfig
from nemf_core.model.encoders import LocalEncoder, RootEncoder

if TYPE_CHECKING:
    from nemf_core.model.checkpoint import NeMFModel
    from nemf_core.model.prior import NeMFPrior

LOCAL_EXTRA = 7
ROOT_EXTRA = 2


class KeyframeEncoder(nn.Module):
    """(normalized fill features, masks) of B clips of L frames -> (z_l (B, Zl), z_g (B, Zg))."""

    def __init__(self, parents, cfg: ModelConfig):
        super().__init__()
        self.local_encoder = LocalEncoder(parents, cfg, LOCAL_CHANNELS + LOCAL_EXTRA)
        self.root_encoder = RootEncoder(cfg, 6 + ROOT_EXTRA)

    def forward(
        self,
        local: torch.Tensor,
        root_orientation: torch.Tensor,
        root_velocity: torch.Tensor,
        root_height: torch.Tensor,
        joint_mask: torch.Tensor,
        root_mask: torch.Tensor,
        valid: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """local (B, L, J, 15), root_orientation (B, L, 6), root_velocity (B, L, 3), root_height (B, L, 1),
        all normalized; joint_mask (B, L, J), root_mask (B, L) and valid (B, L) in {0, 1}."""
        B, L, J, _ = local.shape
        shared = torch.cat([root_velocity, root_height, root_mask[..., None]], dim=-1)  # (B, L, 5)
        x = torch.cat(
            [
                local,
                joint_mask[..., None],
                valid[:, :, None, None].expand(B, L, J, 1),
                shared[:, :, None].expand(B, L, J, shared.shape[-1]),
            ],
            dim=-1,
        )
        r = torch.cat([root_orientation, joint_mask[..., :1], valid[..., None]], dim=-1)
        z_l, _ = self.local_encoder(x)
        z_g, _ = self.root_encoder(r)
        return z_l, z_g

    @classmethod
    def from_prior(cls, prior: NeMFPrior, parents) -> KeyframeEncoder:
        """A keyframe encoder that computes what the prior's encoders compute on the fill alone."""
        enc = cls(parents, prior.cfg)
        _copy_widened(prior.local_encoder, enc.local_encoder, LOCAL_CHANNELS)
        _copy_widened(prior.root_encoder, enc.root_encoder, 6)
        return enc


def _copy_widened(src: nn.Module, dst: nn.Module, c_in: int) -> None:
    """Copy ``src``'s weights into ``dst``, whose first block takes more input channels per joint: the
    old channels keep their weights, the new ones get zeros."""
    state = dst.state_dict()
    for key, value in src.state_dict().items():
        target = state[key]
        if target.shape == value.shape:
            state[key] = value.clone()
            continue
        # first block's convolutions: weight (C_out, groups' inputs, K) with inputs laid out as
        # (neighbours, channels) per group for a skeleton convolution, (channels,) for a 1D one
        out_c, in_w, K = value.shape
        neighbours = in_w // c_in
        wide = target.shape[1] // neighbours
        w = value.new_zeros(out_c, neighbours, wide, K)
        w[:, :, :c_in] = value.reshape(out_c, neighbours, c_in, K)
        state[key] = w.reshape(target.shape)
    dst.load_state_dict(state)


def keyframe_latents(
    model: NeMFModel,
    local_R: torch.Tensor,
    root: torch.Tensor,
    joint_mask: torch.Tensor,
    root_mask: torch.Tensor,
    valid: torch.Tensor,
    encoder: KeyframeEncoder | None = None,
    clipwise: bool = True,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Latents (z_l, z_g) from a canonical fill of B clips of the model's clip length.

    local_R (B, L, J, 3, 3) local rotations, root (B, L, 3) metres, joint_mask (B, L, J), root_mask (B, L)
    and valid (B, L): given rotations, given root positions, frames inside the request. ``encoder``:
    the network to run (default: the model's). ``clipwise`` runs clip by clip, so that a clip's latents
    do not depend on the clips beside it (a batched product rounds differently); training batches.
    """
    net = encoder if encoder is not None else model.keyframe_encoder
    if net is None:
        raise ValueError("this checkpoint has no keyframe encoder")
    feats = compute_features(local_R, root, model.skeleton, model.profile, model.fps)
    norm = model.normalizer
    inputs = (
        norm.normalize("local", feats.local),
        norm.normalize("root_orientation", feats.root_orientation),
        norm.normalize("root_velocity", feats.root_velocity),
        norm.normalize("root_height", feats.root_height),
        joint_mask.to(feats.local.dtype),
        root_mask.to(feats.local.dtype),
        valid.to(feats.local.dtype),
    )
    if not clipwise:
        return net(*inputs)
    clips = [net(*parts) for parts in zip(*(x.split(1) for x in inputs))]
    return torch.cat([c[0] for c in clips]), torch.cat([c[1] for c in clips])


__all__ = ["LOCAL_EXTRA", "ROOT_EXTRA", "KeyframeEncoder", "keyframe_latents"]
