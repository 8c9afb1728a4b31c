"""The viewer where the browser offers no WebGL: the page says so (why, what to do, how to get the results
without it) instead of staying empty, and where WebGL works it starts as before. The page's static files
are served to a headless Chromium from the package folder through Playwright's request routing, with the
server's Content-Security-Policy, so no ``nemf serve`` is needed; only the files are under test."""

from __future__ import annotations

import mimetypes
import time
from pathlib import Path
from urllib.parse import urlsplit

import pytest

from service.viewer import content_security_policy, page_html
from tests.service.viewer.conftest import chromium_path

STATIC = Path(__file__).resolve().parents[3] / "service" / "viewer" / "static"
ORIGIN = "http://viewer.test"
JOB = "0123456789abcdef0123456789abcdef"


def test_the_page_carries_its_webgl_and_javascript_notices():
    html = page_html()
    assert '<script type="module" src="boot.js"></script>' in html  # boot.js checks WebGL first
    assert '<div id="no-webgl" class="notice" role="alert" hidden>' in html and "needs WebGL" in html
    assert "<noscript>" in html and "needs JavaScript" in html
    assert 'import("./viewer.js")' in (STATIC / "boot.js").read_text()


class StaticPage:
    """A viewer page whose requests to ``ORIGIN/viewer/`` are answered from ``STATIC``; every request
    is recorded, anything else is refused."""

    def __init__(self, browser, url: str):
        self.context = browser.new_context(viewport={"width": 900, "height": 500})
        self.requests, self.failures = [], []
        self.context.route("**/*", self._answer)
        self.page = self.context.new_page()
        self.page.on("pageerror", lambda e: self.failures.append(str(e)))
        self.page.goto(url)
        self.wait_until("window.nemfViewer !== undefined")
        self.page.evaluate("window.nemfViewer.ready")

    def _answer(self, route) -> None:
        url = route.request.url
        self.requests.append(url)
        path = urlsplit(url).path
        if not url.startswith(ORIGIN) or not path.startswith("/viewer/"):
            route.fulfill(status=404, body="not here")
            return
        file = STATIC / (path.removeprefix("/viewer/") or "index.html")
        if not file.is_file():
            route.fulfill(status=404, body="no such file")
            return
        kind = mimetypes.guess_type(file.name)[0] or "application/octet-stream"
        headers = {"Content-Security-Policy": content_security_policy(page_html())}
        route.fulfill(status=200, body=file.read_bytes(), headers=headers, content_type=kind)

    def js(self, expression: str):
        return self.page.evaluate(expression)

    def wait_until(self, expression: str, timeout: float = 10.0) -> None:
        deadline = time.monotonic() + timeout
        while not self.page.evaluate(expression):
            assert time.monotonic() < deadline, f"timed out waiting for {expression}"
            time.sleep(0.02)

    def close(self) -> None:
        self.context.close()


@pytest.fixture(scope="module")
def browsers():
    """Two headless Chromiums from one Playwright: as it comes (WebGL 2 through its software renderer
    where there is no GPU) and with WebGL switched off."""
    path = chromium_path()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        plain = playwright.chromium.launch(executable_path=path)
        without = playwright.chromium.launch(executable_path=path, args=["--disable-webgl"])
        try:
            yield {"webgl": plain, "no webgl": without}
        finally:
            without.close()
            plain.close()


@pytest.mark.slow  # a real Chromium, like the other browser tests
def test_without_webgl_the_page_says_so_instead_of_staying_empty(browsers):
    page = StaticPage(browsers["no webgl"], f"{ORIGIN}/viewer/?job={JOB}")
    try:
        assert page.failures == []
        assert page.js("window.nemfViewer.webgl") is False
        assert page.js("window.nemfViewer.panels()") == []
        notice = page.page.locator("#no-webgl")
        assert notice.is_visible()
        text = notice.inner_text()
        assert "needs WebGL" in text and "switched off" in text and "another browser" in text
        assert f"GET /v1/jobs/{JOB}/result?format=glb" in text  # the URL's job, to fetch without the viewer
        assert "WebGL" in page.page.text_content("#status")
        assert page.js("window.nemfViewer.errors")[0].startswith("the viewer needs WebGL")
        assert page.js("document.querySelectorAll('#stage canvas').length") == 0
        assert not page.page.locator("footer").is_visible()  # no playback controls for nothing
        assert not any(urlsplit(u).path.startswith("/v1/") for u in page.requests)  # nothing fetched
        assert not any(u.endswith("/viewer.js") for u in page.requests)  # nor the renderer loaded
    finally:
        page.close()


@pytest.mark.slow
def test_with_webgl_the_page_starts_the_viewer(browsers):
    page = StaticPage(browsers["webgl"], f"{ORIGIN}/viewer/")
    try:
        assert page.failures == [] and page.js("window.nemfViewer.errors") == []
        assert page.js("window.nemfViewer.webgl") is True
        assert not page.page.locator("#no-webgl").is_visible()
        assert page.js("document.querySelectorAll('#stage canvas').length") == 1
        assert page.page.locator("footer").is_visible()
        assert all(u.startswith(f"{ORIGIN}/viewer/") for u in page.requests), page.requests
    finally:
        page.close()
