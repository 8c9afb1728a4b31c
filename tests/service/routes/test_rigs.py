"""Requests on a user's own rig: keyframes and motions with a skeleton block or as BVH come back on that
rig, at its rate, in its conventions or in the ones asked for; GET /v1/rigs lists the presets."""

from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from nemf_core.io import bvh, json_motion
from nemf_core.io import keyframes as keyframes_io
from nemf_core.model.checkpoint import load_checkpoint
from nemf_core.motion.ops import resample
from nemf_core.rig.stock import stock_skeleton
from nemf_core.tasks.rigs import binding
from service.app import create_app
from service.settings import Settings
from tests.io.gltf_validator import assert_valid, report
from tests.service.conftest import wait_for, wait_ready

EXAMPLES = Path(__file__).resolve().parents[3] / "examples"


@pytest.fixture(scope="module")
def model():
    return load_checkpoint(None)  # the bundled model: the stock rigs need its 21 joints


@pytest.fixture(scope="module")
def client(new_database):
    """The service on the bundled model."""
    db = new_database("rigs")
    with TestClient(create_app(Settings(database=db, workers=1, threads_per_worker=1))) as c:
        wait_ready(c)
        yield c


@pytest.fixture(scope="module")
def walk(model):
    """The example motion on the model's skeleton, in metres."""
    return json_motion.load(EXAMPLES / "motion_a.json").to_units("m")


@pytest.fixture(scope="module")
def cmu_120(model, walk):
    """The example walk on a CMU-style 31-joint rig in centimetres at 120 fps (retargeted)."""
    cmu = stock_skeleton(model.skeleton, "cmu")
    return binding(model, cmu).from_model(resample(walk.frames(0, 41), 120.0))


def _keyframes(motion, frames) -> dict:
    return keyframes_io.document_of(motion, frames)


def test_rigs_lists_the_presets(client):
    body = client.get("/v1/rigs").json()
    names = {p["name"] for p in body["presets"]}
    assert {"model", "mixamo", "unreal", "cmu", "lafan1", "smpl"} <= names
    cmu = next(p for p in body["presets"] if p["name"] == "cmu")
    assert "LeftUpLeg" in cmu["joints"]["UpperLeg_L"] and "Hips" in body["model_joints"]


def test_cmu_keyframes_at_120_fps_come_back_on_the_rig_at_120_fps_with_every_value_exact(
    client, cmu_120, tmp_path
):
    frames = [*range(0, 40), 160]  # 10 context frames and a target at 30 fps
    doc = _keyframes(cmu_120, frames)
    job = wait_for(
        client, client.post("/v1/inbetween", json={"keyframes": doc, "iterations": 2}).json()["id"]
    )
    assert job["status"] == "succeeded", job
    result = client.get(f"/v1/jobs/{job['id']}/result").json()["motion"]
    assert result["joints"] == list(cmu_120.skeleton.names) and result["fps"] == 120
    assert len(result["rotations"]) == 161 and result["units"] == "cm"
    out = json_motion.from_dict(result)
    for f in frames:  # to the 7 decimals of the JSON document
        np.testing.assert_allclose(out.rotations[f], cmu_120.rotations[f], atol=1e-7)
        np.testing.assert_allclose(out.root_positions[f], cmu_120.root_positions[f], atol=1e-5)
    glb = client.get(f"/v1/jobs/{job['id']}/result", params={"format": "glb"})
    assert glb.status_code == 200 and glb.headers["content-type"] == "model/gltf-binary"
    (tmp_path / "result.glb").write_bytes(glb.content)
    assert_valid(report(tmp_path / "result.glb"))


def test_a_bvh_on_a_mixamo_rig_is_reconstructed_on_it_in_the_conventions_asked_for(client, model, walk):
    mixamo = binding(model, stock_skeleton(model.skeleton, "mixamo")).from_model(walk.frames(0, 30))
    text = bvh.dumps(mixamo.to_units("cm"))
    params = {
        "iterations": 1,
        "rig": "mixamo",
        "out_units": "m",
        "out_up_axis": "z",
        "rotation_format": "quat_xyzw",
    }
    answer = client.post(
        "/v1/reconstruct", content=text, headers={"content-type": "text/plain"}, params=params
    )
    job = wait_for(client, answer.json()["id"])
    assert job["status"] == "succeeded", job
    result = client.get(f"/v1/jobs/{job['id']}/result").json()["motion"]
    assert result["joints"] == list(mixamo.skeleton.names)
    assert (
        result["units"] == "m"
        and result["skeleton"]["up_axis"] == "z"
        and result["rotation_format"] == "quat_xyzw"
    )
    assert len(result["rotations"]) == 30


def test_a_rig_no_preset_maps_is_422_listing_the_unmapped_joints_and_a_map_fixes_it(client, model, cmu_120):
    doc = _keyframes(cmu_120, [0, 160])
    renamed = {n: f"j{i}" for i, n in enumerate(doc["joints"])}
    doc["joints"] = [renamed[n] for n in doc["joints"]]
    for end in doc["skeleton"]["end_sites"]:
        end["joint"] = renamed[end["joint"]]
    answer = client.post("/v1/inbetween", json={"keyframes": doc, "iterations": 1})
    assert answer.status_code == 422
    body = answer.json()
    assert body["title"] == "Rig not mapped" and "rig.Hips" in {e["field"] for e in body["errors"]}
    cmu_map = {  # the model joint -> CMU joint map the cmu preset would find, in the renamed joints
        m: renamed[u] for m, u in binding(load_checkpoint(None), cmu_120.skeleton).rig_map.joints.items()
    }
    job = client.post("/v1/inbetween", json={"keyframes": doc, "iterations": 1, "rig": cmu_map}).json()
    assert wait_for(client, job["id"])["status"] == "succeeded"


def test_sampling_on_a_target_rig(client, cmu_120):
    target = json_motion.to_dict(cmu_120.frames(0, 1))
    job = client.post("/v1/sample", json={"count": 2, "seed": 1, "skeleton": target}).json()
    assert wait_for(client, job["id"])["status"] == "succeeded"
    motions = client.get(f"/v1/jobs/{job['id']}/result").json()["motions"]
    assert len(motions) == 2 and all(m["joints"] == list(cmu_120.skeleton.names) for m in motions)


def test_the_inbetweening_length_limit_counts_frames_at_the_models_rate(client, cmu_120):
    limit = client.app.state.service.settings.max_inbetween_frames  # frames at 30 fps
    doc = {**_keyframes(cmu_120, [0]), "length": 4 * (limit - 1) + 2}  # one more frame at 30 fps
    answer = client.post("/v1/inbetween", json={"keyframes": doc, "iterations": 1})
    assert answer.status_code == 422 and answer.json()["errors"][0]["field"] == "keyframes.length"
    assert f"{limit + 1} at the model's 30 fps" in answer.json()["detail"]
    doc["length"] -= 1  # 4 (limit - 1) + 1 frames at 120 fps span exactly the limit at 30 fps
    job = client.post("/v1/inbetween", json={"keyframes": doc, "iterations": 1})
    assert job.status_code == 202, job.text
    client.delete(f"/v1/jobs/{job.json()['id']}")
