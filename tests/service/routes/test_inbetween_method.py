"""``POST /v1/inbetween`` with ``method``: the NeMF optimization, the transition model alone, or both;
a transition method is refused at the door where the model or the keyframes cannot take it."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from fastapi.testclient import TestClient

from nemf_core.io import json_motion
from nemf_core.motion.ops import drop_root
from service.app import create_app
from service.settings import Settings
from tests.data.corpus import walker
from tests.service.conftest import wait_for, wait_ready


def _keys(frames=(0, 10, 29), length=30, fps=30) -> dict:
    motion = drop_root(walker(length, seed=4))
    doc = json_motion.to_dict(motion, include_skeleton=False)
    return {
        "fps": fps,
        "length": length,
        "joints": doc["joints"],
        "units": doc["units"],
        "rotation_format": doc["rotation_format"],
        "keyframes": [
            {"frame": f, "root_position": doc["root_positions"][f], "rotations": doc["rotations"][f]}
            for f in frames
        ],
    }


@pytest.fixture(scope="module")
def transition_client(tiny_checkpoint, tmp_path_factory, new_database):
    """The service on the tiny model with a tiny transition model added (its output layer nudged so
    that it corrects the fill)."""
    from nemf_core.model.checkpoint import add_transition, load_checkpoint
    from nemf_core.model.transition import TINY_TRANSITION, TransitionModel

    base = load_checkpoint(tiny_checkpoint)
    torch.manual_seed(0)
    net = TransitionModel(TINY_TRANSITION, base.skeleton.num_joints, len(base.profile.contact_joints))
    with torch.no_grad():
        net.head.weight.normal_(0.0, 0.05)
        net.head.bias.normal_(0.0, 0.05)
    path = add_transition(tiny_checkpoint, net, tmp_path_factory.mktemp("t") / "t.safetensors")
    settings = Settings(checkpoint=path, database=new_database("method"), workers=1, threads_per_worker=1)
    with TestClient(create_app(settings)) as c:
        wait_ready(c)
        yield c


def test_a_transition_method_without_a_transition_model_is_a_422_naming_the_method(client):
    r = client.post("/v1/inbetween", json={"keyframes": _keys(), "method": "transition"})
    assert r.status_code == 422, r.text
    assert "method" in r.text and "no" in r.json()["detail"]
    r = client.post("/v1/inbetween", json={"keyframes": _keys(), "method": "sparkle"})
    assert r.status_code == 422 and "method" in r.text


@pytest.mark.parametrize("method", ["transition", "transition+nemf", "nemf"])
def test_each_method_runs_and_keeps_the_keys(transition_client, method):
    doc = _keys()
    job = transition_client.post("/v1/inbetween", json={"keyframes": doc, "method": method, "iterations": 3})
    assert job.status_code == 202, job.text
    done = wait_for(transition_client, job.json()["id"])
    assert done["status"] == "succeeded", done
    motion = transition_client.get(f"/v1/jobs/{done['id']}/result").json()["motion"]
    assert len(motion["rotations"]) == 30
    for key in doc["keyframes"]:  # to the document's decimals
        np.testing.assert_allclose(motion["root_positions"][key["frame"]], key["root_position"], atol=1e-6)


def test_keys_at_another_rate_are_refused_for_the_transition_model(transition_client):
    r = transition_client.post(
        "/v1/inbetween", json={"keyframes": _keys(length=60, fps=60, frames=(0, 59)), "method": "transition"}
    )
    assert r.status_code == 422, r.text
    assert "30 fps" in r.json()["detail"] and "method" in r.text
