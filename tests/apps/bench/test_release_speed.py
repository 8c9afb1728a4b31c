"""``nemf bench speed --against-release``: a fake release timer (the JSON-lines protocol of the release's
tools/time_step.py, sleeping a known time) against this project's step, alternated; and this project's
step timing at tiny sizes."""

import json
import re
import sys
import textwrap

import pytest
import torch
from typer.testing import CliRunner

from nemf_apps.bench import release_speed
from nemf_apps.bench.release_speed import (
    SMPL_PARENTS,
    Pairing,
    ReleaseError,
    ReleaseTimer,
    compare,
    paper_model,
)
from nemf_apps.bench.tto_speed import make_step, step_flops, step_seconds
from nemf_apps.cli import app
from nemf_core import cpu
from nemf_core.model.config import TINY

FAKE = textwrap.dedent(
    """
    import json, os, sys, time
    SECONDS = {"dec": 0.004, "full": 0.008}  # per step, times the batch size
    log = open(os.environ["FAKE_LOG"], "a")
    for line in sys.stdin:
        cmd = json.loads(line)
        log.write(json.dumps({"side": "release", **cmd, "cwd": os.getcwd(),
                              "omp": os.environ.get("OMP_NUM_THREADS"), "nt": os.environ.get("NTHREADS")}) + "\\n")
        log.flush()
        if cmd["cmd"] == "quit":
            break
        if cmd["cmd"] == "time":
            s = SECONDS[cmd["case"]] * cmd["B"]
            for _ in range(cmd["warm"] + cmd["iters"]):
                time.sleep(s)
            out = {"times": [s] * cmd["iters"], "cpu": [s] * cmd["iters"]}
        elif cmd["cmd"] == "flops":
            out = {"total": 2e9 * cmd["B"], "by_op": {}}
        elif cmd["cmd"] == "info":
            out = {"torch": "fake", "field_params": 23151766, "gmp_params": 1}
        else:
            out = {"error": "unknown " + cmd["cmd"]}
        print(json.dumps(out), flush=True)
    """
)


@pytest.fixture()
def release_dir(tmp_path, monkeypatch):
    (tmp_path / "tools").mkdir()
    (tmp_path / "tools" / "time_step.py").write_text(FAKE)
    log = tmp_path / "log.jsonl"
    monkeypatch.setenv("FAKE_LOG", str(log))
    return tmp_path, log


def read_log(log):
    return [json.loads(x) for x in log.read_text().splitlines()]


def test_compare_alternates_the_sides_and_reports_the_ratio(release_dir):
    directory, log = release_dir

    def ours(case, batch, warm, iters):  # a known 1 ms (dec) / 2 ms (full) per step and batch element
        with open(log, "a") as f:
            f.write(
                json.dumps({"side": "ours", "case": case, "B": batch, "warm": warm, "iters": iters}) + "\n"
            )
        return [0.001 * batch * (2 if case == "full" else 1)] * iters

    lines = []
    with ReleaseTimer(directory, sys.executable, threads=1) as release:
        pairs = compare(release, ours, ("dec", "full"), (1, 2), rounds=3, warm=1, iters=2, echo=lines.append)
    entries = [e for e in read_log(log) if e.get("cmd", "time") == "time"]
    assert all(
        e["cwd"] == str(directory) and e["omp"] == e["nt"] == "1" for e in entries if e["side"] == "release"
    )
    order = [(e["side"], e["case"], e["B"]) for e in entries]
    expected = []
    for r in range(3):
        for case in ("dec", "full"):
            for b in (1, 2):
                pair = [("release", case, b), ("ours", case, b)]
                expected += pair if r % 2 == 0 else pair[::-1]
    assert order == expected
    assert all(e["warm"] == 1 and e["iters"] == 2 for e in entries)
    assert [(p.case, p.batch) for p in pairs] == [("dec", 1), ("dec", 2), ("full", 1), ("full", 2)]
    for p in pairs:  # release 4 ms, ours 1 ms per step and element: the ratio is 4 in every round
        assert p.ratios == pytest.approx([4.0] * 3)
    rows = [x for x in lines if re.match(r"\| \d+ \|", x)]
    assert len(rows) == 12 and rows[0] == "| 1 | decoder only | 1 | fp32 | 4.0 | 1.0 | 4.00 |"
    summary = lines[
        lines.index("| case | B | ours | release ms | ours ms | release / ours: median | quartiles |") + 2 :
    ]
    assert summary[3] == "| with the GMP | 2 | fp32 | 16.0 | 4.0 | 4.00 | 4.00 - 4.00 |"


def test_each_precision_of_ours_gets_its_rows_against_the_same_release_times(release_dir):
    directory, log = release_dir
    timers = {"fp32": lambda c, b, w, i: [0.002] * i, "bf16": lambda c, b, w, i: [0.001] * i}
    lines = []
    with ReleaseTimer(directory, sys.executable, threads=1) as release:
        pairs = compare(release, timers, ("dec",), (1,), rounds=2, warm=1, iters=2, echo=lines.append)
    assert [(p.precision, p.ratios) for p in pairs] == [("fp32", [2.0, 2.0]), ("bf16", [4.0, 4.0])]
    assert pairs[0].release_ms == pairs[1].release_ms  # one release timing per round, shared
    assert "| dec" not in lines and "| decoder only | 1 | bf16 | 4.0 | 1.0 | 4.00 | 4.00 - 4.00 |" in lines


def test_ratio_quartiles_over_rounds():
    p = Pairing("dec", 1, [10.0, 20.0, 30.0, 40.0, 50.0], [10.0] * 5)
    assert p.ratios == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert p.ratio_summary() == (2.0, 3.0, 4.0)


def test_a_failing_or_missing_release_timer_is_reported(tmp_path, release_dir):
    directory, _ = release_dir
    with pytest.raises(ReleaseError, match="no step timer"):
        ReleaseTimer(tmp_path / "nowhere")
    with (
        ReleaseTimer(directory, sys.executable) as release,
        pytest.raises(ReleaseError, match="unknown loop"),
    ):
        release.request({"cmd": "loop"})
    (directory / "tools" / "time_step.py").write_text("import sys; sys.stderr.write('boom'); sys.exit(3)")
    with ReleaseTimer(directory, sys.executable) as release, pytest.raises(ReleaseError, match="boom"):
        release.request({"cmd": "info"})


def tiny_model():
    return paper_model(TINY)


def against_fake_release(directory, monkeypatch, *args):
    monkeypatch.setattr(release_speed, "paper_model", lambda like=None: tiny_model())
    return CliRunner().invoke(
        app,
        [
            "bench", "speed", "--against-release", str(directory), "--release-python", sys.executable,
            "--batches", "1,2", "--rounds", "2", "--iterations", "2", "--warm", "1", *args,
        ],
    )  # fmt: skip


def test_the_command_runs_the_comparison_against_a_fake_release(release_dir, monkeypatch):
    directory, log = release_dir
    if cpu.cpu_features().bf16_hardware:
        r = against_fake_release(directory, monkeypatch, "--flops", "--precisions", "fp32,bf16")
    else:
        with pytest.warns(cpu.EmulatedBf16Warning):
            r = against_fake_release(directory, monkeypatch, "--flops", "--precisions", "fp32,bf16")
    assert r.exit_code == 0, r.output
    assert r.output.splitlines()[0] == f"cpu: {cpu.cpu_features().describe()}"
    assert "release: torch fake" in r.output and "24-joint SMPL skeleton" in r.output
    rows = re.findall(
        r"^\| (\d) \| (decoder only|with the GMP) \| (\d) \| (fp32|bf16) \| ([\d.]+) \| ([\d.]+) \| ([\d.]+) \|$",
        r.output,
        re.M,
    )
    assert len(rows) == 16 and {r[3] for r in rows} == {"fp32", "bf16"}  # our side in both precisions
    for _, case, b, _, rel, ours, ratio in rows:
        assert float(rel) == pytest.approx((8 if case == "with the GMP" else 4) * int(b))
        # the ms are printed to 0.1 and the ratio to 0.01: it agrees with them within that rounding
        assert float(ratio) == pytest.approx(
            float(rel) / float(ours), rel=0.02 + 0.06 / float(ours), abs=0.006
        )
    summary = re.findall(
        r"^\| (decoder only|with the GMP) \| (\d) \| (?:fp32|bf16) \| [\d.]+ \| [\d.]+ \| ([\d.]+) \| ([\d.]+) - ([\d.]+) \|$",
        r.output,
        re.M,
    )
    assert len(summary) == 8 and all(float(a) <= float(m) <= float(c) for _, _, m, a, c in summary)
    assert re.search(
        r"^\| with the GMP \| 2 \| 4\.00 \| [\d.]+ \| [\d.]+ \|$", r.output, re.M
    )  # the flops table
    cmds = [e["cmd"] for e in read_log(log)]
    assert cmds[0] == "info" and cmds.count("time") == 8 and cmds.count("flops") == 4 and cmds[-1] == "quit"


@pytest.mark.parametrize(("kind", "timed"), [("avx2", [False]), ("avx512", [False]), ("amx", [False, True])])
def test_the_command_times_bf16_steps_by_default_only_on_bfloat16_hardware(
    kind, timed, release_dir, monkeypatch, fake_cpu
):
    """Our side's step timer is asked for a bf16 step only where the (faked) CPU has bfloat16 hardware,
    or where --precisions names bf16."""
    from nemf_apps.bench import tto_speed

    directory, log = release_dir
    features = fake_cpu(kind)
    asked = []

    def recorded(model, case, batch, warm=3, iters=10, bf16=False):
        asked.append(bf16)
        return [0.001] * iters

    monkeypatch.setattr(tto_speed, "step_seconds", recorded)
    r = against_fake_release(directory, monkeypatch)
    assert r.exit_code == 0, r.output
    assert r.output.splitlines()[0] == f"cpu: {features.describe()}"
    assert sorted(set(asked)) == timed and len(asked) == 2 * 2 * 2 * len(timed)  # rounds, cases, batches
    ours = {row.split("|")[4].strip() for row in r.output.splitlines() if re.match(r"\| \d \|", row)}
    assert ours == {"bf16" if b else "fp32" for b in timed}
    asked.clear()
    r = against_fake_release(directory, monkeypatch, "--precisions", "fp32")
    assert r.exit_code == 0 and asked == [False] * 8 and "| bf16 |" not in r.output


def test_the_command_rejects_bad_batches(release_dir):
    directory, _ = release_dir
    r = CliRunner().invoke(app, ["bench", "speed", "--against-release", str(directory), "--batches", "0,x"])
    assert r.exit_code != 0 and "batch" in r.output


def test_our_step_timing_at_tiny_sizes():
    model = tiny_model()
    assert model.skeleton.parents == SMPL_PARENTS and model.skeleton.num_joints == 24
    for case in ("dec", "full"):
        times = step_seconds(model, case, 2, warm=1, iters=2)
        assert len(times) == 2 and all(t > 0 for t in times)
    step = make_step(model, "full", 2)
    losses = [float(step()) for _ in range(3)]
    assert losses[-1] < losses[0]  # it optimizes
    assert step_flops(model, "full", 2) > step_flops(model, "dec", 2) > 0  # the GMP adds work
    with pytest.raises(ValueError):
        make_step(model, "gmp", 1)
    assert torch.get_num_threads() >= 1
