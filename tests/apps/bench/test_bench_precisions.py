"""``nemf bench recon`` and ``nemf bench inbetween --precision-check`` on faked CPU kinds: bf16 rows and the
bf16-against-fp32 comparisons by default only where the CPU has bfloat16 hardware, and every bench's
first line naming the CPU."""

import json
from dataclasses import replace

import pytest
from typer.testing import CliRunner

from nemf_apps.cli import app
from nemf_core import cpu
from tests.apps.bench.conftest import KINDS

runner = CliRunner()


def recon(tiny_dataset, tiny_checkpoint, *args):
    base = ["bench", "recon", "--data", str(tiny_dataset), "--checkpoint", str(tiny_checkpoint)]
    return runner.invoke(app, [*base, "--split", "train", "--limit", "2", "--iterations", "0,1", *args])


@pytest.mark.parametrize("kind", KINDS)
def test_recon_runs_bf16_by_default_only_on_bfloat16_hardware(kind, fake_cpu, tiny_dataset, tiny_checkpoint):
    features = fake_cpu(kind)
    r = recon(tiny_dataset, tiny_checkpoint, "--json")
    assert r.exit_code == 0, r.output
    assert r.stderr.splitlines()[0] == f"cpu: {features.describe()}"  # stdout stays JSON
    out = json.loads(r.stdout)
    rows = [(x["iterations"], x["precision"]) for x in out if "agreement" not in x]
    agreement = [x["agreement"] for x in out if "agreement" in x]
    if kind in ("amx", "avx512_bf16"):
        assert rows == [(0, "-"), (1, "fp32"), (1, "bf16")] and len(agreement) == 2
    else:
        assert rows == [(0, "-"), (1, "fp32")] and agreement == []  # nothing to compare with
    assert all(x["rotation_deg"] >= 0 for x in out if "agreement" not in x)


def test_recon_prints_the_cpu_first_and_refuses_bad_precisions(tiny_dataset, tiny_checkpoint):
    r = recon(tiny_dataset, tiny_checkpoint, "--precisions", "fp32")
    assert r.exit_code == 0, r.output
    lines = r.stdout.splitlines()
    assert lines[0] == f"cpu: {cpu.cpu_features().describe()}" and lines[1].startswith(
        "reconstruction, 2 train"
    )
    assert "| 1 | fp32 |" in r.stdout and "| 1 | bf16 |" not in r.stdout
    bad = recon(tiny_dataset, tiny_checkpoint, "--precisions", "fp32,half")
    assert bad.exit_code == 2 and "half" in bad.output


def test_bf16_named_on_a_cpu_without_bfloat16_hardware_runs_with_a_warning(
    fake_cpu, tiny_dataset, tiny_checkpoint
):
    fake_cpu("avx512")
    with pytest.warns(cpu.EmulatedBf16Warning, match="no bfloat16 hardware"):
        r = recon(tiny_dataset, tiny_checkpoint, "--precisions", "fp32,bf16")
    assert r.exit_code == 0, r.output
    assert "| 1 | bf16 |" in r.stdout and "reconstruction, 1 iterations: bf16" in r.stdout


@pytest.fixture()
def few_iterations(monkeypatch):
    """The models' default in-betweening (which the precision check runs) at 2 iterations."""
    from nemf_core.tasks import inbetween

    default = inbetween.default_config
    monkeypatch.setattr(inbetween, "default_config", lambda model: replace(default(model), iterations=2))


def precision_check(tiny_dataset, tiny_checkpoint, *args):
    return runner.invoke(
        app,
        [
            "bench", "inbetween", "--data", str(tiny_dataset), "--checkpoint", str(tiny_checkpoint),
            "--protocols", "lafan1", "--split", "train", "--limit", "2", "--transitions", "5",
            "--method", "Interp", "--batch-size", "2", "--precision-check", *args,
        ],
    )  # fmt: skip


@pytest.mark.parametrize("kind", ["avx512", "amx"])
def test_the_precision_check_runs_by_default_only_on_bfloat16_hardware(
    kind, fake_cpu, few_iterations, tiny_dataset, tiny_checkpoint
):
    features = fake_cpu(kind)
    r = precision_check(tiny_dataset, tiny_checkpoint)
    assert r.exit_code == 0, r.output
    assert r.stdout.splitlines()[0] == f"cpu: {features.describe()}"
    checked = "| LAFAN1 in-betweening, transition 5, bf16 | 2 |" in r.stdout
    assert checked == (kind == "amx")
    assert ("--precision-check left out" in r.stderr) == (kind != "amx")
    assert "| Interp |" in r.stdout  # the benchmark itself ran either way


def test_the_precision_check_runs_where_both_precisions_are_named(
    few_iterations, tiny_dataset, tiny_checkpoint
):
    if cpu.cpu_features().bf16_hardware:
        r = precision_check(tiny_dataset, tiny_checkpoint, "--precisions", "fp32,bf16")
    else:
        with pytest.warns(cpu.EmulatedBf16Warning):
            r = precision_check(tiny_dataset, tiny_checkpoint, "--precisions", "fp32,bf16")
    assert r.exit_code == 0, r.output
    assert "| LAFAN1 in-betweening, transition 5, bf16 | 2 |" in r.stdout
    assert "| LAFAN1 in-betweening, transition 5, fp32 perturbed | 2 |" in r.stdout
    r = precision_check(tiny_dataset, tiny_checkpoint, "--precisions", "fp32")
    assert r.exit_code == 0 and "fp32 perturbed" not in r.stdout and "left out" in r.stderr
