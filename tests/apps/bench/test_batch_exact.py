"""``nemf bench exact``: requests of mixed lengths, rigs and key kinds, posted alone and together to a real
``nemf serve``, each answer compared with its answer alone."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from nemf_apps.bench import batch_exact
from nemf_apps.cli import app


def test_the_pool_mixes_lengths_rigs_and_kinds_of_key():
    bodies = batch_exact.request_pool(4, seed=3, iterations=7)
    docs = [b["keyframes"] for b in bodies]
    assert [d["length"] for d in docs] == [41, 31, 41, 31]
    assert [d["units"] for d in docs] == ["m", "m", "cm", "cm"]  # the model's rig, then the CMU rig
    assert docs[0]["joints"] != docs[2]["joints"] and all(b["iterations"] == 7 for b in bodies)
    for d in docs:
        kinds = {type(k.get("rotations")).__name__ for k in d["keyframes"]}
        assert kinds == {"list", "dict", "NoneType"}  # whole poses, partial poses, root-only keys
        assert d["keyframes"][0]["frame"] == 0 and d["keyframes"][-1]["frame"] == d["length"] - 1


@pytest.mark.slow
def test_the_command_finds_every_answer_equal_to_its_answer_alone():
    """Two rounds of three (two workers, few iterations): the command starts its own server, prints a
    line per round and exits 0 only when every answer was its answer alone."""
    result = CliRunner().invoke(
        app, ["bench", "exact", "--rounds", "2", "--jobs", "3", "--pool", "4", "--iterations", "6"]
    )
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    assert lines[0].startswith("cpu: ")
    assert sum(line.startswith("round ") for line in lines) == 2
    assert "6/6 answers in 2 rounds of 3 equal to their answers alone" in lines[-1]


def test_a_differing_answer_is_reported_with_its_distance():
    """The comparison itself: a result off by 1e-6 m at the root is not equal, and its distance is told."""
    import json

    a = {"motion": {"units": "m", "root_positions": [[0.0, 1.0, 0.0]], "rotations": [[[1.0, 0, 0, 0]]]}}
    b = json.loads(json.dumps(a))
    b["motion"]["root_positions"][0][1] += 1e-6
    ja, jb = json.dumps(a, sort_keys=True), json.dumps(b, sort_keys=True)
    assert ja != jb
    root_cm, rotation = batch_exact._difference(ja, jb)
    assert root_cm == pytest.approx(1e-4) and rotation == 0.0
