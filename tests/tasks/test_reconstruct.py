import numpy as np
import pytest

from nemf_core.errors import RigMapError
from nemf_core.model.checkpoint import load_checkpoint
from nemf_core.motion.kinematics import motion_global_positions
from nemf_core.motion.ops import drop_root, resampled_frames
from nemf_core.optimization import TTOConfig
from nemf_core.tasks.reconstruct import blend_windows, reconstruct, window_starts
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


def test_reconstruction_at_a_new_rate_counts_frames_as_resampling_does(model):
    """127 frame steps at 30 fps are 198.97 at 47 fps: 199 frames within the span (rounding gave 200)."""
    out = reconstruct(model, walker(128, seed=4), iterations=0, fps=47)
    assert out.num_frames == resampled_frames(128, 30.0, 47.0) == 199


def test_the_configs_iteration_count_is_the_one_that_runs(model):
    calls = []
    reconstruct(
        model, walker(40, seed=4), config=TTOConfig(iterations=3), callback=lambda *a: calls.append(a)
    )
    assert len(calls) == 3


def test_optimization_brings_the_reconstruction_closer(model):
    raw = walker(128, seed=5)
    target = motion_global_positions(drop_root(raw))
    err = []
    for it in (0, 40):
        out = reconstruct(model, raw, iterations=it)
        P = motion_global_positions(out)
        err.append(np.abs((P - P[:, :1]) - (target - target[:, :1])).mean())
    assert err[1] < err[0]


def test_skeletons_no_rig_preset_maps_are_refused_with_the_map_format(model):
    other = walker(40, seed=7)
    other = other.replace(
        skeleton=other.skeleton.replace(names=tuple(n + "_x" for n in other.skeleton.names))
    )
    with pytest.raises(RigMapError, match="Hips") as err:
        reconstruct(model, other, iterations=0)
    assert '{"Hips": ' in str(err.value)


def test_window_starts_cover_the_motion_and_end_at_its_last_frame():
    assert window_starts(300, 128, 64) == [0, 64, 128, 172]
    assert window_starts(129, 128, 64) == [0, 1]


def test_blending_crosses_over_smoothly_and_keeps_each_piece_outside_the_overlap(model):
    base = drop_root(walker(10, seed=1)).to_units("m")
    a = base.replace(root_positions=np.zeros((10, 3)))
    b = base.replace(root_positions=np.ones((10, 3)))
    out = blend_windows([a, b], [0, 6], 16)
    x = out.root_positions[:, 0]
    assert out.num_frames == 16 and np.all(x[:6] == 0) and np.all(x[10:] == 1)
    assert np.all(np.diff(x[5:11]) > 0) and 0 < x[6] < 0.5 < x[9] < 1


@pytest.mark.parametrize("fps", [None, 60])
def test_motions_longer_than_a_clip_are_reconstructed_in_blended_windows(model, fps):
    raw = walker(300, seed=6)
    out = reconstruct(model, raw, iterations=0, fps=fps)
    r = (fps or 30) // 30
    assert out.num_frames == 299 * r + 1 and out.skeleton.units == "cm"
    # before the second window starts (frame 64), the result is the first window's reconstruction alone
    first = reconstruct(model, raw.frames(0, 128), iterations=0, fps=fps)
    np.testing.assert_allclose(out.root_positions[: 64 * r], first.root_positions[: 64 * r], atol=1e-4)
    np.testing.assert_allclose(np.abs(out.rotations[: 64 * r]), np.abs(first.rotations[: 64 * r]), atol=1e-4)


def test_a_long_real_motion_has_no_seam_where_windows_meet(bandai_bvh_texts):
    from nemf_core.io import bvh
    from nemf_core.motion.ops import resample

    model = load_checkpoint(None)  # the bundled model
    slow = bvh.loads(
        bandai_bvh_texts[0]
    )  # 128 frames at 30 fps, played at 15 fps: 255 frames at the model's rate
    slow = slow.replace(fps=slow.fps / 2)
    out = reconstruct(model, slow, iterations=0, fps=30.0)  # rendered at the model's rate
    truth = motion_global_positions(resample(drop_root(slow), 30.0).to_units(out.skeleton.units))
    P = motion_global_positions(out)
    assert P.shape == truth.shape
    pose_error = np.linalg.norm((P - P[:, :1]) - (truth - truth[:, :1]), axis=-1)
    assert pose_error.mean() < 10.0  # cm, root-relative, encoder alone, of a motion slowed out of the data
    step = np.linalg.norm(np.diff(P, axis=0), axis=-1).max(axis=-1)  # fastest joint's step per frame, cm
    true_step = np.linalg.norm(np.diff(truth, axis=0), axis=-1).max(axis=-1)
    # windows [0, 128), [64, 192), [127, 255) meet in frames 64-191: no step there much above the truth's
    assert step[64:191].max() < 1.5 * true_step[64:191].max() + 0.5
    assert step.max() < 2.0 * true_step.max() + 0.5  # and the encoder alone never jumps anywhere


def test_reconstruct_command_writes_a_bvh(tiny_checkpoint, tmp_path):
    from typer.testing import CliRunner

    from nemf_apps.cli import app
    from nemf_core.io import bvh

    src = tmp_path / "walk.bvh"
    bvh.save(walker(64, seed=8), src)
    result = CliRunner().invoke(
        app,
        [
            "reconstruct",
            str(src),
            str(tmp_path / "out.bvh"),
            "--iterations",
            "3",
            "--checkpoint",
            str(tiny_checkpoint),
        ],
    )
    assert result.exit_code == 0, result.output
    assert bvh.load(tmp_path / "out.bvh").num_frames == 64
