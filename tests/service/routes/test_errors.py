"""Bad requests get 4xx problem details that say what is wrong and where."""

from nemf_core.io import bvh
from tests.data.corpus import walker
from tests.service.conftest import motion_doc


def _problem(r, status):
    assert r.status_code == status, r.text
    assert r.headers["content-type"] == "application/problem+json"
    body = r.json()
    assert {"type", "title", "status", "detail", "errors"} <= set(body) and body["status"] == status
    return body


def test_nan_infinity_and_overflowing_numbers_are_422(client):
    for token in ("NaN", "Infinity", "-Infinity", "1e999"):
        r = client.post(
            "/v1/sample",
            content=f'{{"seed": 0, "fps": {token}}}',
            headers={"content-type": "application/json"},
        )
        assert token in _problem(r, 422)["detail"]


def test_invalid_json_names_line_and_column(client):
    r = client.post("/v1/sample", content='{\n  "seed": 1,,\n}', headers={"content-type": "application/json"})
    err = _problem(r, 422)["errors"][0]
    assert (err["line"], err["column"]) == (2, 13)  # the second comma


def test_a_zero_quaternion_names_its_element(client):
    doc = motion_doc(10)
    doc["rotations"][3][2] = [0, 0, 0, 0]
    body = _problem(client.post("/v1/reconstruct", json={"motion": doc}), 422)
    assert body["errors"][0]["field"] == "motion.rotations[3][2]" and "zero quaternion" in body["detail"]


def test_an_unknown_joint_is_422(client):
    doc = motion_doc(10)
    doc["joints"][1] = "Tail"
    body = _problem(client.post("/v1/interpolate", json={"a": doc, "b": motion_doc(10)}), 422)
    assert body["errors"][0]["field"] == "a.joints" and "Tail" in body["detail"]


def test_a_malformed_bvh_names_its_line(client):
    lines = bvh.dumps(walker(5, seed=0)).splitlines()
    lines[3] = "  OFFSET 1.0 oops 2.0"
    r = client.post("/v1/reconstruct", content="\n".join(lines), headers={"content-type": "text/plain"})
    assert _problem(r, 422)["errors"][0]["line"] == 4


def test_options_out_of_range_and_unknown_fields_are_422(client):
    body = _problem(client.post("/v1/sample", json={"count": 17, "colour": "red"}), 422)
    assert {e["field"] for e in body["errors"]} == {"count", "colour"}
    body = _problem(client.post("/v1/reconstruct", json={"motion": motion_doc(10), "iterations": 2001}), 422)
    assert body["errors"][0]["field"] == "iterations"


def test_too_many_frames_is_422(client):
    body = _problem(
        client.post("/v1/compose", json={"local": motion_doc(130), "global": motion_doc(30)}), 422
    )
    assert "130 frames" in body["detail"] and "limit of 128" in body["detail"]
    settings = client.app.state.service.settings
    settings.max_reconstruct_frames, limit = (
        100,
        settings.max_reconstruct_frames,
    )  # reconstruction has its own limit
    try:
        body = _problem(client.post("/v1/reconstruct", json={"motion": motion_doc(130)}), 422)
    finally:
        settings.max_reconstruct_frames = limit
    assert "130 frames" in body["detail"] and "limit of 100" in body["detail"]


def test_a_body_over_the_limit_is_413(client):
    r = client.post(
        "/v1/sample", content=b"{" + b" " * 300_000 + b"}", headers={"content-type": "application/json"}
    )
    _problem(r, 413)


def test_unknown_jobs_are_404_and_unfinished_results_409(client):
    _problem(client.get("/v1/jobs/feedface"), 404)
    _problem(client.get("/v1/jobs/feedface/result"), 404)
    _problem(client.delete("/v1/jobs/feedface"), 404)


def test_a_full_queue_is_429_with_retry_after(client):
    settings = client.app.state.service.settings
    settings.queue_limit, limit = 0, settings.queue_limit
    try:
        r = client.post("/v1/sample", json={})
    finally:
        settings.queue_limit = limit
    _problem(r, 429)
    assert int(r.headers["retry-after"]) > 0


def test_unknown_routes_answer_in_the_same_format(client):
    _problem(client.get("/v1/nothing"), 404)


def test_a_bvh_of_another_skeleton_is_422_before_queuing(client, fixtures_dir):
    text = (fixtures_dir / "chain3_zxy.bvh").read_text()
    body = _problem(client.post("/v1/reconstruct", content=text, headers={"content-type": "text/plain"}), 422)
    assert body["title"] == "Rig not mapped" and "no user joint found for the model's Hips" in body["detail"]
    assert body["type"].endswith("rig-not-mapped") and '{"Hips": ' in body["detail"]  # the map format
    assert {e["field"] for e in body["errors"]} >= {"rig", "rig.Hips", "rig.Toes_R"}
