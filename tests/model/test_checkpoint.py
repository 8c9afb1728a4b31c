import json

import numpy as np
import pytest
import torch
from safetensors.torch import save_file
from typer.testing import CliRunner

from nemf_apps.cli import app
from nemf_core.errors import CheckpointError, SkeletonMismatchError
from nemf_core.model.checkpoint import (
    build_networks,
    load_checkpoint,
    read_metadata,
    save_checkpoint,
    stats_to_json,
)
from nemf_core.model.config import TINY
from nemf_core.motion.profile import SkeletonProfile
from nemf_core.motion.skeleton import Skeleton

SK = Skeleton(
    ("hips", "spine", "foot"), (-1, 0, 0), np.array([[0, 1, 0], [0, 0.2, 0], [0.1, -0.9, 0]]), units="m"
)
PROFILE = SkeletonProfile(("foot",), (0.08,), (0.0,))
STATS = {
    "local_mean": np.zeros((3, 15)),
    "local_std": np.ones((3, 15)),
    "root_orientation_mean": np.zeros(6),
    "root_orientation_std": np.ones(6),
    "root_velocity_mean": np.zeros(3),
    "root_velocity_std": np.ones(3),
    "root_height_mean": np.ones(1),
    "root_height_std": np.ones(1),
}


def meta():
    return {
        "config": TINY.to_dict(),
        "skeleton": SK.to_dict(),
        "profile": PROFILE.to_dict(),
        "stats": stats_to_json(STATS),
        "fps": 30.0,
        "clip_length": 128,
        "license": "CC-BY-NC-4.0",
        "metrics": {},
        "commit": "abc",
    }


@pytest.fixture()
def saved(tmp_path):
    torch.manual_seed(0)
    _, prior, gmp = build_networks(TINY, SK, PROFILE, STATS)
    path = save_checkpoint(tmp_path / "c.safetensors", meta(), prior=prior, gmp=gmp)
    return path, prior, gmp


def test_a_loaded_checkpoint_computes_what_was_saved(saved):
    path, prior, gmp = saved
    model = load_checkpoint(path)
    x, r = torch.randn(1, 128, 3, 15), torch.randn(1, 128, 6)
    prior.eval(), gmp.eval()
    torch.testing.assert_close(model.prior(x, r, sample=False)[0], prior(x, r, sample=False)[0])
    torch.testing.assert_close(model.gmp(x)["velocity"], gmp(x)["velocity"])
    assert not any(p.requires_grad for p in model.prior.parameters())


def test_metadata_describes_the_model_without_loading_weights(saved):
    m = read_metadata(saved[0])
    assert m["format"] == "nemf-checkpoint" and m["parts"] == ["prior", "gmp"]
    assert m["skeleton"]["joints"] == ["hips", "spine", "foot"] and m["license"] == "CC-BY-NC-4.0"


def test_non_checkpoints_are_refused_clearly(tmp_path):
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"not a safetensors file at all")
    with pytest.raises(CheckpointError, match="not a safetensors"):
        read_metadata(junk)
    plain = tmp_path / "plain.safetensors"
    save_file({"w": torch.zeros(2)}, str(plain))
    with pytest.raises(CheckpointError, match="without NeMF metadata"):
        read_metadata(plain)
    with pytest.raises(CheckpointError, match="no such"):
        read_metadata(tmp_path / "missing.safetensors")


def test_a_missing_part_is_an_error(tmp_path):
    _, prior, _ = build_networks(TINY, SK, PROFILE, STATS)
    path = save_checkpoint(tmp_path / "p.safetensors", meta(), prior=prior)
    with pytest.raises(CheckpointError, match="gmp"):
        load_checkpoint(path)


def test_motions_of_another_skeleton_are_refused(saved):
    model = load_checkpoint(saved[0])
    model.check_skeleton(SK)
    other = Skeleton(("hips", "spine", "hand"), (-1, 0, 1), np.zeros((3, 3)), units="m")
    with pytest.raises(SkeletonMismatchError, match="missing \\['foot'\\], unknown \\['hand'\\]"):
        model.check_skeleton(other)
    reparented = Skeleton(("hips", "spine", "foot"), (-1, 0, 1), np.zeros((3, 3)), units="m")
    with pytest.raises(SkeletonMismatchError, match="foot"):
        model.check_skeleton(reparented)


def test_info_command_prints_the_metadata(saved):
    result = CliRunner().invoke(app, ["info", "--checkpoint", str(saved[0])])
    assert result.exit_code == 0, result.output
    doc = json.loads(result.output)
    assert doc["config"]["decoder_width"] == TINY.decoder_width and "stats" not in doc
    from nemf_core.cpu import cpu_features

    assert doc["cpu"] == cpu_features().as_dict()  # this machine's CPU kind beside the checkpoint's


def test_bundling_tolerates_last_bit_differences_between_two_builds_but_not_real_ones():
    from nemf_core.model.checkpoint import _same

    a = {"standing_heights": [0.07490863855240831, 0.0], "contact_joints": ["Foot_L", "Toes_L"]}
    b = {"standing_heights": [0.07490863855240826, 0.0], "contact_joints": ["Foot_L", "Toes_L"]}
    assert _same(a, b)
    assert not _same(a, {**b, "standing_heights": [0.0749, 0.0]})
    assert not _same(a, {**b, "contact_joints": ["Foot_R", "Toes_L"]})
    assert not _same({"x": True}, {"x": 1})
