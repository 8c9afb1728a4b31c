"""Skeleton: validation, lookups, scaling and the dict round trip."""

import numpy as np
import pytest

from nemf_core.motion.skeleton import UNIT_SCALE, Skeleton, unit_factor


def make(**changes):
    fields = dict(
        names=("root", "spine", "head", "arm"),
        parents=(-1, 0, 1, 1),
        offsets=np.array([[0.0, 90.0, 0.0], [0.0, 10.0, 0.0], [0.0, 20.0, 0.0], [15.0, 18.0, 0.0]]),
        end_site_parents=(2, 3),
        end_sites=np.array([[0.0, 8.0, 0.0], [20.0, 0.0, 0.0]]),
        euler_orders=("ZXY", "XYZ", "YZX", "ZYX"),
        units="cm",
        up_axis="y",
    )
    fields.update(changes)
    return Skeleton(**fields)


def test_valid_skeleton_exposes_its_fields():
    """A well-formed skeleton keeps its names, parents and float64 (J, 3) offsets."""
    sk = make()
    assert sk.num_joints == 4
    assert sk.names == ("root", "spine", "head", "arm")
    assert sk.offsets.dtype == np.float64 and sk.offsets.shape == (4, 3)
    assert sk.end_sites.shape == (2, 3)


def test_default_euler_orders_are_zxy():
    """Without euler_orders every joint gets ZXY."""
    assert make(euler_orders=()).euler_orders == ("ZXY",) * 4


def test_euler_orders_and_up_axis_are_normalized_to_canonical_case():
    """Orders are upper-cased and the up axis lower-cased."""
    sk = make(euler_orders=("zxy", "xyz", "yzx", "zyx"), up_axis="Z")
    assert sk.euler_orders == ("ZXY", "XYZ", "YZX", "ZYX") and sk.up_axis == "z"


def test_duplicate_names_are_rejected_and_named():
    """Two joints with one name: ValueError listing the duplicate."""
    with pytest.raises(ValueError, match=r"duplicate joint names: \['spine'\]"):
        make(names=("root", "spine", "spine", "arm"))


def test_root_must_be_joint_zero():
    """Joint 0 must have parent -1."""
    with pytest.raises(ValueError, match="must be the root"):
        make(parents=(0, 0, 1, 1))


@pytest.mark.parametrize("parents", [(-1, 0, 3, 1), (-1, 0, 2, 1), (-1, -1, 1, 1), (-1, 0, 1, 7)])
def test_parents_must_precede_children(parents):
    """A parent index at or after the child, a second root, or out of range is rejected naming the joint."""
    with pytest.raises(ValueError, match="parents must precede children"):
        make(parents=parents)


def test_parents_count_must_match_names():
    """One parent per joint."""
    with pytest.raises(ValueError, match="need 4 entries"):
        make(parents=(-1, 0, 1))


def test_euler_orders_count_must_match_names():
    """One Euler order per joint (or none)."""
    with pytest.raises(ValueError, match="need 4 entries"):
        make(euler_orders=("ZXY", "ZXY"))


def test_euler_orders_must_be_valid_orders():
    """An order that is not an Euler order is rejected when the skeleton is built, not when writing BVH."""
    with pytest.raises(ValueError, match="ABC"):
        make(euler_orders=("ZXY", "ABC", "ZXY", "ZXY"))


def test_end_site_parent_out_of_range_is_rejected():
    """End Sites must hang off an existing joint."""
    with pytest.raises(ValueError, match="End Site parent 9"):
        make(end_site_parents=(2, 9))


def test_offsets_with_wrong_size_are_rejected():
    """Offsets need J x 3 numbers."""
    with pytest.raises(ValueError):
        make(offsets=np.zeros((3, 3)))


def test_end_sites_count_must_match_their_parents():
    """E End Site parents need E offsets."""
    with pytest.raises(ValueError):
        make(end_sites=np.zeros((3, 3)))


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_offsets_are_rejected(bad):
    """NaN or infinite offsets (joints or End Sites) are errors."""
    offsets = make().offsets.copy()
    offsets[2, 1] = bad
    with pytest.raises(ValueError, match="finite"):
        make(offsets=offsets)
    with pytest.raises(ValueError, match="finite"):
        make(end_sites=np.array([[0.0, bad, 0.0], [1.0, 0.0, 0.0]]))


def test_bad_up_axis_is_rejected():
    """Only y and z are up axes."""
    with pytest.raises(ValueError, match="up_axis"):
        make(up_axis="x")


def test_empty_skeleton_is_rejected():
    """At least one joint."""
    with pytest.raises(ValueError, match="at least one joint"):
        Skeleton(names=(), parents=(), offsets=np.zeros((0, 3)))


def test_index_finds_joint_and_unknown_name_is_a_keyerror_naming_it():
    """index() returns the position; a missing name raises KeyError with that name."""
    sk = make()
    assert sk.index("head") == 2
    with pytest.raises(KeyError, match="'tail'"):
        sk.index("tail")


def test_children_and_edges():
    """children() lists direct children; edges() is (parent, child) per non-root joint."""
    sk = make()
    assert sk.children(1) == [2, 3] and sk.children(2) == []
    assert sk.edges() == [(0, 1), (1, 2), (1, 3)]


def test_scaled_multiplies_every_length_and_relabels_units():
    """scaled(0.01, 'm') divides offsets and End Sites by 100."""
    sk = make()
    m = sk.scaled(0.01, "m")
    assert m.units == "m"
    np.testing.assert_allclose(m.offsets, sk.offsets / 100)
    np.testing.assert_allclose(m.end_sites, sk.end_sites / 100)
    assert m.names == sk.names and m.parents == sk.parents and m.euler_orders == sk.euler_orders


def test_same_topology_compares_names_and_parents_only():
    """Different offsets keep the topology; different parents or names do not."""
    sk = make()
    assert sk.same_topology(make(offsets=np.ones((4, 3))))
    assert not sk.same_topology(make(parents=(-1, 0, 1, 2)))
    assert not sk.same_topology(make(names=("root", "spine", "head", "hand")))


def test_same_rig_also_needs_the_up_axis_and_the_rest_offsets_in_metres():
    sk = make()
    assert sk.same_rig(make()) and sk.same_rig(make(offsets=sk.offsets / 100, units="m"))
    assert not sk.same_rig(make(up_axis="z"))
    assert not sk.same_rig(make(offsets=sk.offsets * 1.01))
    assert not sk.same_rig(make(offsets=sk.offsets, units="m"))  # the same numbers in other units
    assert not sk.same_rig(make(parents=(-1, 0, 1, 2)))


def test_dict_round_trip_keeps_everything():
    """to_dict -> from_dict gives an equal skeleton, including units, up axis, orders and End Sites."""
    sk = make(units="m", up_axis="z")
    d = sk.to_dict()
    assert d["end_sites"][0] == {"joint": "head", "offset": [0.0, 8.0, 0.0]}
    back = Skeleton.from_dict(d)
    assert back.names == sk.names and back.parents == sk.parents
    np.testing.assert_array_equal(back.offsets, sk.offsets)
    np.testing.assert_array_equal(back.end_sites, sk.end_sites)
    assert back.end_site_parents == sk.end_site_parents
    assert back.euler_orders == sk.euler_orders and back.units == "m" and back.up_axis == "z"


def test_from_dict_rejects_end_site_on_unknown_joint():
    """An End Site naming a joint that is not there is a ValueError naming it."""
    d = make().to_dict()
    d["end_sites"][0]["joint"] = "nope"
    with pytest.raises(ValueError, match="'nope'"):
        Skeleton.from_dict(d)


def test_unit_factor_converts_between_known_units():
    """cm -> m is 0.01, m -> cm is 100, in -> cm is 2.54."""
    assert unit_factor("cm", "m") == pytest.approx(0.01)
    assert unit_factor("m", "cm") == pytest.approx(100.0)
    assert unit_factor("in", "cm") == pytest.approx(2.54)
    assert UNIT_SCALE["m"] == 1.0


def test_unit_factor_unknown_unit_is_a_valueerror_naming_it():
    """Unknown units are named in the error."""
    with pytest.raises(ValueError, match="'furlong'"):
        unit_factor("furlong", "m")


def test_euler_orders_with_a_repeated_axis_are_rejected():
    """BVH channels cannot express proper-Euler orders such as XYX, so a skeleton may not hold one."""
    with pytest.raises(ValueError, match="XYX"):
        Skeleton(("a", "b"), (-1, 0), np.zeros((2, 3)), euler_orders=("ZXY", "XYX"))
