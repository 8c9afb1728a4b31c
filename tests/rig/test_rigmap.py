import json

import numpy as np
import pytest

from nemf_core.errors import MotionFormatError, RigMapError, TaskInputError
from nemf_core.io.formats import MAX_RIG_MAP_ENTRIES
from nemf_core.motion.skeleton import Skeleton
from nemf_core.rig.presets import PRESETS
from nemf_core.rig.rigmap import load_rig_map, resolve_rig
from nemf_core.rig.stock import stock_skeleton


def _renamed(sk: Skeleton, names: dict[str, str]) -> Skeleton:
    return sk.replace(names=tuple(names.get(n, n) for n in sk.names))


def _without(sk: Skeleton, drop: set[str]) -> Skeleton:
    """``sk`` less the joints in ``drop`` and everything below them."""
    gone = set()
    for j, (n, p) in enumerate(zip(sk.names, sk.parents)):
        if n in drop or p in gone:
            gone.add(j)
    keep = [j for j in range(sk.num_joints) if j not in gone]
    new = {j: i for i, j in enumerate(keep)}
    ends = [e for e, p in enumerate(sk.end_site_parents) if p in new]
    return sk.replace(
        names=tuple(sk.names[j] for j in keep),
        parents=tuple(new[sk.parents[j]] if sk.parents[j] >= 0 else -1 for j in keep),
        offsets=sk.offsets[keep],
        euler_orders=tuple(sk.euler_orders[j] for j in keep),
        end_site_parents=tuple(new[sk.end_site_parents[e]] for e in ends),
        end_sites=sk.end_sites[ends],
    )


@pytest.mark.parametrize("preset", list(PRESETS))
def test_auto_detects_each_preset_on_its_stock_rig(model_skeleton, preset):
    rig = stock_skeleton(model_skeleton, preset, pose="A", units="in", up_axis="z")
    found = resolve_rig(rig, model_skeleton)
    assert found.preset == preset
    assert found.joints == PRESETS[preset].match(rig)
    assert resolve_rig(rig, model_skeleton, preset) == found


def test_the_model_and_the_raw_files_with_their_static_root_are_the_model_rig(model_skeleton):
    assert resolve_rig(model_skeleton, model_skeleton).preset == "model"
    raw = Skeleton(
        names=("joint_Root", *model_skeleton.names),
        parents=(-1, *(p + 1 for p in model_skeleton.parents)),
        offsets=np.vstack([np.zeros(3), model_skeleton.offsets]) * 100,
        units="cm",
    )
    found = resolve_rig(raw, model_skeleton)
    assert found.preset == "model" and found.joints["Hips"] == "Hips"


def test_names_match_under_any_namespace_and_case(model_skeleton):
    rig = stock_skeleton(model_skeleton, "mixamo")
    rig = rig.replace(names=tuple(n.replace("mixamorig:", "Armature|mixamorig7:").upper() for n in rig.names))
    found = resolve_rig(rig, model_skeleton)
    assert found.preset == "mixamo"
    assert found.joints["Chest"] == "ARMATURE|MIXAMORIG7:SPINE2"


def test_a_user_map_completes_and_overrides_the_detected_preset(model_skeleton):
    rig = _renamed(stock_skeleton(model_skeleton, "mixamo"), {"mixamorig:LeftToeBase": "toe.L"})
    with pytest.raises(RigMapError):
        resolve_rig(rig, model_skeleton)
    found = resolve_rig(rig, model_skeleton, {"Toes_L": "toe.L", "Chest": "mixamorig:Spine1"})
    assert found.preset == "user"
    assert found.joints["Toes_L"] == "toe.L"
    assert found.joints["Chest"] == "mixamorig:Spine1"
    assert found.joints["Hips"] == "mixamorig:Hips"


def test_a_whole_user_map_binds_any_names(model_skeleton):
    rig = model_skeleton.replace(names=tuple(f"bone{j}" for j in range(model_skeleton.num_joints)))
    joints = {m: f"bone{j}" for j, m in enumerate(model_skeleton.names)}
    found = resolve_rig(rig, model_skeleton, joints)
    assert found.preset == "user" and found.joints == joints


def test_a_rig_missing_joints_names_exactly_those_the_closest_preset_and_the_format(model_skeleton):
    rig = _without(
        stock_skeleton(model_skeleton, "mixamo"), {"mixamorig:LeftToeBase", "mixamorig:RightToeBase"}
    )
    with pytest.raises(RigMapError) as caught:
        resolve_rig(rig, model_skeleton)
    err = caught.value
    assert isinstance(err, TaskInputError)
    assert err.unmapped == ["Toes_L", "Toes_R"]
    assert err.preset == "mixamo"
    message = str(err)
    assert "Toes_L, Toes_R" in message and "'mixamo'" in message
    assert '{"Hips": "<your root joint>", "Spine": "...", ...}' in message


def test_a_rig_no_preset_knows_says_so(model_skeleton):
    rig = model_skeleton.replace(names=tuple(f"bone{j}" for j in range(model_skeleton.num_joints)))
    with pytest.raises(RigMapError) as caught:
        resolve_rig(rig, model_skeleton)
    assert caught.value.unmapped == list(model_skeleton.names)
    assert caught.value.preset is None


def test_a_forced_preset_that_does_not_fit_fails(model_skeleton):
    with pytest.raises(RigMapError) as caught:
        resolve_rig(stock_skeleton(model_skeleton, "cmu"), model_skeleton, "lafan1")
    assert caught.value.unmapped == ["Chest", "Toes_L", "Toes_R"]
    with pytest.raises(RigMapError, match="unknown rig preset 'maya'"):
        resolve_rig(model_skeleton, model_skeleton, "maya")


@pytest.mark.parametrize(
    "joints,message",
    [
        ({"Foot_L": "LowerLeg_L", "LowerLeg_L": "Foot_L"}, "nearest mapped joint above it"),
        ({"Toes_L": "Foot_L"}, "both map to 'Foot_L'"),
        ({"Toes_L": "Nose"}, "no joint 'Nose'"),
        ({"Tail": "Hips"}, "'Tail' is not a model joint"),
        ({"Neck": "Shoulder_L", "Shoulder_L": "Neck"}, "nearest mapped joint above it"),
    ],
)
def test_a_user_map_that_breaks_the_rules_is_refused(model_skeleton, joints, message):
    with pytest.raises(RigMapError, match=message):
        resolve_rig(model_skeleton, model_skeleton, joints)


def test_rig_map_files_are_read_with_errors_naming_the_place(tmp_path):
    good = tmp_path / "map.json"
    good.write_text(json.dumps({"Hips": "pelvis", "Spine": "spine_01"}))
    assert load_rig_map(good) == {"Hips": "pelvis", "Spine": "spine_01"}
    bad = tmp_path / "bad.json"
    bad.write_text('{\n "Hips": "pelvis",\n}')
    with pytest.raises(MotionFormatError) as caught:
        load_rig_map(bad)
    assert caught.value.line == 3
    bad.write_text('["Hips"]')
    with pytest.raises(MotionFormatError, match="JSON object") as caught:
        load_rig_map(bad)
    assert caught.value.field == "$"
    bad.write_text('{"Hips": 3}')
    with pytest.raises(MotionFormatError) as caught:
        load_rig_map(bad)
    assert caught.value.field == "Hips"


# --- hostile maps (issue 27, item 2) -----------------------------------------------------------------


def test_a_map_of_more_entries_than_the_limit_is_refused_by_its_size(model_skeleton):
    """250,000 unknown joints made a 146 MB message (each repeated the model's joint names)."""
    rig = {f"j{i:06d}": "Hips" for i in range(250_000)}
    with pytest.raises(RigMapError) as caught:
        resolve_rig(model_skeleton, model_skeleton, rig)
    message = str(caught.value)
    assert (
        f"250,000 entries, more than the limit of {MAX_RIG_MAP_ENTRIES:,}" in message and len(message) < 400
    )


def test_keys_that_are_not_model_joints_make_one_problem_of_bounded_length(model_skeleton):
    rig = {f"j{i:03d}": "Hips" for i in range(MAX_RIG_MAP_ENTRIES)}
    with pytest.raises(RigMapError) as caught:
        resolve_rig(model_skeleton, model_skeleton, rig)
    message = str(caught.value)
    assert (
        "'j000', 'j001'" in message
        and f"and {MAX_RIG_MAP_ENTRIES - 10:,} more are not model joints" in message
    )
    assert message.count("Shoulder_L") == 1 and len(message) < 1_500


def test_a_huge_value_is_shown_briefly(model_skeleton):
    with pytest.raises(RigMapError) as caught:
        resolve_rig(model_skeleton, model_skeleton, {"Hips": "x" * 4_000_000})
    assert "'Hips' -> 'xxx" in str(caught.value) and len(str(caught.value)) < 1_000


def test_each_value_is_looked_up_without_going_through_the_rigs_joints(model_skeleton, monkeypatch):
    """Values matched by normalized name normalized every joint of the rig for each entry (entries x
    joints); the rig's names are normalized once."""
    from nemf_core.rig import rigmap

    extra = 1_000
    rig = model_skeleton.replace(
        names=(*model_skeleton.names, *(f"finger{i}" for i in range(extra))),
        parents=(*model_skeleton.parents, *([0] * extra)),
        offsets=np.vstack([model_skeleton.offsets, np.full((extra, 3), 0.01)]),
        euler_orders=(),
    )
    found = resolve_rig(rig, model_skeleton, {m: m.upper() for m in model_skeleton.names})
    assert found.joints == {m: m for m in model_skeleton.names}  # matched by normalized name
    calls = []
    normalize = rigmap.normalize_name
    monkeypatch.setattr(rigmap, "normalize_name", lambda n: calls.append(n) or normalize(n))
    with pytest.raises(RigMapError, match="the rig has no joint 'nosuch0'"):
        resolve_rig(rig, model_skeleton, {m: f"nosuch{j}" for j, m in enumerate(model_skeleton.names)})
    assert len(calls) <= rig.num_joints + model_skeleton.num_joints  # not 21 x 1,021


def test_a_rig_map_file_of_more_entries_than_the_limit_is_refused(tmp_path):
    path = tmp_path / "map.json"
    path.write_text(json.dumps({f"j{i}": "x" for i in range(MAX_RIG_MAP_ENTRIES + 1)}))
    with pytest.raises(MotionFormatError, match=f"at most {MAX_RIG_MAP_ENTRIES:,} entries") as caught:
        load_rig_map(path)
    assert caught.value.field == "$"
