import pytest

from nemf_core.rig.presets import MODEL_JOINTS, PRESETS, normalize_name
from nemf_core.rig.stock import stock_skeleton


@pytest.mark.parametrize(
    "name,expected",
    [
        ("mixamorig:Hips", "hips"),
        ("mixamorig1:LeftArm", "leftarm"),
        ("Armature|Hips", "hips"),
        ("rig|char:spine_01", "spine_01"),
        ("LeftUpLeg", "leftupleg"),
    ],
)
def test_names_compare_without_namespace_and_case(name, expected):
    assert normalize_name(name) == expected


def test_every_preset_names_every_model_joint_and_the_model_comes_first():
    assert list(PRESETS)[0] == "model"
    assert set(PRESETS) == {"model", "mixamo", "unreal", "cmu", "lafan1", "smpl"}
    for preset in PRESETS.values():
        assert set(preset.candidates) == set(MODEL_JOINTS), preset.name
        assert all(preset.candidates[m] for m in MODEL_JOINTS)


@pytest.mark.parametrize(
    "preset,model_joint,user_joint",
    [
        ("mixamo", "Chest", "mixamorig:Spine2"),
        ("mixamo", "UpperArm_L", "mixamorig:LeftArm"),
        ("mixamo", "Toes_R", "mixamorig:RightToeBase"),
        ("unreal", "Chest", "spine_03"),
        ("unreal", "Shoulder_R", "clavicle_r"),
        ("cmu", "Spine", "Spine"),
        ("cmu", "Chest", "Spine1"),
        ("lafan1", "Chest", "Spine2"),
        ("lafan1", "Toes_L", "LeftToe"),
        ("smpl", "Chest", "spine3"),
        ("smpl", "Toes_L", "left_foot"),
        ("smpl", "UpperArm_L", "left_shoulder"),
        ("model", "Toes_R", "Toes_R"),
    ],
)
def test_a_preset_matches_its_stock_rig(model_skeleton, preset, model_joint, user_joint):
    found = PRESETS[preset].match(stock_skeleton(model_skeleton, preset))
    assert set(found) == set(MODEL_JOINTS)
    assert found[model_joint] == user_joint


def test_unreal_takes_the_highest_spine_present(model_skeleton):
    ue4 = stock_skeleton(model_skeleton, "unreal")
    ue5 = ue4.replace(
        names=tuple({"spine_03": "spine_05", "spine_02": "spine_03"}.get(n, n) for n in ue4.names)
    )
    assert PRESETS["unreal"].match(ue5)["Chest"] == "spine_05"


def test_extras_tell_a_mixamo_rig_from_the_cmu_names_it_also_fits(model_skeleton):
    rig = stock_skeleton(model_skeleton, "mixamo")
    assert set(PRESETS["cmu"].match(rig)) == set(MODEL_JOINTS)  # CMU's names fit too (Chest -> Spine1)
    assert PRESETS["mixamo"].known(rig) == rig.num_joints
    assert PRESETS["cmu"].known(rig) < rig.num_joints


def test_a_static_root_counts_as_known(model_skeleton):
    rig = stock_skeleton(model_skeleton, "unreal")
    assert PRESETS["unreal"].known(rig) == rig.num_joints
