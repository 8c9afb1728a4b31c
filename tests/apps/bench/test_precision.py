"""``nemf_apps.bench.precision``: bfloat16 against float32 end results, and the chaos floor beside them."""

import math

import pytest
import torch

from nemf_apps.bench.precision import agreement_lines, merged, recon_agreement, root_agreement
from nemf_core.data.dataset import DatasetFolder
from nemf_core.model.checkpoint import load_checkpoint
from nemf_core.rotations import axis_angle_to_matrix


def test_root_agreement_measures_the_root_angle_and_distance_over_the_frames_asked():
    B, T, J = 2, 5, 3
    R = torch.eye(3).expand(B, T, J, 3, 3).clone()
    root = torch.zeros(B, T, 3)
    turned, moved = R.clone(), root.clone()
    turned[1, :, 0] = axis_angle_to_matrix(torch.tensor([0.0, math.pi / 2, 0.0]))  # clip 1: 90 degrees
    turned[:, :, 1] = axis_angle_to_matrix(torch.tensor([1.0, 0.0, 0.0]))  # not the root: ignored
    moved[0, 2:] += torch.tensor([0.0, 0.0, 0.02])  # clip 0: 2 cm on frames 2..4
    same = root_agreement((R, root), (R, root))
    assert same["orientation_deg"] == 0 and same["position_cm"] == 0 and same["clips"] == 2
    got = root_agreement((R, root), (turned, moved))
    assert got["orientation_deg"] == pytest.approx(45.0) and got["orientation_deg_max"] == pytest.approx(90.0)
    assert got["position_cm"] == pytest.approx(2 * 3 / 10) and got["position_cm_max"] == pytest.approx(1.2)
    late = root_agreement((R, root), (turned, moved), frames=torch.arange(T) >= 2)
    assert late["position_cm"] == pytest.approx(1.0) and late["position_cm_max"] == pytest.approx(2.0)
    quats = torch.tensor([1.0, 0.0, 0.0, 0.0]).expand(B, T, J, 4)
    assert root_agreement((quats, root), (R, root))["orientation_deg"] == pytest.approx(0.0, abs=1e-6)


def test_batches_merge_by_clip_count():
    a = {
        "orientation_deg": 1.0,
        "orientation_deg_max": 2.0,
        "position_cm": 3.0,
        "position_cm_max": 4.0,
        "clips": 1,
    }
    b = {
        "orientation_deg": 4.0,
        "orientation_deg_max": 5.0,
        "position_cm": 0.0,
        "position_cm_max": 1.0,
        "clips": 3,
    }
    m = merged([a, b])
    assert m == {
        "clips": 4, "orientation_deg": 3.25, "orientation_deg_max": 5.0, "position_cm": 0.75, "position_cm_max": 4.0
    }  # fmt: skip
    assert agreement_lines([("x", m)])[-1] == "| x | 4 | 3.250 | 5.000 | 0.750 | 4.000 |"


def test_reconstructions_in_bf16_and_from_perturbed_starts_are_compared_with_fp32(
    tiny_checkpoint, tiny_dataset
):
    model = load_checkpoint(tiny_checkpoint)
    got = recon_agreement(model, DatasetFolder(tiny_dataset), "train", iterations=3, limit=4)
    assert set(got) == {"bf16", "fp32 perturbed"}
    for r in got.values():
        assert r["clips"] == 4 and 0 < r["orientation_deg"] < 5 and 0 < r["position_cm"] < 50


def test_in_betweenings_in_bf16_and_on_perturbed_inputs_are_compared_with_fp32(tiny_checkpoint, tiny_dataset):
    from dataclasses import replace

    from nemf_apps.bench.inbetween import lafan_windows
    from nemf_apps.bench.precision import inbetween_agreement
    from nemf_core.tasks.inbetween import default_config

    model = load_checkpoint(tiny_checkpoint)
    windows = lafan_windows(model, (m for _, m in DatasetFolder(tiny_dataset).motions("train"))).subset(3)
    config = replace(default_config(model), iterations=3)
    rows = inbetween_agreement(model, windows, transitions=(5,), config=config)
    assert [(what, n) for what, n, _ in rows] == [("bf16", 5), ("fp32 perturbed", 5)]
    for _, _, r in rows:
        assert r["clips"] == 3 and 0 < r["orientation_deg"] < 5 and 0 < r["position_cm"] < 50
