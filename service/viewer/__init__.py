"""The browser viewer: ``GET /viewer`` (a redirect to ``/viewer/``, the page) and its files under ``/viewer/``.

The page plays job results (``/viewer?job=ID``, ``?job=A&job=B`` side by side) and files dropped on it
(BVH, JSON motion, glTF). It is static, like ``/docs/assets``: HTML, the page's own JavaScript and CSS and
the vendored three.js (``/viewer/vendor/``, pinned in ``tools/viewer/package.json``, copied by
``tools/viewer/vendor.py``), none of which holds data of the service, so they are public. Everything the
page reads about jobs it fetches from the keyed ``/v1`` API with an ``X-API-Key`` header: the key comes
from the URL fragment (``/viewer?job=ID#key=...``; browsers never send a fragment to a server, so it
reaches no access log) or from the key field of the page, and is kept in the tab's ``sessionStorage``.
A browser cannot send a header when it navigates, so putting the page itself behind the key would need a
cookie or the key in the query string (logged); neither is needed when the page holds no data.

The page's Content-Security-Policy lets it load and connect only to this server (``'self'``; ``blob:``
and ``data:`` for the textures of a dropped glTF), so it cannot reach anything outside.
"""

from __future__ import annotations

import base64
import hashlib
import re
from importlib import resources

from fastapi import FastAPI
from fastapi.responses import Response
from fastapi.staticfiles import StaticFiles

MOUNT = "/viewer"
STATIC_PACKAGE = ("service.viewer", "static")
_IMPORT_MAP = re.compile(r'<script type="importmap">(.*?)</script>', re.S)


def page_html() -> str:
    return (resources.files("service.viewer") / "static" / "index.html").read_text(encoding="utf-8")


def content_security_policy(html: str) -> str:
    """The page's policy: scripts, styles, images and connections from this server only; the inline
    import map (which maps ``three`` to the vendored module) allowed by its hash."""
    hashes = " ".join(
        f"'sha256-{base64.b64encode(hashlib.sha256(m.encode()).digest()).decode()}'"
        for m in _IMPORT_MAP.findall(html)
    )
    return (
        "default-src 'none'; "
        f"script-src 'self' {hashes}; "
        "style-src 'self'; "
        "img-src 'self' data: blob:; "
        "connect-src 'self' data: blob:; "
        "base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
    )


class ViewerFiles(StaticFiles):
    """The package's ``static/`` folder, ``index.html`` for the folder itself, with the page's headers."""

    def __init__(self) -> None:
        super().__init__(packages=[STATIC_PACKAGE], html=True)
        self.extra_headers = {
            "Content-Security-Policy": content_security_policy(page_html()),
            "Referrer-Policy": "no-referrer",
            "X-Content-Type-Options": "nosniff",
            "Cache-Control": "no-cache",
        }

    async def get_response(self, path: str, scope) -> Response:
        response = await super().get_response(path, scope)
        response.headers.update(self.extra_headers)
        return response


def install_viewer(app: FastAPI) -> None:
    """Serve the viewer's files under ``/viewer`` on ``app`` (``/viewer`` answers with a redirect to
    ``/viewer/``, the page), public like ``/docs/assets``: they hold no data of the service; the page
    reads jobs through the keyed ``/v1`` API."""
    app.mount(MOUNT, ViewerFiles(), name="viewer")
