"""The keyframe reader at the boundary: joint names and counts refused in linear time, with short
messages that name the field."""

import time

import numpy as np
import pytest

from nemf_core.errors import MotionFormatError
from nemf_core.io import keyframes
from nemf_core.motion.skeleton import MAX_JOINTS, Skeleton

SKELETON = Skeleton(names=("pelvis", "spine", "head"), parents=(-1, 0, 1), offsets=np.eye(3))


def doc(**changes) -> dict:
    """Two keyframes on SKELETON: a full pose at frame 0, a root position at frame 9."""
    base = {
        "fps": 30,
        "length": 10,
        "joints": ["pelvis", "spine", "head"],
        "keyframes": [
            {"frame": 0, "root_position": [0, 1, 0], "rotations": [[1, 0, 0, 0]] * 3},
            {"frame": 9, "root_position": [1, 1, 0]},
        ],
    }
    return base | changes


def error_of(document: dict) -> MotionFormatError:
    with pytest.raises(MotionFormatError) as info:
        keyframes.from_dict(document, SKELETON)
    return info.value


def test_the_base_document_reads():
    kf = keyframes.from_dict(doc(), SKELETON)
    assert kf.rotation_mask.sum() == 3 and kf.root_mask.all()


def test_a_joints_list_over_the_limit_is_refused_quickly_with_a_short_message():
    """50,000 names twice: refused on the count, not with a megabyte-long list of unknown joints."""
    start = time.perf_counter()
    err = error_of(doc(joints=[f"j{i:05d}" for i in range(50_000)] * 2))
    assert time.perf_counter() - start < 1.0
    assert err.field == "joints" and f"more than the limit of {MAX_JOINTS}" in err.reason
    assert len(str(err)) < 200


@pytest.mark.parametrize("name", ["sp\ud83d", "sp\nine", "sp\x7f"])
def test_joint_names_that_would_break_a_file_are_refused_naming_the_index(name):
    err = error_of(doc(joints=["pelvis", name, "head"]))
    assert err.field == "joints[1]"


def test_many_unknown_joints_in_a_partial_keyframe_are_listed_briefly():
    rotations = {f"tail{i}": [1, 0, 0, 0] for i in range(5000)}
    err = error_of(doc(keyframes=[{"frame": 0, "rotations": rotations}]))
    assert err.field == "keyframes[0].rotations" and "and 4990 more" in err.reason
    assert len(str(err)) < 300


def test_a_keyframe_document_of_a_motion_reads_back_on_its_own_rig():
    from nemf_core.io import json_motion
    from nemf_core.io.keyframes import document_of, from_dict
    from tests.data.corpus import walker

    motion = json_motion.from_dict(json_motion.to_dict(walker(12, seed=2)))  # 7 decimals, as written
    doc = document_of(motion, [0, 5, 11])
    kf = from_dict(doc)  # no skeleton given: the document's own block
    assert kf.skeleton.names == motion.skeleton.names and kf.length == 12 and kf.fps == motion.fps
    assert kf.frames.tolist() == [0, 5, 11] and kf.rotation_mask.all() and kf.root_mask.all()
    np.testing.assert_allclose(kf.rotations, motion.rotations[[0, 5, 11]], atol=1e-6)
    np.testing.assert_allclose(kf.root_positions, motion.root_positions[[0, 5, 11]], atol=1e-6)
