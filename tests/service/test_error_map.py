"""One map from exceptions to problems (``service.errors``): a request refused at the door and a job that
fails in a worker with the same exception describe it the same way (type, title, detail, errors)."""

import inspect

import pytest

import nemf_core.errors
from nemf_core.io import json_motion
from nemf_core.model.checkpoint import load_checkpoint
from service.errors import job_error, problem_of
from service.jobs.spec import job_spec, json_source
from service.jobs.store import JobStore
from service.jobs.worker import execute
from tests.data.corpus import walker
from tests.service.conftest import motion_doc

LIBRARY_ERRORS = [
    cls
    for _, cls in inspect.getmembers(nemf_core.errors, inspect.isclass)
    if issubclass(cls, Exception) and cls.__module__ == nemf_core.errors.__name__
]


@pytest.mark.parametrize("cls", LIBRARY_ERRORS, ids=lambda c: c.__name__)
def test_every_library_error_is_a_problem_with_a_type(cls):
    problem = problem_of(cls("something is wrong"))
    assert (
        problem is not None and 400 <= problem.status < 600 and problem.type.startswith("urn:nemf:problem:")
    )
    assert job_error(cls("something is wrong"))["type"] == problem.type


def _zero_quaternion() -> dict:
    doc = motion_doc(10)
    doc["rotations"][3][2] = [0, 0, 0, 0]
    return doc


def _other_skeleton() -> dict:
    """A rig no preset maps: the dataset's joints renamed."""
    doc = json_motion.to_dict(walker(10, seed=1).to_units("m"))
    doc["joints"] = [f"bone{i}" for i in range(len(doc["joints"]))]
    return doc


@pytest.mark.parametrize("make_doc", [_zero_quaternion, _other_skeleton], ids=["motion-format", "skeleton"])
def test_a_failed_job_records_the_problem_a_request_gets(client, tiny_checkpoint, tmp_path, make_doc):
    doc = make_doc()
    answer = client.post("/v1/reconstruct", json={"motion": doc, "iterations": 1})
    assert answer.status_code == 422, answer.text
    store = JobStore(tmp_path / "jobs.sqlite3")
    store.create("reconstruct", job_spec("reconstruct", {"motion": json_source(doc)}, {"iterations": 1}), 4)
    job = store.claim(worker_pid=1)
    execute(load_checkpoint(tiny_checkpoint), store, job, timeout_s=60)
    error = store.get(job.id).error
    assert error == {k: answer.json()[k] for k in ("type", "title", "detail", "errors")}
