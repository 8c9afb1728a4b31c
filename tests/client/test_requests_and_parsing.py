"""The client's pure parts, without a server: the request each input form becomes (content type, body,
query), server-sent event parsing, ``Retry-After`` and the retry waits, and the result format of a file
name."""

from __future__ import annotations

import json
from datetime import UTC, datetime, timedelta
from email.utils import format_datetime

import httpx
import pytest

from nemf_client import RetryPolicy
from nemf_client.base import split_fields
from nemf_client.endpoints import format_of_path, task_call
from nemf_client.events import parse_events
from nemf_client.retry import retry_after_s
from tests.client.conftest import bvh_text, keyframe_doc

BVH = bvh_text(4)


def test_a_bvh_motion_is_the_text_body_with_the_options_in_the_query(tmp_path):
    path = tmp_path / "walk.bvh"
    path.write_text(BVH)
    call = task_call("reconstruct", {"motion": path}, {"iterations": 5, "fps": None, "units": "cm"})
    assert call.content == BVH and call.json is None and call.headers["Content-Type"].startswith("text/plain")
    assert call.params == {"iterations": "5", "units": "cm"}


def test_booleans_in_the_query_are_true_and_false():
    assert task_call("fit", {"motion": BVH.encode()}, {"x": True, "y": False}).params == {
        "x": "true",
        "y": "false",
    }


def test_json_inputs_go_wrapped_with_their_options(tmp_path):
    doc = keyframe_doc(10)
    (tmp_path / "keys.json").write_text(json.dumps(doc))
    for given in (
        doc,
        json.dumps(doc),
        json.dumps(doc).encode(),
        tmp_path / "keys.json",
        str(tmp_path / "keys.json"),
    ):
        call = task_call("inbetween", {"keyframes": given}, {"iterations": 3})
        assert (
            call.json == {"keyframes": doc, "iterations": 3}
            and call.headers["Content-Type"] == "application/json"
        )


def test_bvh_text_goes_in_the_field_where_the_body_is_json():
    call = task_call("compose", {"local": BVH, "global": {"fps": 30}}, {})
    assert call.json == {"local": BVH, "global": {"fps": 30}}


def test_each_call_has_a_fresh_idempotency_key_unless_given():
    keys = {task_call("sample", {}, {}).headers["Idempotency-Key"] for _ in range(3)}
    assert len(keys) == 3
    assert task_call("sample", {}, {}, "mine").headers["Idempotency-Key"] == "mine"


def test_keyword_fields_split_into_inputs_and_options():
    assert split_fields("compose", {"local": 1, "global_": 2, "fps": 60}, {"iterations": 1}) == (
        {"local": 1, "global": 2},
        {"iterations": 1, "fps": 60},
    )
    with pytest.raises(TypeError, match="keyframes"):
        split_fields("inbetween", {"iterations": 2}, None)


def test_inputs_that_are_not_documents_are_refused(tmp_path):
    with pytest.raises(ValueError, match="not a BVH"):
        task_call("inbetween", {"keyframes": BVH}, {})
    with pytest.raises(FileNotFoundError):
        task_call("reconstruct", {"motion": tmp_path / "missing.bvh"}, {})
    with pytest.raises(ValueError, match="line 1"):
        task_call("reconstruct", {"motion": "{not json\n"}, {})


def test_server_sent_events_are_parsed_with_comments_and_multiline_data():
    lines = [
        ": keep-alive",
        "",
        "event: progress",
        'data: {"iteration": 1,',
        'data: "total": 2}',
        "",
        "data: x",
        "",
    ]
    events = parse_events(lines)
    assert [e.event for e in events] == ["progress", "message"]
    assert events[0].json() == {"iteration": 1, "total": 2} and events[1].data == "x"


def test_retry_after_is_read_as_seconds_or_a_date():
    def after(value):
        return retry_after_s(httpx.Response(429, headers={"Retry-After": value} if value else {}))

    assert after("5") == 5 and after(None) is None and after("soon") is None
    in_ten = format_datetime(datetime.now(UTC) + timedelta(seconds=10), usegmt=True)
    assert 8 <= after(in_ten) <= 10


def test_waits_honour_retry_after_up_to_the_cap_and_back_off_without_it():
    policy = RetryPolicy(attempts=3, max_wait_s=4, backoff_s=0.5)
    full = httpx.Response(429, headers={"Retry-After": "3"})
    assert (
        policy.wait_s(1, full) == 3
        and policy.wait_s(1, httpx.Response(429, headers={"Retry-After": "30"})) == 4
    )
    assert [policy.wait_s(n) for n in (1, 2, 3)] == [0.5, 1.0, 2.0]
    assert (
        policy.retries(full, 2) and not policy.retries(full, 3) and not policy.retries(httpx.Response(500), 1)
    )


def test_the_result_format_is_the_file_suffix():
    assert [format_of_path(p) for p in ("a.json", "b.BVH", "c/d.glb")] == ["json", "bvh", "glb"]
    with pytest.raises(ValueError, match="gltf"):
        format_of_path("e.gltf")
