"""A worker's handling of one job: outcomes recorded in the store, throttled progress, no crash."""

import pytest

from nemf_core.checkpoint import load_checkpoint
from service.jobs.spec import job_spec, json_source
from service.jobs.store import JobStore
from service.jobs.worker import ProgressWriter, execute
from tests.service.conftest import motion_doc


@pytest.fixture(scope="module")
def model(tiny_checkpoint):
    return load_checkpoint(tiny_checkpoint)


@pytest.fixture
def store(tmp_path):
    return JobStore(tmp_path / "jobs.sqlite3")


def _claimed(store, spec):
    store.create(spec["kind"], spec, queue_limit=4)
    return store.claim(worker_pid=1)


def test_progress_is_written_every_few_iterations_and_on_the_last(store):
    job = _claimed(store, job_spec("sample", {}, {}))
    writes = []
    store.update_progress = lambda *args: writes.append(args[1])
    progress = ProgressWriter(store, job.id, every=5)
    for i in range(1, 13):
        progress(i, 12, 0.1)
    assert writes == [1, 5, 10, 12]


def test_a_bad_spec_fails_the_job_with_the_field(model, store):
    doc = motion_doc(10)
    doc["root_positions"][4][0] = "x"
    job = _claimed(store, job_spec("reconstruct", {"motion": json_source(doc)}, {"iterations": 1}))
    execute(model, store, job, timeout_s=60)
    failed = store.get(job.id)
    assert failed.status == "failed" and failed.error["errors"][0]["field"] == "motion.root_positions"


def test_a_job_past_its_timeout_fails(model, store):
    job = _claimed(store, job_spec("reconstruct", {"motion": json_source(motion_doc(20))}, {"iterations": 50}))
    execute(model, store, job, timeout_s=0)
    assert store.get(job.id).error["title"] == "Job timed out"


def test_a_cancel_flag_set_before_the_run_cancels_it(model, store):
    job = _claimed(store, job_spec("reconstruct", {"motion": json_source(motion_doc(20))}, {"iterations": 50}))
    store.request_cancel(job.id)
    execute(model, store, job, timeout_s=60)
    assert store.get(job.id).status == "cancelled" and store.get(job.id).result is None
