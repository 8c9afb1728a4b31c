import numpy as np
import pytest
import torch

from nemf_core.errors import TaskInputError
from nemf_core.io import bvh
from nemf_core.io.keyframes import Keyframes
from nemf_core.motion.axes import skeleton_to_up_axis, to_up_axis
from nemf_core.motion.motion import Motion
from nemf_core.motion.ops import resample
from nemf_core.motion.skeleton import Skeleton
from nemf_core.rig.presets import PRESETS
from nemf_core.rig.retarget import bind
from nemf_core.rig.rigmap import resolve_rig
from nemf_core.rig.stock import stock_skeleton
from nemf_core.rotations import (
    axis_angle_to_matrix,
    matrix_to_axis_angle,
    matrix_to_quat,
    quat_conjugate,
    quat_multiply,
    quat_to_matrix,
)
from tests.rig.conftest import world_positions

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def _angles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Geodesic angles (radians) between quaternion arrays (..., 4), precise near zero."""
    a, b = np.broadcast_arrays(a, b)
    r = quat_multiply(quat_conjugate(torch.from_numpy(a)), torch.from_numpy(b)).numpy()
    return 2.0 * np.arctan2(np.linalg.norm(r[..., 1:], axis=-1), np.abs(r[..., 0]))


def _binding(model, preset, reference=None, **stock):
    user = stock_skeleton(model, preset, **stock)
    return bind(user, model, resolve_rig(user, model), reference)


@pytest.fixture(params=["synthetic", pytest.param("real", marks=pytest.mark.real_data)])
def take(request) -> Motion:
    """A take on the model's skeleton: the synthetic one, and the real one when the data is there."""
    return request.getfixturevalue(f"{request.param}_take")


def test_the_model_rig_is_bound_as_identity_and_copied_exactly(model_skeleton, synthetic_take):
    b = bind(model_skeleton, model_skeleton, resolve_rig(model_skeleton, model_skeleton))
    assert b.identity and b.scale == 1.0
    out = b.to_model(synthetic_take)
    assert np.array_equal(out.rotations, synthetic_take.rotations)
    assert np.array_equal(out.root_positions, synthetic_take.root_positions)
    assert np.array_equal(b.from_model(out).rotations, synthetic_take.rotations)


def test_the_model_rig_in_centimetres_and_z_up_only_changes_units_and_axes(model_skeleton, synthetic_take):
    user = skeleton_to_up_axis(model_skeleton.scaled(100.0, "cm"), "z")
    b = bind(user, model_skeleton, resolve_rig(user, model_skeleton))
    assert b.identity
    on_user = b.from_model(synthetic_take)
    assert on_user.skeleton is user
    expected = to_up_axis(synthetic_take.to_units("cm"), "z")
    np.testing.assert_allclose(on_user.root_positions, expected.root_positions, atol=1e-12)
    assert _angles(on_user.rotations, expected.rotations).max() < 1e-7
    back = b.to_model(on_user)
    np.testing.assert_allclose(back.root_positions, synthetic_take.root_positions, atol=1e-12)


def test_the_raw_rig_with_its_static_root_converts_to_the_model(model_skeleton, reference, take):
    """The raw files' 22 joints (a static joint_Root above Hips, centimetres): the same rest pose, so the
    reference is not used and the model's motion comes back as it was."""
    raw = Skeleton(
        names=("joint_Root", *model_skeleton.names),
        parents=(-1, *(p + 1 for p in model_skeleton.parents)),
        offsets=np.vstack([np.zeros(3), model_skeleton.offsets]) * 100.0,
        units="cm",
    )
    b = bind(raw, model_skeleton, resolve_rig(raw, model_skeleton), reference)
    assert not b.identity and np.allclose(b.alignments, np.eye(3), atol=1e-12)
    rotations = np.concatenate([np.broadcast_to(IDENTITY, (take.num_frames, 1, 4)), take.rotations], axis=1)
    root = (take.root_positions - model_skeleton.offsets[0]) * 100.0
    out = b.to_model(Motion(raw, rotations, root, take.fps))
    assert _angles(out.rotations, take.rotations).max() < 1e-7
    np.testing.assert_allclose(out.root_positions, take.root_positions, atol=1e-9)
    on_raw = b.from_model(take)
    np.testing.assert_allclose(world_positions(on_raw)[:, 1:], world_positions(take), atol=1e-9)


@pytest.mark.real_data
def test_a_raw_dataset_file_comes_to_the_model_as_the_dataset_prepares_it(
    model_skeleton, reference, bandai_bvh_texts
):
    """A raw BVH (joint_Root above Hips, centimetres, the root motion on Hips' channels) through the
    model's own preset gives what the dataset adapter gives, joint for joint."""
    from nemf_core.adapters.bandai import BandaiNamcoAdapter

    raw = bvh.loads(bandai_bvh_texts[0]).frames(0, 60)
    b = bind(raw.skeleton, model_skeleton, resolve_rig(raw.skeleton, model_skeleton), reference)
    assert b.rig_map.preset == "model"
    out = b.to_model(raw)
    prepared = BandaiNamcoAdapter().prepare(raw)
    assert _angles(out.rotations, prepared.rotations).max() < 1e-6
    np.testing.assert_allclose(world_positions(out), world_positions(prepared), atol=1e-6)


ROUND_TRIPS = [
    ("mixamo", {}),
    ("unreal", {"up_axis": "z"}),
    ("cmu", {"pose": "A", "units": "in"}),
    ("lafan1", {"units": "m", "euler_order": "XYZ"}),
    ("smpl", {"pose": "A", "units": "m", "up_axis": "z", "euler_order": "YXZ"}),
    ("model", {"pose": "A"}),
]


@pytest.mark.parametrize("preset,stock", ROUND_TRIPS, ids=[p for p, _ in ROUND_TRIPS])
@pytest.mark.parametrize("with_reference", [True, False], ids=["reference", "rest"])
def test_model_to_rig_to_model_is_exact(
    model_skeleton, reference, synthetic_take, preset, stock, with_reference
):
    b = _binding(model_skeleton, preset, reference if with_reference else None, **stock)
    on_user = b.from_model(synthetic_take)
    assert on_user.skeleton is b.user and on_user.fps == synthetic_take.fps
    back = b.to_model(on_user)
    assert back.skeleton is model_skeleton
    assert _angles(back.rotations, synthetic_take.rotations).max() < 1e-6
    np.testing.assert_allclose(world_positions(back), world_positions(synthetic_take), atol=1e-7)


REAL_RIGS = [
    ("mixamo", {}, None),
    ("unreal", {"up_axis": "z"}, None),
    ("cmu", {}, None),
    ("cmu", {"pose": "A", "units": "in", "up_axis": "z", "euler_order": "XYZ"}, 120.0),
    ("smpl", {"pose": "A"}, None),
]


@pytest.mark.real_data
@pytest.mark.parametrize(
    "preset,stock,fps", REAL_RIGS, ids=["mixamo", "unreal-zup", "cmu", "cmu-a-in-zup-xyz-120", "smpl-a"]
)
def test_a_real_take_round_trips_through_a_rig_and_its_bvh_file(
    model_skeleton, reference, real_take, preset, stock, fps
):
    """Model -> rig -> BVH text -> rig -> model: within 0.5 degrees (all 21 joints) and 0.5 cm (every joint)."""
    take = resample(real_take, fps) if fps else real_take
    b = _binding(model_skeleton, preset, reference, **stock)
    on_user = b.from_model(take)
    read = bvh.loads(bvh.dumps(on_user), units=b.user.units, up_axis=b.user.up_axis)
    assert read.skeleton.names == b.user.names and read.skeleton.euler_orders == b.user.euler_orders
    back = b.to_model(read)
    assert back.fps == take.fps and back.num_frames == take.num_frames
    assert np.degrees(_angles(back.rotations, take.rotations)).max() < 0.5
    assert np.abs(world_positions(back) - world_positions(take)).max() < 0.005


@pytest.mark.real_data
@pytest.mark.parametrize("preset", [p for p in PRESETS if p != "model"])
def test_the_rig_joints_follow_the_model_joints(model_skeleton, reference, real_take, preset):
    """World positions of the mapped user joints, scaled by s, are the model's within 2 cm (the spread
    spine joints bend the chain a little differently); an A pose and inches change nothing."""
    b = _binding(model_skeleton, preset, reference, pose="A", units="in")
    on_user = world_positions(b.from_model(real_take))[:, list(b.user_index)]
    assert np.abs(on_user * b.scale - world_positions(real_take)).max() < 0.02


def _insert_spine1(model: Skeleton, scale: float) -> tuple[Skeleton, list[int]]:
    """The model's rig renamed to LaFAN1's names, with ``Spine1`` halfway along the chest bone, every
    length times ``scale``, in centimetres; and for each user joint its model joint (-1 for Spine1)."""
    names = [PRESETS["lafan1"].candidates[n][0] for n in model.names]
    spine, chest = model.index("Spine"), model.index("Chest")
    order = list(range(chest)) + [-1] + list(range(chest, model.num_joints))
    new = {m: i for i, m in enumerate(order)}
    parents = []
    for m in order:
        if m < 0:
            parents.append(new[spine])
        elif m == chest:
            parents.append(new[-1])
        else:
            parents.append(new[model.parents[m]] if model.parents[m] >= 0 else -1)
    offsets = np.array([model.offsets[chest] / 2 if m in (-1, chest) else model.offsets[m] for m in order])
    user = Skeleton(
        names=tuple("Spine1" if m < 0 else names[m] for m in order),
        parents=tuple(parents),
        offsets=offsets * scale * 100.0,
        units="cm",
    )
    return user, order


def test_an_independent_rig_with_an_extra_joint_and_other_lengths_gives_the_take_back(
    model_skeleton, reference, take
):
    """A rig made by hand: LaFAN1 names, an extra Spine1 at rest, bones 10 % longer, centimetres. Its
    motion has the take's world pose (scaled), and to_model gives the take's joint positions back."""
    user, order = _insert_spine1(model_skeleton, 1.1)
    rotations = np.stack(
        [
            np.broadcast_to(IDENTITY, take.rotations[:, 0].shape) if m < 0 else take.rotations[:, m]
            for m in order
        ],
        1,
    )
    motion = Motion(user, rotations, take.root_positions * 110.0, take.fps)
    b = bind(user, model_skeleton, resolve_rig(user, model_skeleton), reference)
    assert b.rig_map.preset == "lafan1" and b.scale == pytest.approx(1 / 1.1)
    back = b.to_model(motion)
    np.testing.assert_allclose(world_positions(back), world_positions(take), atol=1e-6)


def test_an_a_pose_rig_whose_motion_is_built_by_hand_gives_the_take_back(model_skeleton, take):
    """The model's rig with its arms turned 45 degrees at the shoulders in the rest offsets, and a motion
    built on it to put every joint where the take has it: to_model gives the take back."""
    W = {}
    offsets = model_skeleton.offsets.copy()
    rotations = take.rotations.copy()
    for side, sign in (("L", 1.0), ("R", -1.0)):
        Wm = axis_angle_to_matrix(torch.tensor([0.0, 0.0, -sign * np.pi / 4], dtype=torch.float64))
        W[side] = Wm
        arm = [model_skeleton.index(f"{n}_{side}") for n in ("UpperArm", "LowerArm", "Hand")]
        for j in arm[1:]:
            offsets[j] = Wm.numpy() @ offsets[j]
        R = quat_to_matrix(torch.from_numpy(take.rotations[:, arm]))
        R = torch.cat([R[:, :1] @ Wm.T, Wm @ R[:, 1:] @ Wm.T], dim=1)
        rotations[:, arm] = matrix_to_quat(R).numpy()
    user = model_skeleton.replace(offsets=offsets)
    motion = Motion(user, rotations, take.root_positions, take.fps)
    assert np.allclose(world_positions(motion), world_positions(take), atol=1e-9)
    b = bind(user, model_skeleton, resolve_rig(user, model_skeleton))
    assert not b.identity
    back = b.to_model(motion)
    np.testing.assert_allclose(world_positions(back), world_positions(take), atol=1e-6)
    assert _angles(back.rotations, take.rotations).max() < 1e-6


def test_a_users_knee_bend_reaches_the_model_as_the_datas_knee_bend(model_skeleton, reference):
    """With the reference pose, bending both of a T-posed Mixamo rig's knees reaches the model as the
    data's knee bends: about the knees' local +y on both legs (the rest-pose arc turns the right one)."""
    b = _binding(model_skeleton, "mixamo", reference)
    q = np.broadcast_to(IDENTITY, (1, b.user.num_joints, 4)).copy()
    bend = matrix_to_quat(
        axis_angle_to_matrix(torch.tensor([np.radians(30.0), 0.0, 0.0], dtype=torch.float64))
    )
    for name in ("mixamorig:LeftLeg", "mixamorig:RightLeg"):
        q[0, b.user.index(name)] = bend.numpy()
    out = b.to_model(Motion(b.user, q, np.zeros((1, 3)), 30.0))
    for knee in ("LowerLeg_L", "LowerLeg_R"):
        v = matrix_to_axis_angle(
            quat_to_matrix(torch.from_numpy(out.rotations[0, model_skeleton.index(knee)]))
        ).numpy()
        assert np.degrees(np.linalg.norm(v)) == pytest.approx(30.0, abs=0.5)
        assert v[1] / np.linalg.norm(v) > 0.95, knee


def test_path_joints_share_the_rotation_and_co_located_ones_stay_at_rest(
    model_skeleton, reference, synthetic_take
):
    cmu = _binding(model_skeleton, "cmu", reference)
    on_cmu = cmu.from_model(synthetic_take)
    neck1, head = cmu.user.index("Neck1"), cmu.user.index("Head")
    assert _angles(on_cmu.rotations[:, neck1], on_cmu.rotations[:, head]).max() < 1e-9
    assert _angles(on_cmu.rotations[:, neck1], IDENTITY).max() > 0.05
    for name in ("LHipJoint", "RHipJoint", "LowerBack"):
        assert np.allclose(on_cmu.rotations[:, cmu.user.index(name)], IDENTITY)
    unreal = _binding(model_skeleton, "unreal", reference)
    on_ue = unreal.from_model(synthetic_take)
    s2, s3 = unreal.user.index("spine_02"), unreal.user.index("spine_03")
    assert _angles(on_ue.rotations[:, s2], on_ue.rotations[:, s3]).max() < 1e-9


def test_off_path_joints_keep_the_source_or_rest_and_the_root_is_solved(
    model_skeleton, reference, synthetic_take
):
    b = _binding(model_skeleton, "unreal", reference)
    T = synthetic_take.num_frames
    g = torch.Generator().manual_seed(3)
    source_q = matrix_to_quat(
        axis_angle_to_matrix(0.4 * torch.randn(T, b.user.num_joints, 3, generator=g, dtype=torch.float64))
    )
    source = Motion(b.user, source_q.numpy(), np.zeros((T, 3)), synthetic_take.fps)
    plain, kept = b.from_model(synthetic_take), b.from_model(synthetic_take, source=source)
    for name in ("root", "upperarm_twist_01_l", "upperarm_twist_01_r"):
        j = b.user.index(name)
        assert np.allclose(plain.rotations[:, j], IDENTITY)
        assert _angles(kept.rotations[:, j], source.rotations[:, j]).max() < 1e-9
    hips = b.user.index("pelvis")
    for motion in (plain, kept):  # the pelvis lands where the model's hips are, whatever the root does
        at = world_positions(motion)[:, hips] * b.scale
        np.testing.assert_allclose(at, world_positions(synthetic_take)[:, 0], atol=1e-9)
        assert _angles(b.to_model(motion).rotations, synthetic_take.rotations).max() < 1e-6
    with pytest.raises(TaskInputError, match="frames"):
        b.from_model(synthetic_take, source=source.frames(0, 5))
    with pytest.raises(TaskInputError, match="skeleton"):
        b.to_model(synthetic_take)


def _keyframes(motion: Motion, frames: list[int], mask: np.ndarray, root_mask: np.ndarray) -> Keyframes:
    rotations = np.where(mask[..., None], motion.rotations[frames], IDENTITY)
    return Keyframes(
        motion.skeleton,
        motion.fps,
        motion.num_frames,
        np.array(frames),
        rotations,
        mask,
        motion.root_positions[frames],
        root_mask,
        units=motion.skeleton.units,
    )


def test_keyframes_come_to_the_model_with_the_joints_they_fully_give(
    model_skeleton, reference, synthetic_take
):
    b = _binding(model_skeleton, "unreal", reference, up_axis="z")
    on_user = b.from_model(synthetic_take)
    names = b.user.index
    mask = np.ones((4, b.user.num_joints), dtype=bool)
    mask[1, names("spine_02")] = False  # Chest depends on spine_02 and spine_03
    mask[1, names("upperarm_twist_01_l")] = False  # off every path: no model joint depends on it
    mask[2, names("root")] = False  # above the hips: the hips count it at rest, the root position needs it
    mask[3] = False
    mask[3, names("calf_l")] = True
    kf = _keyframes(on_user, [0, 10, 20, 30], mask, np.array([True, False, True, True]))
    out = b.keyframes_to_model(kf)
    assert (
        out.skeleton is model_skeleton and out.length == kf.length and np.array_equal(out.frames, kf.frames)
    )
    model_names = list(model_skeleton.names)
    assert out.rotation_mask[0].all() and out.root_mask[0]
    assert [model_names[m] for m in np.flatnonzero(~out.rotation_mask[1])] == ["Chest"]
    assert out.rotation_mask[2].all() and not out.root_mask[2]
    assert [model_names[m] for m in np.flatnonzero(out.rotation_mask[3])] == ["LowerLeg_L"]
    assert not out.root_mask[1] and not out.root_mask[3]
    full = b.to_model(on_user.frames(0, 1))
    assert _angles(out.rotations[0], full.rotations[0]).max() < 1e-9
    np.testing.assert_allclose(out.root_positions[0], full.root_positions[0], atol=1e-9)
    given = out.rotation_mask[1:3]
    assert _angles(out.rotations[1:3][given], synthetic_take.rotations[[10, 20]][given]).max() < 1e-6


def test_keyframes_of_a_rig_rooted_at_its_hips_keep_the_root_mask(model_skeleton, synthetic_take):
    b = _binding(model_skeleton, "mixamo")
    on_user = b.from_model(synthetic_take)
    mask = np.ones((2, b.user.num_joints), dtype=bool)
    kf = _keyframes(on_user, [0, 5], mask, np.array([False, True]))
    out = b.keyframes_to_model(kf)
    assert out.root_mask.tolist() == [False, True]
    np.testing.assert_allclose(out.root_positions[1], synthetic_take.root_positions[5], atol=1e-9)


def _steps(q: np.ndarray) -> np.ndarray:
    """(T - 1, J) angle between consecutive frames."""
    return _angles(q[1:], q[:-1])


def test_restored_keys_are_exact_and_fade_in_without_a_pop(model_skeleton, reference, synthetic_take):
    b = _binding(model_skeleton, "mixamo", reference)
    result = b.from_model(synthetic_take)
    T, J = result.num_frames, result.skeleton.num_joints
    g = torch.Generator().manual_seed(5)
    axes = torch.randn(J, 3, generator=g, dtype=torch.float64)
    nudge = axis_angle_to_matrix(axes / axes.norm(dim=-1, keepdim=True) * np.radians(3.0))
    wanted = matrix_to_quat(quat_to_matrix(torch.from_numpy(result.rotations)) @ nudge).numpy()
    frames = [6, 18, 34]
    mask = np.zeros((3, J), dtype=bool)
    mask[:, : J // 2] = True
    mask[1, J // 2 :] = True  # the other joints keyed once
    kf = Keyframes(
        result.skeleton,
        result.fps,
        T,
        np.array(frames),
        np.where(mask[..., None], wanted[frames], IDENTITY),
        mask,
        result.root_positions[frames] + np.array([2.0, 0.0, -1.5]),
        np.array([True, False, True]),
        units="cm",
    )
    restored = b.restore_keys(result, kf)
    for k, f in enumerate(frames):
        assert np.array_equal(restored.rotations[f, mask[k]], kf.rotations[k, mask[k]])
    assert np.array_equal(restored.root_positions[[6, 34]], kf.root_positions[[0, 2]])
    own, after = _steps(result.rotations), _steps(restored.rotations)
    assert (after <= own + np.radians(1.0)).all()  # the 3 degree corrections spread over several frames
    popped = result.rotations.copy()
    for k, f in enumerate(frames):
        popped[f, mask[k]] = kf.rotations[k, mask[k]]
    assert (_steps(popped) > own + np.radians(1.0)).any()  # overwriting the keys alone would pop
    root_steps = np.linalg.norm(np.diff(restored.root_positions, axis=0), axis=-1)
    own_root = np.linalg.norm(np.diff(result.root_positions, axis=0), axis=-1)
    assert (root_steps <= own_root + 0.7).all()  # 2.5 cm eased in over 6 frames
    far = np.arange(T) > 34 + 6
    assert np.array_equal(restored.root_positions[far], result.root_positions[far])
    with pytest.raises(TaskInputError, match="frames"):
        b.restore_keys(result.frames(0, T - 1), kf)
