import csv
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
import torch
from safetensors.torch import load_file
from typer.testing import CliRunner

from nemf_apps.cli import app
from nemf_core.model.checkpoint import bundle_checkpoints, load_checkpoint
from nemf_core.model.config import TINY, TRAIN_CONFIGS
from nemf_core.training.trainer import Run, train

pytestmark = pytest.mark.slow  # training

TCFG = TRAIN_CONFIGS["tiny"]


def run(kind, data, out, epochs, **kw):
    return train(Run(kind, data, out, TINY, replace(TCFG, epochs=epochs, **kw), progress=False))


def test_training_logs_each_epoch_and_keeps_the_best_checkpoint(tiny_dataset, tmp_path):
    summary = run("prior", tiny_dataset, tmp_path, epochs=2)
    rows = list(csv.DictReader((tmp_path / "log.csv").open()))
    assert [int(r["epoch"]) for r in rows] == [1, 2]
    assert all(np.isfinite(float(r["val_total"])) for r in rows)
    assert summary["best_val"] == min(float(r["val_total"]) for r in rows)
    assert (tmp_path / "curves.png").read_bytes()[:4] == b"\x89PNG"
    model = load_checkpoint(tmp_path / "best.safetensors", parts=("prior",))
    assert model.metadata["metrics"]["prior"]["epoch"] in (1, 2)
    assert model.metadata["data"]["license"] == "CC-BY-NC-4.0"


def test_resuming_gives_the_same_weights_as_one_uninterrupted_run(tiny_dataset, tmp_path):
    torch.set_num_threads(1)
    run("prior", tiny_dataset, tmp_path / "straight", epochs=2)
    run("prior", tiny_dataset, tmp_path / "resumed", epochs=1)
    summary = run("prior", tiny_dataset, tmp_path / "resumed", epochs=2)
    assert summary["resumed_from"] == 1
    a = torch.load(tmp_path / "straight" / "state.pt", weights_only=True)["model"]
    b = torch.load(tmp_path / "resumed" / "state.pt", weights_only=True)["model"]
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=1e-5, atol=1e-6)


def test_gmp_trains_and_bundles_with_a_prior(tiny_dataset, tmp_path):
    run("prior", tiny_dataset, tmp_path / "p", epochs=1)
    run("gmp", tiny_dataset, tmp_path / "g", epochs=1)
    path = bundle_checkpoints(
        tmp_path / "p" / "best.safetensors", tmp_path / "g" / "best.safetensors", tmp_path / "m.safetensors"
    )
    model = load_checkpoint(path)
    assert model.prior is not None and model.gmp is not None
    assert set(model.metadata["metrics"]) == {"prior", "gmp"}
    keys = load_file(str(path)).keys()
    assert any(k.startswith("prior.") for k in keys) and any(k.startswith("gmp.") for k in keys)


def test_a_gmp_of_other_sizes_bundles_with_a_prior_and_other_differences_are_refused(tiny_dataset, tmp_path):
    """A smaller GMP trained later goes with an existing prior: the bundle takes the GMP's sizes from the
    GMP's file and the rest of the config from the prior's; a prior of another config is refused."""
    from nemf_core.errors import CheckpointError

    run("prior", tiny_dataset, tmp_path / "p", epochs=1)
    small = replace(TINY, gmp_skeleton_channels=(2, 2), gmp_conv_channels=(8, 8), gmp_kernel=3)
    train(Run("gmp", tiny_dataset, tmp_path / "g", small, replace(TCFG, epochs=1), progress=False))
    model = load_checkpoint(
        bundle_checkpoints(
            tmp_path / "p" / "best.safetensors",
            tmp_path / "g" / "best.safetensors",
            tmp_path / "m.safetensors",
        )
    )
    assert model.config.gmp_kernel == 3 and model.config.gmp_conv_channels == (8, 8)
    assert model.config.decoder_width == TINY.decoder_width
    other = replace(TINY, decoder_width=TINY.decoder_width * 2)
    train(Run("gmp", tiny_dataset, tmp_path / "o", other, replace(TCFG, epochs=1), progress=False))
    with pytest.raises(CheckpointError, match="outside the GMP"):
        bundle_checkpoints(
            tmp_path / "p" / "best.safetensors",
            tmp_path / "o" / "best.safetensors",
            tmp_path / "x.safetensors",
        )


def test_bf16_autocast_trains(tiny_dataset, tmp_path):
    summary = run("gmp", tiny_dataset, tmp_path, epochs=1, bf16=True)
    assert np.isfinite(summary["best_val"])


def test_train_command_runs_and_reports_json(tiny_dataset, tmp_path):
    result = CliRunner().invoke(
        app,
        [
            "train",
            "gmp",
            "--config",
            "tiny",
            "--data",
            str(tiny_dataset),
            "--out",
            str(tmp_path),
            "--epochs",
            "1",
        ],
    )
    assert result.exit_code == 0, result.output
    assert '"epochs_done": 1' in result.output


def test_distributed_training_on_two_cpu_processes_with_gloo(tiny_dataset, tmp_path):
    """torchrun starts two ranks; DistributedDataParallel syncs gradients over gloo; rank 0 writes."""
    torchrun = os.path.join(os.path.dirname(sys.executable), "torchrun")
    cmd = [
        torchrun,
        "--standalone",
        "--nproc-per-node",
        "2",
        "-m",
        "nemf_apps",
        "train",
        "prior",
        "--config",
        "tiny",
        "--data",
        str(tiny_dataset),
        "--out",
        str(tmp_path),
        "--epochs",
        "1",
        "--threads",
        "1",
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (tmp_path / "best.safetensors").exists()
    rows = list(csv.DictReader((tmp_path / "log.csv").open()))
    assert len(rows) == 1


def test_train_all_bundles_a_usable_checkpoint_and_bench_recon_reads_it(tiny_dataset, tmp_path):
    runner = CliRunner()
    result = runner.invoke(
        app,
        [
            "train",
            "all",
            "--config",
            "tiny",
            "--data",
            str(tiny_dataset),
            "--out",
            str(tmp_path),
            "--epochs",
            "1",
        ],
    )
    assert result.exit_code == 0, result.output
    ckpt = tmp_path / "model.safetensors"
    args = [
        "bench",
        "recon",
        "--data",
        str(tiny_dataset),
        "--checkpoint",
        str(ckpt),
        "--split",
        "val",
        "--iterations",
        "0,2",
        "--precisions",
        "fp32,bf16",
        "--local-weights",
        "0,1",
        "--json",
    ]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    import json

    out = json.loads(result.output.strip().splitlines()[-1])
    rows = [r for r in out if "agreement" not in r]
    agreement = [r["agreement"] for r in out if "agreement" in r]  # fp32 and bf16 both asked for
    assert agreement == [
        "reconstruction, 2 iterations: bf16",
        "reconstruction, 2 iterations: fp32 from starts x(1 + 1e-6 noise)",
    ]
    assert [(r["iterations"], r["precision"], r["lambda_local"]) for r in rows] == [
        (0, "-", None),
        (2, "fp32", 0),
        (2, "fp32", 1),
        (2, "bf16", 0),
        (2, "bf16", 1),
    ]
    for res in rows:
        assert res["clips"] == 1 and res["seconds"] > 0
        assert all(
            np.isfinite(res[k]) and res[k] > 0
            for k in ("rotation_deg", "position_cm", "orientation_deg", "translation_cm")
        )
    result = runner.invoke(app, [*args[:-5], "--precisions", "fp16"])
    assert result.exit_code != 0 and "fp32 and/or bf16" in result.output
    result = runner.invoke(app, [*args[:-3], "--local-weights", "-1"])
    assert result.exit_code != 0 and "--local-weights" in result.output


def test_a_half_precision_bundle_is_half_the_size_and_computes_nearly_the_same(tiny_dataset, tmp_path):
    run("prior", tiny_dataset, tmp_path / "p", epochs=1)
    run("gmp", tiny_dataset, tmp_path / "g", epochs=1)
    full = bundle_checkpoints(
        tmp_path / "p" / "best.safetensors", tmp_path / "g" / "best.safetensors", tmp_path / "f.safetensors"
    )
    half = bundle_checkpoints(
        tmp_path / "p" / "best.safetensors",
        tmp_path / "g" / "best.safetensors",
        tmp_path / "h.safetensors",
        half=True,
    )
    assert half.stat().st_size < 0.6 * full.stat().st_size
    a, b = load_checkpoint(full), load_checkpoint(half)
    assert b.metadata["weights_dtype"] == "float16"
    x, r = torch.randn(1, 128, a.skeleton.num_joints, 15), torch.randn(1, 128, 6)
    torch.testing.assert_close(
        b.prior(x, r, sample=False)[0], a.prior(x, r, sample=False)[0], rtol=0.02, atol=0.02
    )
