"""The global motion predictor: local motion -> root velocity, root height and foot contacts."""

from __future__ import annotations

import torch
from torch import nn

from nemf_core.features.channels import LOCAL_CHANNELS
from nemf_core.model.config import ModelConfig
from nemf_core.model.fused import gmp as fused_gmp
from nemf_core.model.normalizer import Normalizer
from nemf_core.model.skeleton_conv import ConvOutput, ConvResidual, SkeletonResidual, pointwise


class GlobalMotionPredictor(nn.Module):
    """Local features (B, T, J, 15), raw units -> velocity (B, T, 3) m/s, height (B, T, 1) m, contact
    logits (B, T, C). Fully convolutional over time, so any T works.

    Skeleton blocks on J joints (pooled after each block when ``cfg.gmp_pool``: J_1, J_2, ... joints),
    then 1D blocks on the J_last * C_last channels, then the output layer ``out``: a 1x1 ``nn.Conv1d``
    (``cfg.gmp_out_kernel`` 1) or a ``ConvOutput`` (kernel-k conv plus a 1x1 shortcut).

    With frozen weights the blocks run through ``fused.gmp`` (the same function as one autograd node;
    ``nemf_core.model.fused`` says when, and how to turn it off)."""

    def __init__(self, parents, num_contacts: int, cfg: ModelConfig, normalizer: Normalizer):
        super().__init__()
        self.normalizer = normalizer
        blocks, c_in, tree = [], LOCAL_CHANNELS, tuple(parents)
        self.joint_counts = [len(tree)]  # joints seen by each skeleton block, then after the last one
        for c_out in cfg.gmp_skeleton_channels:
            block = SkeletonResidual(tree, c_in, c_out, cfg.gmp_kernel, 1, 1, pool=cfg.gmp_pool)
            blocks.append(block)
            c_in, tree = c_out, block.parents_out
            self.joint_counts.append(len(tree))
        chans = (len(tree) * c_in, *cfg.gmp_conv_channels)
        self.conv_in_channels = chans[0]  # into the first 1D block (or the output layer)
        blocks += [
            ConvResidual(a, b, cfg.gmp_conv_kernel or cfg.gmp_kernel, down=False)
            for a, b in zip(chans[:-1], chans[1:])
        ]
        self.blocks = nn.Sequential(*blocks)
        outputs = 4 + num_contacts
        if cfg.gmp_out_kernel == 1:
            self.out = nn.Conv1d(chans[-1], outputs, 1)
        else:
            self.out = ConvOutput(chans[-1], outputs, cfg.gmp_out_kernel)

    def forward(self, local: torch.Tensor) -> dict[str, torch.Tensor]:
        B, T, J, C = local.shape
        x = self.normalizer.normalize("local", local).reshape(B, T, J * C).transpose(1, 2)
        if fused_gmp.applies(self, x):
            y = fused_gmp.forward(self, x).transpose(1, 2)
        else:
            h = self.blocks(x)
            y = pointwise(self.out, h) if isinstance(self.out, nn.Conv1d) else self.out(h)
            y = y.transpose(1, 2)  # (B, T, 4 + C)
        return {
            "velocity": self.normalizer.denormalize("root_velocity", y[..., :3]),
            "height": self.normalizer.denormalize("root_height", y[..., 3:4]),
            "contact_logits": y[..., 4:],
        }
