"""Viewer fixtures: ``nemf serve`` as a real subprocess on a loopback port (the tiny checkpoint, one
worker, an API key), a headless Chromium driven by Playwright for Python with the system browser, and the
finished jobs the page plays. One server and one browser serve the whole module; tests skip, saying why,
where Debian's ``chromium`` or the ``playwright`` package is missing."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

API_KEY = "viewer-test-key"
READY_TIMEOUT_S = 90.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """One ``nemf serve`` process group; ``client`` talks to it over real HTTP with the key."""

    def __init__(self, workdir: Path, checkpoint: Path):
        self.port = free_port()
        self.origin = f"http://127.0.0.1:{self.port}"
        self.log_path = workdir / "server.log"
        env = {
            **os.environ,
            "NEMF_CHECKPOINT": str(checkpoint),
            "NEMF_DATABASE": str(workdir / "jobs.sqlite3"),
            "NEMF_WORKERS": "1",
            "NEMF_THREADS_PER_WORKER": "1",
            "NEMF_PORT": str(self.port),
            "NEMF_HOST": "127.0.0.1",
            "NEMF_API_KEY": API_KEY,
            "HOME": str(workdir),
        }
        with open(self.log_path, "wb") as log:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "nemf_apps", "serve"],
                env=env,
                cwd=workdir,
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        self.client = httpx.Client(base_url=self.origin, timeout=30, headers={"X-API-Key": API_KEY})

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def wait_ready(self) -> None:
        deadline = time.monotonic() + READY_TIMEOUT_S
        while True:
            assert self.proc.poll() is None, f"the server exited:\n{self.log()[-3000:]}"
            try:
                if self.client.get("/health/ready").status_code == 200:
                    return
            except httpx.TransportError:
                pass
            assert time.monotonic() < deadline, f"the server was not ready in {READY_TIMEOUT_S} s"
            time.sleep(0.2)

    def finished(self, job_id: str, timeout: float = 60.0) -> dict:
        deadline = time.monotonic() + timeout
        while (job := self.client.get(f"/v1/jobs/{job_id}").json())["status"] in ("queued", "running"):
            assert time.monotonic() < deadline, f"job {job_id} did not finish in {timeout} s"
            time.sleep(0.1)
        assert job["status"] == "succeeded", (job, self.log()[-3000:])
        return job

    def close(self) -> None:
        self.client.close()
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait(timeout=30)


def chromium_path() -> str:
    """Debian's chromium (never a browser Playwright downloads), or skip."""
    pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install playwright)")
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None:
        pytest.skip("no system chromium (apt-get install chromium)")
    return path


@pytest.fixture(scope="module")
def browser():
    path = chromium_path()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        launched = playwright.chromium.launch(executable_path=path)
        try:
            yield launched
        finally:
            launched.close()


@pytest.fixture(scope="module")
def server(tiny_checkpoint, tmp_path_factory):
    chromium_path()  # skip before starting anything
    started = Server(tmp_path_factory.mktemp("viewer"), Path(tiny_checkpoint))
    try:
        started.wait_ready()
        yield started
    finally:
        started.close()
