import re

import pytest
from typer.testing import CliRunner

from nemf_apps.cli import app

runner = CliRunner()


def test_speed_prints_seconds_per_iteration_for_each_precision_and_part(tiny_checkpoint):
    r = runner.invoke(
        app,
        ["bench", "speed", "--checkpoint", str(tiny_checkpoint), "--configs", "default", "--iterations", "1"],
    )
    assert r.exit_code == 0, r.output
    rows = [line for line in r.output.splitlines() if line.startswith("| default")]
    assert [row.split("|")[2].strip() for row in rows] == ["decoder", "decoder + GMP"]
    assert all(re.search(r"\| x\d+\.\d\d \|", row) for row in rows)


def test_speed_times_whole_in_betweenings_in_both_precisions(tiny_checkpoint):
    args = [
        "bench",
        "speed",
        "--checkpoint",
        str(tiny_checkpoint),
        "--configs",
        "default",
        "--iterations",
        "1",
        "--inbetween-frames",
        "41",
        "--repeats",
        "1",
        "--inbetween-iterations",
        "2",
        "--inbetween-batches",
        "1,3",
    ]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    assert "in-betweening 41-frame windows" in r.output and "2 iterations" in r.output
    table = [line for line in r.output.splitlines() if re.match(r"\| \d+ \|", line)]
    rows = [line.strip("|").split("|") for line in table]
    assert [int(row[0]) for row in rows] == [1, 3]
    for row in rows:
        assert float(row[1]) > 0 and float(row[2]) > 0 and row[3].strip().startswith("x")
    anatomy = re.search(
        r"one fp32 iteration of it at batch 1: ([\d.]+) ms .*; (\d+) MFLOP of matrix products, ([\d.]+) ms "
        r"at this run's float32 limit of (\d+) GFLOP/s; (\d+) operator calls",
        r.output,
    )
    assert anatomy is not None, r.output
    ms, mflop, at_limit, limit, calls = (float(x) for x in anatomy.groups())
    assert 0 <= at_limit < ms and limit > 0 and calls > 100  # the tiny model: well under 0.05 ms
    assert at_limit == pytest.approx(mflop / limit, abs=0.06)  # MFLOP / (GFLOP/s) = ms, as printed


def test_an_iteration_is_counted_in_flops_operators_and_time(tiny_checkpoint):
    from nemf_apps.bench.tto_speed import iteration_anatomy
    from nemf_core.model.checkpoint import load_checkpoint

    model = load_checkpoint(tiny_checkpoint)
    a = iteration_anatomy(model, frames=20, iterations=2)
    b = iteration_anatomy(model, frames=40, iterations=2)
    assert a["frames"] == 20 and b["operator_calls"] == a["operator_calls"]  # the same graph at any length
    assert b["mflop"] > 1.5 * a["mflop"] > 0  # the field's and GMP's products grow with the frames


def test_speed_compares_the_frozen_paths_with_plain_autograd(tiny_checkpoint):
    """--autograd-reference times the same in-betweening with the field and GMP as autograd graphs:
    the same optimization, so the results agree to float rounding."""
    args = [
        "bench",
        "speed",
        "--checkpoint",
        str(tiny_checkpoint),
        "--configs",
        "default",
        "--iterations",
        "1",
        "--inbetween-frames",
        "20",
        "--repeats",
        "1",
        "--inbetween-iterations",
        "3",
        "--autograd-reference",
    ]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    assert "autograd path (s)" in r.output
    row = next(line for line in r.output.splitlines() if line.startswith("| 1 |")).strip("|").split("|")
    assert float(row[6]) > 0 and row[7].strip().startswith("x") and float(row[8]) < 0.01  # cm


def test_speed_times_the_parts_of_an_iteration(tiny_checkpoint):
    args = [
        "bench",
        "speed",
        "--checkpoint",
        str(tiny_checkpoint),
        "--configs",
        "default",
        "--iterations",
        "1",
        "--parts-frames",
        "41",
    ]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    head, _, values = r.output.strip().splitlines()[-3:]
    assert [h.strip() for h in head.strip("|").split("|")] == [
        "path",
        "field",
        "rotations",
        "kinematics",
        "features",
        "gmp",
    ]
    cells = values.strip("|").split("|")
    assert cells[0].strip() == "fused paths" and all(float(v) > 0 for v in cells[1:])


def test_speed_parts_with_the_autograd_reference_add_its_row(tiny_checkpoint):
    args = [
        "bench",
        "speed",
        "--checkpoint",
        str(tiny_checkpoint),
        "--configs",
        "default",
        "--iterations",
        "1",
        "--parts-frames",
        "20",
        "--autograd-reference",
    ]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    rows = [line.strip("|").split("|")[0].strip() for line in r.output.strip().splitlines()[-2:]]
    assert rows == ["fused paths", "autograd path"]


def test_train_speed_prints_clips_per_second(tiny_dataset):
    r = runner.invoke(
        app, ["bench", "train-speed", "--data", str(tiny_dataset), "--configs", "tiny", "--steps", "1"]
    )
    assert r.exit_code == 0, r.output
    assert r.output.count("tiny ") == 4 and "bf16 speed-up" in r.output
