import json
import math

import pytest
import torch
from typer.testing import CliRunner

from nemf_apps.bench.sample import benchmark_sampling, root_speed, sample_clips, world_positions
from nemf_apps.cli import app
from nemf_apps.cli.bench_sample import format_table
from nemf_apps.fid.checkpoint import load_feature_ae
from nemf_core.data.dataset import DatasetFolder
from nemf_core.model.checkpoint import load_checkpoint
from nemf_core.model.decoding import decode_tensors
from nemf_core.tasks.sample import sample_latents


@pytest.fixture(scope="module")
def result(tiny_checkpoint, tiny_feature_ae, tiny_dataset):
    model, fae = load_checkpoint(tiny_checkpoint), load_feature_ae(tiny_feature_ae[0])
    return benchmark_sampling(model, fae, DatasetFolder(tiny_dataset), count=8, seeds=2, reference="train")


def test_samples_come_with_features_and_world_positions(tiny_checkpoint):
    model = load_checkpoint(tiny_checkpoint)
    feats, positions = sample_clips(model, 3, seed=0)
    J = model.skeleton.num_joints
    assert feats["local"].shape == (3, model.clip_length, J, 15) and positions.shape == (
        3,
        model.clip_length,
        J,
        3,
    )


def test_root_speed_is_the_horizontal_speed_of_the_root_path():
    t = torch.arange(11, dtype=torch.float64) / 10  # 11 frames at 10 fps
    zero = torch.zeros_like(t)
    along_x = torch.stack([t, zero, zero], -1)  # 1 m/s along x
    vertical = torch.stack([zero, 2 * t, zero], -1)  # 2 m/s along y
    diagonal = torch.stack([zero, zero, 3 * t], -1) + torch.stack([4 * t, zero, zero], -1)  # 3 and 4 m/s
    paths = torch.stack([along_x, vertical, diagonal])
    assert torch.allclose(root_speed(paths, 10.0, "y"), torch.tensor([1.0, 0.0, 5.0], dtype=torch.float64))
    # with z up the vertical axis is z: the y path now moves horizontally, the z part of the diagonal not
    assert torch.allclose(root_speed(paths, 10.0, "z"), torch.tensor([1.0, 2.0, 4.0], dtype=torch.float64))


def test_joint_0_of_the_world_positions_is_the_root_path(tiny_checkpoint):
    model = load_checkpoint(tiny_checkpoint)
    with torch.no_grad():
        local_R, root = decode_tensors(model, *sample_latents(model, 2, 0))
    assert torch.allclose(world_positions(model, local_R, root)[:, :, 0], root, atol=1e-6)


def test_the_benchmark_reports_fid_diversity_and_skating_over_seeds(result):
    assert result["count"] == 8 and result["seeds"] == 2 and result["references"] == ["train"]
    fid = result["fid"]
    assert set(fid) >= {"samples_vs_train", "train_vs_train"}
    for stat in (*fid.values(), *result["diversity"].values(), *result["foot_skating_cm"].values()):
        assert stat["mean"] >= 0 and stat["std"] >= 0
    assert fid["train_vs_train"]["mean"] > 0  # two disjoint halves of a split differ at this size
    assert result["halves"]["train"] == 8


def test_the_benchmark_reports_root_speed_against_the_reference(result):
    speeds = result["root_speed"]
    assert set(speeds) == {"samples", "train"}
    for stat in speeds.values():
        assert math.isfinite(stat["mean"]) and math.isfinite(stat["std"]) and stat["std"] >= 0
    assert speeds["samples"]["mean"] >= 0
    assert speeds["train"]["mean"] > 0  # the reference clips move
    ratio = result["root_speed_ratio"]
    assert math.isfinite(ratio) and ratio == pytest.approx(
        speeds["samples"]["mean"] / speeds["train"]["mean"]
    )


def test_the_table_has_a_row_per_set_and_the_floor(result):
    text = "\n".join(format_table(result))
    assert "| prior samples (8) |" in text and "(floor, 8 / 8)" in text and "| train clips |" in text
    assert "| motions | diversity | foot skating (cm/frame) | root speed (m/s) |" in text
    line = f"samples move at {result['root_speed_ratio']:.2f}x of the train clips' mean root speed"
    assert line in text


def test_a_reference_split_smaller_than_the_count_is_refused(tiny_checkpoint, tiny_feature_ae, tiny_dataset):
    model, fae = load_checkpoint(tiny_checkpoint), load_feature_ae(tiny_feature_ae[0])
    with pytest.raises(ValueError, match="at least 100 clips"):
        benchmark_sampling(model, fae, DatasetFolder(tiny_dataset), count=100, seeds=1, reference="train")


def test_the_command_prints_json(tiny_checkpoint, tiny_feature_ae, tiny_dataset):
    args = [
        "bench",
        "sample",
        "--data",
        str(tiny_dataset),
        "--checkpoint",
        str(tiny_checkpoint),
        "--feature-ae",
        str(tiny_feature_ae[0]),
        "--count",
        "6",
        "--seeds",
        "1",
        "--reference",
        "train",
        "--json",
    ]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    from nemf_core import cpu

    assert r.stderr.splitlines()[0] == f"cpu: {cpu.cpu_features().describe()}"  # stdout stays JSON
    res = json.loads(r.stdout)
    assert res["fid"]["samples_vs_train"]["mean"] >= 0
    assert set(res["root_speed"]) == {"samples", "train"} and res["root_speed_ratio"] > 0
