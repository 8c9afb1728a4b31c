"""Client fixtures: one real ``nemf serve`` subprocess for all the client tests (the tiny trained
checkpoint, one one-thread worker, an API key, a queue of one job so that a third job really gets 429),
clients of it, and inputs on the tiny model's skeleton as files, text and dicts."""

from __future__ import annotations

import pytest

from nemf_client import Client, RetryPolicy
from nemf_core.io import bvh, json_motion
from nemf_core.motion.ops import drop_root
from tests.data.corpus import walker
from tests.serve_process import ServeProcess
from tests.service.conftest import motion_doc

API_KEY = "client-test-key"
FAST_RETRY = RetryPolicy(attempts=200, max_wait_s=0.1, backoff_s=0.05)
"""Retries as the default policy makes them, their waits cut to 0.1 s (the queue's Retry-After is 5 s)."""


@pytest.fixture(scope="session")
def server(tiny_checkpoint, tmp_path_factory):
    """The one server of the client tests: API key ``API_KEY``, queue limit 1 (NEMF_QUEUE_LIMIT)."""
    s = ServeProcess(
        tiny_checkpoint,
        tmp_path_factory.mktemp("client-server"),
        {"NEMF_API_KEY": API_KEY, "NEMF_QUEUE_LIMIT": "1", "NEMF_DRAIN_TIMEOUT_S": "1"},
    )
    try:
        s.wait_ready()
        yield s
    finally:
        s.close()


@pytest.fixture
def client(server):
    """A sync client with the right key and fast retries."""
    with Client(server.url, api_key=API_KEY, retry=FAST_RETRY) as c:
        yield c


# --- inputs on the tiny model's skeleton --------------------------------------------------------------


def keyframe_doc(length: int = 30, seed: int = 0) -> dict:
    """A keyframe file: the first pose of a walk and its last root position, centimetres."""
    doc = motion_doc(length, seed)
    keys = [
        {"frame": 0, "root_position": doc["root_positions"][0], "rotations": doc["rotations"][0]},
        {"frame": length - 1, "root_position": doc["root_positions"][-1]},
    ]
    return {k: doc[k] for k in ("fps", "joints", "units")} | {"length": length, "keyframes": keys}


def bvh_text(frames: int = 32, seed: int = 1) -> str:
    """A BVH file of a walk on the tiny model's skeleton (rigid bones), centimetres."""
    return bvh.dumps(drop_root(walker(frames, seed=seed)))


def fit_doc(frames: int = 20) -> dict:
    """A JSON motion with its skeleton block (what ``/v1/fit`` takes)."""
    return json_motion.to_dict(drop_root(walker(frames, seed=4)))
