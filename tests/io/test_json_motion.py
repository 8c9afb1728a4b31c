"""The JSON motion format: round trips, rotation formats, skeleton matching and field-path errors."""

import copy
import json
import math
import time

import numpy as np
import pytest

from nemf_core.errors import MotionFormatError
from nemf_core.io import bvh, json_motion, load_motion, save_motion
from nemf_core.io.formats import MAX_END_SITES
from nemf_core.motion.kinematics import motion_global_positions
from nemf_core.motion.motion import Motion
from nemf_core.motion.skeleton import MAX_JOINTS, Skeleton

FIXTURES = ["chain3_zxy.bvh", "mixamo4_orders.bvh", "animated_translation.bvh"]


def same_rotations(q1, q2, atol):
    """Quaternion arrays equal up to the sign of each quaternion."""
    return np.allclose(np.abs((q1 * q2).sum(-1)), 1.0, atol=atol)


def random_motion(T=4, seed=0, units="m"):
    rng = np.random.default_rng(seed)
    sk = Skeleton(
        names=("pelvis", "spine", "head"),
        parents=(-1, 0, 1),
        offsets=np.array([[0.0, 1.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.3, 0.0]]),
        end_site_parents=(2,),
        end_sites=np.array([[0.0, 0.1, 0.0]]),
        euler_orders=("ZXY", "XYZ", "YZX"),
        units=units,
    )
    q = rng.normal(size=(T, 3, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return Motion(sk, q, rng.normal(size=(T, 3)), 30)


def base_doc(T=2, J=3):
    """A minimal valid document with identity rotations."""
    return {
        "fps": 30,
        "joints": ["pelvis", "spine", "head"][:J],
        "units": "m",
        "root_positions": [[0.0, 1.0, 0.0]] * T,
        "rotations": [[[1.0, 0.0, 0.0, 0.0]] * J for _ in range(T)],
        "skeleton": {"parents": [-1, 0, 1][:J], "offsets": [[0, 1, 0], [0, 0.1, 0], [0, 0.3, 0]][:J]},
    }


def error_of(doc, **kw):
    with pytest.raises(MotionFormatError) as info:
        json_motion.from_dict(doc, **kw)
    return info.value


# --- round trips -----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", FIXTURES)
def test_bvh_to_json_to_bvh_keeps_positions(fixtures_dir, name):
    """BVH -> JSON text -> Motion -> BVH text -> Motion keeps joint and End Site positions within 1e-4."""
    m = bvh.load(fixtures_dir / name)
    text = json.dumps(json_motion.to_dict(m))
    back = bvh.loads(bvh.dumps(json_motion.loads(text)))
    assert back.skeleton.names == m.skeleton.names
    assert back.skeleton.euler_orders == m.skeleton.euler_orders
    assert back.fps == m.fps
    np.testing.assert_allclose(
        motion_global_positions(back, include_end_sites=True),
        motion_global_positions(m, include_end_sites=True),
        atol=1e-4,
    )


def test_json_keeps_skeleton_metadata(fixtures_dir):
    """Units, up axis, End Sites, Euler orders and animated translations survive to_dict / from_dict."""
    m = bvh.load(fixtures_dir / "animated_translation.bvh", up_axis="z")
    back = json_motion.from_dict(json.loads(json.dumps(json_motion.to_dict(m))))
    assert back.skeleton.units == "cm" and back.skeleton.up_axis == "z"
    assert back.skeleton.end_site_parents == m.skeleton.end_site_parents
    np.testing.assert_allclose(back.skeleton.end_sites, m.skeleton.end_sites)
    np.testing.assert_allclose(back.joint_translations, m.joint_translations)


def test_save_and_load_a_json_file(tmp_path, fixtures_dir):
    """save_motion / load_motion with a .json path give the same motion back."""
    m = bvh.load(fixtures_dir / "mixamo4_orders.bvh")
    path = tmp_path / "m.json"
    save_motion(m, path)
    back = load_motion(path)
    assert back.skeleton.names == m.skeleton.names
    np.testing.assert_allclose(motion_global_positions(back), motion_global_positions(m), atol=1e-4)


@pytest.mark.parametrize("fmt", sorted(json_motion.ROTATION_FORMATS))
def test_every_rotation_format_reads_back_the_same_rotation(fmt):
    """to_dict in each rotation_format, through JSON text, and from_dict give the same rotations."""
    m = random_motion()
    doc = json.loads(json.dumps(json_motion.to_dict(m, rotation_format=fmt)))
    assert doc["rotation_format"] == fmt
    assert np.asarray(doc["rotations"]).shape == (4, 3, *json_motion.ROTATION_FORMATS[fmt])
    back = json_motion.from_dict(doc)
    assert same_rotations(back.rotations, m.rotations, 1e-6)
    np.testing.assert_allclose(back.root_positions, m.root_positions, atol=1e-6)


def test_rotation_format_layouts_are_pinned():
    """90 degrees about z, [cos45, 0, 0, sin45] wxyz, is written as xyzw, rows, 6D rows and ZXY degrees."""
    c = math.cos(math.pi / 4)
    sk = Skeleton(names=("a",), parents=(-1,), offsets=np.zeros((1, 3)))
    m = Motion(sk, np.array([[[c, 0, 0, c]]]), np.zeros((1, 3)), 30)
    rot = {
        fmt: np.asarray(json_motion.to_dict(m, rotation_format=fmt)["rotations"])[0, 0]
        for fmt in json_motion.ROTATION_FORMATS
    }
    np.testing.assert_allclose(rot["quat_wxyz"], [c, 0, 0, c], atol=1e-7)
    np.testing.assert_allclose(rot["quat_xyzw"], [0, 0, c, c], atol=1e-7)
    np.testing.assert_allclose(rot["matrix"], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-7)
    np.testing.assert_allclose(rot["6d"], [0, -1, 0, 1, 0, 0], atol=1e-7)
    np.testing.assert_allclose(rot["euler"], [90, 0, 0], atol=1e-5)


def test_euler_in_radians_and_another_order_is_read():
    """rotation_format euler with euler_order XYZ and angle_units rad: X = pi/2 is [cos45, sin45, 0, 0]."""
    doc = base_doc(T=1, J=1)
    doc.update(
        rotation_format="euler", euler_order="XYZ", angle_units="rad", rotations=[[[math.pi / 2, 0.0, 0.0]]]
    )
    m = json_motion.from_dict(doc)
    c = math.cos(math.pi / 4)
    np.testing.assert_allclose(m.rotations[0, 0], [c, c, 0, 0], atol=1e-12)


def test_slightly_unnormalized_quaternions_are_accepted_and_normalized():
    """Norms within QUAT_NORM_TOLERANCE of 1 are fine and get normalized."""
    doc = base_doc()
    doc["rotations"][1][2] = [1.0005, 0.0, 0.0, 0.0]
    m = json_motion.from_dict(doc)
    np.testing.assert_allclose(m.rotations[1, 2], [1, 0, 0, 0], atol=1e-15)


# --- a given skeleton --------------------------------------------------------------------------------


def test_loading_with_a_skeleton_reorders_joints_by_name_and_converts_units():
    """Joints listed in another order are matched by name; cm in the document become the skeleton's m."""
    m = random_motion(units="m")
    doc = json_motion.to_dict(m.to_units("cm"), include_skeleton=False)
    perm = [2, 0, 1]
    doc["joints"] = [doc["joints"][k] for k in perm]
    doc["rotations"] = [[frame[k] for k in perm] for frame in doc["rotations"]]
    assert doc["units"] == "cm" and "skeleton" not in doc
    back = json_motion.from_dict(doc, skeleton=m.skeleton)
    assert back.skeleton is m.skeleton
    assert same_rotations(back.rotations, m.rotations, 1e-6)
    np.testing.assert_allclose(back.root_positions, m.root_positions, atol=1e-8)
    np.testing.assert_allclose(motion_global_positions(back), motion_global_positions(m), atol=1e-6)


def test_loading_with_a_skeleton_converts_m_to_cm_and_reorders_translations():
    """Metres into a centimetre skeleton multiply by 100, joint_translations included and reordered."""
    m = random_motion(units="m")
    sk_cm = m.skeleton.scaled(100.0, "cm")
    doc = json_motion.to_dict(m)
    doc["joint_translations"] = [[[0.0, 1.0, 0.0], [0.0, 0.2, 0.0], [0.0, 0.3, 0.0]]] * 4
    doc["joints"] = ["head", "pelvis", "spine"]
    doc["rotations"] = [[frame[2], frame[0], frame[1]] for frame in doc["rotations"]]
    doc["joint_translations"] = [[f[2], f[0], f[1]] for f in doc["joint_translations"]]
    back = json_motion.from_dict(doc, skeleton=sk_cm)
    np.testing.assert_allclose(back.root_positions, m.root_positions * 100, atol=1e-4)
    np.testing.assert_allclose(back.joint_translations[0], [[0, 100, 0], [0, 20, 0], [0, 30, 0]], atol=1e-9)
    assert same_rotations(back.rotations, m.rotations, 1e-6)


def test_unknown_joint_with_a_skeleton_is_an_error_on_joints():
    """A joint the skeleton lacks is named, field 'joints'."""
    m = random_motion()
    doc = json_motion.to_dict(m)
    doc["joints"][1] = "tail"
    err = error_of(doc, skeleton=m.skeleton)
    assert err.field == "joints" and "'tail'" in str(err) and "unknown" in str(err)


def test_missing_joint_with_a_skeleton_is_an_error_on_joints():
    """Every skeleton joint is required; the missing one is named."""
    m = random_motion()
    doc = json_motion.to_dict(m)
    doc["joints"] = doc["joints"][:2]
    doc["rotations"] = [f[:2] for f in doc["rotations"]]
    err = error_of(doc, skeleton=m.skeleton)
    assert err.field == "joints" and "missing" in str(err) and "'head'" in str(err)


# --- errors --------------------------------------------------------------------------------------------


def test_base_doc_is_valid():
    """The document the error cases start from is accepted."""
    m = json_motion.from_dict(base_doc())
    assert m.num_frames == 2 and m.skeleton.units == "m"


def test_zero_quaternion_is_reported_at_its_index():
    """rotations[1][2] = [0, 0, 0, 0] is 'zero quaternion' at field rotations[1][2]."""
    doc = base_doc()
    doc["rotations"][1][2] = [0.0, 0.0, 0.0, 0.0]
    err = error_of(doc)
    assert err.field == "rotations[1][2]" and "zero quaternion" in str(err)
    assert str(err).startswith("rotations[1][2]:")


def test_unnormalized_quaternion_is_reported_with_its_norm():
    """A quaternion of norm 2 at rotations[0][1] is rejected naming that element and its norm."""
    doc = base_doc()
    doc["rotations"][0][1] = [2.0, 0.0, 0.0, 0.0]
    err = error_of(doc)
    assert err.field == "rotations[0][1]" and "norm 2" in str(err)


def test_xyzw_quaternion_error_uses_the_document_index():
    """The same check applies to quat_xyzw."""
    doc = base_doc()
    doc["rotation_format"] = "quat_xyzw"
    doc["rotations"] = [[[0.0, 0.0, 0.0, 1.0]] * 3, [[0.0, 0.0, 0.0, 1.0], [0, 0, 0, 0.5], [0, 0, 0, 1.0]]]
    err = error_of(doc)
    assert err.field == "rotations[1][1]"


@pytest.mark.parametrize("token", ["NaN", "Infinity", "-Infinity"])
def test_non_finite_json_tokens_are_rejected(token):
    """JSON's non-standard NaN / Infinity tokens are MotionFormatErrors naming the token."""
    text = json.dumps(base_doc()).replace("[0.0, 1.0, 0.0]", f"[0.0, {token}, 0.0]", 1)
    with pytest.raises(MotionFormatError, match=token):
        json_motion.loads(text)


def test_overflowing_number_is_rejected_at_its_index():
    """1e999 parses as infinity and is rejected with its field path."""
    text = json.dumps(base_doc())
    text = text.replace(
        '"root_positions": [[0.0, 1.0, 0.0], [0.0, 1.0, 0.0]]',
        '"root_positions": [[0.0, 1.0, 0.0], [0.0, 1e999, 0.0]]',
    )
    with pytest.raises(MotionFormatError) as info:
        json_motion.loads(text)
    assert info.value.field == "root_positions[1][1]" and "finite" in str(info.value)


def test_overflowing_fps_is_rejected():
    """fps 1e999 (infinity) is not a positive number."""
    text = json.dumps(base_doc()).replace('"fps": 30', '"fps": 1e999')
    with pytest.raises(MotionFormatError) as info:
        json_motion.loads(text)
    assert info.value.field == "fps"


def test_nan_in_a_rotation_is_reported_at_its_index():
    """A NaN reaching from_dict (e.g. from Python) names the element, not just the array."""
    doc = base_doc()
    doc["rotations"][1][0] = [1.0, float("nan"), 0.0, 0.0]
    err = error_of(doc)
    assert err.field == "rotations[1][0][1]"


def test_duplicate_joint_names_are_an_error_on_joints():
    """Joint names must be unique."""
    doc = base_doc()
    doc["joints"] = ["pelvis", "spine", "spine"]
    err = error_of(doc)
    assert err.field == "joints" and "duplicate" in str(err) and "'spine'" in str(err)


@pytest.mark.parametrize("key", ["fps", "joints", "root_positions", "rotations"])
def test_missing_required_field_is_named(key):
    """Each required field missing is 'is required' on that field."""
    doc = base_doc()
    del doc[key]
    err = error_of(doc)
    assert err.field == key and "required" in str(err)


def test_missing_skeleton_without_a_given_skeleton_is_an_error():
    """Without a skeleton argument the document needs its skeleton block."""
    doc = base_doc()
    del doc["skeleton"]
    assert error_of(doc).field == "skeleton"


@pytest.mark.parametrize("key", ["parents", "offsets"])
def test_missing_skeleton_parts_are_named(key):
    """The skeleton block needs parents and offsets."""
    doc = base_doc()
    del doc["skeleton"][key]
    assert error_of(doc).field == f"skeleton.{key}"


def test_invalid_skeleton_is_an_error_on_skeleton():
    """A skeleton that fails validation (parent after child) is reported on field 'skeleton'."""
    doc = base_doc()
    doc["skeleton"]["parents"] = [-1, 2, 0]
    err = error_of(doc)
    assert err.field == "skeleton" and "parents must precede" in str(err)


def test_bad_end_site_offset_is_named():
    """End Site offsets are checked element by element."""
    doc = base_doc()
    doc["skeleton"]["end_sites"] = [{"joint": "head", "offset": [0.0, 1.0]}]
    assert error_of(doc).field == "skeleton.end_sites[0].offset"


def test_more_end_sites_than_the_limit_are_refused_by_their_count():
    doc = base_doc()
    doc["skeleton"]["end_sites"] = [{"joint": "head", "offset": [0.0, 1.0, 0.0]}] * (MAX_END_SITES + 1)
    err = error_of(doc)
    assert err.field == "skeleton.end_sites" and f"more than the limit of {MAX_END_SITES}" in str(err)
    doc["skeleton"]["end_sites"] = doc["skeleton"]["end_sites"][:MAX_END_SITES]
    assert len(json_motion.from_dict(doc).skeleton.end_site_parents) == MAX_END_SITES


@pytest.mark.parametrize(
    "key, value, field",
    [
        ("rotations", [[[1.0, 0.0, 0.0, 0.0]] * 2] * 2, "rotations"),  # 2 joints instead of 3
        ("rotations", [[[1.0, 0.0, 0.0, 0.0]] * 3] * 3, "rotations"),  # 3 frames instead of 2
        ("rotations", [[[1.0, 0.0, 0.0]] * 3] * 2, "rotations"),  # 3 numbers per quaternion
        ("root_positions", [[0.0, 1.0]] * 2, "root_positions"),
        ("root_positions", [0.0, 1.0, 0.0], "root_positions"),
        ("joint_translations", [[[0.0, 0.0, 0.0]] * 3], "joint_translations"),  # 1 frame instead of 2
    ],
)
def test_wrong_shapes_are_reported_with_the_expected_shape(key, value, field):
    """Arrays of the wrong shape name the field, the shape found and the one expected."""
    doc = base_doc()
    doc[key] = value
    err = error_of(doc)
    assert err.field == field and "expected" in str(err) and "has shape" in str(err)


def test_ragged_lists_are_reported_as_not_numbers():
    """Ragged nested lists are not arrays."""
    doc = base_doc()
    doc["root_positions"] = [[0.0, 1.0, 0.0], [0.0, 1.0]]
    err = error_of(doc)
    assert err.field == "root_positions" and "nested list of numbers" in str(err)


@pytest.mark.parametrize("fps", [0, -1, "30", True, None])
def test_bad_fps_is_rejected(fps):
    """fps must be a positive number (not a string or a boolean)."""
    doc = base_doc()
    doc["fps"] = fps
    assert error_of(doc).field == "fps"


@pytest.mark.parametrize("joints", [[], "pelvis", ["pelvis", 3, "head"]])
def test_bad_joints_list_is_rejected(joints):
    """joints must be a non-empty list of strings."""
    doc = base_doc()
    doc["joints"] = joints
    assert error_of(doc).field == "joints"


def test_unknown_units_are_rejected():
    """units must be a known length unit."""
    doc = base_doc()
    doc["units"] = "furlong"
    assert error_of(doc).field == "units"


def test_unknown_rotation_format_is_rejected():
    """rotation_format must be one of ROTATION_FORMATS."""
    doc = base_doc()
    doc["rotation_format"] = "axis_angle"
    err = error_of(doc)
    assert err.field == "rotation_format" and "'axis_angle'" in str(err)


def test_non_rotation_matrix_is_reported_at_its_index():
    """A reflection at rotations[1][0] is not a rotation matrix."""
    doc = base_doc()
    eye = [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]
    doc["rotation_format"] = "matrix"
    doc["rotations"] = [[eye] * 3, [[[-1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]], eye, eye]]
    err = error_of(doc)
    assert err.field == "rotations[1][0]" and "not a rotation matrix" in str(err)


@pytest.mark.parametrize("bad", [[0.0] * 6, [1.0, 0, 0, 2.0, 0, 0]])
def test_degenerate_6d_is_reported_at_its_index(bad):
    """A 6D rotation whose halves are zero or parallel names no rotation; it is rejected at its index."""
    doc = base_doc()
    ok = [1.0, 0, 0, 0, 1.0, 0]
    doc["rotation_format"] = "6d"
    doc["rotations"] = [[ok] * 3, [ok, ok, bad]]
    err = error_of(doc)
    assert err.field == "rotations[1][2]" and "degenerate" in str(err)


def test_unknown_angle_units_are_rejected():
    """angle_units must be 'deg' or 'rad' (anything else must not silently mean radians)."""
    doc = base_doc(T=1, J=1)
    doc.update(rotation_format="euler", angle_units="degrees", rotations=[[[90.0, 0.0, 0.0]]])
    err = error_of(doc)
    assert err.field == "angle_units" and "'degrees'" in str(err)


def test_unknown_euler_order_is_rejected():
    """euler_order must be an Euler order, reported on its field."""
    doc = base_doc(T=1, J=1)
    doc.update(rotation_format="euler", euler_order="XXZ", rotations=[[[0.0, 0.0, 0.0]]])
    assert error_of(doc).field == "euler_order"


def test_document_must_be_an_object():
    """A JSON array is not a motion."""
    with pytest.raises(MotionFormatError, match="must be an object"):
        json_motion.loads("[1, 2, 3]")


def test_invalid_json_reports_its_line():
    """A syntax error on line 3 is reported at line 3."""
    text = '{\n  "fps": 30,\n  "joints": ["a",, "b"]\n}'
    with pytest.raises(MotionFormatError) as info:
        json_motion.loads(text)
    assert info.value.line == 3 and "invalid JSON" in str(info.value)


def test_load_adds_the_path_to_errors(tmp_path):
    """Errors from load() keep the field and name the file."""
    doc = base_doc()
    doc["rotations"][1][2] = [0.0, 0.0, 0.0, 0.0]
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc), encoding="utf-8")
    with pytest.raises(MotionFormatError) as info:
        json_motion.load(path)
    assert info.value.source == str(path) and info.value.field == "rotations[1][2]"
    assert str(info.value).startswith(f"{path}, rotations[1][2]:")


def test_from_dict_does_not_modify_the_document():
    """Reading a document leaves it as it was."""
    doc = base_doc()
    before = copy.deepcopy(doc)
    json_motion.from_dict(doc)
    assert doc == before


@pytest.mark.parametrize("bad", ["1.0", True, None, [1.0, 2.0]])
def test_strings_booleans_and_ragged_values_are_not_numbers(bad):
    """A string, boolean, null or list where a number belongs is an error on that field, not coerced."""
    doc = base_doc()
    doc["root_positions"][1][2] = bad
    err = error_of(doc)
    assert err.field == "root_positions" and "numbers" in err.reason


def test_non_utf8_json_file_is_a_format_error(tmp_path):
    path = tmp_path / "bad.json"
    path.write_bytes(b'{"fps": 30, "joints": ["\xff"]}')
    with pytest.raises(MotionFormatError, match="not UTF-8"):
        load_motion(path)


# --- hostile joints and numbers ------------------------------------------------------------------------

BAD_NAMES = [
    ("sp\ud83d", "lone surrogate"),  # "\ud83d" in JSON: every result format would fail to encode it
    ("sp\nine", "control character"),
    ("sp\tine", "control character"),
    ("sp\x00", "control character"),
    ("sp\u2028ine", "line separator"),
    ("sp  ine", "single spaces"),
    (" spine", "single spaces"),
    ("spine {", "must not end with '{'"),
    ("", "non-empty"),
]


def test_a_joints_list_over_the_limit_is_refused_quickly():
    """The probe's 50,000 names twice: refused on the count in well under a second (the duplicate check
    was quadratic and took 121 s), with a short message."""
    doc = base_doc() | {"joints": [f"j{i:05d}" for i in range(50_000)] * 2}
    start = time.perf_counter()
    err = error_of(doc)
    assert time.perf_counter() - start < 1.0
    assert err.field == "joints" and f"100000 joints is more than the limit of {MAX_JOINTS}" in err.reason


def test_many_duplicate_names_are_listed_briefly():
    doc = base_doc() | {"joints": [f"j{i}" for i in range(500)] * 2}
    err = error_of(doc)
    assert err.field == "joints" and "duplicate" in err.reason and "and 490 more" in err.reason
    assert len(str(err)) < 300


@pytest.mark.parametrize("name, words", BAD_NAMES)
def test_joint_names_that_would_break_a_file_are_refused_naming_the_index(name, words):
    """One rule (``check_joint_name``) for names from the document's skeleton and for the model's."""
    doc = base_doc()
    doc["joints"][1] = name
    err = error_of(doc)
    assert err.field == "joints[1]" and words in err.reason
    assert error_of(doc, skeleton=random_motion().skeleton).field == "joints[1]"


def test_names_with_spaces_colons_and_any_script_round_trip_through_json_and_bvh():
    doc = base_doc()
    doc["joints"] = ["mixamorig:Hips", "Left Up Leg", "腕🦴"]
    motion = json_motion.from_dict(doc)
    assert bvh.loads(bvh.dumps(motion)).skeleton.names == tuple(doc["joints"])
    assert json_motion.loads(json.dumps(json_motion.to_dict(motion))).skeleton.names == tuple(doc["joints"])


@pytest.mark.parametrize(
    "edit, field",
    [
        (lambda d: d["skeleton"]["offsets"][1].__setitem__(1, 1e300), "skeleton.offsets[1][1]"),
        (lambda d: d.update(joint_translations=[[[0, 1e300, 0]] * 3] * 2), "joint_translations[0][0][1]"),
        (lambda d: d.update(rotation_format="euler", rotations=[[[0, 0, 1e300]] * 3] * 2), "rotations[0][0][2]"),
        (lambda d: d.update(rotation_format="6d", rotations=[[[1e300, 0, 0, 0, 1, 0]] * 3] * 2), "rotations[0][0][0]"),
    ],
)  # fmt: skip
def test_huge_finite_numbers_anywhere_are_refused_naming_the_element(edit, field):
    """1e300 is finite but no length or angle: refused (as over 1e7) before it becomes NaN downstream."""
    doc = base_doc()
    edit(doc)
    err = error_of(doc)
    assert err.field == field and "1e+07 in magnitude" in err.reason


def test_euler_orders_that_are_not_strings_are_an_error_on_skeleton():
    """Numbers for Euler orders were an AttributeError (a 500 on /v1/fit)."""
    doc = base_doc()
    doc["skeleton"]["euler_orders"] = [1, 2, 3]
    err = error_of(doc)
    assert err.field == "skeleton" and "euler_orders" in err.reason


# --- issue 27: unknown fields, integers beyond int64 ---------------------------------------------------


@pytest.mark.parametrize(
    "extra, words",
    [({"up_axis": "z"}, "up_axis belongs in the skeleton block"), ({"colour": "red"}, "'root_positions'")],
    ids=["up_axis", "colour"],
)
def test_an_unknown_top_level_field_is_refused_naming_it(extra, words):
    name = next(iter(extra))
    err = error_of(base_doc() | extra)
    assert err.field == name and f"unknown field [{name!r}]" in err.reason and words in err.reason


def test_a_result_document_with_its_contacts_still_reads():
    contacts = {"joints": ["head"], "probability": [[0.0], [1.0]]}
    motion = json_motion.from_dict(base_doc() | {"contacts": contacts})
    assert motion.num_frames == 2


def test_every_document_the_writer_makes_reads_back():
    motion = random_motion()
    for fmt in ("quat_wxyz", "euler", "6d"):
        json_motion.from_dict(json_motion.to_dict(motion, rotation_format=fmt))


@pytest.mark.parametrize("fps", [2**64, 10**400], ids=["2^64", "10^400"])
def test_a_frame_rate_of_any_integer_size_is_refused_naming_it(fps):
    err = error_of(base_doc() | {"fps": fps})
    assert err.field == "fps" and len(str(err)) < 200


@pytest.mark.parametrize(
    "parent", [10**400, 2**63, -(10**400), True, 5], ids=["10^400", "2^63", "-10^400", "bool", "5"]
)
def test_a_parent_index_out_of_range_is_refused_naming_it_briefly(parent):
    doc = base_doc()
    doc["skeleton"]["parents"] = [-1, parent, 1]
    err = error_of(doc)
    assert err.field == "skeleton.parents[1]" and len(str(err)) < 200, err


def test_an_integer_too_long_for_python_to_read_is_a_format_error():
    text = json.dumps(base_doc()).replace('"fps": 30', '"fps": ' + "9" * 5000)
    with pytest.raises(MotionFormatError, match="more than 4300 digits"):
        json_motion.loads(text)
