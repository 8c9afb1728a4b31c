"""Integration fixtures: one real ``nemf serve`` on the tiny trained checkpoint for the whole folder (one
one-thread worker, an API key, a database in a temporary folder), and the add-on's source folder on
``sys.path`` so that its bpy-free modules import outside Blender."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from tests.serve_process import ServeProcess

ROOT = Path(__file__).resolve().parents[2]
ADDON_DIR = ROOT / "integrations" / "blender"
API_KEY = "integration-key"
READY_TIMEOUT_S = 120.0
LOCAL = {"no_proxy": "127.0.0.1,localhost", "NO_PROXY": "127.0.0.1,localhost"}

if str(ADDON_DIR) not in sys.path:
    sys.path.insert(0, str(ADDON_DIR))


@pytest.fixture(scope="module", autouse=True)
def _loopback_without_proxy():
    """urllib must not send the tests' loopback requests through a proxy the environment names."""
    with pytest.MonkeyPatch.context() as mp:
        for name, value in LOCAL.items():
            mp.setenv(name, value)
        yield


@pytest.fixture(scope="session")
def service(tiny_checkpoint, tmp_path_factory) -> ServeProcess:
    """A running ``nemf serve`` that needs ``API_KEY``."""
    started = ServeProcess(
        tiny_checkpoint, tmp_path_factory.mktemp("nemf_serve"), {**LOCAL, "NEMF_API_KEY": API_KEY}
    )
    try:
        started.wait_ready(READY_TIMEOUT_S)
        yield started
    finally:
        started.close()
