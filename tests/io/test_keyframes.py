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


# --- issue 27: integers beyond int64, unknown fields --------------------------------------------------


@pytest.mark.parametrize(
    "length, frame, field",
    [
        (2**64, 2**63, "length"),
        (10**400 + 1, 10**400, "length"),
        (2**63, 0, "length"),
        (10, 2**63, "keyframes[1].frame"),
        (10, 10**400, "keyframes[1].frame"),
    ],
    ids=["2^64", "10^400+1", "2^63", "frame-2^63", "frame-10^400"],
)
def test_a_length_or_frame_beyond_int64_is_refused_naming_it_briefly(length, frame, field):
    document = doc(length=length)
    document["keyframes"][1]["frame"] = frame
    err = error_of(document)
    assert err.field == field and len(str(err)) < 200, err


def test_the_longest_int64_length_reads_with_its_last_frame():
    document = doc(length=2**63 - 1)
    document["keyframes"][1]["frame"] = 2**63 - 2
    assert keyframes.from_dict(document, SKELETON).frames.tolist() == [0, 2**63 - 2]


def test_every_frame_is_checked_before_any_keyframe_is_converted():
    """A bad quaternion in keyframe 0 and a frame beyond int64 in keyframe 1: the frame is named."""
    document = doc()
    document["keyframes"][0]["rotations"][0] = [0, 0, 0, 0]
    document["keyframes"][1]["frame"] = 2**64
    assert error_of(document).field == "keyframes[1].frame"


@pytest.mark.parametrize("fps", [2**64, 10**400, -(10**400)], ids=["2^64", "10^400", "-10^400"])
def test_a_frame_rate_of_any_integer_size_is_refused_naming_it(fps):
    err = error_of(doc(fps=fps))
    assert err.field == "fps" and len(str(err)) < 200


def test_an_integer_too_long_for_python_to_read_is_a_format_error():
    text = '{"fps": 30, "length": ' + "1" * 5000 + ', "keyframes": []}'
    with pytest.raises(MotionFormatError, match="more than 4300 digits"):
        keyframes.loads(text, SKELETON)


@pytest.mark.parametrize(
    "extra, words",
    [
        ({"up_axis": "w"}, "up_axis belongs in the skeleton block"),
        ({"colour": "red"}, "'keyframes'"),
        ({"root_positions": [[0, 0, 0]]}, "as root_position"),
    ],
    ids=["up_axis", "colour", "root_positions"],
)
def test_an_unknown_top_level_field_is_refused_naming_it_and_the_known_ones(extra, words):
    err = error_of(doc(**extra))
    name = next(iter(extra))
    assert err.field == name and f"unknown field [{name!r}]" in err.reason and words in err.reason
    assert all(repr(k) in err.reason for k in keyframes.KEYFRAME_FIELDS)


def test_several_unknown_fields_are_all_listed_and_a_long_one_cut():
    err = error_of(doc(colour="red", **{"x" * 10_000: 1}))
    assert err.field == "colour" and "unknown fields ['colour', 'xxx" in err.reason and len(str(err)) < 400


@pytest.mark.parametrize(
    "name", ["keyframes_walk.json", "keyframes_partial.json", "keyframes_cmu_120fps.json"]
)
def test_every_example_keyframe_document_has_only_known_fields(name):
    import json
    from pathlib import Path

    from nemf_core.io.json_motion import check_fields

    example = json.loads((Path(__file__).resolve().parents[2] / "examples" / name).read_text())
    check_fields(example, keyframes.KEYFRAME_FIELDS, "a keyframe document")
