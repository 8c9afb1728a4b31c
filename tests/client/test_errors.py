"""Typed errors carrying the service's problem documents: bad input (422 naming the field, a BVH error
with its line), unknown jobs (404), API keys (401), idempotency conflicts (409) and failed jobs."""

from __future__ import annotations

import pytest

from nemf_client import (
    BadRequest,
    Client,
    Conflict,
    JobFailed,
    NemfError,
    NotFound,
    ProblemError,
    Unauthorized,
    ValidationError,
)
from nemf_core.io import bvh
from tests.client.conftest import API_KEY, bvh_text, keyframe_doc
from tests.data.corpus import walker

UNKNOWN = "0123456789abcdef0123456789abcdef"


def test_an_option_over_the_limit_is_a_validation_error_naming_it(client):
    with pytest.raises(ValidationError) as info:
        client.submit("inbetween", keyframes=keyframe_doc(30), iterations=10**6)
    error = info.value
    assert isinstance(error, BadRequest) and isinstance(error, ProblemError) and isinstance(error, NemfError)
    assert error.status == 422 and error.problem.status == 422 and error.fields == ["iterations"]
    assert error.type == "urn:nemf:problem:invalid-request" and "limit" in error.detail


def test_a_keyframe_out_of_range_names_its_field(client):
    doc = keyframe_doc(30)
    doc["keyframes"][1]["frame"] = 99
    with pytest.raises(ValidationError) as info:
        client.inbetween(doc, iterations=2, progress=False)
    assert info.value.fields and info.value.fields[0].startswith("keyframes")


def test_a_malformed_bvh_file_is_a_validation_error_with_its_line(client):
    text = bvh_text(10).replace("OFFSET 0.000000 15.000000", "OFFSET zero 15.000000", 1)
    with pytest.raises(ValidationError) as info:
        client.submit("reconstruct", motion=text, iterations=1)
    assert info.value.errors[0].line is not None and info.value.errors[0].line > 1


@pytest.mark.parametrize("call", ["get", "cancel", "result", "wait"])
def test_an_unknown_job_is_not_found(client, call):
    with pytest.raises(NotFound) as info:
        getattr(client, call)(UNKNOWN)
    assert info.value.status == 404 and UNKNOWN in info.value.detail


@pytest.mark.parametrize("key", ["wrong-key", None])
def test_a_wrong_or_missing_api_key_is_unauthorized(server, monkeypatch, key):
    monkeypatch.delenv("NEMF_API_KEY", raising=False)
    with Client(server.url, api_key=key) as c, pytest.raises(Unauthorized) as info:
        c.jobs()
    assert info.value.problem.type.endswith("unauthorized") and info.value.status == 401


def test_the_api_key_is_read_from_the_environment(server, monkeypatch):
    monkeypatch.setenv("NEMF_API_KEY", API_KEY)
    with Client(server.url) as c:
        assert c.model()["fps"] == 30


def test_an_idempotency_key_gives_the_same_job_and_refuses_another_body(client):
    first = client.submit("sample", count=1, seed=1, idempotency_key="client-test-same")
    assert client.submit("sample", count=1, seed=1, idempotency_key="client-test-same").id == first.id
    with pytest.raises(Conflict) as info:
        client.submit("sample", count=1, seed=2, idempotency_key="client-test-same")
    assert info.value.problem.type.endswith("idempotency-conflict")
    client.wait(first, progress=False)


def test_a_job_that_fails_raises_job_failed_with_its_problem(client):
    stretchy = bvh.dumps(walker(20, seed=4))  # animated bone lengths: refused by the fit, in the worker
    with pytest.raises(JobFailed) as info:
        client.fit(stretchy, iterations=2, progress=False)
    assert info.value.job.status == "failed" and info.value.problem.title == "Unusable input"
    assert "rigid" in info.value.problem.detail
