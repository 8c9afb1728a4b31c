"""Each task endpoint end to end (queued, run by the worker process, result read back as JSON and BVH)."""

import pytest

from nemf_core.io import bvh, json_motion
from nemf_core.motion.ops import drop_root
from tests.data.corpus import walker
from tests.service.conftest import motion_doc, wait_for


def _run(client, path, body, **kw):
    r = (
        client.post(path, json=body, **kw)
        if not isinstance(body, str)
        else client.post(path, content=body, **kw)
    )
    assert r.status_code == 202, r.text
    job = r.json()
    assert r.headers["location"] == f"/v1/jobs/{job['id']}" and job["status"] in ("queued", "running")
    done = wait_for(client, job["id"])
    assert done["status"] == "succeeded", done
    return done


def _bvh(client, job_id, **params):
    r = client.get(f"/v1/jobs/{job_id}/result", params={"format": "bvh", **params})
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/plain")
    return bvh.loads(r.text, units="cm")


def test_reconstruct_a_json_motion(client):
    job = _run(client, "/v1/reconstruct", {"motion": motion_doc(40), "iterations": 2, "fps": 60})
    assert job["progress"] == {"iteration": 2, "total": 2, "loss": pytest.approx(job["progress"]["loss"])}
    doc = client.get(f"/v1/jobs/{job['id']}/result").json()["motion"]
    assert json_motion.from_dict(doc).num_frames == 39 * 2 + 1
    assert _bvh(client, job["id"]).fps == 60


def test_reconstruct_a_motion_longer_than_a_clip(client):
    job = _run(client, "/v1/reconstruct", {"motion": motion_doc(200), "iterations": 1})
    assert _bvh(client, job["id"]).num_frames == 200


def test_reconstruct_a_bvh_upload_with_options_in_the_query(client):
    text = bvh.dumps(walker(32, seed=1))  # the raw skeleton with joint_Root: the data's adapter drops it
    job = _run(client, "/v1/reconstruct?iterations=1", text, headers={"content-type": "text/plain"})
    assert _bvh(client, job["id"]).num_frames == 32


def test_inbetween_keyframes(client):
    doc = motion_doc(30)
    keyframes = {
        "fps": 30,
        "length": 30,
        "joints": doc["joints"],
        "units": "cm",
        "keyframes": [
            {"frame": 0, "root_position": doc["root_positions"][0], "rotations": doc["rotations"][0]},
            {"frame": 29, "root_position": doc["root_positions"][29]},
        ],
    }
    job = _run(client, "/v1/inbetween", {"keyframes": keyframes, "iterations": 1})
    assert _bvh(client, job["id"]).num_frames == 30


def test_inbetween_keyframes_longer_than_a_clip_with_the_foot_lock(client):
    doc = motion_doc(200)
    keys = [0, 60, 130, 199]
    keyframes = {
        "fps": 30,
        "length": 200,
        "joints": doc["joints"],
        "units": "cm",
        "keyframes": [
            {"frame": f, "root_position": doc["root_positions"][f], "rotations": doc["rotations"][f]}
            for f in keys
        ],
    }
    job = _run(
        client,
        "/v1/inbetween",
        {"keyframes": keyframes, "iterations": 1, "foot_lock": True, "start": "slerp"},
    )
    out = client.get(f"/v1/jobs/{job['id']}/result").json()["motion"]
    assert len(out["root_positions"]) == 200
    for f in keys:
        assert out["root_positions"][f] == pytest.approx(doc["root_positions"][f], abs=1e-6)
    raw = client.post(
        "/v1/inbetween?foot_lock=true&start=slerp&iterations=1", json=keyframes
    )  # the file as it is
    assert raw.status_code == 202, raw.text
    assert wait_for(client, raw.json()["id"])["status"] == "succeeded"
    r = client.post("/v1/inbetween", json={"keyframes": {**keyframes, "length": 100_000}})
    assert r.status_code == 422 and "keyframes.length" in r.text
    r = client.post("/v1/inbetween", json={"keyframes": keyframes, "start": "learned"})
    assert r.status_code == 422 and "start" in r.text
    r = client.post("/v1/inbetween", json={"keyframes": keyframes, "contact_weight": -1})
    assert r.status_code == 422 and "contact_weight" in r.text


def test_sample_several_motions_and_pick_one_as_bvh(client):
    job = _run(client, "/v1/sample", {"count": 2, "seed": 3})
    assert len(client.get(f"/v1/jobs/{job['id']}/result").json()["motions"]) == 2
    assert _bvh(client, job["id"], index=1).num_frames > 0
    assert (
        client.get(f"/v1/jobs/{job['id']}/result", params={"format": "bvh"}).status_code == 422
    )  # which one?


def test_interpolate_two_motions(client):
    job = _run(client, "/v1/interpolate", {"a": motion_doc(30, 1), "b": motion_doc(30, 2), "steps": 3})
    assert len(client.get(f"/v1/jobs/{job['id']}/result").json()["motions"]) == 3


def test_compose_two_motions(client):
    job = _run(client, "/v1/compose", {"local": motion_doc(30, 1), "global": motion_doc(30, 2)})
    assert _bvh(client, job["id"]).num_frames == 30


def test_fit_a_motion_on_its_own_skeleton(client):
    doc = json_motion.to_dict(drop_root(walker(20, seed=4)))  # with its skeleton block
    job = _run(client, "/v1/fit", {"motion": doc, "iterations": 2, "fps": 60})
    assert _bvh(client, job["id"]).num_frames == 19 * 2 + 1


def test_an_idempotency_key_returns_the_same_job_and_refuses_another_body(client):
    headers = {"Idempotency-Key": "sample-once"}
    first = client.post("/v1/sample", json={"seed": 7}, headers=headers)
    again = client.post("/v1/sample", json={"seed": 7}, headers=headers)
    assert first.status_code == again.status_code == 202 and first.json()["id"] == again.json()["id"]
    other = client.post("/v1/sample", json={"seed": 8}, headers=headers)
    assert other.status_code == 409 and other.headers["content-type"] == "application/problem+json"


def test_interpolate_and_compose_accept_bvh_text_for_either_motion(client):
    text = bvh.dumps(
        walker(30, seed=5)
    )  # the raw skeleton (centimetres): the data's adapter drops joint_Root
    job = _run(client, "/v1/interpolate", {"a": text, "b": motion_doc(30, 2), "steps": 2})
    assert len(client.get(f"/v1/jobs/{job['id']}/result").json()["motions"]) == 2
    job = _run(client, "/v1/compose", {"local": motion_doc(30, 1), "global": text})
    assert _bvh(client, job["id"]).num_frames == 30


def test_malformed_bvh_text_in_a_json_field_names_its_line(client):
    bad = bvh.dumps(walker(10, seed=6)).replace("OFFSET", "OFFSTE", 1)
    r = client.post("/v1/compose", json={"local": bad, "global": motion_doc(30, 2)})
    assert r.status_code == 422 and r.json()["errors"][0].get("line") == 4


def test_queued_inbetweenings_of_one_length_run_in_one_batch(client):
    """While the worker is busy, three in-betweenings of one length and iteration count queue up: the
    worker then takes them together (one start time) and each gets its own result."""
    doc = motion_doc(30)

    def keys(f):
        return {
            "fps": 30,
            "length": 30,
            "joints": doc["joints"],
            "units": "cm",
            "keyframes": [
                {"frame": 0, "root_position": doc["root_positions"][0], "rotations": doc["rotations"][0]},
                {"frame": f, "root_position": doc["root_positions"][f], "rotations": doc["rotations"][f]},
            ],
        }

    busy = client.post("/v1/reconstruct", json={"motion": motion_doc(128), "iterations": 400}).json()["id"]
    ids = [
        client.post("/v1/inbetween", json={"keyframes": keys(f), "iterations": 3}).json()["id"]
        for f in (10, 20, 29)
    ]
    assert client.get(f"/v1/jobs/{busy}").json()["status"] in ("queued", "running")
    done = [wait_for(client, i) for i in ids]
    assert [d["status"] for d in done] == ["succeeded"] * 3
    assert len({d["started_at"] for d in done}) == 1
    last = [client.get(f"/v1/jobs/{i}/result").json()["motion"]["root_positions"][-1] for i in ids]
    assert last[2] == pytest.approx(doc["root_positions"][29], abs=1e-6) and last[0] != last[2]
    wait_for(client, busy)
