"""End to end on the bundled default model: the example keyframe file through HTTP to a valid BVH."""

import json
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from nemf_core.io import bvh
from nemf_core.model.checkpoint import read_metadata
from service.app import create_app
from service.settings import Settings
from tests.service.conftest import wait_for, wait_ready

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.fixture(scope="module")
def bundled_client(new_database):
    settings = Settings(database=new_database("bundled"), workers=1, threads_per_worker=1)
    with TestClient(create_app(settings)) as c:
        wait_ready(c)
        yield c


def test_example_keyframes_inbetween_to_a_bvh_of_the_model_skeleton(bundled_client):
    keys = json.loads((EXAMPLES / "keyframes_walk.json").read_text())
    r = bundled_client.post("/v1/inbetween", json={"keyframes": keys, "iterations": 20})
    assert r.status_code == 202, r.text
    job = wait_for(bundled_client, r.json()["id"], timeout=120)
    assert job["status"] == "succeeded", job
    text = bundled_client.get(f"/v1/jobs/{job['id']}/result", params={"format": "bvh"}).text
    motion = bvh.loads(text)
    model_joints = bundled_client.get("/v1/model").json()["skeleton"]["joints"]
    assert list(motion.skeleton.names) == model_joints and motion.num_frames == keys["length"]


def test_the_model_endpoint_reports_the_bundled_model_and_its_license(bundled_client):
    body = bundled_client.get("/v1/model").json()
    meta = read_metadata(Path(__file__).resolve().parents[2] / "nemf_core/checkpoints/default.safetensors")
    assert body["skeleton"]["joints"] == meta["skeleton"]["joints"]
    assert "CC-BY-NC-4.0" in json.dumps(body)


def _example(name):
    return json.loads((EXAMPLES / name).read_text())


@pytest.mark.parametrize(
    "path, body, count",
    [
        ("/v1/reconstruct", lambda: {"motion": _example("motion_a.json"), "iterations": 2, "fps": 60}, 1),
        ("/v1/inbetween", lambda: {"keyframes": _example("keyframes_partial.json"), "iterations": 2}, 1),
        ("/v1/sample", lambda: {"count": 2, "seed": 1}, 2),
        (
            "/v1/interpolate",
            lambda: {"a": _example("motion_a.json"), "b": _example("motion_b.json"), "steps": 2},
            2,
        ),
        ("/v1/compose", lambda: {"local": _example("motion_a.json"), "global": _example("motion_b.json")}, 1),
        ("/v1/fit", lambda: {"motion": _example("motion_b.json"), "iterations": 2}, 1),
    ],
)
def test_every_task_endpoint_runs_on_the_bundled_model(bundled_client, path, body, count):
    r = bundled_client.post(path, json=body())
    assert r.status_code == 202, r.text
    job = wait_for(bundled_client, r.json()["id"], timeout=120)
    assert job["status"] == "succeeded", job
    result = bundled_client.get(f"/v1/jobs/{job['id']}/result").json()
    motions = result.get("motions") or [result["motion"]]
    assert len(motions) == count
    text = bundled_client.get(
        f"/v1/jobs/{job['id']}/result",
        params={"format": "bvh", "index": 0} if count > 1 else {"format": "bvh"},
    ).text
    assert bvh.loads(text).skeleton.num_joints == 21


def test_the_example_keyframe_file_posted_as_it_is_inbetweens_with_the_query_iterations(bundled_client):
    """``curl --data-binary @examples/keyframes_walk.json -H 'Content-Type: application/json'
    $S/v1/inbetween?iterations=2``: the file is the body, the options are in the query."""
    raw = (EXAMPLES / "keyframes_walk.json").read_bytes()
    r = bundled_client.post(
        "/v1/inbetween?iterations=2", content=raw, headers={"content-type": "application/json"}
    )
    assert r.status_code == 202, r.text
    job = wait_for(bundled_client, r.json()["id"], timeout=120)
    assert job["status"] == "succeeded" and job["progress"]["total"] == 2, job


@pytest.mark.parametrize("path", ["/v1/reconstruct", "/v1/fit"])
def test_the_example_motion_file_posted_as_it_is_runs_with_the_query_options(bundled_client, path):
    raw = (EXAMPLES / "motion_a.json").read_bytes()
    r = bundled_client.post(
        f"{path}?iterations=2&fps=60", content=raw, headers={"content-type": "application/json"}
    )
    assert r.status_code == 202, r.text
    job = wait_for(bundled_client, r.json()["id"], timeout=120)
    assert job["status"] == "succeeded" and job["progress"]["total"] == 2, job
    frames = len(json.loads(raw)["root_positions"])
    motion = bundled_client.get(f"/v1/jobs/{job['id']}/result").json()["motion"]
    assert motion["fps"] == 60 and len(motion["root_positions"]) == (frames - 1) * 2 + 1


def test_the_model_endpoint_shows_the_bundled_data_provenance_without_paths(bundled_client):
    data = bundled_client.get("/v1/model").json()["data"]
    meta = read_metadata(Path(__file__).resolve().parents[2] / "nemf_core/checkpoints/default.safetensors")
    assert meta["data"]["dataset"].startswith("/") and "/" in meta["data"]["source"]  # what training wrote
    assert data["dataset"] == "bandai" and data["source"] == "bandai-namco-motion.tar.xz"
    assert data["name"] == meta["data"]["name"] and data["license"] == "CC-BY-NC-4.0"
