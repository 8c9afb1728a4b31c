"""How close the test-time optimization step comes to the machine: the floating-point operations of each
part of one step and the fraction of this CPU's float32 and bfloat16 matrix-product limits it reaches.

The limits are measured in the same run (:func:`measure_limit`: the best of several square products
on the threads torch has, as large as a few seconds allow), so a busy machine lowers both sides alike,
and only in the precisions asked for (``nemf bench limits --precisions``; by default float32, and
bfloat16 only where the CPU has bfloat16 hardware, ``nemf_core.cpu``). The parts, at the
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
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import torch

from nemf_core.model.checkpoint import NeMFModel

PRECISION_DTYPES = {"fp32": torch.float32, "bf16": torch.bfloat16}
PRECISION_NAMES = {"fp32": "float32", "bf16": "bfloat16"}

LIMIT_BUDGET_S = 5.0
"""Seconds one precision's product limit takes at most by default (:func:`measure_limit`; one product
more where a single product alone takes longer)."""


@dataclass(frozen=True)
class ProductLimit:
    """A measured matrix-product limit: ``gflops`` of the fastest of ``products`` timed (size x size) @
    (size x size) products in ``precision`` (``fp32`` or ``bf16``), ``seconds`` spent on it in all."""

    precision: str
    gflops: float
    size: int
    products: int
    seconds: float

    def describe(self) -> str:
        return (
            f"{PRECISION_NAMES[self.precision]} {self.gflops:.0f} GFLOP/s "
            f"(best of {self.products} {self.size} x {self.size} products)"
        )


def measure_limit(
    precision: str,
    budget_s: float = LIMIT_BUDGET_S,
    size: int | None = None,
    repeats: int = 5,
    max_size: int = 2048,
    start: int = 128,
) -> ProductLimit:
    """This machine's matrix-product limit in ``precision`` on the current torch threads, within about
    ``budget_s`` seconds: square products from ``start`` rows, doubled while ``repeats`` products of
    twice the size (and its warm-up) would still fit the budget, up to ``max_size`` (or only ``size``),
    then up to ``repeats`` timed products at the size reached, as many as the budget leaves (at least
    one). Each size is warmed up by one untimed product. So a CPU that emulates bfloat16 (24-40x slower
    than float32) measures it on small products in seconds instead of minutes on 2048-row ones."""
    dtype = PRECISION_DTYPES[precision]
    began = time.perf_counter()

    def elapsed() -> float:
        return time.perf_counter() - began

    def timed(a: torch.Tensor, b: torch.Tensor) -> float:
        t0 = time.perf_counter()
        a @ b
        return time.perf_counter() - t0

    n = size or min(start, max_size)
    while True:
        a, b = torch.randn(n, n).to(dtype), torch.randn(n, n).to(dtype)
        a @ b  # warm-up: kernels chosen, memory touched
        times = [timed(a, b)]
        # twice the size: eight times the work, for its warm-up and `repeats` timed products
        if size is None and 2 * n <= max_size and elapsed() + 8 * times[0] * (repeats + 1) <= budget_s:
            n *= 2
            continue
        break
    while len(times) < repeats and elapsed() + times[-1] <= budget_s:
        times.append(timed(a, b))
    return ProductLimit(precision, 2 * n**3 / min(times) / 1e9, n, len(times), elapsed())


def product_limit(
    dtype: torch.dtype, size: int | None = None, repeats: int = 5, budget_s: float = LIMIT_BUDGET_S
) -> float:
    """GFLOP/s of :func:`measure_limit` in ``dtype`` (float32 or bfloat16): this machine's
    matrix-product limit on the current torch threads."""
    precision = next(p for p, d in PRECISION_DTYPES.items() if d == dtype)
    return measure_limit(precision, budget_s, size, repeats).gflops


def _inplace_baddbmm_flops(self_shape, a_shape, b_shape, *args, out_shape=None, **kwargs) -> int:
    """FLOPs of ``y.baddbmm_(a, b)``: a (B, M, K) @ b (B, K, N), two per multiply-add."""
    batch, m, k = a_shape
    return 2 * batch * m * k * b_shape[-1]


def flop_counter():
    """A ``FlopCounterMode`` that also counts in-place batched products (``baddbmm_``, which the
    fused GMP's grouped float32 convolutions use and torch's counter leaves out)."""
    from torch.utils.flop_counter import FlopCounterMode

    return FlopCounterMode(display=False, custom_mapping={torch.ops.aten.baddbmm_: _inplace_baddbmm_flops})


def flops_of(call: Callable[[], object], warm: bool = True) -> int:
    """FLOPs of one ``call()`` (after one uncounted call where ``warm``), by :func:`flop_counter`."""
    if warm:
        call()
    with flop_counter() as counter:
        call()
    return int(counter.get_total_flops())


def median_seconds(
    call: Callable[[], object], iterations: int = 10, warm: int = 2, budget_s: float | None = None
) -> float:
    """Median wall seconds of ``call()`` over ``iterations`` after ``warm`` untimed calls; with
    ``budget_s``, fewer timed calls (at least one) where another would end past ``budget_s`` seconds
    from the start (the warm-up included)."""
    began = time.perf_counter()
    times: list[float] = []
    for i in range(warm + iterations):
        t0 = time.perf_counter()
        call()
        if i >= warm:
            times.append(time.perf_counter() - t0)
            if budget_s is not None and time.perf_counter() - began + times[-1] > budget_s:
                break
    return statistics.median(times)


PARTS = ("field", "gmp", "step")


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
    model: NeMFModel,
    batches: tuple[int, ...] = (1, 16),
    iterations: int = 10,
    precisions: tuple[str, ...] | None = None,
    budget_s: float | None = None,
) -> list[PartRate]:
    """Every part of :func:`part_calls` in each of ``precisions`` (``fp32``; ``bf16``: the fused paths'
    bfloat16 products, ``fused.bf16_products``; None: ``nemf_core.cpu.precisions_available()``, bf16
    only where the CPU has bfloat16 hardware), at each batch size: its FLOPs (``flops_of`` on its
    first call, which also warms it up: the count is the same on every call), one untimed call more,
    and the median time of up to ``iterations`` timed calls. With ``budget_s``, the time left is shared
    out evenly among the parts still to measure, each part's further calls stop at its share (the
    untimed one is left out where the share has no room for it and a timed one; one timed call is
    always made), and what a part leaves goes to the next: the table then takes about ``budget_s``
    seconds, or the two calls per part it cannot do without."""
    if precisions is None:
        from nemf_core import cpu

        precisions = cpu.precisions_available()
    if bad := [p for p in precisions if p not in PRECISION_DTYPES]:
        raise ValueError(f"precisions are fp32 and/or bf16, got {bad}")
    cases = [(batch, p) for batch in batches for p in precisions]
    began = time.perf_counter()
    left = len(cases) * len(PARTS)
    rows = []
    for batch, precision in cases:
        for part, call in part_calls(model, batch, precision == "bf16").items():
            share = None if budget_s is None else (budget_s - (time.perf_counter() - began)) / left
            t0 = time.perf_counter()
            flops = flops_of(call, warm=False)
            first = time.perf_counter() - t0
            rest = None if share is None else share - first
            # a plain warm-up too where the share has room for it and a timed call
            warm = 1 if rest is None or rest >= 2 * first else 0
            seconds = median_seconds(call, iterations, warm=warm, budget_s=rest)
            rows.append(PartRate(part, precision, batch, flops / 1e9, seconds, flops / seconds / 1e9))
            left -= 1
    return rows


def limits_table(rows: list[PartRate], limits: Mapping[str, ProductLimit | float]) -> list[str]:
    """Markdown lines: the limits measured (``{"fp32": ..., "bf16": ...}``, either or both, as
    :class:`ProductLimit` or GFLOP/s), then each part's FLOPs, time, rate and its fraction of each of
    them (a column per limit measured)."""
    gflops = {p: v.gflops if isinstance(v, ProductLimit) else float(v) for p, v in limits.items()}
    named = [
        v.describe() if isinstance(v, ProductLimit) else f"{PRECISION_NAMES[p]} {v:.0f} GFLOP/s"
        for p, v in limits.items()
    ]
    lines = [
        f"matrix-product limits on {torch.get_num_threads()} thread(s), measured in this run: "
        + ", ".join(named),
        "",
        "| part | batch | precision | GFLOP per call | ms per call | GFLOP/s |"
        + "".join(f" of the {p} limit |" for p in gflops),
        "|---|---|---|---|---|---|" + "---|" * len(gflops),
    ]
    for r in rows:
        lines.append(
            f"| {r.part} | {r.batch} | {r.precision} | {r.gflop:.2f} | {1000 * r.seconds:.1f} | {r.gflops:.0f} |"
            + "".join(f" {100 * r.fraction(g):.0f}% |" for g in gflops.values())
        )
    return lines


__all__ = [
    "LIMIT_BUDGET_S",
    "PARTS",
    "PartRate",
    "ProductLimit",
    "flops_of",
    "limits_table",
    "measure_limit",
    "measure_parts",
    "part_calls",
    "product_limit",
]
