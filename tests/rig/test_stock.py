import numpy as np
import pytest

from nemf_core.motion.axes import axis_change
from nemf_core.rig.presets import PRESETS
from nemf_core.rig.stock import TOE_HEIGHT, stock_skeleton, t_pose

CMU_JOINTS = [
    "Hips",
    "LHipJoint",
    "LeftUpLeg",
    "LeftLeg",
    "LeftFoot",
    "LeftToeBase",
    "RHipJoint",
    "RightUpLeg",
    "RightLeg",
    "RightFoot",
    "RightToeBase",
    "LowerBack",
    "Spine",
    "Spine1",
    "Neck",
    "Neck1",
    "Head",
    "LeftShoulder",
    "LeftArm",
    "LeftForeArm",
    "LeftHand",
    "LeftFingerBase",
    "LeftHandIndex1",
    "LThumb",
    "RightShoulder",
    "RightArm",
    "RightForeArm",
    "RightHand",
    "RightFingerBase",
    "RightHandIndex1",
    "RThumb",
]


def _rest(sk):
    """(J, 3) rest positions in metres, Y up."""
    pos = np.zeros((sk.num_joints, 3))
    for j, p in enumerate(sk.parents):
        pos[j] = sk.offsets[j] + (pos[p] if p >= 0 else 0)
    k = {"m": 1.0, "cm": 0.01, "in": 0.0254}[sk.units]
    return pos * k @ axis_change(sk.up_axis, "y").T


def test_the_cmu_rig_has_the_31_cmu_joints(model_skeleton):
    sk = stock_skeleton(model_skeleton, "cmu")
    assert list(sk.names) == CMU_JOINTS
    assert sk.names[sk.parents[sk.index("LThumb")]] == "LeftHand"
    assert sk.names[sk.parents[sk.index("LeftShoulder")]] == "Spine1"


def test_the_extra_joints_of_mixamo_and_unreal(model_skeleton):
    mixamo = stock_skeleton(model_skeleton, "mixamo")
    assert all(n.startswith("mixamorig:") for n in mixamo.names)
    assert {"mixamorig:Spine1", "mixamorig:LeftHandIndex1", "mixamorig:RightHandThumb1"} <= set(mixamo.names)
    unreal = stock_skeleton(model_skeleton, "unreal")
    assert unreal.names[:5] == ("root", "pelvis", "spine_01", "spine_02", "spine_03")
    assert unreal.names[unreal.parents[unreal.index("upperarm_twist_01_l")]] == "upperarm_l"
    rest = _rest(unreal)
    assert rest[0, 1] == 0.0 and np.allclose(rest[0, [0, 2]], rest[1, [0, 2]])  # the root: floor below pelvis


@pytest.mark.parametrize("preset", list(PRESETS))
def test_mapped_bones_have_the_model_lengths_and_the_rig_stands_on_the_floor(model_skeleton, preset):
    sk = stock_skeleton(model_skeleton, preset, units="in", up_axis="z", euler_order="XYZ")
    assert (sk.units, sk.up_axis, set(sk.euler_orders)) == ("in", "z", {"XYZ"})
    joints = PRESETS[preset].match(sk)
    rest = _rest(sk)
    for m, p in enumerate(model_skeleton.parents[1:], start=1):
        a, b = sk.index(joints[model_skeleton.names[p]]), sk.index(joints[model_skeleton.names[m]])
        length = np.linalg.norm(rest[b] - rest[a])
        assert length == pytest.approx(np.linalg.norm(model_skeleton.offsets[m]), abs=1e-9)
    assert rest[:, 1].min() == pytest.approx(0.0 if preset == "unreal" else TOE_HEIGHT, abs=1e-9)
    assert len(sk.end_site_parents) == sum(1 for j in range(sk.num_joints) if not sk.children(j))


def test_t_pose_faces_forward_with_the_left_at_plus_x(model_skeleton):
    P = t_pose(model_skeleton)
    assert P["Hand_L"][0] > 0.5 and P["Hand_R"][0] < -0.5
    assert P["Head"][1] > P["Chest"][1] > P["Hips"][1] > P["LowerLeg_L"][1] > P["Foot_L"][1]
    assert P["Toes_L"][2] > P["Foot_L"][2]


def test_the_a_pose_turns_the_arms_45_degrees_down_at_the_shoulders(model_skeleton):
    for preset, arm, hand in (("lafan1", "LeftArm", "LeftHand"), ("smpl", "right_shoulder", "right_wrist")):
        t, a = stock_skeleton(model_skeleton, preset), stock_skeleton(model_skeleton, preset, pose="A")
        rt, ra = _rest(t), _rest(a)
        i, j = t.index(arm), t.index(hand)
        assert np.allclose(rt[i], ra[i])
        assert rt[j, 1] == pytest.approx(rt[i, 1])
        down = ra[j] - ra[i]
        assert np.degrees(np.arctan2(-down[1], abs(down[0]))) == pytest.approx(45.0)
        assert np.linalg.norm(down) == pytest.approx(np.linalg.norm(rt[j] - rt[i]))
