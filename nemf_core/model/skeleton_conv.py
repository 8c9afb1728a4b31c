"""Skeleton convolution and pooling over joint-major channels (B, J * C, T)."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from nemf_core.model.topology import joint_distances, pooled_parents, pooling_groups, pooling_matrix


class SkeletonConv(nn.Module):
    """A temporal Conv1d whose output channels of joint i see only input joints within ``distance``.

    Input (B, J * C_in, T) joint-major; output (B, J * C_out, T'). Each joint's neighbours (up to N,
    zero-padded) are gathered, then one grouped Conv1d (groups = J) convolves each joint's
    neighbourhood: the weights a dense masked convolution would hold, without its wasted work.
    """

    def __init__(
        self,
        parents,
        c_in: int,
        c_out: int,
        kernel: int,
        stride: int = 1,
        distance: int = 2,
        padding: int | None = None,
    ):
        super().__init__()
        J = len(parents)
        dist = joint_distances(parents)
        neighbours = [np.flatnonzero(dist[j] <= distance) for j in range(J)]
        N = max(len(n) for n in neighbours)
        index = np.full((J, N), J, dtype=np.int64)  # J is an all-zero joint appended in forward
        for j, n in enumerate(neighbours):
            index[j, : len(n)] = n
        self.register_buffer("index", torch.from_numpy(index.reshape(-1)), persistent=False)
        self.num_joints, self.c_in, self.neighbours = J, c_in, N
        self.own_joint_only = N == 1 and bool((index[:, 0] == np.arange(J)).all())
        pad = (kernel - stride) // 2 if padding is None else padding
        self.conv = nn.Conv1d(J * N * c_in, J * c_out, kernel, stride=stride, padding=pad, groups=J)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        B, _, T = x.shape
        if self.own_joint_only and self.conv.kernel_size == (1,) and self.conv.padding == (0,):
            return _per_joint_linear(self.conv, x[..., :: self.conv.stride[0]], self.num_joints)
        x = x.reshape(B, self.num_joints, self.c_in, T)
        x = torch.cat([x, x.new_zeros(B, 1, self.c_in, T)], dim=1).index_select(
            1, self.index
        )  # (B, J*N, C_in, T)
        return self.conv(x.reshape(B, -1, T))


def _per_joint_linear(conv: nn.Conv1d, x: torch.Tensor, num_joints: int) -> torch.Tensor:
    """A kernel-1 convolution with one group per joint, as a batched matrix product (the same result
    as ``conv(x)`` without its im2col): x (B, J * C_in, T) -> (B, J * C_out, T)."""
    B, _, T = x.shape
    w = conv.weight[..., 0].reshape(num_joints, -1, conv.in_channels // num_joints)  # (J, C_out, C_in)
    y = w @ x.reshape(B, num_joints, -1, T)  # (B, J, C_out, T)
    return y.reshape(B, -1, T) + conv.bias[:, None]


def pointwise(conv: nn.Conv1d, x: torch.Tensor) -> torch.Tensor:
    """A kernel-1, stride-1, ungrouped convolution (B, C_in, T) -> (B, C_out, T) as one matrix product."""
    y = conv.weight[..., 0] @ x
    return y if conv.bias is None else y + conv.bias[:, None]


class SkeletonPool(nn.Module):
    """Average the channels of merged joints: (B, J * C, T) -> (B, G * C, T)."""

    def __init__(self, parents, channels: int):
        super().__init__()
        self.groups = pooling_groups(parents)
        self.parents_out = pooled_parents(parents, self.groups)
        self.channels = channels
        self.register_buffer(
            "matrix", torch.from_numpy(pooling_matrix(self.groups, len(parents))), persistent=False
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        B, _, T = x.shape
        J, C = self.matrix.shape[1], self.channels
        x = x.reshape(B, J, C, T)
        y = torch.einsum("gj,bjct->bgct", self.matrix.to(x.dtype), x)  # (B, G, C, T)
        return y.reshape(B, -1, T)


def group_norm(num_joints: int, channels_per_joint: int) -> nn.GroupNorm:
    """GroupNorm with one group per joint: valid for any joint count (the released code's
    ``GroupNorm(8, C)`` fails unless C is divisible by 8)."""
    return nn.GroupNorm(num_joints, num_joints * channels_per_joint)


class SkeletonResidual(nn.Module):
    """conv -> GroupNorm -> PReLU (-> pool), plus a 1x1 skeleton-conv shortcut with the same stride and pooling.

    (B, J * C_in, T) -> (B, J' * C_out, T / stride), J' the pooled joint count when ``pool``.
    """

    def __init__(self, parents, c_in: int, c_out: int, kernel: int, stride: int, distance: int, pool: bool):
        super().__init__()
        J = len(parents)
        self.conv = SkeletonConv(parents, c_in, c_out, kernel, stride, distance)
        self.norm = group_norm(J, c_out)
        self.act = nn.PReLU()
        self.shortcut = SkeletonConv(parents, c_in, c_out, 1, stride, 0, padding=0)
        self.shortcut_norm = group_norm(J, c_out)
        self.pool = SkeletonPool(parents, c_out) if pool else None
        self.parents_out = self.pool.parents_out if pool else tuple(parents)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.act(self.norm(self.conv(x))) + self.shortcut_norm(self.shortcut(x))
        return self.pool(y) if self.pool is not None else y


class ConvResidual(nn.Module):
    """1D conv -> GroupNorm -> PReLU, with a 1x1 shortcut; stride 2 by average pooling when ``down``."""

    def __init__(self, c_in: int, c_out: int, kernel: int, down: bool):
        super().__init__()
        self.conv = nn.Conv1d(c_in, c_out, kernel, padding=kernel // 2)
        self.norm = nn.GroupNorm(_groups(c_out), c_out)
        self.act = nn.PReLU()
        self.shortcut = nn.Conv1d(c_in, c_out, 1)
        self.pool = nn.AvgPool1d(2) if down else None
        self.kernel = kernel

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        T = x.shape[-1]
        y = self.act(self.norm(self.conv(x)[..., :T])) + pointwise(self.shortcut, x)
        return self.pool(y) if self.pool is not None else y


class ConvOutput(nn.Module):
    """An output block: a kernel-k "same" 1D conv plus a 1x1 shortcut, no norm, no activation (the
    released GMP's last block; its residual weights 1/5 and 4/5 are folded into the weights).

    (B, C_in, T) -> (B, C_out, T); k odd.
    """

    def __init__(self, c_in: int, c_out: int, kernel: int):
        super().__init__()
        if kernel % 2 == 0:
            raise ValueError(f"the output block needs an odd kernel, got {kernel}")
        self.conv = nn.Conv1d(c_in, c_out, kernel, padding=kernel // 2)
        self.shortcut = nn.Conv1d(c_in, c_out, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv(x) + pointwise(self.shortcut, x)


def _groups(channels: int, target: int = 8) -> int:
    """The largest group count <= target that divides ``channels``."""
    return max(g for g in range(1, target + 1) if channels % g == 0)
