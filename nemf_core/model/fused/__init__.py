"""Fused fast paths: parts of the test-time optimization step written as single autograd nodes.

A test-time optimization differentiates a frozen model with respect to its latents thousands of times
at a few dozen frames, where per-operation overhead, not arithmetic, takes the time. Each module here
computes the same function as a plain autograd path elsewhere in the library, as one node with a
hand-written backward, and each has a value-and-gradient test against that path (``tests/model/fused``):

- ``field``: the motion field with frozen weights (autograd path: ``model.field.MotionField``);
- ``gmp``: the global motion predictor with frozen weights (``model.gmp.GlobalMotionPredictor``);
- ``kinematics``: decoded 6D outputs to rotation matrices, and the GMP's input features
  (``features.representation.rotations_from_outputs`` and ``features_from_kinematics``);
- ``terms``: the masked energy terms of the optimization (``terms.reference_terms``).

Within ``with bf16_products():`` the fused paths multiply their large matrices (the field's hidden
layers, forward and backward) in bfloat16 on float32 inputs and outputs, with float32 accumulation:
this CPU's AMX units run a bfloat16 product about seven times faster than a float32 one. Everything
else (LayerNorm, the heads, the latent terms, rotations, kinematics, the energy) stays float32. The TTO's
``bf16`` setting turns it on; unlike autocast it keeps the fused paths.

One check, ``applies``, says whether a fused path gives what autograd would: fused paths are on, no
autocast is active, the inputs have the weights' dtype and device, and (for a network) none of its
parameters requires a gradient, so training always takes the autograd path. One switch turns every
fused path off: the environment variable ``NEMF_FUSED=0`` at start-up, or ``set_enabled(False)`` /
``with disabled():`` in code (benchmarks use it to time the autograd path beside the fused one).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

import torch

ENV_SWITCH = "NEMF_FUSED"


def switch_value(text: str | None) -> bool:
    """What a value of ``NEMF_FUSED`` means: off for ``0``, ``false``, ``no``, ``off``; on otherwise."""
    return (text or "1").strip().lower() not in ("0", "false", "no", "off")


_enabled = switch_value(os.environ.get(ENV_SWITCH))


def enabled() -> bool:
    """Whether fused paths may run (``NEMF_FUSED`` unless changed by ``set_enabled``)."""
    return _enabled


def set_enabled(on: bool) -> None:
    """Turn every fused path on or off for this process."""
    global _enabled
    _enabled = bool(on)


@contextmanager
def disabled() -> Iterator[None]:
    """Within the block every part runs as a plain autograd graph."""
    before = _enabled
    set_enabled(False)
    try:
        yield
    finally:
        set_enabled(before)


_bf16 = False


def bf16() -> bool:
    """Whether the fused paths multiply their large matrices in bfloat16 now (``bf16_products``)."""
    return _bf16


@contextmanager
def bf16_products(on: bool = True) -> Iterator[None]:
    """Within the block (``on``), the fused paths' large products run in bfloat16 (see the module)."""
    global _bf16
    before = _bf16
    _bf16 = bool(on)
    try:
        yield
    finally:
        _bf16 = before


def applies(module: torch.nn.Module | None, like: torch.Tensor, *inputs: torch.Tensor) -> bool:
    """Whether a fused path computes what autograd would, with the gradients it would: fused paths are
    on, no autocast, every input has ``like``'s dtype and device (``like``: a weight of ``module``, or
    an input), and no parameter of ``module`` (if given) requires a gradient."""
    if not _enabled:
        return False
    if torch.is_autocast_enabled("cpu") or torch.is_autocast_enabled("cuda"):
        return False
    if any(x.dtype != like.dtype or x.device != like.device for x in inputs):
        return False
    return module is None or not any(p.requires_grad for p in module.parameters())


def weights_key(module: torch.nn.Module) -> tuple:
    """Identifies the current values of a module's parameters (storage and in-place version): a cache
    of weight copies built under one key is stale under another."""
    return tuple((p.data_ptr(), p._version) for p in module.parameters())
