"""A worker's handling of one job: outcomes recorded in the store, throttled progress, no crash."""

import pytest

from service.jobs.spec import job_spec, json_source
from service.jobs.worker import ProgressWriter, execute
from tests.service.conftest import motion_doc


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
    job = _claimed(
        store, job_spec("reconstruct", {"motion": json_source(motion_doc(20))}, {"iterations": 50})
    )
    execute(model, store, job, timeout_s=0)
    assert store.get(job.id).error["title"] == "Job timed out"


def test_a_cancel_flag_set_before_the_run_cancels_it(model, store):
    job = _claimed(
        store, job_spec("reconstruct", {"motion": json_source(motion_doc(20))}, {"iterations": 50})
    )
    store.request_cancel(job.id)
    execute(model, store, job, timeout_s=60)
    assert store.get(job.id).status == "cancelled" and store.get(job.id).result is None


def keyframe_doc(length: int, frames, seed: int = 0) -> dict:
    """A keyframe document (centimetres) on the tiny model's skeleton, keyed at ``frames``."""
    from nemf_core.motion.ops import drop_root
    from tests.data.corpus import walker

    m = drop_root(walker(length, seed=seed))
    return {
        "fps": 30,
        "length": length,
        "joints": list(m.skeleton.names),
        "units": m.skeleton.units,
        "rotation_format": "quat_wxyz",
        "keyframes": [
            {
                "frame": int(f),
                "root_position": m.root_positions[f].tolist(),
                "rotations": m.rotations[f].tolist(),
            }
            for f in frames
        ],
    }


def inbetween_spec(length=30, frames=(0, 12, 29), seed=0, iterations=6):
    return job_spec(
        "inbetween", {"keyframes": keyframe_doc(length, frames, seed)}, {"iterations": iterations}
    )


def test_claim_like_takes_only_queued_jobs_with_the_same_batch_key(store):
    from service.jobs.spec import batch_key

    ids = [
        store.create(s["kind"], s, queue_limit=8)[0].id
        for s in (
            inbetween_spec(seed=0),
            inbetween_spec(length=40, frames=(0, 39)),
            inbetween_spec(seed=1),
            job_spec("sample", {}, {}),
            inbetween_spec(seed=2, iterations=7),
            inbetween_spec(seed=3),
        )
    ]
    first = store.claim(worker_pid=7)
    assert first.id == ids[0]
    more = store.claim_like(7, first, limit=1, key=batch_key)
    assert [j.id for j in more] == [ids[2]]
    more = store.claim_like(7, first, limit=8, key=batch_key)
    assert [j.id for j in more] == [ids[5]]
    assert all(
        store.get(i).status == "running" and store.get(i).worker_pid == 7 for i in (ids[0], ids[2], ids[5])
    )
    assert [store.get(i).status for i in (ids[1], ids[3], ids[4])] == ["queued"] * 3
    assert store.claim_like(7, store.get(ids[3]), limit=8, key=batch_key) == []  # sampling never batches


def test_a_batch_records_each_jobs_own_outcome(model, store):
    """Four in-betweenings claimed together: a bad one fails alone naming its field, a cancelled one
    ends cancelled, and the other two succeed with what each gives when run alone, to the bit."""
    from service.jobs.spec import batch_key
    from service.jobs.worker import execute_batch

    bad = inbetween_spec(seed=2)
    bad["inputs"]["keyframes"]["keyframes"][1]["rotations"][0] = [1.0, 0.0]
    specs = [inbetween_spec(seed=0), bad, inbetween_spec(seed=1), inbetween_spec(seed=3)]
    ids = [store.create("inbetween", s, queue_limit=8)[0].id for s in specs]
    first = store.claim(worker_pid=1)
    jobs = [first, *store.claim_like(1, first, limit=7, key=batch_key)]
    assert [j.id for j in jobs] == ids
    store.request_cancel(ids[3])
    execute_batch(model, store, jobs, timeout_s=60)
    done = [store.get(i) for i in ids]
    assert [j.status for j in done] == ["succeeded", "failed", "succeeded", "cancelled"]
    assert done[1].error["errors"][0]["field"].startswith("keyframes.keyframes[1].rotations")
    for i, spec in ((0, specs[0]), (2, specs[2])):
        alone = store.create("inbetween", spec, queue_limit=8)[0]
        execute(model, store, store.claim(worker_pid=2), timeout_s=60)
        assert done[i].result == store.get(alone.id).result


def long_high_rate_spec(model, seed: int = 0) -> dict:
    """An in-betweening at 60 fps spanning two and a half clips at the model's rate (three windows, each
    rendered at 60 fps), keyed every half second."""
    length = 5 * model.clip_length
    doc = keyframe_doc(length, [*range(0, length, 30), length - 1], seed) | {"fps": 60}
    return job_spec("inbetween", {"keyframes": doc}, {"iterations": 2})


class StopsDuringRendering:
    """Stop checks that read the store at every call (no poll interval), and a ``decode_tensors`` for the
    in-betweening's rendering that, at its first call, asks ``stop`` (``"cancel"``: the job's DELETE, on
    the store; ``"timeout"``: its deadline passes) of the jobs in ``targets``; ``rendered`` counts the
    windows decoded."""

    def __init__(self, monkeypatch, store, how: str):
        import nemf_core.tasks.inbetween as inbetween_module
        from service.jobs import worker

        self.store, self.how, self.targets, self.rendered = store, how, [], []
        self.checks: dict[str, worker.StopCheck] = {}
        self._decode, stop_check = inbetween_module.decode_tensors, worker.StopCheck

        def check(store, job_id, *args, **kwargs):
            self.checks[job_id] = stop_check(store, job_id, *args, poll_s=0.0, **kwargs)
            return self.checks[job_id]

        monkeypatch.setattr(worker, "StopCheck", check)
        monkeypatch.setattr(inbetween_module, "decode_tensors", self.decode)

    def decode(self, *args, **kwargs):
        if not self.rendered:
            for job_id in self.targets:
                if self.how == "cancel":
                    self.store.request_cancel(job_id)
                else:
                    self.checks[job_id].deadline = 0.0
        self.rendered.append(1)
        return self._decode(*args, **kwargs)


@pytest.mark.parametrize("how, status", [("cancel", "cancelled"), ("timeout", "failed")])
def test_a_stop_during_the_rendering_ends_the_job_there_with_no_result(
    model, store, monkeypatch, how, status
):
    """A DELETE (or the timeout) that comes once the optimization is over, while the first of three
    windows renders, ends the job after that window: cancelled (or timed out), not succeeded."""
    stops = StopsDuringRendering(monkeypatch, store, how)
    job = _claimed(store, long_high_rate_spec(model))
    stops.targets.append(job.id)
    execute(model, store, job, timeout_s=60)
    done = store.get(job.id)
    assert done.status == status and done.result is None and len(stops.rendered) == 1
    assert how == "cancel" or done.error["title"] == "Job timed out"


def test_a_batch_job_cancelled_during_the_rendering_ends_cancelled_and_the_other_succeeds(
    model, store, monkeypatch
):
    from service.jobs.spec import batch_key
    from service.jobs.worker import execute_batch

    stops = StopsDuringRendering(monkeypatch, store, "cancel")
    ids = [store.create("inbetween", long_high_rate_spec(model, s), queue_limit=8)[0].id for s in (0, 1)]
    first = store.claim(worker_pid=1)
    jobs = [first, *store.claim_like(1, first, limit=7, key=batch_key)]
    stops.targets.append(ids[0])
    execute_batch(model, store, jobs, timeout_s=60)
    done = [store.get(i) for i in ids]
    assert [j.status for j in done] == ["cancelled", "succeeded"]
    assert done[0].result is None and done[1].result["motion"]["fps"] == 60
