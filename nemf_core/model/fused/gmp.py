"""The global motion predictor with frozen weights as one autograd node, for test-time optimization.

Every TTO iteration runs the GMP forward and back to its input features. At a few dozen frames the
library convolutions are slow there (a grouped skeleton convolution of 3.6 M multiply-adds took about a
millisecond), and each block is a dozen autograd nodes. This module computes the same function as
``GlobalMotionPredictor.blocks`` and ``out`` with

- every convolution as an im2col view (a strided ``unfold``, copied once) times a weight matrix: the
  skeleton convolutions as one batched product over joints after gathering each joint's neighbours;
- GroupNorm and PReLU by their native kernels;
- a hand-written backward to the input only: the gradient of a stride-1 "same" convolution is the
  convolution of the padded output gradient with the flipped, transposed kernel (im2col again), and
  GroupNorm's is its native backward.

- a skeleton pooling (``ModelConfig.gmp_pool``) as a fixed (G, J) averaging matrix over the joint
  axis, (B, J, C * T) -> (B, G, C * T); its backward is the transposed matrix;
- an output block with a temporal kernel (``ModelConfig.gmp_out_kernel`` > 1) as its two convolutions.

Used by ``GlobalMotionPredictor`` when no parameter trains, autocast is off, the input has the
weights' dtype, and every convolution is stride 1 with an odd kernel (the GMP's own architecture).
Weight copies are cached on the module and rebuilt when a parameter changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from nemf_core.model.fused import applies as _applies
from nemf_core.model.fused import bf16 as _bf16_now
from nemf_core.model.fused import weights_key

HALF = torch.bfloat16


@dataclass
class FrozenConv:
    """A stride-1 convolution with padding k // 2 (odd k) and G groups: (B, G * Cg, T) -> (B, G * Og, T).

    ``gather`` (optional): the input is first regrouped as x.view(B, J, Ci, T)[:, gather] (B, G * N, Ci,
    T), each group reading N joints (a skeleton convolution; padding neighbours point at joint 0 with
    zero weights). Kernel-1 convolutions multiply the input by ``w`` (G, Og, Cg) forward and ``flip``
    (G, Cg, Og) for the input gradient. Ungrouped ones with k > 1 (``transposed``) multiply the padded
    input cut into frame rows (``_frame_rows``, (T, Cg * k)) by ``w`` stored as (1, Cg * k, Og), and the
    gradient likewise by ``flip`` (flipped in time, transposed), (1, Og * k, Cg). Grouped ones with k > 1
    sum one product per tap, ``taps`` (k, G, Og, Cg), over shifted views of the padded input, and the input
    gradient likewise with ``columns`` (k, G, Cg, Og), the taps flipped in time and transposed: at these
    sizes that beats an im2col copy in float32 (in bfloat16 one grouped im2col product, ``_grouped_product``,
    keeps a single rounding).
    """

    groups: int
    kernel: int
    bias: torch.Tensor | None
    w: torch.Tensor | None = None
    flip: torch.Tensor | None = None
    transposed: bool = False
    taps: torch.Tensor | None = None
    columns: torch.Tensor | None = None  # flipped, transposed taps
    gather: torch.Tensor | None = None
    joint_channels: int = 0
    num_joints: int = 0
    half: dict[str, torch.Tensor] | None = None  # bfloat16 copies of the weights, made on first use

    def weights(self, bf16: bool) -> dict[str, torch.Tensor | None]:
        """``w``, ``flip``, ``taps`` and ``columns``; for ``bf16`` their bfloat16 copies (made once), the
        taps and columns as one matrix per group, (G, O, C * k) and (G, C, O * k), for one product."""
        names = ("w", "flip", "taps", "columns")
        if not bf16:
            return {n: getattr(self, n) for n in names}
        if self.half is None:
            self.half = {n: None if getattr(self, n) is None else getattr(self, n).to(HALF) for n in names}
            for n in ("taps", "columns"):
                if self.half[n] is not None:  # (k, G, O, C) -> (G, O, C * k), row index c * k + j
                    k, G, rows, cols = self.half[n].shape
                    self.half[n] = self.half[n].permute(1, 2, 3, 0).reshape(G, rows, cols * k).contiguous()
        return self.half

    @classmethod
    def of(
        cls,
        conv: nn.Conv1d,
        gather: torch.Tensor | None = None,
        padding_slots: torch.Tensor | None = None,
        joint_channels: int = 0,
    ) -> FrozenConv:
        """From an ``nn.Conv1d``; with ``gather`` (G * N,), ``padding_slots`` (G, N) bool marks the
        gathered slots that hold no joint, and ``joint_channels`` is Ci."""
        G, k = conv.groups, conv.kernel_size[0]
        weight = conv.weight.detach().clone()  # (G * Og, Cg, k)
        Og, Cg = weight.shape[0] // G, weight.shape[1]
        weight = weight.view(G, Og, Cg, k)
        if padding_slots is not None:
            N = padding_slots.shape[1]
            keep = (~padding_slots).to(weight.dtype)[:, None, :, None, None]  # (G, 1, N, 1, 1)
            weight = (weight.view(G, Og, N, Cg // N, k) * keep).reshape(G, Og, Cg, k)
        bias = None if conv.bias is None else conv.bias.detach().clone()
        fc = cls(
            G, k, bias, gather=gather, joint_channels=joint_channels, num_joints=0 if gather is None else G
        )
        if G > 1 and k > 1:
            fc.taps = weight.permute(3, 0, 1, 2).contiguous()
            fc.columns = weight.flip(-1).permute(3, 0, 2, 1).contiguous()
            return fc
        w = weight.reshape(G, Og, Cg * k)
        flip = weight.flip(-1).permute(0, 2, 1, 3).reshape(G, Cg, Og * k)
        fc.transposed = G == 1 and k > 1
        if fc.transposed:
            w, flip = w.transpose(1, 2), flip.transpose(1, 2)
        fc.w, fc.flip = w.contiguous(), flip.contiguous()
        return fc

    def _convolve(self, weight: torch.Tensor, taps: torch.Tensor | None, x: torch.Tensor) -> torch.Tensor:
        """The convolution's products for x (B, G, C, T) -> (B, G, O, T): ``taps`` (grouped, k > 1),
        frame rows (ungrouped, k > 1: ``_frame_rows``), or ``weight`` times the input (k = 1)."""
        if taps is not None:
            return _tap_sum(taps, x) if taps.dtype != HALF else _grouped_product(taps, x, self.kernel)
        if self.transposed:
            return _frame_rows(weight[0], x, self.kernel)
        return weight @ x

    def forward(self, x: torch.Tensor, bf16: bool = False) -> torch.Tensor:
        """(B, C_in, T) float32 -> (B, C_out, T) float32; ``bf16``: the products in bfloat16."""
        B, _, T = x.shape
        w = self.weights(bf16)
        if bf16:
            x = x.to(HALF)
        if self.gather is not None:
            x = x.view(B, -1, self.joint_channels, T).index_select(1, self.gather)
        x = x.reshape(B, self.groups, -1, T)
        y = self._convolve(w["w"], w["taps"], x).reshape(B, -1, T).float()
        return y if self.bias is None else y + self.bias[:, None]

    def backward(self, g: torch.Tensor, bf16: bool = False) -> torch.Tensor:
        """Gradient of the input (B, C_in, T) from that of the output (B, G * Og, T), float32 both."""
        B, _, T = g.shape
        w = self.weights(bf16)
        g = g.reshape(B, self.groups, -1, T)
        if bf16:
            g = g.to(HALF)
        gx = self._convolve(w["flip"], w["columns"], g).float()  # (B, G, Cg, T)
        if self.gather is None:
            return gx.reshape(B, -1, T)
        gx = gx.reshape(B, -1, self.joint_channels, T)
        out = gx.new_zeros(B, self.num_joints, self.joint_channels, T).index_add_(1, self.gather, gx)
        return out.reshape(B, -1, T)


def _frame_rows(weight: torch.Tensor, x: torch.Tensor, k: int) -> torch.Tensor:
    """An ungrouped "same" convolution as one product per frame row: x (B, 1, C, T) padded and cut
    into rows (B, T, C * k) (row index c * k + j: frame t + j - k // 2), times weight (C * k, O) ->
    (B, 1, O, T): one product for the batch."""
    B, _, C, T = x.shape
    p = k // 2
    rows = F.pad(x[:, 0], (p, p)).unfold(-1, k, 1).permute(0, 2, 1, 3).reshape(B, T, C * k)
    y = (rows.reshape(B * T, C * k) @ weight).view(B, T, -1)
    return y.transpose(1, 2)[:, None]


def _grouped_product(flat: torch.Tensor, x: torch.Tensor, k: int) -> torch.Tensor:
    """A grouped "same" convolution as one batched product: flat (G, O, C * k) (row index c * k + j),
    x (B, G, C, T) -> (B, G, O, T), the B padded sequences laid end to end as in ``_tap_sum``."""
    B, G, C, T = x.shape
    p = k // 2
    xp = F.pad(x, (p, p)).permute(1, 2, 0, 3).reshape(G, C, B * (T + 2 * p))
    cols = xp.unfold(-1, k, 1).permute(0, 1, 3, 2).reshape(G, C * k, -1)  # (G, C, k, n): row c * k + j
    return _ends_dropped(torch.bmm(flat, cols), B, T, p)


def _ends_dropped(y: torch.Tensor, B: int, T: int, p: int) -> torch.Tensor:
    """(G, O, B * (T + 2p) - 2p) outputs of sequences laid end to end -> (B, G, O, T), those that
    straddle two sequences dropped."""
    G = y.shape[0]
    if B == 1:
        return y[None]
    y = F.pad(y, (0, 2 * p)).view(G, -1, B, T + 2 * p)[..., :T]
    return y.permute(2, 0, 1, 3)


def _tap_sum(taps: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """Grouped "same" convolution sum_j taps[j] @ x shifted by j - k // 2: taps (k, G, O, C), x (B, G, C,
    T) -> (B, G, O, T). The B padded sequences are laid end to end, (G, C, B * (T + 2p)), so that each
    tap is one batched product over groups on a strided view; the outputs that straddle two sequences
    are dropped."""
    k = taps.shape[0]
    B, G, C, T = x.shape
    p = k // 2
    xp = F.pad(x, (p, p)).permute(1, 2, 0, 3).reshape(G, C, B * (T + 2 * p))
    n = xp.shape[-1] - 2 * p
    y = torch.bmm(taps[0], xp[..., :n])
    for j in range(1, k):
        y.baddbmm_(taps[j], xp[..., j : j + n])
    return _ends_dropped(y, B, T, p)


@dataclass
class FrozenNorm:
    """GroupNorm over (B, C, T) by the native kernels, keeping what its backward needs."""

    groups: int
    weight: torch.Tensor
    bias: torch.Tensor
    eps: float

    @classmethod
    def of(cls, norm: nn.GroupNorm) -> FrozenNorm:
        return cls(norm.num_groups, norm.weight.detach(), norm.bias.detach(), norm.eps)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, tuple]:
        B, C, T = x.shape
        x = x.contiguous()
        out, mean, rstd = torch.native_group_norm(x, self.weight, self.bias, B, C, T, self.groups, self.eps)
        return out, (x, mean, rstd)

    def backward(self, g: torch.Tensor, saved: tuple) -> torch.Tensor:
        x, mean, rstd = saved
        B, C, T = x.shape
        return torch.ops.aten.native_group_norm_backward(
            g.contiguous(), x, mean, rstd, self.weight, B, C, T, self.groups, [True, False, False]
        )[0]


def _prelu_backward(g: torch.Tensor, x: torch.Tensor, slope: torch.Tensor) -> torch.Tensor:
    return torch.where(x > 0, g, g * slope)


def _pool(matrix: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """Joint pooling: matrix (G, J) times x (B, J * C, T) over the joint axis -> (B, G * C, T). The
    backward of a pooling by ``matrix`` is this with ``matrix.T``."""
    B, _, T = x.shape
    J = matrix.shape[1]
    return (matrix @ x.reshape(B, J, -1)).reshape(B, -1, T)


@dataclass
class FrozenBlock:
    """act(norm(conv(x))) + [shortcut_norm](shortcut(x)), then [pooled], as ``SkeletonResidual`` (with a
    normalized shortcut, and a pooling ``pool`` (G, J) when it has one) and ``ConvResidual`` (without)
    compute it at stride 1."""

    conv: FrozenConv
    norm: FrozenNorm
    slope: torch.Tensor
    shortcut: FrozenConv
    shortcut_norm: FrozenNorm | None
    pool: torch.Tensor | None = None
    pool_t: torch.Tensor | None = None  # pool.T, contiguous

    def forward(self, x: torch.Tensor, bf16: bool = False) -> tuple[torch.Tensor, tuple]:
        m, norm_saved = self.norm.forward(self.conv.forward(x, bf16))
        y = F.prelu(m, self.slope)
        s = self.shortcut.forward(x, bf16)
        short_saved = None
        if self.shortcut_norm is not None:
            s, short_saved = self.shortcut_norm.forward(s)
        y = y + s
        if self.pool is not None:
            y = _pool(self.pool, y)
        return y, (m, norm_saved, short_saved)

    def backward(self, g: torch.Tensor, saved: tuple, bf16: bool = False) -> torch.Tensor:
        m, norm_saved, short_saved = saved
        if self.pool_t is not None:
            g = _pool(self.pool_t, g)
        g_norm = self.norm.backward(_prelu_backward(g, m, self.slope), norm_saved)
        g_main = self.conv.backward(g_norm, bf16)
        g_short = g if self.shortcut_norm is None else self.shortcut_norm.backward(g, short_saved)
        return g_main + self.shortcut.backward(g_short, bf16)


@dataclass
class FrozenOutput:
    """The output layer: a 1x1 convolution, or (``ConvOutput``) conv(x) + shortcut(x)."""

    conv: FrozenConv
    shortcut: FrozenConv | None = None

    def forward(self, x: torch.Tensor, bf16: bool = False) -> torch.Tensor:
        y = self.conv.forward(x, bf16)
        return y if self.shortcut is None else y + self.shortcut.forward(x, bf16)

    def backward(self, g: torch.Tensor, bf16: bool = False) -> torch.Tensor:
        gx = self.conv.backward(g, bf16)
        return gx if self.shortcut is None else gx + self.shortcut.backward(g, bf16)


@dataclass
class FrozenGMP:
    key: tuple
    blocks: list[FrozenBlock]
    out: FrozenOutput


def _skeleton_conv(sconv) -> FrozenConv:
    """A ``SkeletonConv`` as a gathered grouped convolution (padding neighbours read joint 0, weight 0)."""
    J, N = sconv.num_joints, sconv.neighbours
    index = sconv.index.view(J, N)
    slots = index >= J
    if sconv.own_joint_only:
        return FrozenConv.of(sconv.conv)
    gather = torch.where(slots, torch.zeros_like(index), index).reshape(-1)
    return FrozenConv.of(sconv.conv, gather, slots, sconv.c_in)


def frozen_gmp(gmp) -> FrozenGMP:
    """The GMP's cached ``FrozenGMP``, rebuilt if a parameter was replaced or changed in place."""
    from nemf_core.model.skeleton_conv import ConvOutput, ConvResidual, SkeletonResidual

    key = weights_key(gmp)
    cached = getattr(gmp, "_frozen", None)
    if cached is not None and cached.key == key:
        return cached
    blocks = []
    with torch.no_grad():
        for b in gmp.blocks:
            if isinstance(b, SkeletonResidual):
                pool = None if b.pool is None else b.pool.matrix.to(b.norm.weight.dtype).contiguous()
                blocks.append(
                    FrozenBlock(
                        _skeleton_conv(b.conv),
                        FrozenNorm.of(b.norm),
                        b.act.weight.detach(),
                        _skeleton_conv(b.shortcut),
                        FrozenNorm.of(b.shortcut_norm),
                        pool,
                        None if pool is None else pool.T.contiguous(),
                    )
                )
            elif isinstance(b, ConvResidual):
                blocks.append(
                    FrozenBlock(
                        FrozenConv.of(b.conv),
                        FrozenNorm.of(b.norm),
                        b.act.weight.detach(),
                        FrozenConv.of(b.shortcut),
                        None,
                    )
                )
            else:
                raise TypeError(f"no frozen form of {type(b).__name__}")
        if isinstance(gmp.out, ConvOutput):
            out = FrozenOutput(FrozenConv.of(gmp.out.conv), FrozenConv.of(gmp.out.shortcut))
        else:
            out = FrozenOutput(FrozenConv.of(gmp.out))
        cached = FrozenGMP(key, blocks, out)
    gmp._frozen = cached
    return cached


class _FrozenGMPFunction(torch.autograd.Function):
    """Normalized joint-major features (B, J * C, T) -> raw outputs (B, 4 + contacts, T) (J the input
    skeleton's joints; pooled blocks shrink the joint count on the way). ``bf16``: the convolutions'
    products in bfloat16 (``fused.bf16_products``); GroupNorm, PReLU and pooling stay float32."""

    @staticmethod
    def forward(ctx, x, frozen: FrozenGMP, bf16: bool):
        saved = []
        for block in frozen.blocks:
            x, s = block.forward(x, bf16)
            saved.append(s)
        ctx.frozen, ctx.saved, ctx.bf16 = frozen, saved, bf16
        return frozen.out.forward(x, bf16)

    @staticmethod
    def backward(ctx, g):
        frozen, bf16 = ctx.frozen, ctx.bf16
        g = frozen.out.backward(g, bf16)
        for block, saved in zip(reversed(frozen.blocks), reversed(ctx.saved)):
            g = block.backward(g, saved, bf16)
        return g, None, None


def forward(gmp, x: torch.Tensor) -> torch.Tensor:
    """``gmp.out(gmp.blocks(x))`` for normalized features (B, J * C, T) through the frozen path (its
    products in bfloat16 within ``fused.bf16_products()``)."""
    return _FrozenGMPFunction.apply(x.contiguous(), frozen_gmp(gmp), _bf16_now())


def applies(gmp, x: torch.Tensor) -> bool:
    """Whether ``forward`` computes what the autograd path would, with its gradients: ``fused.applies``, and
    convolutions of odd kernels with "same" padding at stride 1 (pooled skeleton blocks included), and
    a 1x1 output layer or a ``ConvOutput``."""
    from nemf_core.model.skeleton_conv import ConvOutput, ConvResidual, SkeletonResidual

    out = [gmp.out.conv, gmp.out.shortcut] if isinstance(gmp.out, ConvOutput) else [gmp.out]
    if not isinstance(out[0], nn.Conv1d) or not _applies(gmp, out[0].weight, x):
        return False
    if out[-1].kernel_size != (1,):
        return False
    convs = list(out)
    for b in gmp.blocks:
        if isinstance(b, SkeletonResidual):
            convs += [b.conv.conv, b.shortcut.conv]
        elif isinstance(b, ConvResidual):
            if b.pool is not None:
                return False
            convs += [b.conv, b.shortcut]
        else:
            return False
    for c in convs:
        k = c.kernel_size[0]
        if c.stride != (1,) or k % 2 == 0 or c.padding != (k // 2,) or c.dilation != (1,):
            return False
    return True
