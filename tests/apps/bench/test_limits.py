"""``nemf_apps.bench.limits``: FLOPs and rates of the TTO step's parts against the machine's limits, measured
within a time budget and only in the precisions asked for (by default bf16 only on bfloat16 hardware)."""

import time
from contextlib import nullcontext

import pytest
import torch
from typer.testing import CliRunner

from nemf_apps.bench import limits
from nemf_apps.bench.limits import (
    ProductLimit,
    flops_of,
    limits_table,
    measure_limit,
    measure_parts,
    median_seconds,
    product_limit,
)
from nemf_apps.bench.release_speed import paper_model
from nemf_apps.cli import app as cli
from nemf_core import cpu
from nemf_core.model.config import TINY
from tests.apps.bench.conftest import KINDS


def test_flops_count_the_products_forward_and_backward():
    a, b = torch.randn(8, 16, requires_grad=True), torch.randn(16, 4)

    def call():
        (a @ b).sum().backward()

    assert flops_of(call) == 2 * 8 * 16 * 4 * 2  # the product and its gradient to a
    assert flops_of(call, warm=False) == 2 * 8 * 16 * 4 * 2  # the same on a first call


def test_every_part_in_both_precisions_at_tiny_sizes():
    model = paper_model(TINY)
    rows = measure_parts(model, batches=(1, 2), iterations=1, precisions=("fp32", "bf16"))
    assert [(r.part, r.precision, r.batch) for r in rows][:3] == [
        ("field", "fp32", 1),
        ("gmp", "fp32", 1),
        ("step", "fp32", 1),
    ]
    assert len(rows) == 12 and all(r.gflop > 0 and r.seconds > 0 and r.gflops > 0 for r in rows)
    by = {(r.part, r.precision, r.batch): r for r in rows}
    assert by["field", "fp32", 2].gflop == 2 * by["field", "fp32", 1].gflop  # FLOPs scale with the batch
    limit = product_limit(torch.float32, size=64, repeats=2)
    lines = limits_table(rows, {"fp32": limit, "bf16": 2 * limit})
    assert len(lines) == 4 + len(rows) and lines[4].startswith("| field | 1 | fp32 |")
    assert lines[2].endswith("| of the fp32 limit | of the bf16 limit |")
    fractions = [c.strip() for c in lines[4].strip("|").split("|")][-2:]
    assert fractions == [f"{100 * by['field', 'fp32', 1].gflops / x:.0f}%" for x in (limit, 2 * limit)]


def test_the_table_has_a_column_for_each_limit_measured_only():
    rows = [limits.PartRate("step", "fp32", 1, 2.0, 0.1, 20.0)]
    lines = limits_table(rows, {"fp32": ProductLimit("fp32", 40.0, 1024, 5, 1.0)})
    assert lines[0].endswith("measured in this run: float32 40 GFLOP/s (best of 5 1024 x 1024 products)")
    assert "bf16" not in "\n".join(lines) and "bfloat16" not in lines[0]
    assert lines[2].endswith("| GFLOP/s | of the fp32 limit |") and lines[3].count("---") == 7
    assert lines[4] == "| step | 1 | fp32 | 2.00 | 100.0 | 20 | 50% |"


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_the_product_limit_keeps_to_its_budget(precision):
    """Small products first, larger ones only while they fit: an emulated bfloat16 (24-40x slower than
    float32) is measured in about a second, not minutes on 2048-row products."""
    t0 = time.perf_counter()
    got = measure_limit(precision, budget_s=1.0)
    wall = time.perf_counter() - t0
    assert got.precision == precision and got.gflops > 0 and 1 <= got.products <= 5
    assert 128 <= got.size <= 2048 and got.seconds <= wall < 2.5
    fixed = measure_limit(precision, budget_s=1.0, size=64, repeats=3)
    assert fixed.size == 64 and fixed.products == 3  # tiny products: all three fit


def test_a_tiny_bf16_product_is_right_whatever_the_cpu():
    """Correctness only (the speed of bfloat16 is the next test's): emulated or not, a bfloat16 product
    agrees with the float32 one to bfloat16's rounding."""
    a, b = torch.randn(64, 64), torch.randn(64, 64)
    exact = a @ b
    got = (a.bfloat16() @ b.bfloat16()).float()
    assert (got - exact).abs().max() < 0.05 * exact.abs().max()


@pytest.mark.skipif(
    not cpu.cpu_features().bf16_hardware,
    reason=f"no bfloat16 hardware on {cpu.cpu_features().describe()}: bfloat16 products are emulated or converted",
)
def test_bf16_products_outrun_fp32_on_bfloat16_hardware():
    fp32, bf16 = measure_limit("fp32", budget_s=2.0), measure_limit("bf16", budget_s=2.0)
    assert bf16.gflops > fp32.gflops, (fp32, bf16)


def test_timed_calls_stop_at_the_budget_but_one_is_always_made():
    calls = []

    def call():
        calls.append(1)
        time.sleep(0.02)

    median_seconds(call, iterations=100, warm=1, budget_s=0.15)
    assert 3 <= len(calls) <= 9  # the warm-up and about 0.15 s of 0.02 s calls
    calls.clear()
    assert median_seconds(call, iterations=5, warm=0, budget_s=0.0) >= 0.02 and len(calls) == 1
    calls.clear()
    median_seconds(call, iterations=4, warm=2)
    assert len(calls) == 6  # no budget: every call


def test_parts_are_called_twice_at_least_and_at_most_iterations_plus_one(monkeypatch):
    counts: dict[tuple, int] = {}
    real = limits.part_calls

    def counted(model, batch, bf16):
        def wrap(key, call):
            def run():
                counts[key] = counts.get(key, 0) + 1
                return call()

            return run

        return {p: wrap((p, batch, bf16), c) for p, c in real(model, batch, bf16).items()}

    monkeypatch.setattr(limits, "part_calls", counted)
    model = paper_model(TINY)
    rows = measure_parts(model, (1,), iterations=3, precisions=("fp32",), budget_s=0.0)
    assert [r.precision for r in rows] == ["fp32"] * 3
    assert counts == {(p, 1, False): 2 for p in ("field", "gmp", "step")}  # the FLOP count, one timed
    counts.clear()
    measure_parts(model, (1,), iterations=3, precisions=("fp32",))
    assert counts == {(p, 1, False): 5 for p in ("field", "gmp", "step")}  # no budget: a warm-up, 3 timed
    with pytest.raises(ValueError, match="fp16"):
        measure_parts(model, (1,), precisions=("fp16",))


def tiny_limits(monkeypatch, *args):
    import nemf_apps.bench.release_speed as rs

    monkeypatch.setattr(rs, "paper_model", lambda like=None: paper_model(TINY, like))
    return CliRunner().invoke(cli, ["bench", "limits", "--batches", "1", "--iterations", "1", *args])


def test_the_command_prints_the_limits_and_the_table(monkeypatch):
    """On this CPU, with its default precisions: bf16 only where it has bfloat16 hardware."""
    t0 = time.perf_counter()
    result = tiny_limits(monkeypatch, "--budget", "5")
    assert result.exit_code == 0, result.output
    assert time.perf_counter() - t0 < 30
    lines = result.output.splitlines()
    assert lines[0] == f"cpu: {cpu.cpu_features().describe()}"
    assert "matrix-product limits" in result.output and "| step | 1 | fp32 |" in result.output
    bf16 = cpu.cpu_features().bf16_hardware
    assert ("| step | 1 | bf16 |" in result.output) == bf16
    assert ("of the bf16 limit" in result.output) == bf16 and ("bfloat16 " in "\n".join(lines[1:])) == bf16


def test_the_command_measures_bf16_when_asked_even_emulated(monkeypatch):
    with pytest.warns(cpu.EmulatedBf16Warning) if not cpu.cpu_features().bf16_hardware else nullcontext():
        result = tiny_limits(monkeypatch, "--budget", "3", "--precisions", "fp32,bf16")
    assert result.exit_code == 0, result.output
    assert "| step | 1 | bf16 |" in result.output and "of the bf16 limit |" in result.output
    assert "float32 " in result.output and "bfloat16 " in result.output
    only = tiny_limits(monkeypatch, "--budget", "3", "--precisions", "fp32")
    assert only.exit_code == 0 and "bf16" not in only.output.split("\n", 1)[1]
    bad = tiny_limits(monkeypatch, "--precisions", "fp32,fp8")
    assert bad.exit_code == 2 and "fp8" in bad.output


@pytest.mark.parametrize("kind", KINDS)
def test_the_default_precisions_follow_the_cpu_kind(kind, fake_cpu, monkeypatch):
    features = fake_cpu(kind)
    result = tiny_limits(monkeypatch, "--budget", "2")
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    assert lines[0] == f"cpu: {features.describe()}" and f"Fake {kind} CPU: {kind} (" in lines[0]
    rows = {line.split("|")[3].strip() for line in lines if line.startswith("| step |")}
    assert rows == ({"fp32", "bf16"} if kind in ("amx", "avx512_bf16") else {"fp32"})
    assert ("of the bf16 limit" in result.output) == (kind in cpu.BF16_ISAS)


def test_in_place_batched_products_are_counted_too():
    a, b, y = torch.randn(2, 3, 4), torch.randn(2, 4, 5), torch.zeros(2, 3, 5)
    assert flops_of(lambda: y.baddbmm_(a, b)) == 2 * 2 * 3 * 4 * 5
