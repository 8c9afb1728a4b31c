"""Fixtures of the rig tests: the bundled model's skeleton and mean pose, a synthetic take on it, and a
real take (from the built dataset cache, else the archive; skipped when neither is there)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from nemf_core.motion.axes import to_up_axis
from nemf_core.motion.kinematics import motion_global_positions
from nemf_core.motion.motion import Motion
from nemf_core.motion.skeleton import Skeleton
from nemf_core.rotations import axis_angle_to_matrix, matrix_to_quat, quat_normalize

ROOT = Path(__file__).resolve().parents[2]
DATASET = ROOT / "cache" / "bandai"
REAL_FRAMES = 90


@pytest.fixture(scope="session")
def metadata() -> dict:
    from nemf_core.model.checkpoint import DEFAULT_CHECKPOINT, read_metadata

    return read_metadata(DEFAULT_CHECKPOINT)


@pytest.fixture(scope="session")
def model_skeleton(metadata) -> Skeleton:
    return Skeleton.from_dict(metadata["skeleton"])


@pytest.fixture(scope="session")
def reference(metadata) -> np.ndarray:
    """(21, 3, 3) the training data's mean pelvis-frame rotations, the pose ``bind`` takes twists from."""
    from nemf_core.features.channels import ROTATION
    from nemf_core.rotations import sixd_to_matrix

    mean = torch.as_tensor(np.asarray(metadata["stats"]["local_mean"])[:, ROTATION], dtype=torch.float64)
    return sixd_to_matrix(mean).numpy()


@pytest.fixture(scope="session")
def synthetic_take(model_skeleton, reference) -> Motion:
    """48 frames at 30 fps on the model's skeleton: the data's mean pose upright on its hips, every joint
    swinging smoothly by up to about 20 degrees, walking forward along +Z with a bob."""
    T, J = 48, model_skeleton.num_joints
    g = np.random.default_rng(7)
    t = np.arange(T)[:, None, None] / 30.0
    amp, freq, phase = (
        g.uniform(-0.35, 0.35, (1, J, 3)),
        g.uniform(0.3, 1.2, (1, J, 3)),
        g.uniform(0, 6, (1, J, 3)),
    )
    swing = axis_angle_to_matrix(torch.from_numpy(amp * np.sin(2 * np.pi * freq * t + phase)))
    parents = [max(p, 0) for p in model_skeleton.parents]
    rest = torch.from_numpy(reference[parents].transpose(0, 2, 1) @ reference)
    upright = axis_angle_to_matrix(torch.tensor([0.0, 0.0, np.pi / 2], dtype=torch.float64))
    rest[0] = upright
    local = rest @ swing
    root = np.stack([0.05 * np.sin(t[:, 0, 0]), 0.92 + 0.02 * np.sin(6 * t[:, 0, 0]), 1.2 * t[:, 0, 0]], -1)
    return Motion(model_skeleton, matrix_to_quat(local).numpy(), root, 30.0)


def _cached_take() -> Motion | None:
    if not (DATASET / "manifest.json").is_file():
        return None
    from nemf_core.data.dataset import DatasetFolder

    try:
        return next(m for _, m in DatasetFolder(DATASET).motions("val"))
    except (FileNotFoundError, StopIteration):
        return None


@pytest.fixture(scope="session")
def real_take(request, model_skeleton) -> Motion:
    """A real take on the model's skeleton (metres, 30 fps, its first 90 frames): the dataset cache's
    first validation file, else the first BVH of the archive prepared as the dataset prepares it."""
    motion = _cached_take()
    if motion is None:
        from nemf_core.adapters.bandai import BandaiNamcoAdapter
        from nemf_core.io import bvh

        text = request.getfixturevalue("bandai_bvh_texts")[0]
        motion = BandaiNamcoAdapter().prepare(bvh.loads(text))
    rotations = quat_normalize(torch.from_numpy(motion.rotations[:REAL_FRAMES].astype(np.float64))).numpy()
    return Motion(model_skeleton, rotations, motion.root_positions[:REAL_FRAMES], motion.fps)


def world_positions(motion: Motion) -> np.ndarray:
    """(T, J, 3) world joint positions in metres, Y up, whatever the motion's units and up axis."""
    return motion_global_positions(to_up_axis(motion.to_units("m"), "y"))
