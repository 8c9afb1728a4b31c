"""``service.limits``: the size of a result counted before its job runs is the size its task returns, for
every kind of job; echoed text is cut within its bytes; an error document stays under 64 kB whatever it
holds (issue 27, items 2 and 3). And ``service.body``'s checks of a whole JSON text (floats beyond any
float, nesting), which run over its bytes at C speed so that a 4 MB body is refused within a second."""

from __future__ import annotations

import json
import math

import pytest

from nemf_core.errors import RigMapError
from nemf_core.io import json_motion
from nemf_core.io import keyframes as keyframes_io
from nemf_core.io.formats import ROTATION_FORMATS
from nemf_core.model.checkpoint import load_checkpoint
from nemf_core.motion.ops import drop_root
from service.body import parse_json
from service.errors import Problem, field_error, job_error, problem_of
from service.jobs.runner import run_job
from service.jobs.spec import decode_inputs, job_spec, json_source
from service.limits import (
    ERROR_DOCUMENT_BYTES,
    ERROR_ENTRIES,
    ResultTooLarge,
    brief,
    check_result_size,
    result_size,
)
from service.problems import problem_response
from tests.data.corpus import walker


@pytest.fixture(scope="module")
def model(tiny_checkpoint):
    return load_checkpoint(tiny_checkpoint)


def _doc(frames: int, seed: int = 0, fps: float = 30.0, root: bool = True) -> dict:
    """A walk on the corpus rig, a rig of its own: a static root above the model's joints (which the
    model's tasks drop), or without it (``root=False``, as a fit takes it)."""
    motion = walker(frames, seed=seed, fps=fps)
    return json_motion.to_dict(motion if root else drop_root(motion))


SPECS = {
    "reconstruct": ("reconstruct", {"motion": json_source(_doc(20, fps=24.0))}, {"fps": 60, "iterations": 0}),
    "reconstruct-windows": ("reconstruct", {"motion": json_source(_doc(200))}, {"fps": 45, "iterations": 0}),
    "inbetween": ("inbetween", {"keyframes": keyframes_io.document_of(walker(40, seed=1, fps=24.0), [0, 39])}, {"iterations": 1}),
    "sample": ("sample", {}, {"count": 2, "fps": 60}),
    "sample-target": ("sample", {}, {"count": 3, "skeleton": _doc(1)}),
    "interpolate": ("interpolate", {"a": json_source(_doc(30, fps=24.0)), "b": json_source(_doc(40, 1))}, {"steps": 3}),
    "compose": ("compose", {"local": json_source(_doc(30)), "global": json_source(_doc(40, 1, fps=24.0))}, {"fps": 50}),
    "fit": ("fit", {"motion": json_source(_doc(20, root=False))}, {"fps": 50, "iterations": 1}),
}  # fmt: skip


def _shape(result: dict) -> tuple[int, int, int, int]:
    """(frames, joints, motions, values per rotation) of a job's result document."""
    docs = result.get("motions") or [result["motion"]]
    values = math.prod(ROTATION_FORMATS[docs[0]["rotation_format"]])
    return len(docs[0]["rotations"]), len(docs[0]["joints"]), len(docs), values


@pytest.mark.parametrize("case", list(SPECS))
@pytest.mark.parametrize("fmt", ["quat_wxyz", "matrix"])
def test_the_size_counted_at_the_door_is_the_size_the_job_returns(model, case, fmt):
    kind, inputs, options = SPECS[case]
    options = options | ({} if kind == "fit" else {"rotation_format": fmt})
    spec = job_spec(kind, inputs, options)
    decoded = decode_inputs(spec, model.skeleton)
    size = result_size(kind, decoded, spec["options"], model.skeleton, model.fps, model.clip_length)
    frames, joints, motions, values = _shape(run_job(model, spec, None, None))
    assert (size.frames, size.joints, size.motions, size.values) == (frames, joints, motions, values)
    assert size.total == frames * joints * motions * values


def test_a_size_over_the_limit_names_each_field_that_sets_a_factor(model):
    kind, inputs, options = SPECS["sample-target"]
    spec = job_spec(kind, inputs, options | {"fps": 60, "rotation_format": "matrix"})
    decoded = decode_inputs(spec, model.skeleton)
    args = kind, decoded, spec["options"], model.skeleton, model.fps, model.clip_length
    size = check_result_size(*args, limit=10**9)
    with pytest.raises(ResultTooLarge) as caught:
        check_result_size(*args, limit=size.total - 1)
    problem = problem_of(caught.value)
    assert (problem.status, problem.slug) == (422, "result-too-large")
    assert [e["field"] for e in problem.errors] == ["fps", "skeleton", "count", "rotation_format"]
    assert problem.errors[2]["message"] == "sets 3 motions of the result"
    assert f"= {size.total:,} values" in problem.detail


@pytest.mark.parametrize(
    "text",
    ["x" * 4_000_000, "\x01" * 50_000, "é" * 50_000, '"' * 50_000, "\U0001f600" * 50_000, "\ud83d" * 5000],
)
def test_brief_text_fits_its_bytes_as_json_whatever_it_holds(text):
    cut = brief(text, 1_200)
    assert len(json.dumps(cut, ensure_ascii=False).encode()) - 2 <= 1_200
    assert cut.endswith(" more characters)") and cut[:10] == text[:10].replace("\ud83d", "\ufffd")


def test_short_text_is_kept_as_it_is():
    assert brief("rotations[12][3]: zero quaternion", 200) == "rotations[12][3]: zero quaternion"


def _worst_problem() -> Problem:
    """A problem that echoes as much as it can: the largest detail, fields and messages, of the
    characters JSON writes longest (control characters: six bytes each), and 1,000 entries."""
    big = "\x01" * 100_000
    return Problem(
        422, "Invalid request", big, [field_error(big, big, 10**9, 10**9)] * 1_000, "invalid-request"
    )


def test_an_error_document_stays_under_64_kB_whatever_it_echoes():
    problem = _worst_problem()
    size = len(problem_response(problem).body)
    assert size <= ERROR_DOCUMENT_BYTES < 64_000
    assert len(problem.errors) == ERROR_ENTRIES and problem.errors_left_out == 1_000 - ERROR_ENTRIES
    assert (
        problem.errors[0]["line"] == 10**9
        and f"({1_000 - ERROR_ENTRIES} more errors left out)" in problem.detail
    )


def test_a_failed_jobs_error_is_bounded_as_an_answer_is():
    """A job's error is recorded with the job (and read by every status poll)."""
    error = job_error(RigMapError([f"J{i}" for i in range(5_000)], None, "y" * 1_000_000))
    assert len(json.dumps(error)) < ERROR_DOCUMENT_BYTES and "more characters" in error["detail"]
    error = job_error(RuntimeError("z" * 1_000_000))
    assert error["title"] == "Job failed" and len(error["detail"]) < 5_000


# --- the JSON body's checks, over the whole text at C speed (service.body) ---------------------------


@pytest.mark.parametrize(
    "raw, token",
    [
        (b"[1e999]", "1e999"),
        (b'{"a": [1, 2, -1E+400]}', "-1E+400"),
        (b"[" + b"9" * 310 + b".5]", "9" * 310 + ".5"),
        (b"[1" + b"0" * 250 + b"e60]", "1" + "0" * 250 + "e60"),
        (b"\xef\xbb\xbf[0.5, 1e400]", "1e400"),
    ],
    ids=["1e999", "-1E+400", "310-digits", "251-digits-e60", "after-a-bom"],
)
def test_a_float_beyond_any_float_is_422_naming_it(raw, token):
    with pytest.raises(Problem) as caught:
        parse_json(raw)
    assert caught.value.detail.startswith(f"{token} is out of range") and caught.value.errors[0]["line"] == 1


@pytest.mark.parametrize(
    "raw",
    [
        b'["1e999"]',
        b"[" + b"9" * 320 + b"]",
        b"[1e-999, 1e99, 1E+09, 12e+1]",
        b'["a\\"[[[[[[[[[[[[[[[[[[[", 1]',
    ],
    ids=["in-a-string", "an-integer", "finite-exponents", "brackets-in-a-string"],
)
def test_numbers_that_stay_finite_and_text_in_strings_are_taken(raw):
    parse_json(raw)


@pytest.mark.parametrize(
    "raw",
    [b"[" * 17 + b"1" + b"]" * 17, b'["a\\\\", ' + b"[" * 16 + b"1" + b"]" * 17],
    ids=["plain", "after-a-backslash"],
)
def test_nesting_past_the_limit_is_422_whatever_strings_precede_it(raw):
    with pytest.raises(Problem, match="nested more than 16 levels"):
        parse_json(raw)
