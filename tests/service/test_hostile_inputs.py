"""Hostile inputs: each gets its documented 4xx with a problem body naming the field (or the line), and
the service is still ready afterwards.

Bodies that JSON encoders refuse to write (NaN, invalid UTF-8, truncated or deeply nested JSON) are sent
raw. The session app has ``max_body_bytes=200_000`` and the default limits of 128 frames and keyframes.
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import anyio.to_thread
import pytest

from nemf_core.io import bvh, json_motion
from nemf_core.motion.ops import drop_root
from nemf_core.motion.skeleton import MAX_JOINTS
from service.problems import invalid
from service.routes import tasks
from tests.data.corpus import walker
from tests.service.conftest import motion_doc, wait_for

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"

JSON = {"content-type": "application/json"}
BVH = {"content-type": "text/plain"}


@pytest.fixture(autouse=True)
def still_ready(client):
    """After each hostile request, the service still answers and is ready (workers up, model loaded)."""
    yield
    assert client.get("/health/live").status_code == 200
    assert client.get("/health/ready").status_code == 200


def problem(r, status: int) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"] == "application/problem+json"
    body = r.json()
    assert body["status"] == status and body["title"] and body["detail"]
    return body


def fields(body: dict) -> list[str]:
    return [e["field"] for e in body["errors"]]


def keyframe_doc(frames=(0, 20, 39), length: int = 40) -> dict:
    """A keyframe document on the tiny model's skeleton: full poses of a walk at ``frames``."""
    doc = motion_doc(length)
    keyframes = [
        {"frame": f, "root_position": doc["root_positions"][f], "rotations": doc["rotations"][f]}
        for f in frames
    ]
    return {k: doc[k] for k in ("fps", "joints", "units")} | {"length": length, "keyframes": keyframes}


def bvh_text(frames: int = 5) -> str:
    return bvh.dumps(walker(frames, seed=0))


# --- numbers JSON cannot hold ------------------------------------------------------------------------


@pytest.mark.parametrize("token", ["NaN", "Infinity", "-Infinity", "1e999", "-1e999"])
def test_non_finite_numbers_in_a_motion_are_422_naming_their_line(client, token):
    text = json.dumps({"motion": motion_doc(10), "iterations": 0}, indent=1)
    first = text.index("90.")  # the first root height, in the root_positions block
    raw = text[:first] + token + text[text.index(",", first) :]
    body = problem(client.post("/v1/reconstruct", content=raw, headers=JSON), 422)
    assert token in body["detail"] and fields(body) == ["body"]
    assert body["errors"][0]["line"] == text[:first].count("\n") + 1


@pytest.mark.parametrize("value", [1e300, -1e8])
def test_enormous_finite_positions_are_422_naming_the_element(client, value):
    doc = motion_doc(10)
    doc["root_positions"][3][0] = value
    body = problem(client.post("/v1/reconstruct", json={"motion": doc}), 422)
    assert fields(body) == ["motion.root_positions[3][0]"] and "1e+07 in magnitude" in body["detail"]
    kf = keyframe_doc()
    kf["keyframes"][1]["root_position"][2] = value
    body = problem(client.post("/v1/inbetween", json={"keyframes": kf}), 422)
    assert fields(body) == ["keyframes.keyframes[1].root_position[2]"]


@pytest.mark.parametrize("fps", [1e-300, 0.1, 5000])
def test_frame_rates_out_of_range_are_422_with_a_short_message(client, fps):
    body = problem(client.post("/v1/reconstruct", json={"motion": motion_doc(10) | {"fps": fps}}), 422)
    assert (
        fields(body) == ["motion.fps"]
        and "between 0.5 and 1000" in body["detail"]
        and len(body["detail"]) < 200
    )
    body = problem(client.post("/v1/inbetween", json={"keyframes": keyframe_doc() | {"fps": fps}}), 422)
    assert fields(body) == ["keyframes.fps"]


# --- shapes and sizes --------------------------------------------------------------------------------


def test_a_huge_keyframe_array_is_422_naming_the_limit(client):
    doc = keyframe_doc() | {"length": 128}
    doc["keyframes"] = [{"frame": i % 128, "root_position": [0, 90, 0]} for i in range(3000)]
    body = problem(client.post("/v1/inbetween", json={"keyframes": doc}), 422)
    assert fields(body) == ["keyframes.keyframes"] and "3000 keyframes" in body["detail"]


def test_a_huge_frame_array_is_422_naming_the_limit(client):
    doc = motion_doc(10)
    doc["root_positions"] *= 100  # 1000 frames of root positions, rotations of 10
    body = problem(client.post("/v1/reconstruct", json={"motion": doc}), 422)
    assert fields(body) == ["motion.rotations"]


def test_a_huge_array_where_a_number_belongs_is_422(client):
    body = problem(client.post("/v1/sample", json={"count": [1] * 20_000}), 422)
    assert fields(body) == ["count"]


@pytest.mark.parametrize("depth", [50, 90_000])
def test_deeply_nested_json_is_422(client, depth):
    raw = '{"motion": ' + "[" * depth + "]" * depth + "}"
    body = problem(client.post("/v1/reconstruct", content=raw, headers=JSON), 422)
    assert fields(body) == ["body"] and "nested" in body["detail"]


def test_deep_nesting_hidden_in_an_ignored_field_is_422(client):
    doc = motion_doc(10)
    raw = json.dumps({"motion": doc})[:-2] + ', "notes": ' + "[" * 500 + "]" * 500 + "}}"
    body = problem(client.post("/v1/reconstruct", content=raw, headers=JSON), 422)
    assert fields(body) == ["body"] and "nested" in body["detail"]


@pytest.mark.parametrize(
    "url, payload, field",
    [
        ("/v1/sample", {"count": "three"}, "count"),
        ("/v1/sample", {"seed": 1.5}, "seed"),
        ("/v1/reconstruct", {"motion": [1, 2, 3]}, "motion"),
        ("/v1/reconstruct", {"motion": motion_doc(5) | {"fps": "30"}}, "motion.fps"),
        ("/v1/reconstruct", {"motion": motion_doc(5) | {"units": ["cm"]}}, "motion.units"),
        ("/v1/reconstruct", {"motion": motion_doc(5) | {"rotation_format": {}}}, "motion.rotation_format"),
        ("/v1/reconstruct", {"motion": motion_doc(5) | {"joints": "Hips"}}, "motion.joints"),
        ("/v1/reconstruct", {"motion": motion_doc(5) | {"root_positions": [[0, True, 0]] * 5}}, "motion.root_positions"),
        ("/v1/inbetween", {"keyframes": keyframe_doc() | {"length": "40"}}, "keyframes.length"),
        ("/v1/inbetween", {"keyframes": keyframe_doc() | {"units": 100}}, "keyframes.units"),
        ("/v1/inbetween", {"keyframes": keyframe_doc() | {"rotation_format": "euler", "euler_order": 3}},
         "keyframes.euler_order"),
        ("/v1/interpolate", {"a": 42, "b": motion_doc(5)}, "a"),
        ("/v1/fit", {"motion": motion_doc(5) | {"skeleton": {"parents": [-1] + [0] * 10, "offsets": [[0, 1, 0]] * 11,
                                                            "up_axis": ["y"]}}}, "motion.skeleton.up_axis"),
    ],
)  # fmt: skip
def test_wrong_types_are_422_naming_the_field(client, url, payload, field):
    body = problem(client.post(url, json=payload), 422)
    assert field in fields(body), body


def test_a_json_array_body_is_422(client):
    assert fields(problem(client.post("/v1/sample", json=[1, 2]), 422)) == ["body"]


# --- joints ------------------------------------------------------------------------------------------


def test_duplicate_joint_names_are_422(client):
    doc = motion_doc(10)
    doc["joints"][2] = doc["joints"][1]
    body = problem(client.post("/v1/reconstruct", json={"motion": doc}), 422)
    assert fields(body) == ["motion.joints"] and "duplicate" in body["detail"]


def test_duplicate_joint_names_in_keyframes_are_422(client):
    doc = keyframe_doc()
    doc["joints"][2] = doc["joints"][1]
    body = problem(client.post("/v1/inbetween", json={"keyframes": doc}), 422)
    assert fields(body) == ["keyframes.joints"]


def test_unknown_joint_names_are_422(client):
    doc = motion_doc(10)
    doc["joints"][3] = "Tail"
    body = problem(client.post("/v1/reconstruct", json={"motion": doc}), 422)
    assert fields(body) == ["motion.joints"] and "Tail" in body["detail"]


def test_an_unknown_joint_in_a_partial_keyframe_is_422(client):
    doc = keyframe_doc()
    doc["keyframes"][1]["rotations"] = {"Tail": [1, 0, 0, 0]}
    body = problem(client.post("/v1/inbetween", json={"keyframes": doc}), 422)
    assert fields(body) == ["keyframes.keyframes[1].rotations"] and "Tail" in body["detail"]


# --- frames ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("frame", [-1, -(10**30), 40, 10**30])
def test_keyframes_outside_the_clip_are_422(client, frame):
    doc = keyframe_doc()
    doc["keyframes"][1]["frame"] = frame
    body = problem(client.post("/v1/inbetween", json={"keyframes": doc}), 422)
    assert fields(body) == ["keyframes.keyframes[1].frame"]


@pytest.mark.parametrize("length", [0, -5, 10**30])
def test_a_clip_length_out_of_range_is_422(client, length):
    body = problem(client.post("/v1/inbetween", json={"keyframes": keyframe_doc() | {"length": length}}), 422)
    assert fields(body) == ["keyframes.length"]


@pytest.mark.parametrize("query", ["limit=-1", "limit=0", f"limit={10**30}"])
def test_a_job_list_limit_out_of_range_is_422(client, query):
    assert fields(problem(client.get(f"/v1/jobs?{query}"), 422)) == ["query.limit"]


def test_a_negative_result_index_is_422(client):
    assert fields(problem(client.get("/v1/jobs/feedface/result?format=bvh&index=-1"), 422)) == ["query.index"]


@pytest.mark.parametrize("frames", [(20, 0, 39), (0, 20, 20, 39)], ids=["unsorted", "duplicate"])
def test_unsorted_and_duplicate_keyframes_are_422(client, frames):
    body = problem(client.post("/v1/inbetween", json={"keyframes": keyframe_doc(frames)}), 422)
    bad = next(i for i in range(1, len(frames)) if frames[i] <= frames[i - 1])
    assert fields(body) == [f"keyframes.keyframes[{bad}].frame"] and "sorted and unique" in body["detail"]


# --- quaternions -------------------------------------------------------------------------------------


@pytest.mark.parametrize("quat, words", [([0, 0, 0, 0], "zero quaternion"), ([2, 0, 0, 0], "norm 2")])
def test_zero_and_unnormalized_quaternions_are_422_naming_the_element(client, quat, words):
    doc = motion_doc(10)
    doc["rotations"][4][1] = quat
    body = problem(client.post("/v1/reconstruct", json={"motion": doc}), 422)
    assert fields(body) == ["motion.rotations[4][1]"] and words in body["detail"]


@pytest.mark.parametrize("quat", [[0, 0, 0, 0], [0.5, 0.5, 0.5, 0.6]])
def test_bad_quaternions_in_keyframes_are_422(client, quat):
    doc = keyframe_doc()
    doc["keyframes"][2]["rotations"][3] = quat
    body = problem(client.post("/v1/inbetween", json={"keyframes": doc}), 422)
    assert fields(body) == ["keyframes.keyframes[2].rotations[3]"]


# --- BVH ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "edit, line",
    [
        (lambda lines: lines[:3] + ["  OFFSET 1.0 oops 2.0"] + lines[4:], 4),
        (lambda lines: lines[:2] + ["  CHANNELS 6 Xposition"] + lines[3:], 3),
        (lambda lines: ["HIERARCHY", "ROOT"] + lines[2:], 2),
    ],
    ids=["bad-number", "short-channels", "nameless-root"],
)
def test_malformed_bvh_is_422_naming_its_line(client, edit, line):
    text = "\n".join(edit(bvh_text().splitlines()))
    body = problem(client.post("/v1/reconstruct", content=text, headers=BVH), 422)
    assert body["errors"][0]["line"] == line, body


def test_truncated_bvh_is_422_naming_its_line(client):
    lines = bvh_text(5).splitlines()
    text = "\n".join(lines[:-2]) + "\n" + lines[-2][: len(lines[-2]) // 2]  # a frame cut in half, one missing
    body = problem(client.post("/v1/reconstruct", content=text, headers=BVH), 422)
    assert body["errors"][0]["line"] >= len(lines) - 2, body


def test_bvh_cut_inside_the_hierarchy_is_422(client):
    lines = bvh_text(5).splitlines()
    body = problem(client.post("/v1/fit", content="\n".join(lines[:8]), headers=BVH), 422)
    assert "line" in body["errors"][0], body


def test_bvh_text_in_a_json_field_names_the_field_and_line(client):
    lines = bvh_text().splitlines()
    lines[3] = "  OFFSET 1.0 oops 2.0"
    body = problem(client.post("/v1/interpolate", json={"a": "\n".join(lines), "b": motion_doc(5)}), 422)
    assert body["errors"][0]["line"] == 4


def test_bvh_of_another_skeleton_is_422(client, fixtures_dir):
    text = (fixtures_dir / "chain3_zxy.bvh").read_text()
    body = problem(client.post("/v1/compose", json={"local": text, "global": motion_doc(5)}), 422)
    assert "no user joint found for the model's Hips" in body["detail"]


# --- bytes -------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "url, headers", [("/v1/sample", JSON), ("/v1/reconstruct", BVH)], ids=["json", "bvh"]
)
def test_invalid_utf8_is_422_naming_the_byte(client, url, headers):
    body = problem(client.post(url, content=b'{"seed": "\xff\xfe"}', headers=headers), 422)
    assert fields(body) == ["body"] and "byte 10" in body["detail"]


@pytest.mark.parametrize(
    "url, headers", [("/v1/sample", JSON), ("/v1/reconstruct", BVH), ("/v1/inbetween", JSON)]
)
def test_an_empty_body_is_422(client, url, headers):
    body = problem(client.post(url, content=b"", headers=headers), 422)
    assert fields(body) == ["body"]


def test_truncated_json_is_422_naming_line_and_column(client):
    raw = json.dumps({"motion": motion_doc(5)}, indent=1)
    cut = raw[: len(raw) // 2]
    err = problem(client.post("/v1/reconstruct", content=cut, headers=JSON), 422)["errors"][0]
    assert err["field"] == "body" and err["line"] == cut.count("\n") + 1


def test_an_oversized_body_is_413(client):
    r = client.post("/v1/reconstruct", content=b"[" + b"0," * 150_000 + b"0]", headers=JSON)
    problem(r, 413)


def test_an_oversized_streamed_body_without_length_is_413(client):
    def chunks():
        for _ in range(30):
            yield b" " * 10_000

    problem(client.post("/v1/reconstruct", content=chunks(), headers=BVH), 413)


def test_a_lying_content_length_is_refused_before_reading(client):
    r = client.post("/v1/sample", content=b"{}", headers=JSON | {"content-length": "999999999"})
    problem(r, 413)


# --- joints: counts, names, depths (the probe's items 1-3) -------------------------------------------


@pytest.fixture
def megabyte_bodies(client):
    """Bodies up to 2 MB for one test (the session app takes 200 kB), as the probe sent."""
    settings = client.app.state.service.settings
    limit, settings.max_body_bytes = settings.max_body_bytes, 2_000_000
    yield
    settings.max_body_bytes = limit


def flat_bvh(joints: int) -> str:
    """A BVH whose root has ``joints - 1`` children, one frame."""
    lines = ["HIERARCHY", "ROOT Root", "{", "OFFSET 0 0 0", "CHANNELS 3 Zrotation Xrotation Yrotation"]
    for j in range(1, joints):
        lines += [f"JOINT J{j}", "{", "OFFSET 0 1 0", "CHANNELS 3 Zrotation Xrotation Yrotation", "}"]
    lines += ["}", "MOTION", "Frames: 1", "Frame Time: 0.04", " ".join(["0"] * 3 * joints)]
    return "\n".join(lines) + "\n"


def chain_bvh(joints: int, frames: int = 4) -> str:
    """A BVH chain ``joints`` deep (each joint the child of the one before), every joint turning."""
    lines = ["HIERARCHY", "ROOT J0", "{", "OFFSET 0 0 0"]
    lines += ["CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"]
    for j in range(1, joints):
        lines += [f"JOINT J{j}", "{", "OFFSET 0 1 0", "CHANNELS 3 Zrotation Xrotation Yrotation"]
    lines += ["End Site", "{", "OFFSET 0 1 0", "}"] + ["}"] * joints
    lines += ["MOTION", f"Frames: {frames}", "Frame Time: 0.04"]
    lines += [" ".join(["0", "0", "0"] + [str(t)] * 3 * joints) for t in range(frames)]
    return "\n".join(lines) + "\n"


def test_a_joints_list_over_the_limit_is_422_within_2_s(client, megabyte_bodies):
    """The probe's 1 MB motion whose joints are 50,000 names twice got its 422 after 121 s (a quadratic
    duplicate check); the joint limit refuses it at once."""
    doc = {"fps": 30, "joints": [f"j{i:05d}" for i in range(50_000)] * 2}
    doc |= {"root_positions": [[0, 0, 0]], "rotations": [[[1, 0, 0, 0]]]}
    start = time.perf_counter()
    body = problem(client.post("/v1/reconstruct", json=doc), 422)
    assert time.perf_counter() - start < 2.0
    assert fields(body) == ["motion.joints"] and f"more than the limit of {MAX_JOINTS}" in body["detail"]


def test_a_bvh_over_the_joint_limit_is_422_naming_its_line_within_2_s(client, megabyte_bodies):
    """The probe's 10,000-joint BVH took 23-28 s to read, and was accepted."""
    text = flat_bvh(10_000)
    start = time.perf_counter()
    body = problem(client.post("/v1/fit", content=text, headers=BVH), 422)
    assert time.perf_counter() - start < 2.0
    assert body["errors"][0]["line"] == text.splitlines().index(f"JOINT J{MAX_JOINTS}") + 1


@pytest.fixture
def two_default_threads(client):
    """The default thread pool (plain routes: health, job polls) cut to 2 threads for one test."""
    limiter = client.portal.call(anyio.to_thread.current_default_thread_limiter)
    total = limiter.total_tokens
    client.portal.call(setattr, limiter, "total_tokens", 2)
    yield
    client.portal.call(setattr, limiter, "total_tokens", total)


def test_health_answers_at_once_while_more_task_bodies_are_validated_than_the_pool_has_threads(
    client, monkeypatch, two_default_threads
):
    """Four bodies that take 0.6 s each to validate, more than the default pool's threads: /health/live
    is not queued behind them (task bodies are parsed in their own bounded pool). With validation in the
    default pool it waited about 1 s here, and the probe's 42 bodies held it a median 3.2 s."""

    def slow_check(state, spec):
        time.sleep(0.6)
        raise invalid("count", "refused after a slow check")

    monkeypatch.setattr(tasks, "_check_limits", slow_check)
    statuses = []
    posts = [
        threading.Thread(
            target=lambda: statuses.append(client.post("/v1/sample", json={"count": 1}).status_code)
        )
        for _ in range(4)
    ]
    for thread in posts:
        thread.start()
    time.sleep(0.2)  # the bodies are being validated
    start = time.perf_counter()
    assert client.get("/health/live").status_code == 200
    waited = time.perf_counter() - start
    for thread in posts:
        thread.join()
    assert statuses == [422] * 4  # each was checked (no job made)
    assert waited < 0.3, f"/health/live waited {waited:.2f} s behind body validation"


def test_health_answers_while_a_job_is_written_to_a_slow_store(client, monkeypatch):
    """The job store's write of a new job (up to 5 MB of spec, and up to 30 s waiting for SQLite's lock)
    ran on the event loop, so every request, /health/live included, waited for it."""
    store = client.app.state.service.store
    create = store.create

    def slow_create(*args, **kwargs):
        time.sleep(0.8)
        return create(*args, **kwargs)

    monkeypatch.setattr(store, "create", slow_create)
    statuses = []
    post = threading.Thread(
        target=lambda: statuses.append(client.post("/v1/sample", json={"count": 1}).status_code)
    )
    post.start()
    time.sleep(0.3)  # the job is being written
    start = time.perf_counter()
    assert client.get("/health/live").status_code == 200
    waited = time.perf_counter() - start
    post.join()
    assert statuses == [202]
    assert waited < 0.3, f"/health/live waited {waited:.2f} s behind the store's write"


def test_a_chain_as_deep_as_the_joint_limit_fits_and_its_bvh_result_reads_back(client):
    """A 1,000-deep chain was accepted and its BVH result was a 500 (RecursionError in the writer)."""
    r = client.post("/v1/fit?iterations=1", content=chain_bvh(MAX_JOINTS), headers=BVH)
    assert r.status_code == 202, r.text
    assert wait_for(client, r.json()["id"], timeout=120)["status"] == "succeeded"
    result = client.get(f"/v1/jobs/{r.json()['id']}/result?format=bvh")
    assert result.status_code == 200, result.text
    assert bvh.loads(result.text).skeleton.parents == tuple(range(-1, MAX_JOINTS - 1))


def test_a_chain_deeper_than_the_joint_limit_is_422_naming_its_line(client):
    text = chain_bvh(1_200)
    body = problem(client.post("/v1/fit", content=text, headers=BVH), 422)
    assert body["errors"][0]["line"] == text.splitlines().index(f"JOINT J{MAX_JOINTS}") + 1


def fit_doc() -> dict:
    """A JSON motion with its skeleton block, as /v1/fit takes."""
    return json_motion.to_dict(drop_root(walker(10, seed=0)))


@pytest.mark.parametrize("name", ["Sp\ud83d", "Sp\nine", "Sp\x00"], ids=["lone-surrogate", "newline", "nul"])
@pytest.mark.parametrize(
    "url, make, wrap, field",
    [
        ("/v1/fit", fit_doc, "motion", "motion.joints[1]"),
        ("/v1/reconstruct", lambda: motion_doc(10), "motion", "motion.joints[1]"),
        ("/v1/inbetween", keyframe_doc, "keyframes", "keyframes.joints[1]"),
    ],
    ids=["fit", "reconstruct", "inbetween"],
)
def test_joint_names_that_no_result_could_carry_are_422_naming_the_joint(
    client, name, url, make, wrap, field
):
    """A lone surrogate was accepted, and then every result format failed to encode it (500); a newline
    wrote a broken BVH. The body is sent as ASCII JSON (``"\\ud83d"``), as a client would."""
    doc = make()
    doc["joints"][1] = name
    raw = json.dumps({wrap: doc})
    body = problem(client.post(url, content=raw, headers=JSON), 422)
    assert fields(body) == [field] and repr(name) in body["detail"]


def test_a_bvh_joint_name_no_result_could_carry_is_422_naming_its_line(client):
    lines = bvh_text().splitlines()
    k = next(i for i, line in enumerate(lines) if line.strip().startswith("JOINT"))
    lines[k] = lines[k] + "\ud83d"
    raw = json.dumps({"a": "\n".join(lines), "b": motion_doc(5)})
    body = problem(client.post("/v1/interpolate", content=raw, headers=JSON), 422)
    assert body["errors"][0]["line"] == k + 1 and "surrogate" in body["detail"]


# --- numbers too large to be lengths or angles (the probe's item 6) ------------------------------------


def test_a_bvh_frame_of_1e300_is_422_naming_its_line(client):
    """examples/motion_a.bvh with one frame's channels at 1e300 was a 500 (NaN rotations, a ValueError)."""
    lines = (EXAMPLES / "motion_a.bvh").read_text().splitlines()
    k = lines.index("MOTION") + 3 + 5  # the sixth frame
    lines[k] = " ".join(["1e300"] * len(lines[k].split()))
    body = problem(client.post("/v1/reconstruct", content="\n".join(lines), headers=BVH), 422)
    assert body["errors"][0]["line"] == k + 1 and "1e+07 in magnitude" in body["detail"]


@pytest.mark.parametrize(
    "url, edit, field",
    [
        ("/v1/reconstruct", lambda d: d.update(rotation_format="euler", rotations=[[[0, 0, 1e300]] * len(d["joints"])] * 10),
         "motion.rotations[0][0][2]"),
        ("/v1/fit", lambda d: d["skeleton"]["offsets"][2].__setitem__(0, 1e300), "motion.skeleton.offsets[2][0]"),
        ("/v1/inbetween", lambda d: d["keyframes"][1]["rotations"][2].__setitem__(1, -1e300),
         "keyframes.keyframes[1].rotations[2][1]"),
    ],
    ids=["euler-angle", "skeleton-offset", "keyframe-quaternion"],
)  # fmt: skip
def test_huge_finite_numbers_in_json_are_422_naming_the_element(client, url, edit, field):
    doc = {"/v1/fit": fit_doc, "/v1/reconstruct": lambda: motion_doc(10), "/v1/inbetween": keyframe_doc}[
        url
    ]()
    edit(doc)
    wrap = "keyframes" if url == "/v1/inbetween" else "motion"
    body = problem(client.post(url, json={wrap: doc}), 422)
    assert fields(body) == [field] and "1e+07 in magnitude" in body["detail"]


# --- numeric options: one set of bounds for every endpoint, in the body and in the query (item 8) -----

MAX_ITERATIONS = 2000  # NEMF_MAX_ITERATIONS of the session app: the default
FPS = (0.5, 240.0)
OPTION_BOUNDS = {  # endpoint: {option: (lowest, highest) taken}
    "/v1/reconstruct": {"iterations": (0, MAX_ITERATIONS), "fps": FPS},
    "/v1/inbetween": {"iterations": (0, MAX_ITERATIONS)},
    "/v1/sample": {"count": (1, 16), "seed": (0, 2**63 - 1), "fps": FPS},
    "/v1/interpolate": {"steps": (2, 16), "iterations": (0, MAX_ITERATIONS), "fps": FPS},
    "/v1/compose": {"iterations": (0, MAX_ITERATIONS), "fps": FPS},
    "/v1/fit": {"iterations": (1, MAX_ITERATIONS), "fps": FPS},
}


def task_inputs(url: str) -> dict:
    """The documents of a request to ``url``, without options."""
    return {
        "/v1/reconstruct": lambda: {"motion": motion_doc(10)},
        "/v1/inbetween": lambda: {"keyframes": keyframe_doc()},
        "/v1/sample": dict,
        "/v1/interpolate": lambda: {"a": motion_doc(10), "b": motion_doc(10, seed=1)},
        "/v1/compose": lambda: {"local": motion_doc(10), "global": motion_doc(10, seed=1)},
        "/v1/fit": lambda: {"motion": fit_doc()},
    }[url]()


def beyond(lo, hi) -> list:
    """Values just and far outside ``[lo, hi]`` (the probe's: fps 1e-9 and 5e-324, seed 2**70)."""
    if isinstance(lo, float):
        return [lo - 0.01, hi + 0.01, 1e-9, 5e-324, 0.0, -30.0]
    return [lo - 1, hi + 1, 2**70, -(2**70)]


def post_task(client, url: str, name: str, value, where: str):
    """POST ``url`` with its documents and ``name=value`` in the JSON body or in the query string."""
    body, params = task_inputs(url), {}
    if where == "body":
        body[name] = value
    else:
        params[name] = repr(value)
    return client.post(url, json=body, params=params)


@pytest.mark.parametrize("where", ["body", "query"])
@pytest.mark.parametrize("url", OPTION_BOUNDS)
def test_numeric_options_beyond_their_bounds_are_422_naming_them(client, url, where):
    for name, (lo, hi) in OPTION_BOUNDS[url].items():
        for value in beyond(lo, hi):
            body = problem(post_task(client, url, name, value, where), 422)
            assert fields(body) == [name], (name, value)


@pytest.mark.parametrize("where", ["body", "query"])
@pytest.mark.parametrize("url", OPTION_BOUNDS)
def test_numeric_options_at_their_bounds_are_taken(client, url, where):
    for name, bounds in OPTION_BOUNDS[url].items():
        for value in bounds:
            r = post_task(client, url, name, value, where)
            assert r.status_code == 202, (name, value, r.text)
            client.delete(f"/v1/jobs/{r.json()['id']}")  # the job is not what this checks


@pytest.mark.parametrize(
    "url, options",
    [
        ("/v1/sample", {"fps": 0.5, "count": 16}),
        ("/v1/sample", {"fps": 240, "seed": 2**63 - 1}),
        ("/v1/reconstruct", {"fps": 0.5, "iterations": 0}),
        ("/v1/interpolate", {"fps": 240, "steps": 2}),
    ],
)
def test_a_job_with_options_at_their_bounds_succeeds_and_its_bvh_reads_back(client, url, options):
    """fps 1e-9 made a job whose BVH result was a 422, 5e-324 and seed 2**70 jobs that failed inside."""
    r = client.post(url, json=task_inputs(url) | options)
    assert r.status_code == 202, r.text
    assert wait_for(client, r.json()["id"])["status"] == "succeeded"
    result = client.get(f"/v1/jobs/{r.json()['id']}/result", params={"format": "bvh", "index": 0})
    assert result.status_code == 200 and result.text.startswith("HIERARCHY")


# --- Idempotency-Key: 1 to 200 visible ASCII characters (item 9) ---------------------------------------


@pytest.mark.parametrize("key", ["", "a b", "x" * 201, b"cl\xe9", "ключ".encode()], ids=str)
def test_an_idempotency_key_empty_or_beyond_visible_ascii_is_422_naming_the_header(client, key):
    body = problem(client.post("/v1/sample", json={"seed": 1}, headers={"Idempotency-Key": key}), 422)
    assert fields(body) == ["header.idempotency-key"]


def test_an_empty_idempotency_key_is_never_stored(client):
    """An empty key was stored as a key: the next empty-key request with another body got 409."""
    for seed in (1, 2):
        problem(client.post("/v1/sample", json={"seed": seed}, headers={"Idempotency-Key": ""}), 422)


@pytest.mark.parametrize("key", ["k", "!~" * 100], ids=["1-char", "200-char"])
def test_an_idempotency_key_at_its_bounds_returns_the_same_job(client, key):
    headers = {"Idempotency-Key": key}
    first, again = [client.post("/v1/sample", json={"seed": 9}, headers=headers) for _ in range(2)]
    assert first.status_code == again.status_code == 202 and first.json()["id"] == again.json()["id"]
    client.delete(f"/v1/jobs/{first.json()['id']}")
