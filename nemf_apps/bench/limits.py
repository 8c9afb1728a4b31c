"""How close the test-time optimization step comes to the machine: the floating-point operations of each
part of one step and the fraction of this CPU's float32 and bfloat16 matrix-product limits it reaches.

The limits are measured in the same run (:func:`product_limit`: the best of several large square
products on the threads torch has), so a busy machine lowers both sides alike. The parts, at the
paper's sizes on a 24-joint skeleton (``release_speed.paper_model``), ``T`` frames and batch ``B``:

- ``field``: the motion field forward and back to its latents (``fused.field``), whose products are
  the hidden layers, the latent terms and the heads;
- ``gmp``: the global motion predictor forward and back to its input features (``fused.gmp``);
- ``step``: a whole optimization step with the GMP (``tto_speed.make_step``, case ``full``).

FLOPs are counted by ``torch.utils.flop_counter.FlopCounterMode`` (matrix products and convolutions,
forward and backward; two per multiply-add); elementwise work is not counted, so a part's rate is its
product FLOPs over its whole time.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

import torch

from nemf_core.model.checkpoint import NeMFModel


def product_limit(dtype: torch.dtype, size: int = 2048, repeats: int = 5) -> float:
    """GFLOP/s of the fastest of ``repeats`` (size x size) @ (size x size) products in ``dtype``: this
    machine's matrix-product limit on the current torch threads."""
    a, b = torch.randn(size, size).to(dtype), torch.randn(size, size).to(dtype)
    a @ b  # warm-up: kernels chosen, memory touched
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t0)
    return 2 * size**3 / best / 1e9


def _inplace_baddbmm_flops(self_shape, a_shape, b_shape, *args, out_shape=None, **kwargs) -> int:
    """FLOPs of ``y.baddbmm_(a, b)``: a (B, M, K) @ b (B, K, N), two per multiply-add."""
    batch, m, k = a_shape
    return 2 * batch * m * k * b_shape[-1]


def flop_counter():
    """A ``FlopCounterMode`` that also counts in-place batched products (``baddbmm_``, which the
    fused GMP's grouped float32 convolutions use and torch's counter leaves out)."""
    from torch.utils.flop_counter import FlopCounterMode

    return FlopCounterMode(display=False, custom_mapping={torch.ops.aten.baddbmm_: _inplace_baddbmm_flops})


def flops_of(call: Callable[[], object]) -> int:
    """FLOPs of one ``call()`` (after one uncounted call), by :func:`flop_counter`."""
    call()
    with flop_counter() as counter:
        call()
    return int(counter.get_total_flops())


def median_seconds(call: Callable[[], object], iterations: int = 10, warm: int = 2) -> float:
    """Median wall seconds of ``call()`` over ``iterations`` after ``warm`` untimed calls."""
    times = []
    for i in range(warm + iterations):
        t0 = time.perf_counter()
        call()
        if i >= warm:
            times.append(time.perf_counter() - t0)
    return statistics.median(times)


def part_calls(model: NeMFModel, batch: int, bf16: bool) -> dict[str, Callable[[], object]]:
    """The parts of the module docstring as calls of no arguments, each a forward and a backward."""
    from nemf_apps.bench.tto_speed import make_step
    from nemf_core.features.representation import features_from_kinematics
    from nemf_core.model.decoding import _rotations, low_precision
    from nemf_core.model.field import clip_times
    from nemf_core.motion.kinematics import positions_from_global_rotations

    cfg, T = model.config, model.clip_length
    g = torch.Generator().manual_seed(0)
    zl = torch.randn(batch, cfg.z_local, generator=g).requires_grad_(True)
    zg = torch.randn(batch, cfg.z_global, generator=g).requires_grad_(True)
    t = clip_times(T, T)
    offsets = torch.as_tensor(model.skeleton.offsets, dtype=torch.float32)
    with torch.no_grad():
        R, G = _rotations(model, zl, zg, t)
        P = positions_from_global_rotations(G, offsets, model.skeleton.parents)
        feats = features_from_kinematics(R, G, P, model.fps).requires_grad_(True)

    def field():
        with low_precision(model.prior, bf16):
            rot6, root6 = model.prior.decode(zl, zg, t)
        (rot6.sum() + root6.sum()).backward()

    def gmp():
        with low_precision(model.gmp, bf16):
            out = model.gmp(feats)
        (out["velocity"].sum() + out["height"].sum() + out["contact_logits"].sum()).backward()

    return {"field": field, "gmp": gmp, "step": make_step(model, "full", batch, bf16=bf16)}


@dataclass(frozen=True)
class PartRate:
    part: str
    precision: str
    batch: int
    gflop: float  # per call
    seconds: float  # median per call
    gflops: float  # achieved, product FLOPs over the whole time

    def fraction(self, limit_gflops: float) -> float:
        return self.gflops / limit_gflops


def measure_parts(
    model: NeMFModel, batches: tuple[int, ...] = (1, 16), iterations: int = 10
) -> list[PartRate]:
    """Every part of :func:`part_calls` in float32 and in bfloat16 (``fused.bf16_products``), at each
    batch size."""
    rows = []
    for batch in batches:
        for bf16 in (False, True):
            for part, call in part_calls(model, batch, bf16).items():
                flops = flops_of(call)
                seconds = median_seconds(call, iterations)
                precision = "bf16" if bf16 else "fp32"
                rows.append(PartRate(part, precision, batch, flops / 1e9, seconds, flops / seconds / 1e9))
    return rows


def limits_table(rows: list[PartRate], fp32_limit: float, bf16_limit: float) -> list[str]:
    """Markdown lines: each part's FLOPs, time, rate and its fractions of the two limits."""
    lines = [
        f"matrix-product limits on {torch.get_num_threads()} thread(s), measured in this run: "
        f"float32 {fp32_limit:.0f} GFLOP/s, bfloat16 {bf16_limit:.0f} GFLOP/s",
        "",
        "| part | batch | precision | GFLOP per call | ms per call | GFLOP/s | of the fp32 limit | of the bf16 limit |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r.part} | {r.batch} | {r.precision} | {r.gflop:.2f} | {1000 * r.seconds:.1f} | {r.gflops:.0f}"
            f" | {100 * r.fraction(fp32_limit):.0f}% | {100 * r.fraction(bf16_limit):.0f}% |"
        )
    return lines


__all__ = ["PartRate", "flops_of", "limits_table", "measure_parts", "part_calls", "product_limit"]
