"""End to end on the bundled default model: the example keyframe file through HTTP to a valid BVH."""

import json
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from nemf_core.checkpoint import read_metadata
from nemf_core.io import bvh
from service.app import create_app
from service.settings import Settings
from tests.service.conftest import wait_for, wait_ready

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.fixture(scope="module")
def bundled_client(tmp_path_factory):
    settings = Settings(database=tmp_path_factory.mktemp("bundled") / "jobs.sqlite3", workers=1, threads_per_worker=1)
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
