"""The documentation works offline: ``/docs`` and ``/redoc`` load only what the app serves itself (the
pinned Swagger UI and ReDoc files), they keep needing the API key when one is set, and the OpenAPI carries
the files of ``examples/`` as request examples that run real jobs on the bundled model."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import tomllib
from html.parser import HTMLParser
from importlib.metadata import version
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from jsonschema_rs import Draft202012Validator  # comes with schemathesis (dev)

from service.app import create_app
from service.docs import EXAMPLE_ITERATIONS, JSON, examples_folder, request_examples
from service.settings import Settings
from tests.service.conftest import wait_for, wait_ready

ROOT = Path(__file__).resolve().parents[2]
PAGES = ("/docs", "/redoc")
EXAMPLES = request_examples(examples_folder())
EXAMPLE_CASES = [(path, media, name) for (path, media), named in EXAMPLES.items() for name in named]


class _Assets(HTMLParser):
    """The URLs a page loads: ``(kind, url)`` with kind ``script``, ``stylesheet`` or ``icon``."""

    def __init__(self):
        super().__init__()
        self.found: list[tuple[str, str]] = []

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "script" and attrs.get("src"):
            self.found.append(("script", attrs["src"]))
        elif tag == "link" and attrs.get("href"):
            rel = attrs.get("rel", "")
            kind = "icon" if "icon" in rel.split() else rel
            self.found.append((kind, attrs["href"]))


def page_assets(html: str) -> list[tuple[str, str]]:
    parser = _Assets()
    parser.feed(html)
    return parser.found


def schema_url(html: str) -> str:
    """The OpenAPI URL a page reads (Swagger UI's ``url: '...'``, ReDoc's ``spec-url``)."""
    match = re.search(r"url: '([^']+)'", html) or re.search(r'spec-url="([^"]+)"', html)
    return match.group(1)


def is_local(url: str) -> bool:
    return url.startswith("/") and not url.startswith("//")


# --- the pages and their assets ---------------------------------------------------------------------


@pytest.mark.parametrize("page", PAGES)
def test_the_page_loads_nothing_from_another_host(client, page):
    html = client.get(page).text
    assets = page_assets(html)
    assert {kind for kind, _ in assets} >= {"script", "icon"}, assets
    assert all(is_local(url) for _, url in assets), assets
    assert is_local(schema_url(html)) and "http://" not in html and "https://" not in html


@pytest.mark.parametrize("page", PAGES)
def test_every_asset_of_the_page_is_served_with_its_content_type(client, page):
    expected = {"script": "javascript", "stylesheet": "text/css", "icon": "image/"}
    for kind, url in page_assets(client.get(page).text):
        r = client.get(url)
        assert r.status_code == 200 and r.content, url
        assert expected[kind] in r.headers["content-type"], (url, r.headers["content-type"])
    assert client.get(schema_url(client.get(page).text)).json()["openapi"].startswith("3.")


def test_the_pages_need_the_key_and_their_assets_do_not(client, api_key):
    for page in PAGES:
        assert client.get(page).status_code == 401, page
        r = client.get(page, headers={"X-API-Key": api_key})
        assert r.status_code == 200 and "text/html" in r.headers["content-type"], page
        for _, url in page_assets(r.text):  # released Swagger UI / ReDoc files, nothing of the service
            assert client.get(url).status_code == 200, url


def test_the_asset_package_is_pinned_and_installed():
    dependencies = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    pins = [d.split("==")[1] for d in dependencies if d.startswith("fastapi-offline==")]
    assert pins == [version("fastapi-offline")]


# --- the request examples ---------------------------------------------------------------------------


def body_examples(spec: dict, path: str, media_type: str = JSON) -> dict:
    return spec["paths"][path]["post"]["requestBody"]["content"][media_type]["examples"]


def test_the_inbetween_example_is_the_example_keyframe_file(client):
    keyframes = json.loads((ROOT / "examples" / "keyframes_walk.json").read_text())
    example = body_examples(client.get("/openapi.json").json(), "/v1/inbetween")["walk"]
    assert example["value"] == {"keyframes": keyframes, "iterations": EXAMPLE_ITERATIONS}
    assert EXAMPLE_ITERATIONS <= 50 and example["summary"]


def test_every_example_is_in_the_openapi_and_valid_for_its_schema(client):
    spec = client.get("/openapi.json").json()
    for path, media_type, name in EXAMPLE_CASES:
        content = spec["paths"][path]["post"]["requestBody"]["content"][media_type]
        assert content["examples"][name] == EXAMPLES[path, media_type][name]
        Draft202012Validator(content["schema"]).validate(content["examples"][name]["value"])


@pytest.fixture(scope="module")
def bundled_client(tmp_path_factory):
    """An app on the bundled model: the examples are motions on its skeleton (SQLite: the documentation
    does not depend on the backend)."""
    db = tmp_path_factory.mktemp("docs") / "jobs.sqlite3"
    with TestClient(create_app(Settings(database=db, workers=1, threads_per_worker=1))) as c:
        wait_ready(c)
        yield c


def post_example(client: TestClient, spec: dict, path: str, media_type: str, name: str):
    """Send an example as Swagger's "Try it out" does: the body, and the query parameters' examples."""
    operation = spec["paths"][path]["post"]
    value = operation["requestBody"]["content"][media_type]["examples"][name]["value"]
    query = {
        p["name"]: p["example"] for p in operation["parameters"] if p["in"] == "query" and "example" in p
    }
    if media_type == JSON:
        return client.post(path, json=value, params=query)
    return client.post(path, content=value, params=query, headers={"content-type": media_type})


# The README's in-betweening runs in the local loop; the other examples' real jobs only in the full run.
RUN_CASES = [
    case if case[0] == "/v1/inbetween" and case[2] == "walk" else pytest.param(*case, marks=pytest.mark.slow)
    for case in EXAMPLE_CASES
]


@pytest.mark.parametrize("path, media_type, name", RUN_CASES)
def test_the_example_runs_a_job_that_succeeds(bundled_client, path, media_type, name):
    spec = bundled_client.get("/openapi.json").json()
    r = post_example(bundled_client, spec, path, media_type, name)
    assert r.status_code == 202, r.text
    job = wait_for(bundled_client, r.json()["id"], timeout=120)
    assert job["status"] == "succeeded", job


# --- packaging of the examples ----------------------------------------------------------------------


def test_a_built_package_carries_the_example_files(tmp_path):
    for name in ("pyproject.toml", "setup.py", "README.md"):
        shutil.copy(ROOT / name, tmp_path / name)
    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    command = [sys.executable, "setup.py", "-q", "build_py", "--build-lib", str(tmp_path / "build")]
    subprocess.run(command, cwd=tmp_path, check=True, capture_output=True)
    packaged = tmp_path / "build" / "service" / "examples"
    assert request_examples(packaged) == EXAMPLES


def test_the_docker_image_installs_the_example_files():
    dockerfile = (ROOT / "Dockerfile").read_text()
    ignored = (ROOT / ".dockerignore").read_text().split()
    assert "setup.py" in dockerfile and "COPY examples/*.json examples/*.bvh ./examples/" in dockerfile
    assert dockerfile.index("./examples/") < dockerfile.index("pip install .")
    assert not {"examples", "examples/", "examples/*", "*.json", "*.bvh"} & set(ignored)
