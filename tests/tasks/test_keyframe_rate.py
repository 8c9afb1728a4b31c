import numpy as np
import pytest

from nemf_core.io import keyframes as kfio
from nemf_core.model.checkpoint import load_checkpoint
from nemf_core.motion.ops import drop_root, resample
from nemf_core.tasks.inbetween import inbetween
from nemf_core.tasks.keyframe_rate import keyframes_at_rate, model_length
from tests.data.corpus import walker
from tests.tasks.test_inbetween import keyframe_doc


@pytest.fixture(scope="module")
def model(tiny_checkpoint):
    return load_checkpoint(tiny_checkpoint)


@pytest.fixture(scope="module")
def truth_120(model):
    """A walk on the model's skeleton at 120 fps, 4 x 40 + 1 frames (the span of 41 at 30 fps)."""
    return resample(drop_root(walker(41, seed=5)).to_units("m"), 120.0)


def test_the_model_length_covers_the_last_frame():
    assert model_length(161, 120, 30) == 41  # 160 / 4 frames later, exactly on the grid
    assert model_length(162, 120, 30) == 42  # 161 / 4 = 40.25: one more frame to cover it
    assert model_length(50, 30, 30) == 50
    assert model_length(1, 120, 30) == 1


def test_keys_on_the_grid_are_kept_and_between_consecutive_keys_are_interpolated(model, truth_120):
    doc = keyframe_doc(truth_120, [*range(0, 40), 160])  # 40 context frames at 120 fps, a target
    doc["fps"] = 120
    kf = kfio.from_dict(doc, model.skeleton)
    at30 = keyframes_at_rate(kf, 30.0)
    assert at30.fps == 30 and at30.length == 41
    # frames 0..9 are 0, 4, ..., 36 exactly; 39 is nearest to frame 10 (39 / 4 = 9.75); 160 is frame 40
    assert at30.frames.tolist() == [*range(0, 11), 40]
    for k in range(10):
        np.testing.assert_array_equal(at30.rotations[k], truth_120.rotations[4 * k])
    np.testing.assert_array_equal(at30.rotations[10], truth_120.rotations[39])
    np.testing.assert_array_equal(at30.root_positions[-1], truth_120.root_positions[160])


def test_a_key_off_the_grid_moves_to_its_nearest_frame_and_runs_give_interpolations(model, truth_120):
    doc = keyframe_doc(truth_120, [0, 1, 2, 3, 4, 5, 6, 7, 9, 103])
    doc["fps"] = 120
    at30 = keyframes_at_rate(kfio.from_dict(doc, model.skeleton), 30.0)
    # 30 fps frame 1 is 120 fps frame 4 (given); frame 2 is 8, not given, and 7 and 9 are not consecutive:
    # both are nearest to frame 2 (1.75, 2.25) and 1 frame from 8, and the earlier wins; 103 / 4 = 25.75
    # lands on 26
    assert at30.frames.tolist() == [0, 1, 2, 26]
    np.testing.assert_array_equal(at30.rotations[2], truth_120.rotations[7])
    np.testing.assert_array_equal(at30.rotations[3], truth_120.rotations[103])


def test_keyframes_at_120_fps_come_back_at_120_fps_with_every_key_exact(model, truth_120):
    frames = [*range(0, 40), 100, 160]
    doc = keyframe_doc(truth_120, frames)
    doc["fps"] = 120
    kf = kfio.from_dict(doc, model.skeleton)
    out = inbetween(model, kf, iterations=4)
    assert out.fps == 120 and out.num_frames == 161
    for f in frames:
        np.testing.assert_allclose(out.rotations[f], truth_120.rotations[f], atol=1e-12)
        np.testing.assert_allclose(out.root_positions[f], truth_120.root_positions[f], atol=1e-12)
    # rendered from the field at 120 fps: smooth, no step far above the motion's own
    step = np.linalg.norm(np.diff(out.root_positions, axis=0), axis=-1)
    assert step.max() < 4 * np.median(step) + 1e-3


def test_keyframes_at_24_fps_longer_than_a_clip_come_back_at_24_fps(model):
    L = model.clip_length
    n = int(2.2 * L * 24 / 30)
    truth = resample(drop_root(walker(int(2.2 * L) + 2, seed=8)).to_units("m"), 24.0)
    frames = [*range(0, n, 9), n - 1]
    doc = keyframe_doc(truth.frames(0, n), frames)
    doc["fps"] = 24
    out = inbetween(model, kfio.from_dict(doc, model.skeleton), iterations=3)
    assert out.fps == 24 and out.num_frames == n
    for f in frames:
        np.testing.assert_allclose(out.rotations[f], truth.rotations[f], atol=1e-12)
        np.testing.assert_allclose(out.root_positions[f], truth.root_positions[f], atol=1e-12)


def test_a_batch_at_two_rates_is_refused(model, truth_120):
    from nemf_core.errors import TaskInputError
    from nemf_core.tasks.inbetween import inbetween_batch

    doc = keyframe_doc(truth_120, [0, 160])
    a = kfio.from_dict({**doc, "fps": 120}, model.skeleton)
    b = kfio.from_dict({**doc, "fps": 60}, model.skeleton)
    with pytest.raises(TaskInputError, match="one frame rate"):
        inbetween_batch(model, [a, b], iterations=1)


def test_the_foot_lock_at_another_rate_keeps_every_key(model, truth_120):
    frames = [0, 80, 160]
    doc = keyframe_doc(truth_120, frames)
    doc["fps"] = 120
    out = inbetween(model, kfio.from_dict(doc, model.skeleton), iterations=2, foot_lock=True)
    assert out.num_frames == 161
    for f in frames:
        np.testing.assert_allclose(out.rotations[f], truth_120.rotations[f], atol=1e-12)
