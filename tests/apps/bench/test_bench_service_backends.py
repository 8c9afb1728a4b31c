"""``nemf bench service --backend sqlite,postgres``: both backends in one run, side by side (PostgreSQL
from the binaries on PATH, as the job tests' fixture starts it; skipped without them)."""

from __future__ import annotations

import csv

import pytest
from typer.testing import CliRunner

from nemf_apps.bench.service_load import parse_backends
from nemf_apps.cli import app
from service.jobs.pg_local import LocalPostgres, PostgresUnavailable

runner = CliRunner()


def test_backends_are_parsed_and_checked():
    assert parse_backends("sqlite, postgres,sqlite") == ["sqlite", "postgres"]
    for bad in ("", "mysql", "sqlite,redis"):
        with pytest.raises(ValueError):
            parse_backends(bad)


@pytest.mark.slow  # a PostgreSQL server, a replica and a worker process
def test_one_run_gives_both_backends_side_by_side(tiny_checkpoint, tmp_path):
    try:
        LocalPostgres().remove()
    except PostgresUnavailable as exc:
        pytest.skip(str(exc))
    csv_path = tmp_path / "rows.csv"
    args = ["bench", "service", "--backend", "sqlite,postgres", "--workers", "1", "--concurrency", "1"]
    args += ["--requests", "3", "--iterations", "4", "--threads-per-worker", "1"]
    args += ["--checkpoint", str(tiny_checkpoint), "--csv", str(csv_path)]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    assert "## backend sqlite" in r.output and "## backend postgres" in r.output
    side = r.output.split("backends side by side")[1].splitlines()
    header = [c.strip() for c in side[1].strip("|").split("|")]
    assert header[:3] == ["workers", "clients", "sqlite jobs/min"] and "postgres p95 (s)" in header
    assert [c.strip() for c in side[3].strip("|").split("|")][:2] == ["1", "1"]
    with open(csv_path, newline="") as f:
        rows = [row for row in csv.DictReader(f) if row["kind"] == "all"]
    assert {row["backend"] for row in rows} == {"sqlite", "postgres"}
    for row in rows:
        assert row["accepted"] == row["completed"] == "3" and row["lost"] == "0", row
    assert r.output.count("every accepted job completed: yes") == 2
