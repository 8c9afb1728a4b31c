"""Hostile input, round three (issue 27): integers beyond int64 in a keyframe document (item 1), a rig the
job would refuse (item 8) and unknown top-level fields (item 11) are each a 422 at the door naming the
field, never a 500 or a 202 whose job then fails. The session app has the default limits (512 frames of
in-betweening at the model's rate, 128 keyframes)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nemf_core.io import bvh, json_motion
from nemf_core.io import keyframes as keyframes_io
from nemf_core.motion.motion import Motion
from tests.data.corpus import walker
from tests.service.conftest import motion_doc
from tests.service.test_hostile_inputs import JSON, fields, keyframe_doc, problem, still_ready  # noqa: F401

# --- item 1: integers no int64 holds ----------------------------------------------------------------


@pytest.mark.parametrize(
    "length, frame",
    [(2**64, 2**63), (10**400 + 1, 10**400), (2**63, 2**63 - 1)],
    ids=["2^64", "10^400+1", "2^63"],
)
@pytest.mark.parametrize("fps", [30, 24], ids=["model-rate", "other-rate"])
def test_a_keyframe_length_and_frame_beyond_int64_are_422_naming_the_length(client, length, frame, fps):
    doc = keyframe_doc() | {"fps": fps, "length": length}
    doc["keyframes"][2]["frame"] = frame
    body = problem(client.post("/v1/inbetween", json={"keyframes": doc}), 422)
    assert fields(body) == ["keyframes.length"] and len(body["detail"]) < 300, body


def test_a_length_within_int64_over_the_limit_is_422_before_its_keyframes_are_read(client):
    """The frame limit at the model's rate is held before the keyframes are decoded: a length of
    2^63 - 1 with a last keyframe at 2^63 - 2 and a bad quaternion is refused for its length."""
    doc = keyframe_doc() | {"length": 2**63 - 1}
    doc["keyframes"][2]["frame"] = 2**63 - 2
    doc["keyframes"][1]["rotations"][0] = [0, 0, 0, 0]
    body = problem(client.post("/v1/inbetween", json={"keyframes": doc}), 422)
    assert fields(body) == ["keyframes.length"] and "limit of 512" in body["detail"]


@pytest.mark.parametrize("frame", [2**63, 2**64, 10**400], ids=["2^63", "2^64", "10^400"])
def test_a_keyframe_frame_beyond_int64_in_a_short_clip_is_422_naming_it(client, frame):
    doc = keyframe_doc()
    doc["keyframes"][2]["frame"] = frame
    body = problem(client.post("/v1/inbetween", json={"keyframes": doc}), 422)
    assert fields(body) == ["keyframes.keyframes[2].frame"] and len(body["detail"]) < 300


@pytest.mark.parametrize("fps", [2**64, 10**400], ids=["2^64", "10^400"])
def test_a_frame_rate_beyond_any_float_is_422_naming_it(client, fps):
    body = problem(client.post("/v1/inbetween", json={"keyframes": keyframe_doc() | {"fps": fps}}), 422)
    assert fields(body) == ["keyframes.fps"] and "between 0.5 and 1000" in body["detail"]
    body = problem(client.post("/v1/reconstruct", json={"motion": motion_doc(10) | {"fps": fps}}), 422)
    assert fields(body) == ["motion.fps"] and len(body["detail"]) < 300


# --- item 8: a rig whose legs have no length at rest ------------------------------------------------


def _flat(motion: Motion, scale: float) -> Motion:
    """``motion`` on its rig with every offset times ``scale`` (0: all zero)."""
    sk = motion.skeleton
    flat = type(sk)(
        names=sk.names,
        parents=sk.parents,
        offsets=sk.offsets * scale,
        end_site_parents=sk.end_site_parents,
        end_sites=sk.end_sites * scale,
        euler_orders=sk.euler_orders,
        units=sk.units,
        up_axis=sk.up_axis,
    )
    return Motion(flat, motion.rotations, motion.root_positions, motion.fps)


@pytest.mark.parametrize("scale", [0.0, 1e-9], ids=["zero", "1e-9"])
def test_keyframes_on_a_rig_without_leg_length_are_422_at_the_door_naming_the_offsets(client, scale):
    """The walker's own rig (joint_Root above the tiny model's joints) maps onto the model; with its
    offsets flattened the job's binding would fail ("no length at rest"): refused before queuing."""
    doc = keyframes_io.document_of(_flat(walker(40, seed=0), scale), [0, 20, 39])
    body = problem(client.post("/v1/inbetween", json={"keyframes": doc}), 422)
    assert fields(body) == ["keyframes.skeleton.offsets"] and "no length at rest" in body["detail"]
    assert body["type"].endswith("unusable-input")


def test_a_motion_on_a_rig_without_leg_length_is_422_at_the_door(client):
    doc = json_motion.to_dict(_flat(walker(10, seed=0), 0.0))
    body = problem(client.post("/v1/reconstruct", json={"motion": doc, "iterations": 1}), 422)
    assert fields(body) == ["motion.skeleton.offsets"] and "no length at rest" in body["detail"]
    text = bvh.dumps(_flat(walker(10, seed=0), 0.0))
    body = problem(client.post("/v1/reconstruct", content=text, headers={"content-type": "text/plain"}), 422)
    assert fields(body) == ["motion"] and "no length at rest" in body["detail"]


def test_a_sampling_target_rig_without_leg_length_is_422_at_the_door(client):
    target = json_motion.to_dict(_flat(walker(1, seed=0), 0.0))
    body = problem(client.post("/v1/sample", json={"count": 1, "skeleton": target}), 422)
    assert fields(body) == ["skeleton.skeleton.offsets"] and "no length at rest" in body["detail"]


def test_the_same_rig_with_its_lengths_is_still_accepted(client):
    doc = keyframes_io.document_of(walker(40, seed=0), [0, 20, 39])
    r = client.post("/v1/inbetween", json={"keyframes": doc, "iterations": 1})
    assert r.status_code == 202, r.text
    client.delete(f"/v1/jobs/{r.json()['id']}")


# --- item 11: unknown and misplaced top-level fields ------------------------------------------------


@pytest.mark.parametrize(
    "extra, words",
    [({"up_axis": "w"}, "skeleton block"), ({"colour": "red"}, "'keyframes'"), ({"lenght": 40}, "'length'")],
    ids=["up_axis", "colour", "typo"],
)
@pytest.mark.parametrize("raw", [False, True], ids=["wrapped", "raw"])
def test_an_unknown_top_level_keyframe_field_is_422_naming_it(client, extra, words, raw):
    doc = keyframe_doc() | extra
    r = client.post("/v1/inbetween", json=doc if raw else {"keyframes": doc})
    body = problem(r, 422)
    name = next(iter(extra))
    assert fields(body) == [f"keyframes.{name}"] and f"unknown field [{name!r}]" in body["detail"], body
    assert words in body["detail"] and len(body["detail"]) < 600


@pytest.mark.parametrize("extra", [{"up_axis": "z"}, {"colour": "red"}], ids=["up_axis", "colour"])
def test_an_unknown_top_level_motion_field_is_422_naming_it(client, extra):
    body = problem(client.post("/v1/reconstruct", json={"motion": motion_doc(10) | extra}), 422)
    assert fields(body) == [f"motion.{next(iter(extra))}"] and "JSON motion document" in body["detail"]


def test_a_huge_unknown_key_is_named_briefly(client):
    raw = json.dumps({"keyframes": keyframe_doc() | {"k" * 100_000: 1}})
    body = problem(client.post("/v1/inbetween", content=raw, headers=JSON), 422)
    assert fields(body) == ["keyframes"] and len(body["detail"]) < 600


def test_a_result_document_with_its_contacts_is_taken_back_as_a_motion(client):
    """Results carry ``contacts`` at their top level (README: Result documents): still a motion."""
    doc = motion_doc(10)
    contacts = {"joints": ["Foot_L"], "probability": np.zeros((10, 1)).tolist()}
    r = client.post("/v1/reconstruct", json={"motion": doc | {"contacts": contacts}, "iterations": 1})
    assert r.status_code == 202, r.text
    client.delete(f"/v1/jobs/{r.json()['id']}")


def test_an_integer_too_long_to_convert_is_a_422_not_a_500(client):
    """A JSON integer of more digits than Python converts (4,300) anywhere in the body."""
    body = '{"keyframes": {"fps": 30, "length": ' + "9" * 5000 + ', "keyframes": []}}'
    r = client.post("/v1/inbetween", content=body, headers={"Content-Type": "application/json"})
    assert r.status_code == 422, r.text
    assert r.json()["type"].endswith("invalid-json") and len(r.content) < 64_000
