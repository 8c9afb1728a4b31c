"""The add-on's bpy-free conversions (``nemf_blender.convert``): Blender's bone conventions against the
service's, checked with the core's readers and forward kinematics."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from nemf_blender import convert
from nemf_blender.convert import ConversionError, Pose, RestBone

from nemf_core.io import json_motion
from nemf_core.io import keyframes as keyframes_io
from nemf_core.motion.kinematics import forward_kinematics
from nemf_core.rotations import quat_to_matrix

Z_TO_Y = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # (x, y, z) Z up -> (x, z, -y) Y up


def random_quat(rng) -> tuple:
    return convert.quat_normalized(rng.normal(size=4))


def matrix(q) -> np.ndarray:
    return quat_to_matrix(torch.tensor(q, dtype=torch.float64)).numpy()


def chain(rng, up_axis: str = "z", metres_per_unit: float = 1.0):
    """A hips bone with a spine of two bones and a leg, random rest orientations, Z up heads."""
    heads = {"Hips": (0.1, -0.2, 0.9), "Spine": (0.1, -0.2, 1.05), "Chest": (0.1, -0.15, 1.3)}
    heads["Leg"] = (0.2, -0.2, 0.85)
    parents = {"Hips": None, "Spine": "Hips", "Chest": "Spine", "Leg": "Hips"}
    bones = [
        RestBone(n, parents[n], heads[n], tuple(np.add(heads[n], (0.0, 0.0, 0.1))), random_quat(rng))
        for n in ("Hips", "Spine", "Chest", "Leg")
    ]
    return convert.rig_of(bones, metres_per_unit, up_axis), bones


def blender_fk(bones: list[RestBone], pose: Pose, metres_per_unit: float) -> tuple[dict, dict]:
    """Armature-space rotations and head positions (metres) of posed bones as Blender computes them:
    G = G_parent R_parent^-1 R Q, head = head_parent + G_parent R_parent^-1 (h - h_parent), root h + R l."""
    G, heads = {}, {}
    by_name = {b.name: b for b in bones}
    for b in bones:
        R, Q = matrix(b.rotation), matrix(pose.rotations[b.name])
        if b.parent is None:
            G[b.name] = R @ Q
            heads[b.name] = np.array(b.head) + R @ np.array(pose.root_location)
        else:
            p = by_name[b.parent]
            to_child = G[p.name] @ matrix(p.rotation).T
            G[b.name] = to_child @ R @ Q
            heads[b.name] = heads[p.name] + to_child @ (np.array(b.head) - np.array(p.head))
    return G, {n: h * metres_per_unit for n, h in heads.items()}


def random_pose(rng, bones) -> Pose:
    return Pose({b.name: random_quat(rng) for b in bones}, tuple(rng.normal(size=3) * 0.1))


@pytest.mark.parametrize("up_axis", ["z", "y"])
def test_the_service_sees_the_pose_blender_shows(up_axis):
    rng = np.random.default_rng(1)
    k = 0.01  # an armature in centimetres
    rig, bones = chain(rng, up_axis, k)
    pose = random_pose(rng, bones)
    motion = json_motion.from_dict(convert.motion_document(rig, 24.0, [pose]))
    G_service, P_service = forward_kinematics(
        quat_to_matrix(torch.from_numpy(motion.rotations)),
        torch.from_numpy(motion.root_positions),
        torch.from_numpy(motion.local_offsets()),
        motion.skeleton.parents,
    )
    G_blender, P_blender = blender_fk(bones, pose, k)
    turn = Z_TO_Y if up_axis == "z" else np.eye(3)
    for j, b in enumerate(rig.bones):
        rest = matrix(next(x.rotation for x in bones if x.name == b.name))
        np.testing.assert_allclose(
            G_service[0, j].numpy(), turn @ G_blender[b.name] @ rest.T @ turn.T, atol=1e-9
        )
        np.testing.assert_allclose(P_service[0, j].numpy(), turn @ P_blender[b.name], atol=1e-9)


def test_basis_rotation_inverts_service_rotation():
    rng = np.random.default_rng(2)
    for _ in range(20):
        rest, q = random_quat(rng), random_quat(rng)
        back = convert.basis_rotation(rest, convert.service_rotation(rest, q))
        np.testing.assert_allclose(convert.same_hemisphere(q, back), q, atol=1e-12)


def test_root_location_inverts_root_position():
    rng = np.random.default_rng(3)
    rig, _ = chain(rng, "z", 0.01)
    loc = (3.0, -40.0, 12.5)
    np.testing.assert_allclose(convert.root_location(rig, convert.root_position(rig, loc)), loc, atol=1e-12)


def test_rest_pose_at_rest_is_the_skeleton_block():
    rig, _ = chain(np.random.default_rng(4), "z", 2.0)
    block = convert.skeleton_block(rig)
    assert block["parents"] == [-1, 0, 1, 0] and block["up_axis"] == "y"
    np.testing.assert_allclose(block["offsets"][0], [0.2, 1.8, 0.4])  # (0.1, -0.2, 0.9) Y up, doubled
    np.testing.assert_allclose(block["offsets"][1], [0.0, 0.3, 0.0], atol=1e-12)
    assert [e["joint"] for e in block["end_sites"]] == ["Chest", "Leg"]
    np.testing.assert_allclose(block["end_sites"][0]["offset"], [0.0, 0.2, 0.0], atol=1e-12)
    identity = Pose({b.name: (1.0, 0.0, 0.0, 0.0) for b in rig.bones}, (0.0, 0.0, 0.0))
    position, rotations = convert.service_pose(rig, identity)
    np.testing.assert_allclose(position, block["offsets"][0], atol=1e-12)
    np.testing.assert_allclose(rotations, [[1.0, 0.0, 0.0, 0.0]] * 4, atol=1e-12)


def test_the_main_root_is_sent_parents_first():
    def bone(name, parent):
        return RestBone(name, parent, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0, 0.0))

    bones = [bone("Leg", "Hips"), bone("IK_target", None), bone("Foot", "Leg"), bone("Hips", None)]
    bones.append(bone("Spine", "Hips"))
    assert convert.rig_of(bones).names == ["Hips", "Leg", "Foot", "Spine"]
    with pytest.raises(ConversionError, match="no bones"):
        convert.rig_of([])
    with pytest.raises(ConversionError, match="no root bone"):
        convert.rig_of([bone("A", "B"), bone("B", "A")])


def test_keyframe_document_reads_back_in_the_core():
    rng = np.random.default_rng(5)
    rig, bones = chain(rng)
    keys = {11: random_pose(rng, bones), 30: random_pose(rng, bones), 99: random_pose(rng, bones)}
    doc = convert.keyframe_document(rig, 24.0, 10, 40, keys)
    kf = keyframes_io.from_dict(doc)
    assert (kf.length, kf.fps, list(kf.frames)) == (31, 24.0, [1, 20])  # frame 99 is outside the range
    assert kf.skeleton.names == tuple(rig.names) and kf.skeleton.up_axis == "y"
    assert kf.rotation_mask.all() and kf.root_mask.all()
    position, rotations = convert.service_pose(rig, keys[30])
    np.testing.assert_allclose(kf.rotations[1], rotations, atol=1e-12)
    np.testing.assert_allclose(kf.root_positions[1], position, atol=1e-12)


def test_keyframe_document_needs_keys_in_the_range():
    rig, bones = chain(np.random.default_rng(6))
    pose = random_pose(np.random.default_rng(6), bones)
    with pytest.raises(ConversionError, match="no keys in the frame range 1-10"):
        convert.keyframe_document(rig, 24.0, 1, 10, {20: pose})
    with pytest.raises(ConversionError, match="is empty"):
        convert.keyframe_document(rig, 24.0, 10, 1, {5: pose})


def test_a_result_comes_back_as_the_poses_sent():
    rng = np.random.default_rng(7)
    rig, bones = chain(rng, "z", 0.01)
    poses = [random_pose(rng, bones) for _ in range(4)]
    doc = json_motion.to_dict(json_motion.from_dict(convert.motion_document(rig, 30.0, poses)))
    back = convert.poses_of_result(rig, {"motion": doc})  # the document's 7 decimals of metres
    for sent, got in zip(poses, back):
        np.testing.assert_allclose(got.root_location, sent.root_location, atol=1e-7 / 0.01)
        for name, q in sent.rotations.items():
            np.testing.assert_allclose(convert.same_hemisphere(q, got.rotations[name]), q, atol=1e-6)


def test_result_quaternions_stay_in_one_hemisphere():
    rig, _ = chain(np.random.default_rng(8), "y")
    flip = [[-c for c in q] for q in ([1.0, 0.0, 0.0, 0.0],) * 4]
    doc = {"joints": rig.names, "root_positions": [[0.0, 0.9, 0.0]] * 2, "rotations": [flip, flip]}
    doc["rotations"][0] = [[1.0, 0.0, 0.0, 0.0]] * 4
    poses = convert.poses_of_result(rig, doc)
    assert all(p.rotations[n][0] > 0 for p in poses for n in rig.names)


def test_results_that_do_not_fit_are_refused():
    rig, _ = chain(np.random.default_rng(9))
    ok = {"joints": rig.names, "root_positions": [[0, 1, 0]], "rotations": [[[1, 0, 0, 0]] * 4]}
    with pytest.raises(ConversionError, match=r"no values for bones \['Leg'\]"):
        convert.poses_of_result(rig, {**ok, "joints": rig.names[:3]})
    with pytest.raises(ConversionError, match="'euler', not quat_wxyz"):
        convert.poses_of_result(rig, {**ok, "rotation_format": "euler"})
    with pytest.raises(ConversionError, match="'z' up"):
        convert.poses_of_result(rig, {**ok, "skeleton": {"up_axis": "z"}})
    with pytest.raises(ConversionError, match="holds no motion"):
        convert.poses_of_result(rig, {"motions": []})


def test_units_of_a_result_are_converted():
    rig, _ = chain(np.random.default_rng(10), "y")
    doc = {
        "joints": rig.names,
        "units": "cm",
        "root_positions": [[0, 150, 0]],
        "rotations": [[[1, 0, 0, 0]] * 4],
    }
    pose = convert.poses_of_result(rig, doc)[0]
    np.testing.assert_allclose(convert.root_position(rig, pose.root_location), [0, 1.5, 0], atol=1e-12)


def test_request_bodies_ask_for_metres_y_up_and_quaternions():
    body = convert.request_body("inbetween", {"k": 1}, 10, {"Hips": "pelvis"})
    assert body == {
        "keyframes": {"k": 1},
        "rig": {"Hips": "pelvis"},
        "out_units": "m",
        "out_up_axis": "y",
        "rotation_format": "quat_wxyz",
        "iterations": 10,
    }
    body = convert.request_body("reconstruct", {"m": 1}, None)
    assert body["motion"] == {"m": 1} and body["rig"] == "auto" and "iterations" not in body
    with pytest.raises(ConversionError, match="unknown task"):
        convert.request_body("dance", {}, None)


def test_rig_option_is_the_map_file_else_the_preset():
    assert convert.rig_option("mixamo", None) == "mixamo"
    assert convert.rig_option("", "") == "auto"
    assert convert.rig_option("auto", '{"Hips": "pelvis"}') == {"Hips": "pelvis"}
    with pytest.raises(ConversionError, match="not valid JSON"):
        convert.rig_option("auto", "{")
    with pytest.raises(ConversionError, match="JSON object"):
        convert.rig_option("auto", '["Hips"]')
    with pytest.raises(ConversionError, match=r"bone names; not for \['Spine'\]"):
        convert.rig_option("auto", '{"Hips": "pelvis", "Spine": 3}')


def test_key_frames_are_whole_frames_in_the_range():
    assert convert.key_frames([1.0, 5.0, 5.0, 9.4, 9.6, 20.0, 0.0], 1, 10) == [1, 5, 9, 10]


def test_up_axis_is_the_armature_axis_pointing_up():
    assert convert.up_axis_of((0.0, 0.0, 2.0)) == "z"
    assert convert.up_axis_of((0.0, 1.0, 0.01)) == "y"
    with pytest.raises(ConversionError, match="Z or Y axis up"):
        convert.up_axis_of((0.0, math.sqrt(0.5), math.sqrt(0.5)))


def test_action_names_say_the_task():
    assert convert.action_name("Walk", "inbetween") == "Walk_nemf_inbetween"
