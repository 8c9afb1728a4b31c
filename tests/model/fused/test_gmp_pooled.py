"""The frozen-weight GMP with skeleton pooling and a temporal output block (the released GMP's layout,
``ModelConfig.gmp_pool`` and ``gmp_out_kernel``) against its autograd path, in value and input gradient."""

from dataclasses import replace

import pytest
import torch

from nemf_core.model.config import TINY
from nemf_core.model.fused import gmp as fused_gmp
from nemf_core.model.fused.gmp import applies
from nemf_core.model.skeleton_conv import ConvOutput
from tests.model.fused.test_gmp import both_paths, frozen_gmp

POOLED = replace(TINY, gmp_pool=True, gmp_kernel=5, gmp_conv_kernel=7, gmp_out_kernel=5)


@pytest.mark.parametrize("B,T", [(1, 41), (3, 64), (2, 5), (1, 3)])
def test_pooled_gmp_matches_autograd_in_value_and_gradient(B, T):
    gmp = frozen_gmp(POOLED)
    assert gmp.joint_counts[0] == 12 and gmp.joint_counts[-1] < 12  # it really pools
    assert isinstance(gmp.out, ConvOutput)
    x = torch.randn(B, T, 12, 15)
    assert applies(gmp, x)
    grads = {
        "velocity": torch.randn(B, T, 3),
        "height": torch.randn(B, T, 1),
        "contact_logits": torch.randn(B, T, 2),
    }
    fast, ref = both_paths(gmp, x, grads)
    for a, b in zip(fast, ref):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)


def test_pooled_gmp_runs_through_the_frozen_node(monkeypatch):
    """The fused path is taken (not only allowed): its forward is called once per GMP call."""
    gmp = frozen_gmp(POOLED)
    calls = []
    real = fused_gmp.forward
    monkeypatch.setattr(fused_gmp, "forward", lambda m, x: calls.append(1) or real(m, x))
    gmp(torch.randn(1, 20, 12, 15))
    assert calls == [1]


def test_the_output_block_alone_and_the_pooling_alone_agree():
    for cfg in (replace(POOLED, gmp_pool=False), replace(POOLED, gmp_out_kernel=1)):
        gmp = frozen_gmp(cfg)
        x = torch.randn(2, 17, 12, 15)
        assert applies(gmp, x)
        fast, ref = both_paths(gmp, x, {"velocity": torch.randn(2, 17, 3), "height": torch.randn(2, 17, 1)})
        for a, b in zip(fast, ref):
            torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)


def test_a_training_pooled_gmp_takes_the_autograd_path():
    gmp = frozen_gmp(POOLED)
    gmp.out.conv.weight.requires_grad_(True)
    assert not applies(gmp, torch.randn(1, 9, 12, 15))
