"""The add-on's standard-library client (``nemf_blender.client``) against a real ``nemf serve``, with
documents that ``nemf_blender.convert`` writes: what the add-on sends, minus Blender."""

from __future__ import annotations

import math

import pytest
from nemf_blender import convert
from nemf_blender.client import BackgroundJob, Client, ServiceError, problem_message
from nemf_blender.convert import Pose, RestBone

# the tiny test model's joints (tests/data/corpus.py), Z up as in Blender: offsets from the parent
MODEL_BONES = [
    ("Hips", None, (0.0, 0.0, 0.9)),
    ("Spine", "Hips", (0.0, 0.0, 0.15)),
    ("Head", "Spine", (0.0, 0.0, 0.45)),
    ("UpperLeg_L", "Hips", (0.09, 0.0, -0.05)),
    ("LowerLeg_L", "UpperLeg_L", (0.0, 0.0, -0.4)),
    ("Foot_L", "LowerLeg_L", (0.0, 0.0, -0.38)),
    ("Toes_L", "Foot_L", (0.0, -0.12, -0.05)),
    ("UpperLeg_R", "Hips", (-0.09, 0.0, -0.05)),
    ("LowerLeg_R", "UpperLeg_R", (0.0, 0.0, -0.4)),
    ("Foot_R", "LowerLeg_R", (0.0, 0.0, -0.38)),
    ("Toes_R", "Foot_R", (0.0, -0.12, -0.05)),
]
ITERATIONS = 10


def model_rig() -> convert.Rig:
    """An armature with the model's joint names and parents (the service's own-skeleton path), each
    bone with a rest orientation of its own."""
    heads, bones = {}, []
    for i, (name, parent, offset) in enumerate(MODEL_BONES):
        base = heads[parent] if parent else (0.0, 0.0, 0.0)
        heads[name] = tuple(b + o for b, o in zip(base, offset))
        a = 0.4 * i
        rest = convert.quat_normalized((math.cos(a), 0.6 * math.sin(a), 0.0, 0.8 * math.sin(a)))
        tail = (heads[name][0], heads[name][1] - 0.05, heads[name][2])
        bones.append(RestBone(name, parent, heads[name], tail, rest))
    return convert.rig_of(bones)


def keys(rig: convert.Rig) -> dict[int, Pose]:
    out = {}
    for f in (1, 13, 25):
        rotations = {
            b.name: convert.quat_normalized((1.0, 0.2 * math.sin(f + i), 0.1 * math.cos(f), 0.05 * i))
            for i, b in enumerate(rig.bones)
        }
        out[f] = Pose(rotations, (0.0, 0.04 * f, 0.01 * f))
    return out


@pytest.fixture
def client(service) -> Client:
    return Client(service.url, service.api_key)


def inbetween_body(rig, start=1, end=25, iterations=ITERATIONS) -> dict:
    doc = convert.keyframe_document(rig, 24.0, start, end, keys(rig))
    return convert.request_body("inbetween", doc, iterations)


def test_in_betweening_keeps_the_keys_of_an_armature_with_the_models_joints(client):
    rig = model_rig()
    result = client.run("/v1/inbetween", inbetween_body(rig))
    poses = convert.poses_of_result(rig, result)
    assert len(poses) == 25
    for f, pose in keys(rig).items():
        got = poses[f - 1]
        assert max(abs(a - b) for a, b in zip(got.root_location, pose.root_location)) < 1e-6
        for name, q in pose.rotations.items():
            same = convert.same_hemisphere(q, got.rotations[name])
            assert max(abs(a - b) for a, b in zip(same, q)) < 1e-6, (f, name)


def test_a_background_job_reports_progress_then_the_result(client):
    seen = []
    job = BackgroundJob(client, "/v1/inbetween", inbetween_body(model_rig()))
    job._update = lambda p: (seen.append(p), setattr(job, "progress", p))
    job.start().join(60)
    assert job.done and job.error is None, job.error
    assert len(convert.result_motion(job.result)["rotations"]) == 25
    assert seen[-1].status == "succeeded" and seen[-1].fraction == 1.0
    assert seen[-1].iteration == seen[-1].total == ITERATIONS


def test_a_cancelled_job_ends_cancelled(client):
    job = BackgroundJob(client, "/v1/inbetween", inbetween_body(model_rig(), iterations=2000))
    job.cancel()
    job.start().join(60)
    assert isinstance(job.error, ServiceError) and str(job.error) == "the job was cancelled"


def test_a_wrong_api_key_says_so(service):
    with pytest.raises(ServiceError, match="^401 Unauthorized: a valid X-API-Key header is required$"):
        Client(service.url, "wrong").rigs()


def test_refused_requests_show_the_problem_and_its_field(client):
    body = inbetween_body(model_rig(), iterations=99_999)
    with pytest.raises(ServiceError, match="^422 .*iterations: 99999 is more than the limit of") as err:
        client.submit("/v1/inbetween", body)
    assert err.value.status == 422 and err.value.problem["status"] == 422


def test_rigs_lists_the_presets(client):
    assert "model" in [p["name"] for p in client.rigs()["presets"]]


def test_an_unreachable_service_is_named():
    with pytest.raises(ServiceError, match="cannot reach the service at http://127.0.0.1:9"):
        Client("http://127.0.0.1:9").rigs()
    with pytest.raises(ServiceError, match="must start with http://"):
        Client("localhost:8000")


def test_problem_messages_name_fields_and_lines_once():
    problem = {
        "status": 422,
        "title": "Invalid input",
        "detail": "keyframes[1].frame: bad",
        "errors": [
            {"field": "keyframes[1].frame", "message": "bad"},
            {"field": "body", "message": "x", "line": 3},
        ],
    }
    assert problem_message(problem) == "422 Invalid input: keyframes[1].frame: bad; body line 3: x"
    assert problem_message({}) == "unknown error"
