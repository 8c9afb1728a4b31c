"""The fused paths' bfloat16 products (``fused.bf16_products``): the field and the GMP in bfloat16 give
float32 outputs and gradients within bfloat16 rounding of the float32 path's, the switch is scoped, and a
TTO with ``bf16`` keeps the fused paths (it does not fall back to autocast)."""

from dataclasses import replace

import pytest
import torch

from nemf_core.model import fused
from nemf_core.model.config import TINY
from nemf_core.model.field import clip_times
from nemf_core.model.fused import field as fused_field
from nemf_core.model.fused import gmp as fused_gmp
from tests.model.fused.test_field import frozen_field
from tests.model.fused.test_gmp import frozen_gmp

WIDE = replace(TINY, decoder_width=64, z_local=32, z_global=16)


def relative(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).norm() / b.norm())


def field_run(f, t, zl, zg, bf16: bool):
    a, b = zl.clone().requires_grad_(True), zg.clone().requires_grad_(True)
    with fused.bf16_products(bf16):
        local, root = f(t, a, b)
    (local.square().sum() + root.square().sum()).backward()
    return local.detach(), root.detach(), a.grad, b.grad


@pytest.mark.parametrize("B", [1, 3])
def test_the_field_in_bf16_is_within_bfloat16_rounding_of_float32(B):
    f = frozen_field(WIDE)
    t = clip_times(41, 128).expand(B, -1)
    zl, zg = torch.randn(B, WIDE.z_local), torch.randn(B, WIDE.z_global)
    exact, half = field_run(f, t, zl, zg, False), field_run(f, t, zl, zg, True)
    for a, b in zip(half, exact):
        assert a.dtype == torch.float32
        assert 0 < relative(a, b) < 0.03  # rounded (not the float32 path), and only by rounding


def _in_channels(conv) -> int:
    if conv.gather is not None:
        return conv.num_joints * conv.joint_channels
    if conv.taps is not None:
        return conv.taps.shape[1] * conv.taps.shape[3]
    return conv.groups * (conv.w.shape[1] if conv.transposed else conv.w.shape[2]) // conv.kernel


@pytest.mark.parametrize("pool", [False, True])
def test_every_gmp_convolution_in_bf16_is_within_bfloat16_rounding_of_float32(pool):
    """Each convolution kind (grouped skeleton taps, frame rows of the 1D blocks, 1x1 products), forward
    and backward. (The whole GMP of random weights amplifies the rounding through its GroupNorms, by up
    to 12% here, so the network is checked by its convolutions and, in use, by the TTO's end results.)"""
    from nemf_core.model.fused.gmp import frozen_gmp as frozen_form

    frozen = frozen_form(frozen_gmp(replace(TINY, gmp_pool=pool, gmp_out_kernel=5 if pool else 1)))
    convs = [c for b in frozen.blocks for c in (b.conv, b.shortcut)] + [frozen.out.conv]
    kinds = {"taps" if c.taps is not None else "rows" if c.transposed else "plain" for c in convs}
    assert kinds == {"taps", "rows", "plain"}
    for conv in convs:
        x = torch.randn(2, _in_channels(conv), 33)
        y, y16 = conv.forward(x), conv.forward(x, bf16=True)
        g = torch.randn_like(y)
        gx, gx16 = conv.backward(g), conv.backward(g, bf16=True)
        assert y16.dtype == gx16.dtype == torch.float32
        assert 0 < relative(y16, y) < 0.01 and 0 < relative(gx16, gx) < 0.01


def test_the_switch_is_scoped_and_a_bf16_tto_keeps_the_fused_paths(tiny_checkpoint, monkeypatch):
    from nemf_core.model.checkpoint import load_checkpoint
    from nemf_core.model.decoding import decode_kinematics

    assert not fused.bf16()
    with fused.bf16_products():
        assert fused.bf16()
        with fused.bf16_products(False):
            assert not fused.bf16()
        assert fused.bf16()
    assert not fused.bf16()
    model = load_checkpoint(tiny_checkpoint)
    seen = []
    for module in (fused_field, fused_gmp):
        real = module.forward
        monkeypatch.setattr(module, "forward", lambda *a, real=real: seen.append(fused.bf16()) or real(*a))
    zl, zg = torch.randn(2, model.config.z_local), torch.randn(2, model.config.z_global)
    decode_kinematics(model, zl.requires_grad_(True), zg.requires_grad_(True), bf16=True)
    assert seen == [True, True]  # the field and the GMP, each fused and in bfloat16
