"""``nemf bench service --hostile``: each step without and with slow and invalid clients, with
``/health/live`` percentiles; the hostile mix's parsing and summary; the refusals (inputs the service
must refuse at the door), their sizes, timing and table."""

from __future__ import annotations

import csv
import json

import httpx
import pytest
from typer.testing import CliRunner

from nemf_apps.bench import refusals
from nemf_apps.bench.hostile import HostileMix, HostileStats, invalid_bodies, parse_hostile
from nemf_apps.bench.service_load import LoadConfig, variants
from nemf_apps.cli import app

runner = CliRunner()
MIX = "slow=3,invalid=1"


@pytest.fixture(scope="module")
def hostile_run(tiny_checkpoint, tmp_path_factory):
    """1 worker, 1 client, 3 s per step without and with the hostile mix; (printed output, CSV rows)."""
    csv_path = tmp_path_factory.mktemp("bench-hostile") / "rows.csv"
    args = ["bench", "service", "--checkpoint", str(tiny_checkpoint), "--workers", "1"]
    args += ["--concurrency", "1", "--duration", "3", "--iterations", "10", "--threads-per-worker", "1"]
    args += ["--hostile", MIX, "--csv", str(csv_path)]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    with open(csv_path, newline="") as f:
        return r.output, list(csv.DictReader(f))


@pytest.mark.slow  # a real server under load
def test_the_hostile_table_has_a_row_without_and_one_with_the_mix(hostile_run):
    output, _ = hostile_run
    _, _, hostile = output.partition("without and with hostile clients")
    table = [
        [c.strip() for c in line.strip("|").split("|")]
        for line in hostile.splitlines()
        if line.startswith("| ")
    ]
    header, rows = table[0], table[1:]
    assert {"health p50 (ms)", "health p95 (ms)", "health p99 (ms)", "health max (ms)", "jobs/min"} <= set(
        header
    )
    assert [r[header.index("hostile")] for r in rows] == ["none", MIX]
    for row in rows:
        assert all(row[header.index(h)] != "-" for h in ("health p50 (ms)", "health max (ms)")), row
    assert f"hostile {MIX}: jobs/min" in output and "/health/live p99" in output


@pytest.mark.slow  # a real server under load
def test_the_hostile_clients_ran_and_the_service_answered_them_without_5xx(hostile_run):
    _, rows = hostile_run
    total = {r["hostile"]: r for r in rows if r["kind"] == "all"}
    calm, hostile = total["none"], total[MIX]
    assert int(calm["slow_opened"]) == 0 and int(calm["invalid_posts"]) == 0
    assert int(hostile["slow_opened"]) >= 3 and int(hostile["invalid_4xx"]) > 0
    assert int(hostile["invalid_5xx"]) == 0 and int(hostile["http_5xx"]) == 0
    assert int(hostile["health_probes"]) > 0 and float(hostile["health_p50_ms"]) > 0


def test_a_hostile_mix_is_parsed_and_a_kind_left_out_has_none():
    assert parse_hostile("slow=20, invalid=4") == HostileMix(slow=20, invalid=4)
    assert parse_hostile("invalid=2") == HostileMix(slow=0, invalid=2)


@pytest.mark.parametrize("text", ["slow=x", "fast=2", "slow=0", ""])
def test_a_bad_hostile_mix_is_refused(text):
    with pytest.raises(ValueError):
        parse_hostile(text)


def test_a_step_with_a_hostile_mix_runs_first_without_it_then_with_it():
    load = LoadConfig(hostile=HostileMix(slow=2))
    calm, hostile = variants(load)
    assert (calm.hostile, calm.probe_health) == (None, True)
    assert (hostile.hostile, hostile.probe_health) == (HostileMix(slow=2), True)
    assert variants(LoadConfig()) == [LoadConfig()]


def test_the_summary_gives_health_percentiles_in_ms_and_the_hostile_counts():
    stats = HostileStats(slow_opened=4, slow_cut_s=[10.0, 12.0], invalid_started=5)
    stats.invalid_statuses = [422, 422, 500, 0]  # and one post unanswered at the end
    stats.health_ms, stats.health_failures = [float(x) for x in range(1, 101)], 2
    row = stats.summary()
    assert row["health_p50_ms"] == pytest.approx(50.5) and row["health_max_ms"] == 100.0
    assert row["health_probes"] == 102 and row["slow_cut"] == 2 and row["slow_cut_p50_s"] == 11.0
    assert row["invalid_posts"] == 5
    assert (row["invalid_4xx"], row["invalid_5xx"], row["invalid_no_answer"]) == (2, 1, 2)


def test_the_invalid_bodies_are_about_a_megabyte_and_one_is_not_json():
    motion, cut = invalid_bodies()
    assert 0.8e6 < len(motion) < 1.5e6 and motion.startswith(cut) and len(cut) < len(motion)


# --- refusals: inputs the service must refuse at the door (issue 27) ---------------------------------

MODEL = {
    "fps": 30.0,
    "skeleton": {
        "joints": ["Hips", "Spine", "Head"],
        "parents": [-1, 0, 1],
        "offsets": [[0.0, 0.9, 0.0], [0.0, 0.2, 0.0], [0.0, 0.3, 0.0]],
        "units": "m",
        "up_axis": "y",
        "end_sites": [{"joint": "Head", "offset": [0.0, 0.1, 0.0]}],
        "euler_orders": ["ZXY"] * 3,
    },
}


def test_refusals_are_a_kind_of_the_mix_that_adds_no_client():
    assert parse_hostile("slow=2, refusals=3") == HostileMix(slow=2, refusals=3)
    assert HostileMix(slow=2, invalid=1, refusals=3).clients == 3
    assert variants(LoadConfig(hostile=HostileMix(refusals=3))) == [LoadConfig()]
    assert len(variants(LoadConfig(hostile=HostileMix(invalid=1, refusals=3)))) == 2


def test_the_refusal_inputs_are_the_probes_at_their_sizes():
    items = {i.name: i for i in refusals.hostile_inputs(MODEL)}
    assert list(items) == list(refusals.NAMES)
    assert all(len(i.body) < 5_000_000 for i in items.values())  # the default body limit
    assert len(json.loads(items["rig-map-250k"].body)["rig"]) == 250_000
    assert len(json.loads(items["rig-map-value-4mb"].body)["rig"]["Hips"]) == 4_000_000
    assert len(json.loads(items["sample-1024-joints"].body)["skeleton"]["joints"]) == 1024
    keys = json.loads(items["inbetween-1000-fps"].body)["keyframes"]
    assert (keys["fps"], keys["length"], len(keys["joints"])) == (1000.0, 17_034, 1024)
    ends = json.loads(items["end-sites-json"].body)["motion"]["skeleton"]["end_sites"]
    assert len(ends) == 100_000 and items["end-sites-bvh"].content_type == "text/plain"
    assert items["end-sites-bvh"].body.decode().count("End Site") == 100_000 + 1  # and the Head's own


def test_an_input_is_posted_timed_and_measured_and_an_accepted_job_is_cancelled():
    seen = []

    def answer(request: httpx.Request) -> httpx.Response:
        seen.append((request.method, request.url.path))
        if request.method == "DELETE":
            return httpx.Response(200, json={})
        if len(seen) == 1:
            return httpx.Response(202, json={"id": "abc"})
        return httpx.Response(422, json={"errors": [{"field": "rig"}, {"field": "rig.Hips"}]})

    item = refusals.HostileInput("x", "/v1/sample?iterations=0", b"{}")
    with httpx.Client(base_url="http://nemf", transport=httpx.MockTransport(answer)) as http:
        row = refusals.time_input(http, item, repeats=3)
    assert seen == [
        ("POST", "/v1/sample"),
        ("DELETE", "/v1/jobs/abc"),
        ("POST", "/v1/sample"),
        ("POST", "/v1/sample"),
    ]
    assert (row["status"], row["fields"], row["accepted"], row["posts"], row["path"]) == (
        422,
        "rig, rig.Hips",
        1,
        3,
        "/v1/sample",
    )
    assert row["max_s"] >= row["p50_s"] > 0 and row["answer_bytes"] > 0


def test_the_refusal_table_and_findings_say_which_inputs_were_not_refused_well():
    good = {"refusal": "a", "path": "/v1/sample", "request_bytes": 10, "status": 422, "fields": "rig"}
    good |= {"p50_s": 0.1, "max_s": 0.2, "answer_bytes": 300, "accepted": 0, "posts": 2, "workers": 1}
    slow = good | {"refusal": "b", "max_s": 7.5}
    big = good | {"refusal": "c", "answer_bytes": 146_500_412}
    taken = good | {"refusal": "d", "status": 202, "accepted": 2}
    refused, rest = refusals.split_refusals([good, {"kind": "all"}, slow])
    assert refused == [good, slow] and rest == [{"kind": "all"}]
    table = refusals.refusal_table([good, big])
    assert len(table) == 4 and "| 146,500,412 |" in table[3]
    lines = refusals.refusal_findings([good, slow, big, taken])
    assert lines[0].endswith(": 1 of 4") and [line.split(":")[0] for line in lines[1:]] == ["b", "c", "d"]


@pytest.mark.slow  # a real server
def test_the_bench_times_every_refusal_on_a_real_server_and_each_is_a_small_422(tiny_checkpoint, tmp_path):
    csv_path = tmp_path / "rows.csv"
    args = ["bench", "service", "--checkpoint", str(tiny_checkpoint), "--workers", "1", "--concurrency", "1"]
    args += ["--requests", "1", "--mix", "sample=1", "--hostile", "refusals=1", "--csv", str(csv_path)]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    assert "hostile inputs the service must refuse at the door" in r.output
    with open(csv_path, newline="") as f:
        rows = [row for row in csv.DictReader(f) if row["refusal"]]
    assert [row["refusal"] for row in rows] == list(refusals.NAMES)
    assert all(row["status"] == "422" and int(row["answer_bytes"]) < 64_000 for row in rows), rows
    assert all(row["accepted"] == "0" for row in rows)
