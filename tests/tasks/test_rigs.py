"""Model tasks on user rigs built from a real take: every key an in-betweening is given comes back exactly on
the rig, reconstruction returns the rig's joints at its rate, and the model's own skeleton binds as the
identity."""

import numpy as np
import pytest

from nemf_core.io.keyframes import Keyframes
from nemf_core.model.checkpoint import load_checkpoint
from nemf_core.motion.ops import resample
from nemf_core.rig.stock import stock_skeleton
from nemf_core.tasks.inbetween import inbetween
from nemf_core.tasks.reconstruct import reconstruct
from nemf_core.tasks.rigs import binding
from tests.rig.conftest import metadata, model_skeleton, real_take  # noqa: F401 (fixtures)

RIGS = {  # name: (preset, stock_skeleton options, frame rate)
    "mixamo": ("mixamo", {}, 30.0),
    "unreal": ("unreal", {}, 30.0),
    "cmu-120fps": ("cmu", {}, 120.0),
    "lafan1-a-pose": ("lafan1", {"pose": "A"}, 30.0),
    "smpl-inches-z-up": ("smpl", {"units": "in", "up_axis": "z"}, 60.0),
    "mixamo-xyz": ("mixamo", {"euler_order": "XYZ"}, 24.0),
    # the model's own joint names on another rest pose, in inches and Z up: still a rig to bind
    "model-names-inches-z-up": ("model", {"units": "in", "up_axis": "z"}, 30.0),
}


@pytest.fixture(scope="module")
def model():
    return load_checkpoint(None)


def _on_rig(model, take, name):
    preset, options, fps = RIGS[name]
    rig = stock_skeleton(model.skeleton, preset, **options)
    return binding(model, rig).from_model(resample(take.frames(0, 45), fps))


def _keys(motion, frames, partial_frames=()) -> Keyframes:
    """Keyframes of ``motion`` at ``frames``: every joint and the root, but only the first half of the
    joints' rotations (no root) at ``partial_frames``."""
    J = motion.skeleton.num_joints
    rotation_mask = np.ones((len(frames), J), dtype=bool)
    root_mask = np.ones(len(frames), dtype=bool)
    for i, f in enumerate(frames):
        if f in partial_frames:
            rotation_mask[i, J // 2 :] = False
            root_mask[i] = False
    f = np.asarray(frames)
    return Keyframes(
        motion.skeleton,
        motion.fps,
        motion.num_frames,
        f,
        np.where(rotation_mask[..., None], motion.rotations[f], [1.0, 0.0, 0.0, 0.0]),
        rotation_mask,
        np.where(root_mask[:, None], motion.root_positions[f], 0.0),
        root_mask,
        motion.skeleton.units,
    )


@pytest.mark.real_data
@pytest.mark.parametrize("name", list(RIGS))
def test_inbetweening_on_a_rig_keeps_every_given_value_exactly(model, real_take, name):  # noqa: F811
    motion = _on_rig(model, real_take, name)
    T, r = motion.num_frames, motion.fps / 30.0
    context = list(range(int(10 * r)))
    middle = int(25 * r)
    kf = _keys(motion, [*context, middle, T - 1], partial_frames=(middle,))
    out = inbetween(model, kf, iterations=2)
    assert out.skeleton.names == motion.skeleton.names and out.fps == motion.fps and out.num_frames == T
    assert out.skeleton.units == motion.skeleton.units and out.skeleton.up_axis == motion.skeleton.up_axis
    for i, f in enumerate(kf.frames):
        given = kf.rotation_mask[i]
        np.testing.assert_array_equal(out.rotations[f, given], kf.rotations[i, given])
        if kf.root_mask[i]:
            np.testing.assert_array_equal(out.root_positions[f], kf.root_positions[i])
    # the in-between is the model's motion, not a copy of the keys: it moves between them, at the
    # pace of the take (a rig read as the model's own, in the wrong units or axes, jumps)
    gap = slice(context[-1] + 1, middle)
    assert np.abs(np.diff(out.root_positions[gap], axis=0)).sum() > 0
    steps = np.linalg.norm(np.diff(out.root_positions[context[-1] :], axis=0), axis=1)
    assert steps.max() <= 1.25 * np.linalg.norm(np.diff(motion.root_positions, axis=0), axis=1).max()


@pytest.mark.real_data
@pytest.mark.parametrize("name", ["cmu-120fps", "smpl-inches-z-up"])
def test_reconstruction_returns_the_rig_at_its_rate(model, real_take, name):  # noqa: F811
    motion = _on_rig(model, real_take, name)
    out = reconstruct(model, motion, iterations=0)
    assert out.skeleton.names == motion.skeleton.names and out.fps == motion.fps
    assert out.skeleton.units == motion.skeleton.units and abs(out.num_frames - motion.num_frames) <= 4


def test_the_models_own_skeleton_binds_as_the_identity(model):
    assert binding(model, model.skeleton).identity
