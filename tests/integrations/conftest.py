"""Integration fixtures: one real ``nemf serve`` on the tiny trained checkpoint for the whole folder (one
one-thread worker, an API key, a database in a temporary folder), and the add-on's source folder on
``sys.path`` so that its bpy-free modules import outside Blender."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from dataclasses import dataclass
from pathlib import Path

import pytest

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


@dataclass
class Service:
    url: str
    api_key: str
    proc: subprocess.Popen
    log_path: Path

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ready(url: str) -> bool:
    try:
        with urllib.request.urlopen(url + "/health/ready", timeout=5) as resp:
            return resp.status == 200
    except (urllib.error.URLError, OSError):
        return False


def _wait_ready(service: Service) -> None:
    deadline = time.monotonic() + READY_TIMEOUT_S
    while not _ready(service.url):
        assert service.proc.poll() is None, f"nemf serve exited:\n{service.log()[-3000:]}"
        assert time.monotonic() < deadline, f"nemf serve not ready in {READY_TIMEOUT_S} s"
        time.sleep(0.2)


@pytest.fixture(scope="session")
def service(tiny_checkpoint, tmp_path_factory) -> Service:
    """A running ``nemf serve`` that needs ``API_KEY``."""
    workdir = tmp_path_factory.mktemp("nemf_serve")
    port = _free_port()
    env = {
        **os.environ,
        **LOCAL,
        "NEMF_CHECKPOINT": str(tiny_checkpoint),
        "NEMF_DATABASE": str(workdir / "jobs.sqlite3"),
        "NEMF_WORKERS": "1",
        "NEMF_THREADS_PER_WORKER": "1",
        "NEMF_PORT": str(port),
        "NEMF_HOST": "127.0.0.1",
        "NEMF_API_KEY": API_KEY,
        "HOME": str(workdir),
    }
    log_path = workdir / "server.log"
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(
            [sys.executable, "-m", "nemf_apps", "serve"],
            env=env,
            cwd=workdir,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    service = Service(f"http://127.0.0.1:{port}", API_KEY, proc, log_path)
    try:
        _wait_ready(service)
        yield service
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait(timeout=30)
