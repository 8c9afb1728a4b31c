"""Hostile input, round three (issue 27): integers beyond int64 in a keyframe document (item 1), a rig map
too large to look at or with a value too large to echo (item 2), a result of more values than the
server's limit (item 3), more End Sites than the limit (item 5), a rig the job would refuse (item 8) and
unknown top-level fields (item 11) are each a 422 at the door naming the field, never a 500 or a 202
whose job then fails, and no error document exceeds 64 kB whatever it echoes. The session app has the
default limits (512 frames of in-betweening at the model's rate, 128 keyframes, 4,000,000 result
values)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nemf_apps.bench import refusals
from nemf_core.io import bvh, json_motion
from nemf_core.io import keyframes as keyframes_io
from nemf_core.io.formats import MAX_END_SITES, MAX_RIG_MAP_ENTRIES
from nemf_core.motion.motion import Motion
from service.limits import ERROR_ENTRIES, MAX_RESULT_VALUES
from service.settings import Settings
from tests.data.corpus import walker
from tests.service.conftest import motion_doc
from tests.service.test_hostile_inputs import BVH, JSON, fields, keyframe_doc, problem, still_ready  # noqa: F401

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
    """Results carry ``contacts`` at their top level (docs/guide/service.md#result-documents): still a
    motion."""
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


# --- items 2, 3 and 5: rig maps, result sizes, End Sites, and the size of every error ---------------


def _model(client) -> dict:
    return client.get("/v1/model").json()


def _own_rig_motion(client, frames: int = 2, extra: int = 1, **kw) -> dict:
    """A rest-pose JSON motion on the model's skeleton plus ``extra`` leaf joints (a rig of its own, so
    that ``rig`` maps it): the bench's builder (``nemf_apps.bench.refusals``)."""
    return refusals.motion_document(refusals.rig_with_extras(_model(client)["skeleton"], extra), frames, **kw)


@pytest.fixture
def five_megabyte_bodies(client):
    """Bodies up to the default limit (5 MB) for one test (the session app takes 200 kB)."""
    settings = client.app.state.service.settings
    limit, settings.max_body_bytes = settings.max_body_bytes, Settings().max_body_bytes
    yield
    settings.max_body_bytes = limit


@pytest.fixture
def result_limit(client):
    """``set(n)``: the app's ``max_result_values`` for one test."""
    settings = client.app.state.service.settings
    before = settings.max_result_values

    def set_limit(n: int) -> None:
        settings.max_result_values = n

    yield set_limit
    settings.max_result_values = before


@pytest.mark.parametrize(
    "name",
    [
        i.name
        for i in refusals.hostile_inputs(
            {
                "skeleton": {
                    "joints": ["Hips", "Spine"],
                    "parents": [-1, 0],
                    "offsets": [[0, 0, 0], [0, 0.1, 0]],
                }
            }
        )
    ],
)
def test_each_input_of_the_bench_is_refused_at_the_door_with_a_small_answer(
    client, five_megabyte_bodies, name
):
    """The probe's inputs as ``nemf bench service --hostile refusals=N`` posts them, at their full size:
    a 250,000-entry rig map (a 146 MB answer), a 4 MB map value (16 MB), results of millions of values
    and 100,000 End Sites (each accepted): every one a 422 naming a field, its answer under 64 kB."""
    item = next(i for i in refusals.hostile_inputs(_model(client)) if i.name == name)
    r = client.post(item.path, content=item.body, headers={"content-type": item.content_type})
    body = problem(r, 422)
    assert len(r.content) < 64_000 and fields(body), (len(r.content), body["detail"][:300])


def test_a_rig_map_of_more_entries_than_a_model_has_joints_is_refused_by_its_size(client):
    rig = {f"j{i:05d}": "Hips" for i in range(MAX_RIG_MAP_ENTRIES + 1)}
    r = client.post("/v1/reconstruct", json={"motion": _own_rig_motion(client), "rig": rig})
    body = problem(r, 422)
    assert fields(body) == ["rig"] and f"at most {MAX_RIG_MAP_ENTRIES:,} entries" in body["detail"]
    assert len(r.content) < 1_000


def test_unknown_model_joints_of_a_rig_map_make_one_brief_problem(client):
    """Each unknown key repeated the model's joint names (5,000 keys: a 2 MB answer)."""
    rig = {f"j{i:03d}": "Hips" for i in range(1_000)}
    r = client.post("/v1/reconstruct", json={"motion": _own_rig_motion(client), "rig": rig})
    body = problem(r, 422)
    assert body["type"].endswith("rig-not-mapped") and fields(body)[0] == "rig"
    assert "'j000', 'j001'" in body["detail"] and "and 990 more are not model joints" in body["detail"]
    assert len(r.content) < 8_000


def test_a_huge_rig_map_value_is_echoed_briefly(client):
    r = client.post(
        "/v1/reconstruct", json={"motion": _own_rig_motion(client), "rig": {"Hips": "x" * 150_000}}
    )
    body = problem(r, 422)
    assert fields(body) == ["rig", "rig.Hips"] and "'Hips' -> 'xxx" in body["detail"]
    assert len(r.content) < 4_000


def test_more_end_sites_than_the_limit_are_422_naming_the_line_or_the_field(client):
    skeleton = _model(client)["skeleton"]
    text = refusals.end_sites_bvh(skeleton, MAX_END_SITES + 1)
    body = problem(client.post("/v1/reconstruct", content=text, headers=BVH), 422)
    first_over = [i for i, line in enumerate(text.splitlines()) if line.strip() == "End Site"][MAX_END_SITES]
    assert body["errors"][0]["line"] == first_over + 1 and "End Sites" in body["detail"]
    ends = [{"joint": skeleton["joints"][-1], "offset": [0, 1, 0]}] * (MAX_END_SITES + 1)
    body = problem(
        client.post("/v1/reconstruct", json={"motion": _own_rig_motion(client, end_sites=ends)}), 422
    )
    assert fields(body) == ["motion.skeleton.end_sites"] and f"limit of {MAX_END_SITES}" in body["detail"]


def _wide(client, joints: int, frames: int = 1) -> dict:
    """A rest-pose JSON motion on a rig of ``joints`` joints that maps onto the model's."""
    return _own_rig_motion(client, frames, joints - len(_model(client)["skeleton"]["joints"]))


SMALL_LIMIT = 50_000


def _large_results(client) -> dict:
    """Requests (route, body) whose results exceed ``SMALL_LIMIT`` values, each kind of job."""
    matrix = {"fps": 240, "rotation_format": "matrix"}  # 10 frames at 30 fps are 73 at 240
    skeleton = _model(client)["skeleton"]
    keys = refusals.keyframe_document(
        refusals.rig_with_extras(skeleton, 64 - len(skeleton["joints"])), 17_034, 1000.0
    )
    return {
        "sample-target": ("/v1/sample", matrix | {"skeleton": _wide(client, 64)}),
        "sample-count": ("/v1/sample", matrix | {"count": 16, "skeleton": _wide(client, 64)}),
        "interpolate": ("/v1/interpolate", matrix | {"a": _wide(client, 64, 10), "b": _wide(client, 64, 10), "steps": 16}),
        "inbetween": ("/v1/inbetween", {"keyframes": keys}),
        "reconstruct": ("/v1/reconstruct", matrix | {"motion": _wide(client, 128, 10), "iterations": 0}),
        "compose": ("/v1/compose", matrix | {"local": _wide(client, 128, 10), "global": _wide(client, 64, 10)}),
        "fit": ("/v1/fit", {"fps": 240, "motion": _wide(client, 200, 10)}),
    }  # fmt: skip


RESULT_FIELDS = {
    "sample-target": ["fps", "skeleton", "rotation_format"],
    "sample-count": ["fps", "skeleton", "count", "rotation_format"],
    "interpolate": ["fps", "a", "steps", "rotation_format"],
    "inbetween": ["keyframes.length", "keyframes.skeleton", "rotation_format"],
    "reconstruct": ["fps", "motion", "rotation_format"],
    "compose": ["fps", "local", "rotation_format"],
    "fit": ["fps", "motion"],  # a fit's result is always quaternions
}


@pytest.mark.parametrize("case", list(RESULT_FIELDS))
def test_a_result_over_the_value_limit_is_422_at_the_door_naming_the_fields_that_make_it(
    client, result_limit, case
):
    """A 56 kB request made a 57 MB result in a 91 s job; now every kind of job has its result's size
    counted before it is made (here against a limit of 50,000 values, so that the inputs stay small)."""
    path, payload = _large_results(client)[case]
    result_limit(SMALL_LIMIT)
    r = client.post(path, json=payload)
    body = problem(r, 422)
    assert body["type"].endswith("result-too-large") and fields(body) == RESULT_FIELDS[case], body
    assert f"more than the limit of {SMALL_LIMIT:,}" in body["detail"] and len(r.content) < 4_000


def test_a_result_at_the_limit_is_accepted_and_one_value_more_is_refused(client, result_limit):
    payload = {"count": 2, "fps": 60, "rotation_format": "6d"}
    model = _model(client)  # a sampled clip at twice the model's rate has twice its frames
    values = 2 * model["clip_length"] * len(model["skeleton"]["joints"]) * 2 * 6
    result_limit(values - 1)
    body = problem(client.post("/v1/sample", json=payload), 422)
    assert f"= {values:,} values, more than the limit of {values - 1:,}" in body["detail"]
    assert fields(body) == ["fps", "count", "rotation_format"]
    result_limit(values)
    r = client.post("/v1/sample", json=payload)
    assert r.status_code == 202, r.text
    client.delete(f"/v1/jobs/{r.json()['id']}")


def test_the_result_value_limit_is_a_setting(monkeypatch):
    monkeypatch.setenv("NEMF_MAX_RESULT_VALUES", "1000")
    assert Settings().max_result_values == 1000
    assert Settings(_env_file=None).max_result_values == 1000
    monkeypatch.delenv("NEMF_MAX_RESULT_VALUES")
    assert Settings().max_result_values == MAX_RESULT_VALUES == 4_000_000


def test_an_error_document_keeps_its_first_entries_and_counts_the_rest(client):
    """A wrapped body with 1,000 unknown fields made 1,000 entries."""
    payload = {"motion": motion_doc(10)} | {f"x{i:03d}": 1 for i in range(1_000)}
    r = client.post("/v1/reconstruct", json=payload)
    body = problem(r, 422)
    assert len(body["errors"]) == ERROR_ENTRIES and body["errors_left_out"] == 1_000 - ERROR_ENTRIES
    assert (
        fields(body)[:2] == ["x000", "x001"]
        and f"({1_000 - ERROR_ENTRIES} more errors left out)" in body["detail"]
    )


def test_an_echoed_joint_name_of_150_kB_is_cut_in_the_answer(client):
    """An unknown joint's name went into the detail and the message whole (300 kB)."""
    doc = motion_doc(2)
    doc["joints"][3] = "y" * 150_000
    r = client.post("/v1/reconstruct", json={"motion": doc})
    body = problem(r, 422)
    assert fields(body) == ["motion.joints"] and "more characters)" in body["detail"]
    assert len(r.content) < 8_000
