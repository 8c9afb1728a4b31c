"""Job specs read the core's rules: its iteration default and limit, and its length checks on inputs."""

import pytest

from nemf_core.errors import UnitsError
from nemf_core.io import bvh
from nemf_core.motion.ops import drop_root
from nemf_core.optimization import DEFAULT_ITERATIONS, MAX_ITERATIONS, TTOConfig
from service import schemas
from service.jobs.spec import batch_key, bvh_source, decode_inputs, job_spec, json_source
from service.settings import Settings
from tests.data.corpus import walker
from tests.service.conftest import motion_doc


@pytest.fixture(scope="module")
def skeleton():
    """The skeleton of ``motion_doc`` (and of the tiny model trained on it), in metres."""
    return drop_root(walker(2, seed=0)).to_units("m").skeleton


def _keyframes(doc: dict, scale: float = 1.0) -> dict:
    frames = (0, 20, 39)
    return {
        "fps": 30,
        "length": 40,
        "joints": doc["joints"],
        "units": doc["units"],
        "keyframes": [
            {"frame": f, "root_position": [scale * x for x in doc["root_positions"][f]]} for f in frames
        ],
    }


def test_the_services_iteration_default_and_limit_are_the_cores():
    defaults = [schemas.ReconstructRequest, schemas.ReconstructQuery]
    assert {m.model_fields["iterations"].default for m in defaults} == {DEFAULT_ITERATIONS}
    assert schemas.InbetweenRequest.model_fields["iterations"].default is None  # the model's default
    assert DEFAULT_ITERATIONS == TTOConfig().iterations
    assert Settings.model_fields["max_iterations"].default == MAX_ITERATIONS


def test_an_inbetweening_without_an_iteration_count_batches_with_the_default(skeleton):
    doc = motion_doc(40)
    spec = job_spec("inbetween", {"keyframes": _keyframes(doc)}, {})
    assert batch_key(spec) == ("inbetween", 40, 30, None, "auto", "nemf", False, None, '"auto"')
    opts = {
        "foot_lock": True,
        "start": "slerp",
        "method": "transition+nemf",
        "contact_weight": 1.0,
        "rig": {"Hips": "Hips"},
    }
    assert batch_key(job_spec("inbetween", {"keyframes": _keyframes(doc)}, opts)) == (
        "inbetween",
        40,
        30,
        None,
        "slerp",
        "transition+nemf",
        True,
        1.0,
        '{"Hips": "Hips"}',
    )
    # keyframes at another rate run in another batch (a batch has one rate)
    other = {**_keyframes(doc), "fps": 120}
    assert batch_key(job_spec("inbetween", {"keyframes": other}, {}))[2] == 120


def test_a_motion_a_hundred_times_too_large_is_refused_naming_the_input(skeleton):
    doc = motion_doc(40)  # centimetres
    doc["root_positions"] = [[100 * x for x in p] for p in doc["root_positions"]]
    spec = job_spec("interpolate", {"a": json_source(motion_doc(40)), "b": json_source(doc)}, {})
    with pytest.raises(UnitsError, match='b.root_positions: .* are the lengths in "mm" rather than "cm"'):
        decode_inputs(spec, skeleton, 128)


def test_a_bvh_read_in_the_wrong_units_is_refused(skeleton):
    text = bvh.dumps(walker(20, seed=1))  # centimetres, the raw skeleton: Hips 90 cm above joint_Root
    spec = job_spec("reconstruct", {"motion": bvh_source(text, units="m")}, {})
    with pytest.raises(UnitsError, match=r"motion\.skeleton\.offsets: the bone to 'Hips' is 90 m long"):
        decode_inputs(spec, skeleton, 128)


def test_keyframes_a_hundred_times_too_large_are_refused(skeleton):
    spec = job_spec("inbetween", {"keyframes": _keyframes(motion_doc(40), 100)}, {})
    with pytest.raises(UnitsError, match=r"keyframes\.keyframes\[\d\]\.root_position: the root"):
        decode_inputs(spec, skeleton, 128)


def test_a_fit_on_its_own_skeleton_takes_any_scale(skeleton):
    doc = motion_doc(40)
    doc["root_positions"] = [[100 * x for x in p] for p in doc["root_positions"]]
    spec = job_spec("fit", {"motion": json_source(doc)}, {})
    assert decode_inputs(spec, skeleton, 128)["motion"].num_frames == 40
