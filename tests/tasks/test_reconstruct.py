import numpy as np
import pytest

from nemf_core.checkpoint import SkeletonMismatchError, load_checkpoint
from nemf_core.kinematics import motion_global_positions
from nemf_core.motion_ops import drop_root
from nemf_core.tasks.common import TaskInputError
from nemf_core.tasks.reconstruct import reconstruct
from tests.data.corpus import walker


@pytest.fixture(scope="module")
def model(tiny_checkpoint):
    return load_checkpoint(tiny_checkpoint)


def test_reconstruction_keeps_the_span_units_and_place_of_the_input(model):
    raw = walker(90, seed=3)  # centimetres, with joint_Root, walking along a random heading
    out = reconstruct(model, raw, iterations=0)
    assert out.num_frames == 90 and out.fps == 30 and out.skeleton.units == "cm"
    assert out.skeleton.names == model.skeleton.names  # joint_Root dropped by the data's adapter
    start = drop_root(raw).root_positions[0]
    np.testing.assert_allclose(out.root_positions[0, [0, 2]], start[[0, 2]], atol=1e-3)


def test_reconstruction_renders_at_a_higher_frame_rate(model):
    out = reconstruct(model, walker(60, seed=4), iterations=0, fps=120)
    assert out.fps == 120 and out.num_frames == 59 * 4 + 1


def test_optimization_brings_the_reconstruction_closer(model):
    raw = walker(128, seed=5)
    target = motion_global_positions(drop_root(raw))
    err = []
    for it in (0, 40):
        out = reconstruct(model, raw, iterations=it)
        P = motion_global_positions(out)
        err.append(np.abs((P - P[:, :1]) - (target - target[:, :1])).mean())
    assert err[1] < err[0]


def test_motions_longer_than_a_clip_and_other_skeletons_are_refused(model):
    with pytest.raises(TaskInputError, match="at most 128"):
        reconstruct(model, walker(200, seed=6), iterations=0)
    other = walker(40, seed=7)
    other = other.replace(skeleton=other.skeleton.replace(names=tuple(n + "_x" for n in other.skeleton.names)))
    with pytest.raises(SkeletonMismatchError):
        reconstruct(model, other, iterations=0)


def test_reconstruct_command_writes_a_bvh(tiny_checkpoint, tmp_path):
    from typer.testing import CliRunner

    from nemf_core.cli import app
    from nemf_core.io import bvh

    src = tmp_path / "walk.bvh"
    bvh.save(walker(64, seed=8), src)
    result = CliRunner().invoke(app, ["reconstruct", str(src), str(tmp_path / "out.bvh"), "--iterations", "3", "--checkpoint", str(tiny_checkpoint)])
    assert result.exit_code == 0, result.output
    assert bvh.load(tmp_path / "out.bvh").num_frames == 64
