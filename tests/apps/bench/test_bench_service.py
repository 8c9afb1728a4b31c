"""``nemf bench service``: the load benchmark against a real ``nemf serve`` on the tiny checkpoint, and
the pure helpers it is built from."""

from __future__ import annotations

import csv

import pytest
from typer.testing import CliRunner

from nemf_apps.bench.service_load import (
    Submission,
    keyframes_from_motion,
    kind_sequence,
    parse_mix,
    queue_depth,
    summarize,
)
from nemf_apps.cli import app

pytestmark = pytest.mark.slow  # load: real servers under closed-loop clients

runner = CliRunner()
QUEUE_LIMIT = 2


@pytest.fixture(scope="module")
def bench_run(tiny_checkpoint, tmp_path_factory):
    """One benchmark: 1 worker, 1 then 4 clients, a queue of 2, 2 s per step; (printed output, CSV rows)."""
    csv_path = tmp_path_factory.mktemp("bench-service") / "rows.csv"
    args = [
        "bench",
        "service",
        "--checkpoint",
        str(tiny_checkpoint),
        "--workers",
        "1",
        "--concurrency",
        "1,4",
        "--queue-limit",
        str(QUEUE_LIMIT),
        "--duration",
        "2",
        "--iterations",
        "40",
        "--threads-per-worker",
        "1",
        "--csv",
        str(csv_path),
    ]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    with open(csv_path, newline="") as f:
        return r.output, list(csv.DictReader(f))


def test_the_table_has_a_row_per_concurrency_and_kind(bench_run):
    output, _ = bench_run
    table = [line.strip("|").split("|") for line in output.splitlines() if line.startswith("| ")]
    header = [c.strip() for c in table[0]]
    assert header[:4] == ["clients", "kind", "req/s", "jobs/min"]
    assert {
        "p50 (s)",
        "p95 (s)",
        "p99 (s)",
        "max queue",
        "429s",
        "5xx",
        "accepted",
        "completed",
        "lost",
    } <= set(header)
    cells = [(row[0].strip(), row[1].strip()) for row in table[1:]]
    assert cells == [(c, k) for c in ("1", "4") for k in ("sample", "inbetween", "all")]
    assert "every accepted job completed: yes" in output


def test_429s_appear_only_once_clients_outnumber_the_worker_and_the_queue(bench_run):
    _, rows = bench_run
    total = {int(r["clients"]): r for r in rows if r["kind"] == "all"}
    assert int(total[1]["rejected_429"]) == 0
    assert int(total[4]["rejected_429"]) > 0
    assert float(total[4]["max_queue"]) <= QUEUE_LIMIT


def test_every_accepted_job_completes_with_no_5xx(bench_run):
    _, rows = bench_run
    for r in rows:
        assert int(r["accepted"]) > 0 and int(r["http_5xx"]) == 0, r
        assert int(r["accepted"]) == int(r["completed"]) and int(r["lost"]) == 0, r


def test_mix_weights_interleave_kinds():
    mix = parse_mix("sample=2, inbetween")
    assert mix == (("sample", 2), ("inbetween", 1))
    assert kind_sequence(mix) == ["sample", "inbetween", "sample"]


@pytest.mark.parametrize("text", ["reconstruct=1", "sample=x", "sample=0", ""])
def test_a_bad_mix_is_refused(text):
    with pytest.raises(ValueError):
        parse_mix(text)


def test_keyframes_are_evenly_spaced_poses_of_the_motion():
    doc = {
        "fps": 30.0,
        "joints": ["a"],
        "units": "m",
        "rotation_format": "quat_wxyz",
        "root_positions": [[0, 0, float(t)] for t in range(10)],
        "rotations": [[[1, 0, 0, 0]]] * 10,
    }
    keys = keyframes_from_motion(doc, count=3, frames=9)
    assert keys["length"] == 9 and [k["frame"] for k in keys["keyframes"]] == [0, 4, 8]
    assert keys["keyframes"][1]["root_position"] == [0, 0, 4.0]


def test_queue_depth_is_read_from_the_metrics_text():
    text = "# HELP nemf_queue_depth Jobs queued\n# TYPE nemf_queue_depth gauge\nnemf_queue_depth 3.0\n"
    assert queue_depth(text) == 3.0 and queue_depth("other 1\n") is None


def test_summary_counts_lost_jobs_and_latency_of_succeeded_ones_only():
    subs = [
        Submission("sample", 202, "a", "succeeded", 1.0),
        Submission("sample", 202, "b", "succeeded", 3.0),
        Submission("sample", 202, "c", "running"),
        Submission("sample", 429),
        Submission("sample", 503),
    ]
    row = summarize(subs, elapsed_s=60.0)
    assert (row["accepted"], row["completed"], row["lost"], row["rejected_429"], row["http_5xx"]) == (
        3,
        2,
        1,
        1,
        1,
    )
    assert row["p50_s"] == 2.0 and row["jobs_per_min"] == 2.0 and row["req_per_s"] == 5 / 60


def test_client_latency_times_lafan_style_inbetweenings_end_to_end(tiny_checkpoint):
    import json

    args = ["bench", "service", "--checkpoint", str(tiny_checkpoint), "--client-latency", "2"]
    r = runner.invoke(app, [*args, "--iterations", "3", "--json"])
    assert r.exit_code == 0, r.output
    res = json.loads(r.output.strip().splitlines()[-1])
    assert res["frames"] == 41 and res["iterations"] == 3 and len(res["runs_s"]) == 2
    assert 0 < res["server_s"] <= res["client_s"]


def test_client_latency_without_a_count_sends_none_and_says_so(tiny_checkpoint, monkeypatch):
    """The text report of ``--default-iterations`` (the measurement itself is the test above's)."""
    from nemf_apps.bench import service_load

    asked = {}

    def measure(runs, frames, iterations, checkpoint, threads):
        asked.update(runs=runs, frames=frames, iterations=iterations)
        return {
            "frames": frames,
            "iterations": iterations,
            "runs_s": [1.5, 1.25],
            "client_s": 1.5,
            "server_s": 1.0,
        }

    monkeypatch.setattr(service_load, "client_latency", measure)
    args = ["bench", "service", "--checkpoint", str(tiny_checkpoint), "--client-latency", "2"]
    r = runner.invoke(app, [*args, "--default-iterations", "--frames", "20"])
    assert r.exit_code == 0, r.output
    assert asked == {"runs": 2, "frames": 20, "iterations": None}
    from nemf_core import cpu

    assert r.output.splitlines()[0] == f"cpu: {cpu.cpu_features().describe()}"
    assert "in-betweening over HTTP, 20 frames" in r.output and "the model's default iterations" in r.output
    assert "client 1.50 s (median of 2: 1.50, 1.25), server 1.00 s" in r.output


def test_lafan_keyframes_are_the_context_and_the_target():
    from nemf_apps.bench.service_load import lafan_keyframes

    doc = {"fps": 30, "joints": ["a"], "units": "m", "rotation_format": "quat_wxyz",
           "rotations": [[[1, 0, 0, 0]]] * 50, "root_positions": [[0, 0, i] for i in range(50)]}  # fmt: skip
    kf = lafan_keyframes(doc, 41)
    assert kf["length"] == 41 and [k["frame"] for k in kf["keyframes"]] == [*range(10), 40]
    with pytest.raises(ValueError, match="frames must be"):
        lafan_keyframes(doc, 60)
