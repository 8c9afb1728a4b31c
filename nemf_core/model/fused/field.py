"""The motion field with frozen weights as one autograd node, for test-time optimization and decoding.

TTO differentiates the field with respect to its latents only, thousands of times, at a few dozen
frames: there the time goes into per-operation overhead (about 25 autograd nodes per layer), not into
the matrix products. This module computes the same function as ``MotionField.forward`` with

- the per-frame terms that do not change between iterations (positional-encoding weights and biases of
  every layer) in one product, and the per-sequence latent terms of every layer in one product per
  latent;
- every layer as one ``addmm`` of the previous layer's output with a pre-transposed weight, then
  LayerNorm and ReLU;
- a hand-written backward that returns gradients for the latents only: ReLU mask, native LayerNorm
  backward, one product per layer with the weight in its natural layout, and one product per latent.

It is used by ``MotionField`` where ``applies`` (``fused.applies``): no parameter trains, no autocast,
the latents have the weights' dtype; training always takes the autograd path. The weight copies are cached
on the field and rebuilt when a parameter changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from nemf_core.model.fused import applies as _applies
from nemf_core.model.fused import bf16 as _bf16_now
from nemf_core.model.fused import weights_key


@dataclass
class FrozenWeights:
    """Contiguous copies of a ``MotionField``'s weights in the layouts its fast path multiplies by.

    L layers of width W, P = 2 * pe_bands, Zl / Zg latent sizes, G = layers that read z_g.
    """

    key: tuple
    pe_t: torch.Tensor  # (P, L * W): positional-encoding weights of every layer, transposed
    bias: torch.Tensor  # (L * W,)
    zl_t: torch.Tensor  # (Zl, L * W) and its transpose zl (L * W, Zl)
    zl: torch.Tensor
    zg_t: torch.Tensor  # (Zg, G * W) and zg (G * W, Zg)
    zg: torch.Tensor
    h_t: list[torch.Tensor]  # layer k >= 1: (W, W) weight on the previous output, transposed ...
    h: list[torch.Tensor]  # ... and as stored (out, in), for the backward
    norm_w: list[torch.Tensor]
    norm_b: list[torch.Tensor]
    eps: float
    local_t: torch.Tensor  # (W, J * 6), local (J * 6, W), local_b (J * 6,)
    local: torch.Tensor
    local_b: torch.Tensor
    global_t: torch.Tensor  # (W, 6), global_ (6, W), global_b (6,)
    global_: torch.Tensor
    global_b: torch.Tensor
    half: Bf16Weights | None = None  # the bfloat16 copies (``bf16_products``), made on first use
    frames: tuple[torch.Tensor, torch.Tensor] | None = None  # the last shared encoding and its terms

    def bf16(self) -> Bf16Weights:
        """The bfloat16 copies of the latent and hidden weights, made once."""
        if self.half is None:
            b = torch.bfloat16
            self.half = Bf16Weights(
                self.zl_t.to(b), self.zl.to(b), self.zg_t.to(b), self.zg.to(b),
                [x.to(b) for x in self.h_t], [x.to(b) for x in self.h],
            )  # fmt: skip
        return self.half


@dataclass
class Bf16Weights:
    """``FrozenWeights``' latent and hidden-layer weights in bfloat16, the same layouts."""

    zl_t: torch.Tensor
    zl: torch.Tensor
    zg_t: torch.Tensor
    zg: torch.Tensor
    h_t: list[torch.Tensor]
    h: list[torch.Tensor]


def frozen_weights(field) -> FrozenWeights:
    """The field's cached ``FrozenWeights``, rebuilt if a parameter was replaced or changed in place."""
    key = weights_key(field)
    cached = getattr(field, "_frozen_weights", None)
    if cached is not None and cached.key == key:
        return cached
    with torch.no_grad():
        W, zl_dim = field.layers[0].frame.out_features, field.z_local_size
        pe_rows, h_t, h = [], [], []
        for k, layer in enumerate(field.layers):
            w = layer.frame.weight  # layer 0: (W, P); later: (W, W + P), previous output first
            pe_rows.append(w[:, -2 * field.bands :])
            if k:
                h.append(w[:, :W].contiguous())
                h_t.append(w[:, :W].t().contiguous())
        zl = torch.cat([layer.latent.weight[:, :zl_dim] for layer in field.layers], dim=0)
        zg = torch.cat(
            [layer.latent.weight[:, zl_dim:] for layer in field.layers[field.first_global :]], dim=0
        )
        cached = FrozenWeights(
            key=key,
            pe_t=torch.cat(pe_rows, dim=0).t().contiguous(),
            bias=torch.cat([layer.frame.bias for layer in field.layers]).contiguous(),
            zl_t=zl.t().contiguous(),
            zl=zl.contiguous(),
            zg_t=zg.t().contiguous(),
            zg=zg.contiguous(),
            h_t=h_t,
            h=h,
            norm_w=[layer.norm.weight.detach() for layer in field.layers],
            norm_b=[layer.norm.bias.detach() for layer in field.layers],
            eps=field.layers[0].norm.eps,
            local_t=field.local_head.weight.t().contiguous(),
            local=field.local_head.weight.detach().contiguous(),
            local_b=field.local_head.bias.detach(),
            global_t=field.global_head.weight.t().contiguous(),
            global_=field.global_head.weight.detach().contiguous(),
            global_b=field.global_head.bias.detach(),
        )
    field._frozen_weights = cached
    return cached


def _latent(x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """x (B, K) @ w (K, N): the per-sequence latent terms, one product for the batch. (A batch of
    in-betweenings that must give each clip its result alone never comes here with B > 1: the
    optimization runs its clips in lockstep, each as a batch of one, ``optimization.engine``.)"""
    return x @ w


def _frame_terms(w: FrozenWeights, enc: torch.Tensor) -> torch.Tensor:
    """The per-frame terms of every layer (positional-encoding weights and biases) for the encoding
    enc (B, T, P): (L, 1, T, W) where the batch shares its times (computed on one row, and kept for the
    next call with the same times: a TTO's every iteration), else (L, B, T, W)."""
    B, T, P = enc.shape
    L, W = len(w.norm_w), w.norm_w[0].shape[0]
    shared = B == 1 or bool((enc == enc[:1]).all())
    rows = enc[:1] if shared else enc
    kept = w.frames
    if shared and kept is not None and kept[0].shape == rows.shape and torch.equal(kept[0], rows):
        return kept[1]
    terms = torch.addmm(w.bias, rows.reshape(-1, P), w.pe_t).view(rows.shape[0], T, L, W)
    terms = terms.permute(2, 0, 1, 3).contiguous()
    if shared:
        w.frames = (rows.clone(), terms)
    return terms


def _hidden(pre: torch.Tensor, h: torch.Tensor, w_t: torch.Tensor) -> torch.Tensor:
    """pre + h @ w_t (float32; ``pre`` may be overwritten): one ``addmm``, or with a bfloat16 ``w_t``
    the product in bfloat16."""
    if w_t.dtype == torch.bfloat16:
        return pre.add_(torch.mm(h.to(torch.bfloat16), w_t))
    return torch.addmm(pre, h, w_t)


def _latent_times(x: torch.Tensor, w_t: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """x (B, K) float32 @ w_t (K, N) in bfloat16, float32 out; ``w`` (N, K) is the same matrix stored
    the other way round: one sequence (B = 1) multiplies it by the vector (a bfloat16 matrix-vector
    product of the (N, K) layout ran about 3x faster here than the one-row matrix product)."""
    if x.shape[0] == 1:
        return torch.mv(w, x[0].to(torch.bfloat16)).float()[None]
    return _times(x, w_t)


def _times(x: torch.Tensor, w_half: torch.Tensor) -> torch.Tensor:
    """x (float32) @ w_half (bfloat16) as a bfloat16 product (float32 accumulation), float32 out."""
    return torch.mm(x.to(torch.bfloat16), w_half).float()


class _FrozenField(torch.autograd.Function):
    """(encoding (B, T, P), z_l (B, Zl), z_g (B, Zg)) -> (local (B, T, J * 6), global (B, T, 6)).
    ``bf16``: the latent and hidden layers' products in bfloat16 (``fused.bf16_products``), the
    positional-encoding terms, LayerNorm, ReLU and the heads in float32."""

    @staticmethod
    def forward(
        ctx, enc, z_local, z_global, w: FrozenWeights, local_after: int, first_global: int, bf16: bool
    ):
        B, T, _ = enc.shape
        L, W = len(w.norm_w), w.norm_w[0].shape[0]
        # Per-frame constant terms plus per-sequence latent terms of every layer: (L, B * T, W).
        half = w.bf16() if bf16 else None
        h_t = w.h_t if half is None else half.h_t
        if half is None:
            lat = _latent(z_local, w.zl_t).view(B, 1, L, W)
        else:
            lat = _latent_times(z_local, half.zl_t, half.zl).view(B, 1, L, W)
        if first_global < L:
            zg_term = (
                _latent(z_global, w.zg_t) if half is None else _latent_times(z_global, half.zg_t, half.zg)
            )
            lat[:, :, first_global:] += zg_term.view(B, 1, L - first_global, W)
        frame, lat = _frame_terms(w, enc), lat.view(B, L, 1, W)
        saved, h, local = [], None, None
        for k in range(L):
            pre = (frame[k] + lat[:, k]).view(B * T, W)
            y = pre if k == 0 else _hidden(pre, h, h_t[k - 1])
            out, mean, rstd = torch.native_layer_norm(y, [W], w.norm_w[k], w.norm_b[k], w.eps)
            h = torch.relu(out)
            saved += [y, mean, rstd, h]
            if k + 1 == local_after:
                local = torch.addmm(w.local_b, h, w.local_t)
        glob = torch.addmm(w.global_b, h, w.global_t)
        ctx.w, ctx.shape, ctx.local_after, ctx.first_global = w, (B, T, L, W), local_after, first_global
        ctx.half = half
        ctx.save_for_backward(*saved)
        return local.view(B, T, -1), glob.view(B, T, -1)

    @staticmethod
    def backward(ctx, g_local, g_global):
        w, (B, T, L, W), half = ctx.w, ctx.shape, ctx.half
        saved = ctx.saved_tensors
        g_h = None if g_global is None else g_global.reshape(B * T, -1) @ w.global_
        g_lat = saved[0].new_zeros(L, B, W)
        for k in reversed(range(L)):
            y, mean, rstd, h = saved[4 * k : 4 * k + 4]
            if k + 1 == ctx.local_after and g_local is not None:
                g_loc = g_local.reshape(B * T, -1) @ w.local
                g_h = g_loc if g_h is None else g_h + g_loc
            if g_h is None:
                continue
            g_out = torch.ops.aten.threshold_backward(g_h, h, 0)
            g_y = torch.ops.aten.native_layer_norm_backward(
                g_out, y, [W], mean, rstd, w.norm_w[k], w.norm_b[k], [True, False, False]
            )[0]
            torch.sum(g_y.view(B, T, W), dim=1, out=g_lat[k])
            g_h = (g_y @ w.h[k - 1] if half is None else _times(g_y, half.h[k - 1])) if k else None
        g_zl = g_zg = None
        if ctx.needs_input_grad[1]:
            g_all = g_lat.permute(1, 0, 2).reshape(B, L * W)
            g_zl = _latent(g_all, w.zl) if half is None else _latent_times(g_all, half.zl, half.zl_t)
        if ctx.needs_input_grad[2] and ctx.first_global < L:
            g_late = g_lat[ctx.first_global :].permute(1, 0, 2).reshape(B, -1)
            g_zg = _latent(g_late, w.zg) if half is None else _latent_times(g_late, half.zg, half.zg_t)
        return None, g_zl, g_zg, None, None, None, None


def forward(
    field, enc: torch.Tensor, z_local: torch.Tensor, z_global: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """``MotionField``'s outputs (local (B, T, J, 6), global (B, T, 6)) from the positional encoding
    (B, T, P) and latents, through the cached frozen weights; differentiable in the latents only. Within
    ``fused.bf16_products()`` the hidden layers multiply in bfloat16."""
    B, T, _ = enc.shape
    local, glob = _FrozenField.apply(
        enc, z_local, z_global, frozen_weights(field), field.local_after, field.first_global, _bf16_now()
    )
    return local.view(B, T, field.num_joints, 6), glob


def applies(field, z_local: torch.Tensor, z_global: torch.Tensor) -> bool:
    """Whether ``forward`` computes what ``MotionField.forward`` would, with its gradients (``fused.applies``)."""
    return _applies(field, field.global_head.weight, z_local, z_global)
