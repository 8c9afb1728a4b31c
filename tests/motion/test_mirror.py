import numpy as np
import pytest
import torch

from nemf_core.motion.kinematics import forward_kinematics
from nemf_core.motion.mirror import Mirror, mirror_pairs, world_reflection
from nemf_core.motion.skeleton import Skeleton
from nemf_core.rotations import axis_angle_to_matrix


def _skeleton(names, parents, offsets):
    return Skeleton(
        names=tuple(names), parents=tuple(parents), offsets=np.asarray(offsets, float), units="m", up_axis="y"
    )


def _legs(left="UpperLeg_L", right="UpperLeg_R", shin_l=(0.4, 0, 0), shin_r=(-0.4, 0, 0)):
    """Hips with two two-bone legs whose left and right frames differ (the right chain's bones lie
    along -x, as in the Bandai rig), and a spine."""
    names = ["Hips", "Spine", left, left.replace("Upper", "Lower"), right, right.replace("Upper", "Lower")]
    parents = [-1, 0, 0, 2, 0, 4]
    offsets = [(0, 0.9, 0), (0.15, 0, 0), (-0.02, -0.07, 0), shin_l, (-0.02, 0.07, 0), shin_r]
    return _skeleton(names, parents, offsets)


@pytest.mark.parametrize(
    "names,expected",
    [
        (["Hips", "LeftUpLeg", "RightUpLeg"], (0, 2, 1)),
        (["mixamorig:Hips", "mixamorig:LeftArm", "mixamorig:RightArm"], (0, 2, 1)),
        (["pelvis", "thigh_l", "thigh_r"], (0, 2, 1)),
        (["Hips", "LHipJoint", "RHipJoint"], (0, 2, 1)),
        (["root", "L_hip", "R_hip"], (0, 2, 1)),
        (["root", "upperarm.L", "upperarm.R"], (0, 2, 1)),
        (["Hips", "Foot_L", "Foot_R"], (0, 2, 1)),
    ],
)
def test_joint_pairs_are_found_by_the_usual_side_markers(names, expected):
    sk = _skeleton(names, [-1, 0, 0], [(0, 1, 0), (0.1, 0, 0), (-0.1, 0, 0)])
    assert mirror_pairs(sk) == expected


def test_centre_joints_with_side_like_letters_are_not_paired():
    sk = _skeleton(["Hips", "LowerBack", "Left", "Right"], [-1, 0, 0, 0], np.zeros((4, 3)))
    assert mirror_pairs(sk) == (0, 1, 3, 2)


def test_a_skeleton_without_pairs_or_with_pairs_at_unmirrored_places_is_refused():
    with pytest.raises(ValueError, match="no left/right"):
        mirror_pairs(_skeleton(["a", "b"], [-1, 0], np.zeros((2, 3))))
    crooked = _skeleton(["Hips", "Leg_L", "Leg_R", "Foot_L"], [-1, 0, 0, 2], np.zeros((4, 3)))
    with pytest.raises(ValueError, match="Foot_L"):
        mirror_pairs(crooked)


def _random_motion(sk, T=20, seed=0):
    g = torch.Generator().manual_seed(seed)
    R = axis_angle_to_matrix(0.6 * torch.randn(T, sk.num_joints, 3, generator=g, dtype=torch.float64))
    p = torch.randn(T, 3, generator=g, dtype=torch.float64) * 0.3
    return R, p


def test_mirrored_joints_are_where_the_reflected_partners_are_even_with_unlike_frames():
    sk = _legs()
    mirror = Mirror(sk)
    R, p = _random_motion(sk)
    R2, p2 = mirror(R, p)
    off = torch.as_tensor(sk.offsets)
    _, world = forward_kinematics(R, p, off, sk.parents)
    _, world2 = forward_kinematics(R2, p2, off, sk.parents)
    M = torch.as_tensor(world_reflection(sk, (0, 0, 1)))
    torch.testing.assert_close(world2, world[:, list(mirror.partner)] @ M.T, atol=1e-9, rtol=0)
    assert torch.allclose(torch.det(R2), torch.ones(()).double(), atol=1e-9)  # proper rotations
    R3, p3 = mirror(R2, p2)  # a symmetric rig mirrors back to the original
    torch.testing.assert_close(R3, R, atol=1e-9, rtol=0)
    torch.testing.assert_close(p3, p, atol=1e-12, rtol=0)


def test_the_reflection_is_through_the_plane_of_up_and_forward():
    M = world_reflection(_legs(), (0, 0, 1))
    np.testing.assert_allclose(M, np.diag([-1.0, 1.0, 1.0]), atol=1e-12)
    M = world_reflection(_legs(), (1, 0, 0))
    np.testing.assert_allclose(M, np.diag([1.0, 1.0, -1.0]), atol=1e-12)
