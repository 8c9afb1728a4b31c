"""Every task end to end through the sync client against a real server: each input form (a BVH file, a
JSON motion file, a keyframe file, text, bytes and dicts), and the result as JSON, BVH and binary glTF."""

from __future__ import annotations

import json

from nemf_client import Job
from nemf_core.io import bvh, json_motion
from tests.client.conftest import bvh_text, fit_doc, keyframe_doc
from tests.service.conftest import motion_doc


def test_inbetween_a_keyframe_file_by_path_and_download_every_format(client, tmp_path):
    path = tmp_path / "keys.json"
    path.write_text(json.dumps(keyframe_doc(30)))
    job = client.submit("inbetween", keyframes=path, iterations=5)
    assert isinstance(job, Job) and job.kind == "inbetween" and job.status in ("queued", "running")
    done = client.wait(job, progress=False)
    assert done.status == "succeeded" and done.progress.total == 5
    doc = client.result(done)["motion"]
    assert json_motion.from_dict(doc).num_frames == 30
    assert bvh.loads(client.result(done, format="bvh"), units="cm").num_frames == 30
    assert client.result(done, format="glb")[:4] == b"glTF"
    for suffix, check in ((".json", b'{"motion"'), (".bvh", b"HIERARCHY"), (".glb", b"glTF")):
        written = client.download(done, tmp_path / f"filled{suffix}")
        assert written.read_bytes().startswith(check), suffix
    assert json.loads((tmp_path / "filled.json").read_text())["motion"] == doc


def test_reconstruct_a_bvh_file_sends_it_as_text_with_the_options_in_the_query(client, tmp_path):
    path = tmp_path / "walk.bvh"
    path.write_text(bvh_text(32))
    result = client.reconstruct(path, iterations=5, fps=60, units="cm", progress=False, format="bvh")
    motion = bvh.loads(result, units="cm")
    assert motion.fps == 60 and motion.num_frames == 31 * 2 + 1


def test_reconstruct_a_json_motion_file_and_in_memory_text(client, tmp_path):
    path = tmp_path / "walk.json"
    path.write_text(json.dumps(motion_doc(24)))
    by_path = client.reconstruct(path, iterations=3, progress=False)["motion"]
    by_text = client.reconstruct(json.dumps(motion_doc(24)), iterations=3, progress=False)["motion"]
    assert len(by_path["rotations"]) == len(by_text["rotations"]) == 24


def test_fit_a_bvh_upload_given_as_bytes(client):
    result = client.fit(bvh_text(20).encode(), iterations=5, progress=False)
    assert len(result["motion"]["rotations"]) == 20


def test_fit_a_json_motion_with_its_skeleton(client):
    assert len(client.fit(fit_doc(20), iterations=5, progress=False)["motion"]["rotations"]) == 20


def test_sample_several_motions_and_pick_one_as_bvh(client):
    job = client.wait(client.submit("sample", count=2, seed=3), progress=False)
    assert len(client.result(job)["motions"]) == 2
    assert bvh.loads(client.result(job, format="bvh", index=1), units="cm").num_frames > 1


def test_interpolate_a_json_motion_to_a_bvh_text(client):
    result = client.interpolate(motion_doc(20, 1), bvh_text(20, 2), steps=3, iterations=2, progress=False)
    assert len(result["motions"]) == 3


def test_compose_takes_global_underscore_for_the_global_motion(client):
    result = client.compose(motion_doc(20, 1), motion_doc(20, 2), iterations=1, progress=False)
    assert len(result["motion"]["rotations"]) == 20


def test_submit_takes_options_as_a_dict_and_returns_the_queued_job(client):
    job = client.submit("inbetween", keyframes=keyframe_doc(30), options={"iterations": 4, "foot_lock": True})
    assert client.get(job.id).id == job.id
    assert client.wait(job.id, progress=False).progress.total == 4
    assert job.id in [j.id for j in client.jobs(limit=50)]
