"""``nemf_apps.bench.limits``: FLOPs and rates of the TTO step's parts against the machine's limits."""

import torch
from typer.testing import CliRunner

from nemf_apps.bench.limits import flops_of, limits_table, measure_parts, product_limit
from nemf_apps.bench.release_speed import paper_model
from nemf_apps.cli import app as cli
from nemf_core.model.config import TINY


def test_flops_count_the_products_forward_and_backward():
    a, b = torch.randn(8, 16, requires_grad=True), torch.randn(16, 4)

    def call():
        (a @ b).sum().backward()

    assert flops_of(call) == 2 * 8 * 16 * 4 * 2  # the product and its gradient to a


def test_every_part_in_both_precisions_at_tiny_sizes():
    model = paper_model(TINY)
    rows = measure_parts(model, batches=(1, 2), iterations=1)
    assert [(r.part, r.precision, r.batch) for r in rows][:3] == [
        ("field", "fp32", 1),
        ("gmp", "fp32", 1),
        ("step", "fp32", 1),
    ]
    assert len(rows) == 12 and all(r.gflop > 0 and r.seconds > 0 and r.gflops > 0 for r in rows)
    by = {(r.part, r.precision, r.batch): r for r in rows}
    assert by["field", "fp32", 2].gflop == 2 * by["field", "fp32", 1].gflop  # FLOPs scale with the batch
    limit = product_limit(torch.float32, size=64, repeats=2)
    lines = limits_table(rows, limit, 2 * limit)
    assert len(lines) == 4 + len(rows) and lines[4].startswith("| field | 1 | fp32 |")


def test_the_command_prints_the_limits_and_the_table(monkeypatch):
    import nemf_apps.bench.release_speed as rs

    monkeypatch.setattr(rs, "paper_model", lambda like=None: paper_model(TINY, like))
    result = CliRunner().invoke(cli, ["bench", "limits", "--batches", "1", "--iterations", "1"])
    assert result.exit_code == 0, result.output
    assert "matrix-product limits" in result.output and "| step | 1 | bf16 |" in result.output


def test_in_place_batched_products_are_counted_too():
    a, b, y = torch.randn(2, 3, 4), torch.randn(2, 4, 5), torch.zeros(2, 3, 5)
    assert flops_of(lambda: y.baddbmm_(a, b)) == 2 * 2 * 3 * 4 * 5
