"""Lengths that cannot be right for the declared units are refused where motions enter a model task,
with the value, where, the limit and a hint about ``units``; real motions pass."""

import json
import re
from pathlib import Path

import numpy as np
import pytest

from nemf_core.errors import UnitsError
from nemf_core.io import keyframes as kfio
from nemf_core.io import load_motion
from nemf_core.model.checkpoint import load_checkpoint
from nemf_core.tasks.blend import compose, interpolate
from nemf_core.tasks.lengths import check_keyframe_lengths, check_motion_lengths
from nemf_core.tasks.reconstruct import reconstruct

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
HINT = 'are the lengths in "cm" rather than "m"? (set "units")'


@pytest.fixture(scope="module")
def model():
    return load_checkpoint()  # the bundled model


@pytest.fixture(scope="module")
def motion_a():
    """The bundled model's example motion: 128 frames at 30 fps, metres, with its skeleton block."""
    return load_motion(EXAMPLES / "motion_a.json", skeleton=None)


def scaled(motion, k: float, root=True, height=True, bones=True):
    """The motion with lengths multiplied by ``k`` but its units unchanged (what a wrong ``units`` does)."""
    p = motion.root_positions.copy()
    if root:
        p[:, [0, 2]] *= k
    if height:
        p[:, 1] *= k
    sk = motion.skeleton
    sk = sk.replace(offsets=sk.offsets * k, end_sites=sk.end_sites * k) if bones else sk
    return motion.replace(skeleton=sk, root_positions=p)


def test_the_example_motion_passes(model, motion_a):
    check_motion_lengths(motion_a)
    assert reconstruct(model, motion_a, iterations=0).num_frames == 128


def test_the_example_motion_in_centimetres_declared_as_metres_is_refused(model, motion_a):
    with pytest.raises(UnitsError) as err:
        reconstruct(model, scaled(motion_a, 100), iterations=0)
    assert err.value.field == "root_positions"
    assert re.fullmatch(
        r"root_positions: the root is [\d.]+ m from the floor at frame \d+, over the limit of 10 m; "
        + re.escape(HINT),
        str(err.value),
    )


def test_a_root_too_fast_for_metres_is_refused_between_two_frames(motion_a):
    with pytest.raises(
        UnitsError,
        match=r"the root moves at [\d.]+ m/s between frames (\d+) and \d+, over the limit of 20 m/s",
    ):
        check_motion_lengths(scaled(motion_a, 100, height=False, bones=False))


def test_bones_too_long_for_metres_are_refused_naming_the_bone(motion_a):
    with pytest.raises(
        UnitsError, match=r"skeleton\.offsets: the bone to '\w+' is [\d.]+ m long, over the limit of 3 m"
    ):
        check_motion_lengths(scaled(motion_a, 100, root=False, height=False))


def test_the_hint_names_the_unit_that_makes_the_motion_human(motion_a):
    with pytest.raises(UnitsError, match='are the lengths in "mm" rather than "m"'):
        check_motion_lengths(scaled(motion_a, 1000))
    in_cm = motion_a.to_units("cm")
    with pytest.raises(UnitsError, match='are the lengths in "mm" rather than "cm"'):
        check_motion_lengths(scaled(in_cm, 10))


def test_every_task_on_motions_refuses_them(model, motion_a):
    bad = scaled(motion_a, 100)
    long_bad = bad.replace(fps=15.0)  # 255 frames at the model's 30 fps: reconstructed in windows
    for run in (
        lambda: interpolate(model, motion_a, bad, 2),
        lambda: compose(model, bad, motion_a),
        lambda: reconstruct(model, long_bad, iterations=0),
    ):
        with pytest.raises(UnitsError, match=re.escape(HINT)):
            run()


def test_keyframes_too_fast_for_metres_are_refused_between_two_keyframes(model):
    doc = json.loads((EXAMPLES / "keyframes_walk.json").read_text())
    check_keyframe_lengths(kfio.from_dict(doc, model.skeleton))  # as bundled: a walk
    for key in doc["keyframes"]:
        key["root_position"] = [
            100 * key["root_position"][0],
            key["root_position"][1],
            100 * key["root_position"][2],
        ]
    with pytest.raises(UnitsError) as err:
        check_keyframe_lengths(kfio.from_dict(doc, model.skeleton))
    keys = doc["keyframes"]
    speeds = [
        np.linalg.norm(np.subtract(b["root_position"], a["root_position"])) / (b["frame"] - a["frame"])
        for a, b in zip(keys[:-1], keys[1:])
    ]
    k = int(np.argmax(speeds)) + 1  # the fastest stretch ends at key k
    assert err.value.field == f"keyframes[{k}].root_position"
    assert re.search(
        rf"the root moves at [\d.]+ m/s between frames {keys[k - 1]['frame']} and {keys[k]['frame']}, "
        "over the limit of 20 m/s",
        str(err.value),
    )


def test_a_motion_converted_since_it_was_read_names_the_declared_units(motion_a):
    bad = scaled(motion_a, 100).to_units("cm")  # read as "m", converted: the hint still says "m"
    with pytest.raises(UnitsError, match=re.escape(HINT)):
        check_motion_lengths(bad, declared="m")
    assert np.isclose(bad.root_positions[0, 1], 100 * 100 * motion_a.root_positions[0, 1])
