"""Job resources: listing, cancellation of queued and running jobs, results before they exist, results as
binary glTF."""

import pygltflib

from tests.io import gltf_validator
from tests.service.conftest import motion_doc, wait_for, wait_for_progress


def test_cancel_a_running_job_and_a_queued_one(client):
    long = client.post("/v1/reconstruct", json={"motion": motion_doc(60), "iterations": 2000}).json()
    wait_for_progress(client, long["id"])
    queued = client.post("/v1/sample", json={}).json()  # one worker, busy: this one waits
    assert client.get(f"/v1/jobs/{queued['id']}/result").status_code == 409
    assert client.delete(f"/v1/jobs/{queued['id']}").json()["status"] == "cancelled"
    flagged = client.delete(f"/v1/jobs/{long['id']}").json()
    assert flagged["cancel_requested"] and flagged["status"] in ("running", "cancelled")
    done = wait_for(client, long["id"], timeout=10)
    assert done["status"] == "cancelled" and done["progress"]["iteration"] < 2000
    assert client.get(f"/v1/jobs/{long['id']}/result").status_code == 409


def test_recent_jobs_are_listed_newest_first(client):
    ids = [client.post("/v1/sample", json={"seed": s}).json()["id"] for s in (11, 12)]
    listed = [j["id"] for j in client.get("/v1/jobs", params={"limit": 5}).json()["jobs"]]
    assert listed[:2] == ids[::-1]
    for i in ids:
        wait_for(client, i)


def test_input_the_core_refuses_fails_the_job_and_the_worker_goes_on(client):
    doc = motion_doc(10)
    keyframes = {
        "fps": 30,
        "length": 10,
        "joints": doc["joints"],
        "units": "cm",
        "keyframes": [{"frame": 0, "root_position": doc["root_positions"][0]}],
    }
    # the test model has no keyframe encoder: only the core's in-betweening knows that
    body = {"keyframes": keyframes, "iterations": 1, "start": "encoder"}
    failed = wait_for(client, client.post("/v1/inbetween", json=body).json()["id"])
    assert failed["status"] == "failed" and "no keyframe encoder" in failed["error"]["detail"]
    assert wait_for(client, client.post("/v1/sample", json={}).json()["id"])["status"] == "succeeded"


def test_pick_one_of_several_motions_as_binary_gltf(client, tmp_path):
    job = wait_for(client, client.post("/v1/sample", json={"count": 2, "seed": 5}).json()["id"])
    assert job["status"] == "succeeded", job
    r = client.get(f"/v1/jobs/{job['id']}/result", params={"format": "glb", "index": 1})
    assert r.status_code == 200 and r.headers["content-type"] == "model/gltf-binary"
    assert r.content[:4] == b"glTF"
    doc = client.get(f"/v1/jobs/{job['id']}/result").json()["motions"][1]
    glb = pygltflib.GLTF2.load_from_bytes(r.content)
    assert [glb.nodes[j].name for j in glb.skins[0].joints] == doc["joints"]
    path = tmp_path / "sample.glb"
    path.write_bytes(r.content)
    gltf_validator.assert_valid(gltf_validator.report(path))
    assert (
        client.get(f"/v1/jobs/{job['id']}/result", params={"format": "glb"}).status_code == 422
    )  # which one?
