"""Reads that take only what they need (#27, item 4): a job's status, the list and a cancel read neither its
spec nor its result, the input route the spec alone, a result download its stored text undecoded; downloads
built from a result are kept beside it and purged with it. Each runs on both backends (``store``).

"Not read" is shown by corrupting the stored spec and result text underneath the store: a read that decoded
either would raise."""

from __future__ import annotations

import json
import sqlite3

import pytest

from service.jobs import exports
from service.jobs.store import JobStore

RESULT = {"motions": [{"fps": 30, "joints": ["a"], "n": i} for i in range(3)]}
SPEC = {"kind": "sample", "inputs": {}, "options": {"seed": 1}}


def execute(store, sqlite_sql: str, postgres_sql: str, args: tuple = ()) -> None:
    """Run SQL on ``store``'s database underneath it (``?`` placeholders on SQLite, ``%s`` on PostgreSQL)."""
    if isinstance(store, JobStore):
        with sqlite3.connect(store.path) as db:
            db.execute(sqlite_sql, args)
    else:
        _postgres(store, postgres_sql, args)


def _postgres(store, sql: str, args: tuple) -> None:
    import psycopg

    with psycopg.connect(store.url, autocommit=True) as db:
        db.execute(sql, args)


def spoil_result(store, job_id: str) -> None:
    """Make the stored result text of ``job_id`` unreadable as JSON, wherever the store keeps it (SQLite:
    ``job_results``, or ``jobs.result`` in a database written before that table)."""
    if not isinstance(store, JobStore):
        _postgres(store, "UPDATE jobs SET result = '{' WHERE id = %s", (job_id,))
        return
    with sqlite3.connect(store.path) as db:
        db.execute("UPDATE jobs SET result = '{' WHERE id = ? AND result IS NOT NULL", (job_id,))
        if db.execute("SELECT 1 FROM sqlite_master WHERE name = 'job_results'").fetchone():
            db.execute("UPDATE job_results SET result = '{' WHERE job_id = ?", (job_id,))


def corrupt(store, job_id: str) -> None:
    """Make the stored spec and result text of ``job_id`` unreadable as JSON."""
    execute(
        store,
        "UPDATE jobs SET spec = '{' WHERE id = ?",
        "UPDATE jobs SET spec = '{' WHERE id = %s",
        (job_id,),
    )
    spoil_result(store, job_id)


def succeeded(store, result: dict = RESULT, spec: dict = SPEC) -> str:
    """A job run to success with ``result`` (queued, claimed and finished through the store)."""
    job, _ = store.create("sample", spec, queue_limit=8)
    assert store.claim(worker_pid=7).id == job.id
    store.update_progress(job.id, 3, 4, 0.25)
    store.succeed(job.id, result)
    return job.id


def test_status_list_and_cancel_read_neither_the_spec_nor_the_result(store):
    job_id = succeeded(store)
    corrupt(store, job_id)
    with pytest.raises(json.JSONDecodeError):  # the whole job cannot be decoded any more
        store.get(job_id)
    summary = store.summary(job_id)
    assert (summary.id, summary.kind, summary.status, summary.cancel_requested) == (
        job_id,
        "sample",
        "succeeded",
        False,
    )
    assert (summary.iteration, summary.total, summary.loss, summary.error, summary.motions) == (
        3,
        4,
        0.25,
        None,
        3,
    )
    assert summary.created_at <= summary.started_at <= summary.finished_at
    assert [j.id for j in store.recent(5)] == [job_id] and store.recent(5)[0] == summary
    assert store.request_cancel(job_id) == summary  # a finished job is left as it is
    assert store.summary("nope") is None and store.request_cancel("nope") is None


def test_a_failed_jobs_summary_has_its_error_and_no_motions(store):
    job, _ = store.create("sample", SPEC, queue_limit=8)
    store.claim(worker_pid=7)
    store.fail(job.id, {"title": "Job failed", "detail": "no"})
    summary = store.summary(job.id)
    assert summary.status == "failed" and summary.error["detail"] == "no" and summary.motions is None
    assert store.open_result(job.id) is None


def test_the_input_route_reads_the_spec_alone(store):
    job_id = succeeded(store)
    spoil_result(store, job_id)
    assert store.spec(job_id) == SPEC and store.spec("nope") is None


def test_the_result_is_read_as_stored_in_pieces(store):
    big = {"motion": {"values": [[i / 7, -i / 3] for i in range(200_000)]}}  # about 8 MB of text
    job_id = succeeded(store, big)
    with store.open_result(job_id) as stored:
        pieces = []
        while piece := stored.read(1 << 20):
            pieces.append(piece)
    text = json.dumps(big, allow_nan=False).encode()
    assert b"".join(pieces) == text and stored.size == len(text) and max(map(len, pieces)) == 1 << 20
    assert store.summary(job_id).motions == 1
    assert store.open_result("nope") is None


def test_downloads_are_kept_by_name_and_purged_with_their_job(store):
    job_id = succeeded(store)
    assert store.export(job_id, "glb/1") is None
    store.put_export(job_id, "glb/1", b"glTF\x00\x01")
    store.put_export(job_id, "bvh/0", b"HIERARCHY")
    assert store.export(job_id, "glb/1") == b"glTF\x00\x01" and store.export(job_id, "bvh/0") == b"HIERARCHY"
    store.put_export("nope", "glb/0", b"x")  # no such job: nothing kept
    assert store.export("nope", "glb/0") is None
    queued, _ = store.create("sample", SPEC, queue_limit=8)
    store.put_export(queued.id, "glb/0", b"x")  # no result yet: nothing kept
    assert store.export(queued.id, "glb/0") is None
    assert store.purge_finished(older_than_s=-1) == 1
    assert store.export(job_id, "glb/1") is None and store.open_result(job_id) is None


def test_a_build_counts_the_motions_once_and_is_kept(store, monkeypatch):
    doc = {"fps": 30, "joints": ["root"], "rotations": [[[1, 0, 0, 0]]], "root_positions": [[0, 0, 0]]}
    job_id = succeeded(store, {"motions": [doc, doc]})
    encoded = []
    monkeypatch.setattr(exports, "encode", lambda d, fmt: encoded.append(fmt) or b"built")
    with pytest.raises(exports.ExportRefused) as refused:
        exports.build(store, job_id, "glb", None)
    assert refused.value.field == "index" and "2 motions" in refused.value.detail
    with pytest.raises(exports.ExportRefused):
        exports.build(store, job_id, "glb", 2)
    assert exports.build(store, job_id, "glb", 1) == ("glb/1", True)
    assert exports.build(store, job_id, "glb", 1) == ("glb/1", False)  # kept: not built again
    assert encoded == ["glb"] and store.export(job_id, "glb/1") == b"built"
    with pytest.raises(exports.ExportGone):
        exports.build(store, "nope", "glb", 0)


def test_a_result_stored_without_its_motion_count_is_counted_from_the_result(store, monkeypatch):
    job_id = succeeded(store)
    execute(
        store,
        "UPDATE job_results SET motions = NULL WHERE job_id = ?",
        "UPDATE jobs SET result_motions = NULL WHERE id = %s",
        (job_id,),
    )
    assert store.summary(job_id).motions is None
    monkeypatch.setattr(exports, "encode", lambda d, fmt: json.dumps(d).encode())
    with pytest.raises(exports.ExportRefused):
        exports.build(store, job_id, "bvh", None)
    assert exports.build(store, job_id, "bvh", 2) == ("bvh/2", True)
    assert json.loads(store.export(job_id, "bvh/2")) == RESULT["motions"][2]


def test_results_of_an_older_sqlite_store_move_to_their_table_when_it_opens(tmp_path):
    store = JobStore(tmp_path / "jobs.sqlite3")
    job, _ = store.create("sample", SPEC, queue_limit=8)
    store.claim(worker_pid=7)
    with sqlite3.connect(store.path) as db:  # as a store before job_results wrote it
        db.execute(
            "UPDATE jobs SET status = 'succeeded', result = ?, finished_at = 1 WHERE id = ?",
            (json.dumps(RESULT), job.id),
        )
    assert JobStore(store.path).get(job.id).result == RESULT
    assert store.summary(job.id).motions == 3
    with sqlite3.connect(store.path) as db:
        assert db.execute("SELECT COUNT(*) FROM jobs WHERE result IS NOT NULL").fetchone() == (0,)
