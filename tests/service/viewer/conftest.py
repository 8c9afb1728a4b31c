"""Viewer fixtures: ``nemf serve`` as a real subprocess on a loopback port (the tiny checkpoint, one
worker, an API key), a headless Chromium driven by Playwright for Python with the system browser, and the
finished jobs the page plays. One server and one browser serve the whole module; tests skip, saying why,
where Debian's ``chromium`` or the ``playwright`` package is missing."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import httpx
import pytest

from tests.serve_process import ServeProcess

API_KEY = "viewer-test-key"


class Server(ServeProcess):
    """The viewer tests' ``nemf serve`` (``API_KEY`` set); ``client`` talks to it over real HTTP with the key."""

    def __init__(self, workdir: Path, checkpoint: Path):
        super().__init__(checkpoint, workdir, {"NEMF_API_KEY": API_KEY})
        self.origin = self.url
        self.client = httpx.Client(base_url=self.origin, timeout=30, headers={"X-API-Key": API_KEY})

    def finished(self, job_id: str, timeout: float = 60.0) -> dict:
        deadline = time.monotonic() + timeout
        while (job := self.client.get(f"/v1/jobs/{job_id}").json())["status"] in ("queued", "running"):
            assert time.monotonic() < deadline, f"job {job_id} did not finish in {timeout} s"
            time.sleep(0.1)
        assert job["status"] == "succeeded", (job, self.log()[-3000:])
        return job

    def close(self) -> None:
        self.client.close()
        super().close()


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
