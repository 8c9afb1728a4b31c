"""``nemf bench speed`` and ``nemf bench train-speed`` on the tiny model: their tables in each precision
measured, and bf16 measured by default only where the CPU (real or faked) has bfloat16 hardware."""

import re
from contextlib import nullcontext

import pytest
from typer.testing import CliRunner

from nemf_apps.cli import app
from nemf_core import cpu

runner = CliRunner()


def cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def table(output: str, first_header: str) -> list[dict[str, str]]:
    """The rows of the markdown table whose header starts with ``first_header``, by column name."""
    lines = output.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(f"| {first_header} |"))
    head = cells(lines[start])
    rows = []
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        rows.append(dict(zip(head, cells(line), strict=True)))
    return rows


def emulated_bf16_warning():
    """``pytest.warns`` of bf16 asked for where this CPU has no bfloat16 hardware (else nothing)."""
    return nullcontext() if cpu.cpu_features().bf16_hardware else pytest.warns(cpu.EmulatedBf16Warning)


def speed(tiny_checkpoint, *args):
    """``nemf bench speed`` of the tiny model on one thread (two threads of tiny ops stall on a busy machine)."""
    base = [
        "bench",
        "speed",
        "--checkpoint",
        str(tiny_checkpoint),
        "--configs",
        "default",
        "--iterations",
        "1",
    ]
    return runner.invoke(app, [*base, "--threads", "1", *map(str, args)])


def test_speed_prints_seconds_per_iteration_for_each_precision_and_part(tiny_checkpoint):
    with emulated_bf16_warning():
        r = speed(tiny_checkpoint, "--precisions", "fp32,bf16")
    assert r.exit_code == 0, r.output
    assert r.output.splitlines()[0] == f"cpu: {cpu.cpu_features().describe()}"
    rows = table(r.output, "config")
    assert [row["part"] for row in rows] == ["decoder", "decoder + GMP"]
    assert all(float(row["fp32 s/it"]) > 0 and float(row["bf16 s/it"]) > 0 for row in rows)
    assert all(re.fullmatch(r"x\d+\.\d\d", row["bf16 speed-up"]) for row in rows)
    assert all(re.fullmatch(r"\d+ / \d+", row["600 iterations fp32 / bf16 (s)"]) for row in rows)


@pytest.mark.parametrize("kind", ["avx512", "amx"])
def test_speed_times_bf16_by_default_only_on_bfloat16_hardware(kind, fake_cpu, tiny_checkpoint):
    features = fake_cpu(kind)
    r = speed(tiny_checkpoint)
    assert r.exit_code == 0, r.output
    assert r.output.splitlines()[0] == f"cpu: {features.describe()}"
    rows = table(r.output, "config")
    if kind == "amx":
        assert list(rows[0])[2:] == [
            "fp32 s/it",
            "bf16 s/it",
            "bf16 speed-up",
            "600 iterations fp32 / bf16 (s)",
        ]
    else:  # no bf16 column and no speed-up: not measured, so not printed
        assert list(rows[0])[2:] == ["fp32 s/it", "600 iterations fp32 (s)"]
    assert len(rows) == 2 and all(float(row["fp32 s/it"]) > 0 for row in rows)


def test_speed_refuses_a_bad_precision(tiny_checkpoint):
    r = speed(tiny_checkpoint, "--precisions", "fp16")
    assert r.exit_code == 2 and "fp16" in r.output


INBETWEEN = ["--inbetween-frames", 41, "--repeats", 1, "--inbetween-iterations", 2]


def test_speed_times_whole_in_betweenings_in_both_precisions(tiny_checkpoint):
    with emulated_bf16_warning():
        r = speed(tiny_checkpoint, *INBETWEEN, "--inbetween-batches", "1,3", "--precisions", "fp32,bf16")
    assert r.exit_code == 0, r.output
    assert "in-betweening 41-frame windows" in r.output and "2 iterations" in r.output
    rows = table(r.output, "windows together")
    assert [int(row["windows together"]) for row in rows] == [1, 3]
    for row in rows:
        assert float(row["fp32 (s)"]) > 0 and float(row["bf16 (s)"]) > 0
        assert row["bf16 speed-up"].startswith("x") and float(row["bf16 vs fp32 root (cm)"]) >= 0
        assert float(row["fp32 s per window"]) == pytest.approx(
            float(row["fp32 (s)"]) / int(row["windows together"]), abs=0.01
        )
    anatomy = re.search(
        r"one fp32 iteration of it at batch 1: ([\d.]+) ms .*; (\d+) MFLOP of matrix products, ([\d.]+) ms "
        r"at this run's float32 limit of (\d+) GFLOP/s; (\d+) operator calls",
        r.output,
    )
    assert anatomy is not None, r.output
    ms, mflop, at_limit, limit, calls = (float(x) for x in anatomy.groups())
    assert 0 <= at_limit < ms and limit > 0 and calls > 100  # the tiny model: well under 0.05 ms
    # MFLOP / (GFLOP/s) = ms, as printed: MFLOP and GFLOP/s to the unit, ms to a tenth
    assert (mflop - 0.5) / (limit + 0.5) - 0.05 <= at_limit <= (mflop + 0.5) / max(limit - 0.5, 0.5) + 0.05


@pytest.mark.parametrize(
    ("precisions", "columns"),
    [
        ("fp32", ["windows together", "fp32 (s)", "fp32 s per window"]),
        ("bf16", ["windows together", "bf16 (s)", "bf16 s per window"]),
    ],
)
def test_in_betweenings_in_one_precision_leave_the_other_out(tiny_checkpoint, precisions, columns):
    with emulated_bf16_warning() if precisions == "bf16" else nullcontext():
        r = speed(tiny_checkpoint, *INBETWEEN, "--precisions", precisions)
    assert r.exit_code == 0, r.output
    rows = table(r.output, "windows together")
    assert len(rows) == 1 and list(rows[0]) == columns and all(float(v) > 0 for v in rows[0].values())
    assert ("one fp32 iteration of it" in r.output) == (precisions == "fp32")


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
    args = ["--inbetween-frames", 20, "--repeats", 1, "--inbetween-iterations", 3, "--autograd-reference"]
    r = speed(tiny_checkpoint, *args, "--precisions", "fp32")
    assert r.exit_code == 0, r.output
    (row,) = table(r.output, "windows together")
    assert float(row["autograd path (s)"]) > 0 and row["fused-path speed-up"].startswith("x")
    assert float(row["autograd vs fused root, max (cm)"]) < 0.01
    with emulated_bf16_warning():
        refused = speed(tiny_checkpoint, *args, "--precisions", "bf16")
    assert refused.exit_code == 2 and "fp32" in refused.output


def test_speed_times_the_parts_of_an_iteration(tiny_checkpoint):
    r = speed(tiny_checkpoint, "--parts-frames", 41)
    assert r.exit_code == 0, r.output
    head, _, values = r.output.strip().splitlines()[-3:]
    assert cells(head) == ["path", "field", "rotations", "kinematics", "features", "gmp"]
    row = cells(values)
    assert row[0] == "fused paths" and all(float(v) > 0 for v in row[1:])


def test_speed_parts_with_the_autograd_reference_add_its_row(tiny_checkpoint):
    r = speed(tiny_checkpoint, "--parts-frames", 20, "--autograd-reference")
    assert r.exit_code == 0, r.output
    rows = [cells(line)[0] for line in r.output.strip().splitlines()[-2:]]
    assert rows == ["fused paths", "autograd path"]


def train_speed(tiny_dataset, *args):
    base = ["bench", "train-speed", "--data", str(tiny_dataset), "--configs", "tiny", "--steps", "1"]
    return runner.invoke(app, [*base, "--threads", "1", *args])


def test_train_speed_prints_clips_per_second(tiny_dataset):
    with emulated_bf16_warning():
        r = train_speed(tiny_dataset, "--precisions", "fp32,bf16")
    assert r.exit_code == 0, r.output
    assert r.output.count("tiny ") == 4 and r.output.count("bf16 speed-up") == 2


@pytest.mark.parametrize("kind", ["avx2", "avx512_bf16"])
def test_train_speed_trains_in_bf16_by_default_only_on_bfloat16_hardware(kind, fake_cpu, tiny_dataset):
    features = fake_cpu(kind)
    r = train_speed(tiny_dataset)
    assert r.exit_code == 0, r.output
    lines = r.output.splitlines()
    assert lines[0] == f"cpu: {features.describe()}"
    rows = [line.split() for line in lines if line.startswith("tiny ")]
    expected = ["fp32", "bf16"] if features.bf16_hardware else ["fp32"]
    assert [(row[1], row[2]) for row in rows] == [(n, p) for n in ("prior", "gmp") for p in expected]
    assert all(float(row[-1]) > 0 for row in rows)  # clips per second
    assert r.output.count("bf16 speed-up") == (2 if features.bf16_hardware else 0)
