"""BVH reading and writing: hand-computed positions, round trips, conventions and error line numbers."""

import math
import time

import numpy as np
import pytest
import torch

from nemf_core.errors import BVHError, MotionFormatError
from nemf_core.io import bvh, load_motion, save_motion
from nemf_core.io.formats import MAX_END_SITES
from nemf_core.motion.kinematics import motion_global_positions
from nemf_core.motion.motion import Motion
from nemf_core.motion.skeleton import MAX_JOINTS, Skeleton
from nemf_core.rotations import euler_to_matrix, matrix_to_quat

FIXTURES = ["chain3_zxy.bvh", "mixamo4_orders.bvh", "animated_translation.bvh"]

# chain3_zxy.bvh, worked out by hand (Root, Mid, Tip, then the Tip's End Site).
# Frame 1: root at (1, 2, 3) turned Rz(90) (x -> y, y -> -x): the bones (0, 10, 0), (0, 5, 0) point along -x.
# Frame 2: Mid ZXY (90, 90, 0) = Rz(90) Rx(90) takes the Tip bone (0, 5, 0) to (0, 0, 5); Tip Y=90 takes the
#   End Site (0, 0, 2) to (2, 0, 0), then Rx(90) keeps it and Rz(90) turns it to (0, 2, 0).
CHAIN3_POSITIONS = np.array(
    [
        [[0, 0, 0], [0, 10, 0], [0, 15, 0], [0, 15, 2]],
        [[1, 2, 3], [-9, 2, 3], [-14, 2, 3], [-14, 2, 5]],
        [[0, 0, 0], [0, 10, 0], [0, 10, 5], [0, 12, 5]],
    ],
    dtype=float,
)

# animated_translation.bvh by hand (joint_Root, Hips, Spine, Spine's End Site).
ANIMATED_POSITIONS = np.array(
    [
        [[0, 0, 0], [0, 90, 0], [0, 100, 0], [0, 120, 0]],
        [[0, 0, 0], [3, 91, 4], [-7, 91, 4], [-27, 91, 4]],
        [[0, 0, 0], [6, 90, 8], [6, 100, 8], [6, 100, 28]],
    ],
    dtype=float,
)


def elementary(axis, degrees):
    t = math.radians(degrees)
    c, s = math.cos(t), math.sin(t)
    return {
        "X": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
        "Y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
        "Z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
    }[axis]


def euler(order, angles):
    return elementary(order[0], angles[0]) @ elementary(order[1], angles[1]) @ elementary(order[2], angles[2])


def read(fixtures_dir, name, **kw):
    return bvh.load(fixtures_dir / name, **kw)


# --- hand-computed positions ---------------------------------------------------------------------


def test_chain3_joint_and_end_site_positions_match_the_hand_computation(fixtures_dir):
    """Every joint and the End Site of the ZXY chain are where the hand computation puts them; the root's
    position channels replace its OFFSET (100, 100, 100)."""
    m = read(fixtures_dir, "chain3_zxy.bvh")
    assert m.skeleton.names == ("Root", "Mid", "Tip")
    assert m.skeleton.parents == (-1, 0, 1)
    P = motion_global_positions(m, include_end_sites=True)
    assert P.shape == (3, 4, 3)
    np.testing.assert_allclose(P, CHAIN3_POSITIONS, atol=1e-9)


def test_chain3_rotations_are_wxyz_quaternions_of_the_channels(fixtures_dir):
    """Frame 1's root Zrotation 90 is the quaternion [cos45, 0, 0, sin45]."""
    m = read(fixtures_dir, "chain3_zxy.bvh")
    c = math.cos(math.pi / 4)
    np.testing.assert_allclose(m.rotations[1, 0], [c, 0, 0, c], atol=1e-12)
    np.testing.assert_allclose(m.rotations[0], [[1, 0, 0, 0]] * 3, atol=1e-12)


def test_mixamo_positions_match_elementary_rotations_in_each_joints_order(fixtures_dir):
    """Each joint's angles are composed in its own channel order (XYZ, YXZ, ZYX, XZY), checked against an
    FK written out here with explicit elementary matrices."""
    m = read(fixtures_dir, "mixamo4_orders.bvh")
    P = motion_global_positions(m, include_end_sites=True)
    # frame 1 of the file
    hips_p = np.array([5.0, 91.0, -2.0])
    G_hips = euler("XYZ", (10, 20, 30))
    G_spine = G_hips @ euler("YXZ", (-15, 25, 35))
    G_upleg = G_hips @ euler("ZYX", (40, -50, 60))
    G_leg = G_upleg @ euler("XZY", (-70, 80, -10))
    spine = hips_p + G_hips @ [0, 12, 0]  # constant position channels (0, 12, 0) replace OFFSET (0, 10, 0)
    upleg = hips_p + G_hips @ [8, -5, 0]
    leg = upleg + G_upleg @ [0, -40, 0]
    spine_end = spine + G_spine @ [0, 20, 0]
    leg_end = leg + G_leg @ [0, -40, 5]
    expected = np.stack([hips_p, spine, upleg, leg, spine_end, leg_end])
    np.testing.assert_allclose(P[1], expected, atol=1e-9)
    # frame 0: no rotation, so positions are sums of offsets
    frame0 = [[0, 90, 0], [0, 102, 0], [8, 85, 0], [8, 45, 0], [0, 122, 0], [8, 5, 5]]
    np.testing.assert_allclose(P[0], frame0, atol=1e-12)


def test_animated_translation_positions_match_the_hand_computation(fixtures_dir):
    """Animated position channels on Hips move it every frame; positions follow by hand."""
    m = read(fixtures_dir, "animated_translation.bvh")
    P = motion_global_positions(m, include_end_sites=True)
    np.testing.assert_allclose(P, ANIMATED_POSITIONS, atol=1e-9)


# --- conventions -----------------------------------------------------------------------------------


def test_fps_is_read_from_frame_time_and_snapped(fixtures_dir):
    """0.0333333 reads as 30 fps and 0.008333333 as 120 fps, exactly."""
    assert read(fixtures_dir, "chain3_zxy.bvh").fps == 30.0
    assert read(fixtures_dir, "mixamo4_orders.bvh").fps == 120.0


def test_fps_of_a_non_integer_rate_is_not_snapped():
    """Frame Time 0.011 gives 1 / 0.011 fps, not a rounded number."""
    assert bvh.fps_from_frame_time(0.011) == pytest.approx(1 / 0.011, rel=1e-12)
    assert bvh.fps_from_frame_time(0.04) == 25.0


def test_euler_orders_are_read_per_joint(fixtures_dir):
    """Each joint keeps the rotation order its CHANNELS line lists."""
    m = read(fixtures_dir, "mixamo4_orders.bvh")
    assert m.skeleton.euler_orders == ("XYZ", "YXZ", "ZYX", "XZY")


def test_euler_orders_are_preserved_by_writing(fixtures_dir):
    """dumps writes each joint's own order, and reading it back gives the same orders."""
    m = read(fixtures_dir, "mixamo4_orders.bvh")
    text = bvh.dumps(m)
    assert "CHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation" in text
    assert "CHANNELS 3 Yrotation Xrotation Zrotation" in text
    assert "CHANNELS 3 Zrotation Yrotation Xrotation" in text
    assert "CHANNELS 3 Xrotation Zrotation Yrotation" in text
    assert bvh.loads(text).skeleton.euler_orders == ("XYZ", "YXZ", "ZYX", "XZY")


def test_names_with_colons_are_kept(fixtures_dir):
    """Mixamo names such as mixamorig:Hips survive reading and writing."""
    m = read(fixtures_dir, "mixamo4_orders.bvh")
    names = ("mixamorig:Hips", "mixamorig:Spine", "mixamorig:LeftUpLeg", "mixamorig:LeftLeg")
    assert m.skeleton.names == names
    assert m.skeleton.parents == (-1, 0, 0, 2)
    assert bvh.loads(bvh.dumps(m)).skeleton.names == names


def test_end_sites_are_read_with_their_parents_and_offsets(fixtures_dir):
    """End Sites keep their joint and offset, in file order."""
    sk = read(fixtures_dir, "mixamo4_orders.bvh").skeleton
    assert sk.end_site_parents == (1, 3)
    np.testing.assert_array_equal(sk.end_sites, [[0, 20, 0], [0, -40, 5]])


def test_constant_position_channels_on_a_non_root_joint_are_folded_into_offsets(fixtures_dir):
    """Spine's position channels are (0, 12, 0) in every frame: they become its offset (replacing the
    OFFSET line's (0, 10, 0)) and the motion has no joint_translations."""
    m = read(fixtures_dir, "mixamo4_orders.bvh")
    assert m.joint_translations is None
    np.testing.assert_array_equal(m.skeleton.offsets[1], [0, 12, 0])
    text = bvh.dumps(m)
    assert text.count("CHANNELS 6") == 1  # only the root is written with position channels


def test_animated_position_channels_on_a_non_root_joint_are_kept(fixtures_dir):
    """Hips' position channels change over time: they stay in joint_translations, and are written back."""
    m = read(fixtures_dir, "animated_translation.bvh")
    assert m.joint_translations is not None and m.joint_translations.shape == (3, 3, 3)
    np.testing.assert_array_equal(m.joint_translations[:, 1], [[0, 90, 0], [3, 91, 4], [6, 90, 8]])
    np.testing.assert_array_equal(m.joint_translations[:, 2], [[0, 10, 0]] * 3)
    np.testing.assert_array_equal(m.root_positions, np.zeros((3, 3)))
    text = bvh.dumps(m)
    assert text.count("CHANNELS 6") == 2  # joint_Root and Hips
    back = bvh.loads(text)
    np.testing.assert_allclose(back.joint_translations[:, 1], m.joint_translations[:, 1], atol=1e-6)


def test_root_without_position_channels_stays_at_its_offset():
    """A root with only rotation channels sits at its OFFSET in every frame."""
    text = "\n".join(
        [
            "HIERARCHY",
            "ROOT A",
            "{",
            "  OFFSET 1 2 3",
            "  CHANNELS 3 Zrotation Xrotation Yrotation",
            "  JOINT B",
            "  {",
            "    OFFSET 0 1 0",
            "  }",
            "}",
            "MOTION",
            "Frames: 2",
            "Frame Time: 0.1",
            "0 0 0",
            "90 0 0",
        ]
    )
    m = bvh.loads(text)
    np.testing.assert_array_equal(m.root_positions, [[1, 2, 3], [1, 2, 3]])
    np.testing.assert_allclose(motion_global_positions(m)[1], [[1, 2, 3], [0, 2, 3]], atol=1e-12)
    np.testing.assert_array_equal(m.rotations[:, 1], [[1, 0, 0, 0]] * 2)  # B has no channels: identity


def test_units_and_up_axis_are_labels(fixtures_dir):
    """units and up_axis label the skeleton without scaling anything."""
    m = read(fixtures_dir, "chain3_zxy.bvh", units="m", up_axis="z")
    assert m.skeleton.units == "m" and m.skeleton.up_axis == "z"
    np.testing.assert_array_equal(m.skeleton.offsets[1], [0, 10, 0])


def test_zero_frames_is_a_valid_empty_motion():
    """Frames: 0 gives a motion with no frames."""
    text = (
        "HIERARCHY\nROOT A\n{\n OFFSET 0 0 0\n CHANNELS 3 Zrotation Xrotation Yrotation\n}\n"
        "MOTION\nFrames: 0\nFrame Time: 0.05\n"
    )
    m = bvh.loads(text)
    assert m.num_frames == 0 and m.fps == 20.0


# --- round trips -----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", FIXTURES)
def test_write_then_read_keeps_joint_and_end_site_positions(fixtures_dir, name):
    """dumps -> loads gives the same joint and End Site positions within 1e-4 file units."""
    m = read(fixtures_dir, name)
    back = bvh.loads(bvh.dumps(m))
    assert back.skeleton.names == m.skeleton.names
    assert back.fps == m.fps and back.num_frames == m.num_frames
    np.testing.assert_allclose(
        motion_global_positions(back, include_end_sites=True),
        motion_global_positions(m, include_end_sites=True),
        atol=1e-4,
    )


@pytest.mark.parametrize("name", FIXTURES)
def test_save_then_load_through_files_keeps_positions(fixtures_dir, tmp_path, name):
    """save_motion / load_motion with a .bvh path round trip the same way."""
    m = load_motion(fixtures_dir / name)
    out = tmp_path / "out.bvh"
    save_motion(m, out)
    back = load_motion(out)
    np.testing.assert_allclose(
        motion_global_positions(back, include_end_sites=True),
        motion_global_positions(m, include_end_sites=True),
        atol=1e-4,
    )


def test_writing_a_skeleton_not_in_depth_first_order_keeps_each_joints_rotation():
    """Parents (-1, 0, 0, 1) are valid but not depth-first: the file lists a, b, d, c and each joint's
    channels must still carry that joint's angles."""
    sk = Skeleton(
        names=("a", "b", "c", "d"),
        parents=(-1, 0, 0, 1),
        offsets=np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]),
        end_site_parents=(2, 3),
        end_sites=np.array([[0, 0, 1.0], [1, 0, 0]]),
    )
    torch.manual_seed(0)
    q = torch.randn(3, 4, 4, dtype=torch.float64)
    q = (q / q.norm(dim=-1, keepdim=True)).numpy()
    m = Motion(sk, q, np.arange(9.0).reshape(3, 3), 30)
    back = bvh.loads(bvh.dumps(m))
    idx = [back.skeleton.index(n) for n in sk.names]
    np.testing.assert_allclose(np.abs((back.rotations[:, idx] * m.rotations).sum(-1)), 1.0, atol=1e-9)
    P = motion_global_positions(m, include_end_sites=True)
    Pb = motion_global_positions(back, include_end_sites=True)
    np.testing.assert_allclose(Pb[:, idx], P[:, :4], atol=1e-5)


def test_write_then_read_keeps_rotations_in_every_order():
    """Random rotations survive a BVH round trip for joints using each Tait-Bryan order."""
    orders = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
    J = len(orders)
    sk = Skeleton(
        names=tuple(f"j{k}" for k in range(J)),
        parents=(-1,) + tuple(range(J - 1)),
        offsets=np.tile([0.0, 1.0, 0.0], (J, 1)),
        euler_orders=orders,
    )
    torch.manual_seed(1)
    q = torch.randn(5, J, 4, dtype=torch.float64)
    q = (q / q.norm(dim=-1, keepdim=True)).numpy()
    back = bvh.loads(bvh.dumps(m := Motion(sk, q, np.zeros((5, 3)), 60)))
    assert back.skeleton.euler_orders == orders
    np.testing.assert_allclose(np.abs((back.rotations * m.rotations).sum(-1)), 1.0, atol=1e-9)


def test_dumps_uses_the_requested_decimals(fixtures_dir):
    """decimals controls how many digits each value gets."""
    text = bvh.dumps(read(fixtures_dir, "chain3_zxy.bvh"), decimals=2)
    assert "OFFSET 0.00 10.00 0.00" in text


# --- errors with line numbers ----------------------------------------------------------------------

BASE = [
    "HIERARCHY",  # 1
    "ROOT Hips",  # 2
    "{",  # 3
    "  OFFSET 0 0 0",  # 4
    "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation",  # 5
    "  JOINT Leg",  # 6
    "  {",  # 7
    "    OFFSET 0 -10 0",  # 8
    "    CHANNELS 3 Zrotation Xrotation Yrotation",  # 9
    "    End Site",  # 10
    "    {",  # 11
    "      OFFSET 0 -5 0",  # 12
    "    }",  # 13
    "  }",  # 14
    "}",  # 15
    "MOTION",  # 16
    "Frames: 2",  # 17
    "Frame Time: 0.0333333",  # 18
    "0 0 0 0 0 0 0 0 0",  # 19
    "1 2 3 10 20 30 40 50 60",  # 20
]


def text_with(replace=None, delete=(), insert=None):
    """BASE with 1-based lines replaced, deleted, or inserted before (insert = {line: text})."""
    lines = list(BASE)
    for k, v in (replace or {}).items():
        lines[k - 1] = v
    for k, v in sorted((insert or {}).items(), reverse=True):
        lines.insert(k - 1, v)
    for k in sorted(delete, reverse=True):
        del lines[k - 1]
    return "\n".join(lines) + "\n"


def error_of(text):
    with pytest.raises(BVHError) as info:
        bvh.loads(text)
    return info.value


def test_base_text_is_valid():
    """The text the error cases start from parses (so each error comes from its one change)."""
    m = bvh.loads(text_with())
    assert m.num_frames == 2 and m.skeleton.names == ("Hips", "Leg")


def test_bvherror_is_a_motionformaterror_and_a_valueerror():
    """Callers can catch BVHError as MotionFormatError or ValueError, and the message names the line."""
    err = error_of(text_with(replace={8: "    OFFSET 0 x 0"}))
    assert isinstance(err, MotionFormatError) and isinstance(err, ValueError)
    assert str(err).startswith("line 8:")


@pytest.mark.parametrize(
    "change, line, message",
    [
        (dict(delete=[7]), 7, "expected '{'"),  # missing '{' after JOINT Leg
        (dict(delete=[3]), 3, "expected '{'"),  # missing '{' after ROOT
        (dict(delete=[11]), 11, "expected '{'"),  # missing '{' after End Site
        (dict(delete=[14]), 15, "MOTION before"),  # missing '}': MOTION comes too early
        (dict(insert={16: "}"}), 16, "without a matching"),  # one '}' too many
        (dict(replace={12: "      }"}), 12, "no OFFSET"),  # End Site block without OFFSET
        (dict(replace={8: "    OFFSET 0 -10"}), 8, "needs 3 numbers"),
        (dict(replace={8: "    OFFSET 0 -10 0 4"}), 8, "needs 3 numbers"),
        (dict(replace={4: "  OFFSET 0 zero 0"}), 4, "not a number"),
        (dict(replace={8: "    OFFSET 0 nan 0"}), 8, "non-finite"),
        (dict(replace={9: "    CHANNELS 3 Zrotation Xrotation Wrotation"}), 9, "unknown channel"),
        (dict(replace={9: "    CHANNELS 3 Zrotation Xrotation Yangle"}), 9, "unknown channel"),
        (dict(replace={9: "    CHANNELS 4 Zrotation Xrotation Yrotation"}), 9, "says 4 channels"),
        (dict(replace={9: "    CHANNELS three Zrotation Xrotation Yrotation"}), 9, "not an integer"),
        (dict(replace={9: "    CHANNELS 3 Zrotation Xrotation Xrotation"}), 9, "repeated channel"),
        (dict(replace={9: "    CHANNELS 2 Zrotation Xrotation"}), 9, "0 or 3 rotation"),
        (dict(replace={6: "  JOINNT Leg"}), 6, "unexpected"),
        (dict(replace={1: "HIERARCH"}), 1, "expected HIERARCHY"),
        (dict(insert={6: "  ROOT Other"}), 6, "only one ROOT"),
        (dict(replace={17: "Frames: two"}), 17, "non-negative integer"),
        (dict(replace={17: "Frames: -1"}), 17, "non-negative integer"),
        (dict(replace={17: "Frame: 2"}), 17, "Frames"),
        (dict(replace={18: "Frame Time: 0"}), 18, "Frame Time must be a positive"),
        (dict(replace={18: "Frame Time: -0.03"}), 18, "Frame Time must be a positive"),
        (dict(replace={18: "Frame Time: fast"}), 18, "Frame Time must be a positive"),
        (dict(replace={18: "Frame Time: nan"}), 18, "Frame Time must be a positive"),
        (dict(replace={18: "Frame Time: 1e-300"}), 18, "between 0.001 and 2 seconds"),
        (dict(replace={18: "Frame Time: 10"}), 18, "between 0.001 and 2 seconds"),
        (dict(replace={18: "FrameTime 0.03"}), 18, "Frame Time"),
        (dict(replace={20: "1 2 3 10 20 30 40 50"}), 20, "8 values"),  # too few values
        (dict(replace={19: "0 0 0 0 0 0 0 0 0 0"}), 19, "10 values"),  # too many values
        (dict(replace={17: "Frames: 3"}), 20, "Frames says 3"),  # fewer frame lines
        (dict(replace={17: "Frames: 1"}), 20, "more frame lines"),  # more frame lines
        (dict(replace={20: "1 2 3 10 nan 30 40 50 60"}), 20, "frame 1 has a bad value 'nan'"),
        (dict(replace={19: "0 0 0 0 0 inf 0 0 0"}), 19, "frame 0 has a bad value 'inf'"),
        (dict(replace={20: "1 2 3 10 1e999 30 40 50 60"}), 20, "bad value '1e999'"),
        (dict(replace={20: "1 2 3 10 x 30 40 50 60"}), 20, "bad value 'x'"),
        (dict(delete=[16, 17, 18, 19, 20]), 15, "ends before MOTION"),
        (dict(delete=[18, 19, 20]), 17, "ends before the Frame Time"),
        (dict(replace={20: "1 2 3 10 1e300 30 40 50 60"}), 20, "bad value '1e300' (over 1e+07 in magnitude)"),
        (dict(replace={19: "1e300 " * 9}), 19, "frame 0 has a bad value '1e300'"),  # a root position too
        (dict(replace={8: "    OFFSET 0 -1e300 0"}), 8, "OFFSET has a value that is over 1e+07"),
        (dict(replace={6: "  JOINT Le\x00g"}), 6, "'\\x00', a control character"),
        (dict(replace={6: "  JOINT Le\ud83dg"}), 6, "a lone surrogate, which UTF-8 cannot encode"),
        (dict(replace={6: "  JOINT Le\x1bg"}), 6, "a control character"),
        (dict(replace={6: "  JOINT Hips"}), 6, "duplicate joint name 'Hips'"),
    ],
)
def test_malformed_bvh_raises_bvherror_at_the_right_line(change, line, message):
    """Each malformation is reported at the 1-based line where it is (or, for a short file, its end)."""
    err = error_of(text_with(**change))
    assert err.line == line, str(err)
    assert message in str(err)


def test_blank_lines_count_towards_line_numbers():
    """A blank line between frames shifts the reported line of a bad frame by one."""
    lines = list(BASE)
    lines.insert(19, "")  # blank line between frame 0 (line 19) and frame 1 (now line 21)
    lines[20] = "1 2 3 10 20 30 40 50"
    err = error_of("\n".join(lines))
    assert err.line == 21


def test_empty_file_is_an_error_at_line_1():
    """An empty text is 'empty file' at line 1."""
    err = error_of("")
    assert err.line == 1 and "empty file" in str(err)


def test_load_names_the_file_and_line(tmp_path):
    """Errors from load() carry the path as source and the line number."""
    path = tmp_path / "broken.bvh"
    path.write_text(text_with(replace={9: "    CHANNELS 3 Zrotation Xrotation Qrotation"}), encoding="utf-8")
    with pytest.raises(BVHError) as info:
        bvh.load(path)
    assert info.value.line == 9 and info.value.source == str(path)
    assert str(info.value).startswith(f"{path}, line 9:")


def test_not_utf8_file_is_a_bvherror_with_the_line_of_the_bad_byte(tmp_path):
    """A Latin-1 byte in a joint name on line 6 is reported as not UTF-8, at line 6, naming the file."""
    path = tmp_path / "latin1.bvh"
    path.write_bytes(text_with(replace={6: "  JOINT Le\xe9g"}).encode("latin-1"))
    with pytest.raises(BVHError) as info:
        bvh.load(path)
    assert "not UTF-8" in str(info.value)
    assert info.value.line == 6 and info.value.source == str(path)


def test_unknown_extension_is_a_valueerror(tmp_path):
    """load_motion only knows .bvh and .json."""
    with pytest.raises(ValueError, match="unknown motion file extension '.fbx'"):
        load_motion(tmp_path / "x.fbx")


def test_a_utf8_byte_order_mark_is_ignored(fixtures_dir):
    text = (fixtures_dir / "chain3_zxy.bvh").read_text()
    with_bom = bvh.loads("\ufeff" + text)
    np.testing.assert_allclose(motion_global_positions(with_bom), motion_global_positions(bvh.loads(text)))


# --- hostile sizes and depths ----------------------------------------------------------------------


def flat_text(joints: int) -> str:
    """A BVH whose root has ``joints - 1`` children, each with an End Site, and one frame."""
    lines = ["HIERARCHY", "ROOT Root", "{", "OFFSET 0 0 0", "CHANNELS 3 Zrotation Xrotation Yrotation"]
    for j in range(1, joints):
        lines += [f"JOINT J{j}", "{", "OFFSET 0 1 0", "CHANNELS 3 Zrotation Xrotation Yrotation"]
        lines += ["End Site", "{", "OFFSET 0 1 0", "}", "}"]
    lines += ["}", "MOTION", "Frames: 1", "Frame Time: 0.04", " ".join(["0"] * 3 * joints)]
    return "\n".join(lines) + "\n"


def chain_motion(joints: int, frames: int = 3) -> Motion:
    """A chain ``joints`` deep (each joint the child of the one before), every joint turning."""
    sk = Skeleton(
        names=tuple(f"J{j}" for j in range(joints)),
        parents=tuple(range(-1, joints - 1)),
        offsets=np.tile([0.0, 1.0, 0.0], (joints, 1)),
        end_site_parents=(joints - 1,),
        end_sites=np.array([[0.0, 1.0, 0.0]]),
    )
    angles = torch.linspace(0, 0.2, frames, dtype=torch.float64)[:, None, None] * torch.ones(
        frames, joints, 3
    )
    q = matrix_to_quat(euler_to_matrix(angles, "ZXY", degrees=True)).numpy()
    return Motion(sk, q, np.zeros((frames, 3)), 30)


def test_a_hierarchy_over_the_joint_limit_is_refused_at_its_line_quickly():
    """10,000 joints (the probe's file) stop at the first joint past MAX_JOINTS, in well under a second:
    reading the hierarchy is linear (it took 23-53 s, and was accepted)."""
    text = flat_text(10_000)
    start = time.perf_counter()
    err = error_of(text)
    assert time.perf_counter() - start < 1.0
    first_line = text.splitlines().index(f"JOINT J{MAX_JOINTS}") + 1
    assert err.line == first_line and f"more than {MAX_JOINTS} joints" in str(err)


def test_a_hierarchy_at_the_joint_limit_reads():
    assert bvh.loads(flat_text(MAX_JOINTS)).skeleton.num_joints == MAX_JOINTS


def test_a_chain_as_deep_as_the_joint_limit_round_trips():
    """Writing is not recursive: a MAX_JOINTS-deep chain writes (it raised RecursionError) and reads back
    with the same hierarchy and joint positions; indentation stops growing at MAX_INDENT levels."""
    motion = chain_motion(MAX_JOINTS)
    text = bvh.dumps(motion)
    back = bvh.loads(text)
    assert back.skeleton.same_topology(motion.skeleton)
    np.testing.assert_allclose(
        motion_global_positions(back, include_end_sites=True),
        motion_global_positions(motion, include_end_sites=True),
        atol=1e-3,
    )
    widest = max(len(line) - len(line.lstrip()) for line in text.splitlines()[: -motion.num_frames])
    assert widest <= 2 * bvh.MAX_INDENT + 4


def end_sites_text(count: int) -> str:
    """A two-joint BVH whose leaf carries ``count`` End Sites."""
    lines = ["HIERARCHY", "ROOT Hips", "{", "OFFSET 0 0 0", "CHANNELS 3 Zrotation Xrotation Yrotation"]
    lines += ["JOINT Head", "{", "OFFSET 0 10 0", "CHANNELS 3 Zrotation Xrotation Yrotation"]
    lines += ["End Site", "{", "OFFSET 0 1 0", "}"] * count
    lines += ["}", "}", "MOTION", "Frames: 1", "Frame Time: 0.04", "0 0 0 0 0 0"]
    return "\n".join(lines) + "\n"


def test_more_end_sites_than_the_limit_are_refused_at_the_first_one_over():
    """100,000 End Sites were read (10.6 s in the service), and carried into every result and glb."""
    text = end_sites_text(MAX_END_SITES + 1)
    err = error_of(text)
    first_over = [i for i, line in enumerate(text.splitlines()) if line == "End Site"][MAX_END_SITES]
    assert err.line == first_over + 1 and f"more than {MAX_END_SITES} End Sites" in str(err)


def test_as_many_end_sites_as_the_limit_read():
    assert len(bvh.loads(end_sites_text(MAX_END_SITES)).skeleton.end_site_parents) == MAX_END_SITES
