"""The viewer (``GET /viewer``) in a real headless Chromium against a real ``nemf serve``: it plays finished
jobs side by side, its forward kinematics match the Python FK within 1 mm (results, keyframe ghosts, a
reconstruction's input overlay, dropped BVH, JSON and glTF files), it draws something, it requests nothing
outside the server, and job data needs the API key. Also: the vendored three.js is the pinned version."""

from __future__ import annotations

import hashlib
import importlib.util
import io
import json
import re
import time
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np
import pytest

from nemf_core.io import json_motion
from nemf_core.motion.kinematics import motion_global_positions
from nemf_core.motion.skeleton import unit_factor
from tests.service.conftest import motion_doc
from tests.service.viewer.conftest import API_KEY

pytestmark = (
    pytest.mark.slow
)  # a real Chromium and a real server: the full suite runs them, the local loop not

ROOT = Path(__file__).resolve().parents[3]
VENDOR = ROOT / "service" / "viewer" / "static" / "vendor"
TOOL = ROOT / "tools" / "viewer"
LENGTH = 40
KEYFRAMES = (0, 20, 39)
MM = 1e-3  # metres


def keyframe_doc() -> dict:
    """Keyframes on the tiny model's skeleton (centimetres): two full poses of a walk, then the root and
    three joints only (the ghost takes the result's pose for the others)."""
    doc = motion_doc(LENGTH)
    first, mid, last = KEYFRAMES
    keys = [
        {"frame": f, "root_position": doc["root_positions"][f], "rotations": doc["rotations"][f]}
        for f in (first, mid)
    ]
    partial = {name: doc["rotations"][last][j] for j, name in enumerate(doc["joints"][:3])}
    keys.append({"frame": last, "root_position": doc["root_positions"][last], "rotations": partial})
    return {k: doc[k] for k in ("fps", "joints", "units")} | {"length": LENGTH, "keyframes": keys}


@pytest.fixture(scope="module")
def jobs(server) -> dict:
    """A finished in-betweening and a finished reconstruction: their ids, results and inputs."""
    keys = keyframe_doc()
    inputs = {"inbetween": {"keyframes": keys}, "reconstruct": {"motion": motion_doc(LENGTH, seed=1)}}
    ids = {}
    for kind, body in inputs.items():
        r = server.client.post(f"/v1/{kind}", json={**body, "iterations": 3})
        assert r.status_code == 202, r.text
        ids[kind] = r.json()["id"]
    out = {}
    for kind, job_id in ids.items():
        server.finished(job_id)
        result = server.client.get(f"/v1/jobs/{job_id}/result").json()["motion"]
        out[kind] = {"id": job_id, "result": result, "input": inputs[kind]}
    return out


class Page:
    """A page of the viewer with every request it made and every response it got."""

    def __init__(self, context, url: str):
        self.page = context.new_page()
        self.requests, self.responses, self.failures = [], [], []
        self.page.on("request", lambda r: self.requests.append(r.url))
        self.page.on("response", lambda r: self.responses.append((r.url, r.status)))
        self.page.on("pageerror", lambda e: self.failures.append(str(e)))
        self.page.goto(url)
        self.wait_until("window.nemfViewer !== undefined")
        self.page.evaluate("window.nemfViewer.ready")

    def js(self, expression: str):
        return self.page.evaluate(expression)

    def wait_until(self, expression: str, timeout: float = 10.0) -> None:
        """Poll ``expression`` until it is true (``wait_for_function`` evaluates strings, which the
        page's Content-Security-Policy forbids)."""
        deadline = time.monotonic() + timeout
        while not self.page.evaluate(expression):
            assert time.monotonic() < deadline, f"timed out waiting for {expression}"
            time.sleep(0.02)


@pytest.fixture(scope="module")
def context(browser):
    ctx = browser.new_context(viewport={"width": 1000, "height": 600})
    yield ctx
    ctx.close()


@pytest.fixture(scope="module")
def viewer(context, server, jobs) -> Page:
    """The viewer playing both jobs side by side, opened with the key in the URL fragment."""
    a, b = jobs["inbetween"]["id"], jobs["reconstruct"]["id"]
    page = Page(context, f"{server.origin}/viewer?job={a}&job={b}&play=0#key={API_KEY}")
    assert page.js("window.nemfViewer.errors") == [] and page.failures == []
    return page


def world_positions(doc: dict, skeleton=None) -> np.ndarray:
    return motion_global_positions(json_motion.from_dict(doc, skeleton=skeleton))


def model_skeleton(server):
    from nemf_core.motion.skeleton import Skeleton

    sk = server.client.get("/v1/model").json()["skeleton"]
    return Skeleton.from_dict(sk)


def assert_close_mm(page_positions, expected: np.ndarray, units: str) -> None:
    got = np.asarray(page_positions, dtype=float)
    assert got.shape == expected.shape, (got.shape, expected.shape)
    error_m = np.abs(got - expected).max() * unit_factor(units, "m")
    assert error_m < MM, f"the page's positions are {error_m * 1000:.3f} mm off"


# --- the vendored three.js ------------------------------------------------------------------------


def test_the_vendored_three_js_is_the_pinned_version():
    pin = json.loads((TOOL / "package.json").read_text())["dependencies"]["three"]
    assert re.fullmatch(r"\d+\.\d+\.\d+", pin), f"three must be pinned to an exact version, not {pin!r}"
    lock = json.loads((TOOL / "package-lock.json").read_text())
    assert lock["packages"]["node_modules/three"]["version"] == pin
    manifest = json.loads((VENDOR / "manifest.json").read_text())
    assert manifest["version"] == pin
    for name, digest in manifest["files"].items():
        assert hashlib.sha256((VENDOR / name).read_bytes()).hexdigest() == digest, name
    build = (VENDOR / "three.module.min.js").read_text()
    revision = re.search(r'const t="(\d+)"', build[:2000]).group(1)  # three's REVISION, its first line
    assert revision == pin.split(".")[1]
    spec = importlib.util.spec_from_file_location("viewer_vendor", TOOL / "vendor.py")
    vendor = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(vendor)
    assert sorted(vendor.FILES.values()) == sorted(manifest["files"])
    if vendor.PACKAGE.is_dir():  # after `npm ci`: the copies are the files npm installed
        for src, dst in vendor.FILES.items():
            assert (vendor.PACKAGE / src).read_bytes() == (VENDOR / dst).read_bytes(), dst


# --- playing jobs ---------------------------------------------------------------------------------


def test_the_page_plays_both_jobs_side_by_side(viewer, jobs):
    panels = viewer.js("window.nemfViewer.panels()")
    assert [p["job"] for p in panels] == [jobs["inbetween"]["id"], jobs["reconstruct"]["id"]]
    assert [p["kind"] for p in panels] == ["inbetween", "reconstruct"]
    assert panels[0]["frames"] == len(jobs["inbetween"]["result"]["root_positions"])
    assert panels[0]["colour"] != panels[1]["colour"] and panels[0]["offset"] != panels[1]["offset"]
    assert panels[0]["keyframes"] == list(KEYFRAMES) and panels[0]["ghosts"] == len(KEYFRAMES)
    assert panels[1]["overlay"] and not panels[0]["overlay"]
    assert viewer.js("document.querySelectorAll('#marks span').length") == len(KEYFRAMES)


def test_the_joint_positions_of_the_page_match_the_forward_kinematics(viewer, jobs):
    for panel, kind in enumerate(("inbetween", "reconstruct")):
        doc = jobs[kind]["result"]
        expected = world_positions(doc)
        for frame in (0, 13, len(expected) - 1):
            got = viewer.js(f"window.nemfViewer.jointPositions({panel}, {frame})")
            assert_close_mm(got, expected[frame], doc["units"])


def test_the_keyframe_ghosts_are_the_keyframe_poses(viewer, jobs, server):
    result, keys = jobs["inbetween"]["result"], jobs["inbetween"]["input"]["keyframes"]
    motion = json_motion.from_dict(result)
    names = list(motion.skeleton.names)
    k = unit_factor(keys["units"], result["units"])
    rotations, roots = motion.rotations.copy(), motion.root_positions.copy()
    for key in keys["keyframes"]:
        given = key["rotations"]
        pairs = given.items() if isinstance(given, dict) else zip(keys["joints"], given)
        for name, quat in pairs:
            rotations[key["frame"], names.index(name)] = quat
        roots[key["frame"]] = np.asarray(key["root_position"]) * k
    posed = motion_global_positions(motion.replace(rotations=rotations, root_positions=roots))
    for i, frame in enumerate(KEYFRAMES):
        assert_close_mm(viewer.js(f"window.nemfViewer.ghostPositions(0, {i})"), posed[frame], result["units"])


def test_a_reconstruction_shows_its_input(viewer, jobs, server):
    source = jobs["reconstruct"]["input"]["motion"]
    skeleton = model_skeleton(server)  # the input has no skeleton block: the page reads the model's
    expected = world_positions(source, skeleton) * unit_factor(skeleton.units, source["units"])
    for frame in (0, LENGTH - 1):
        assert_close_mm(
            viewer.js(f"window.nemfViewer.inputPositions(1, {frame})"), expected[frame], source["units"]
        )


def test_the_marked_contacts_are_the_models_predictions_in_the_result(viewer, jobs):
    for panel, kind in enumerate(("inbetween", "reconstruct")):
        block = jobs[kind]["result"]["contacts"]  # the GMP's, from the worker
        probability = np.asarray(block["probability"])
        assert probability.shape == (len(jobs[kind]["result"]["root_positions"]), len(block["joints"]))
        for frame in range(0, len(probability), 5):
            expected = [n for n, p in zip(block["joints"], probability[frame]) if p >= 0.5]
            assert viewer.js(f"window.nemfViewer.contacts({panel}, {frame})") == expected


def test_playback_controls(viewer):
    page = viewer.page
    page.fill("#timeline", "17")  # scrub
    assert viewer.js("window.nemfViewer.state().frame") == 17
    assert page.text_content("#frame").startswith("frame 17 /")
    page.select_option("#speed", "2")
    page.click("#play")
    viewer.wait_until("window.nemfViewer.state().frame !== 17")
    state = viewer.js("window.nemfViewer.state()")
    assert state["playing"] and state["speed"] == 2
    page.click("#play")
    assert not viewer.js("window.nemfViewer.state().playing")


def test_a_screenshot_is_not_blank(viewer):
    from PIL import Image

    viewer.js("window.nemfViewer.setFrame(20)")
    image = Image.open(io.BytesIO(viewer.page.locator("#stage canvas").screenshot())).convert("RGB")
    pixels = np.asarray(image).reshape(-1, 3)
    colours = {tuple(c) for c in pixels[::7].tolist()}
    assert pixels.std(axis=0).max() > 5 and len(colours) > 50, "the canvas is blank"
    skeleton = np.abs(pixels.astype(int) - np.array([0x4F, 0x8E, 0xF7])).max(axis=1) < 60  # the first colour
    assert skeleton.sum() > 200, "the skeleton of the first job is not drawn"


def test_the_page_requests_nothing_outside_the_server(viewer, server):
    assert viewer.requests
    outside = [u for u in viewer.requests if urlsplit(u)[:2] != urlsplit(server.origin)[:2]]
    assert outside == []
    assert not any(API_KEY in u for u in viewer.requests), "the key went into a URL"
    assert any("/v1/jobs/" in u for u in viewer.requests)
    assert all(status < 400 for _, status in viewer.responses), viewer.responses


def test_the_page_is_locked_to_the_server_by_its_content_security_policy(server):
    r = server.client.get("/viewer/", headers={"X-API-Key": ""})
    csp = r.headers["content-security-policy"]
    assert r.status_code == 200 and "default-src 'none'" in csp
    for directive in ("script-src", "connect-src", "img-src", "style-src"):
        assert re.search(rf"{directive} 'self'[^;]*", csp) and "http" not in csp


# --- the API key ----------------------------------------------------------------------------------


def test_without_the_key_the_page_loads_but_job_data_is_401(browser, server, jobs):
    job = jobs["inbetween"]["id"]
    ctx = browser.new_context()  # a new tab's sessionStorage: no key
    try:
        page = Page(ctx, f"{server.origin}/viewer?job={job}")
        data = [(u, s) for u, s in page.responses if "/v1/" in u]
        assert data and all(s == 401 for _, s in data), data
        assert page.js("window.nemfViewer.panels()") == []
        assert "API key" in page.page.text_content("#status")
        static = [(u, s) for u, s in page.responses if "/v1/" not in u]
        assert static and all(s in (200, 307) for _, s in static), static
        page.page.fill("#api-key", API_KEY)  # the key field, then the job field
        page.page.click("#key-form button")
        page.page.fill("#job-id", job)
        page.page.click("#job-form button")
        page.wait_until("window.nemfViewer.panels().length === 1")
    finally:
        ctx.close()
    bare = server.client.get(f"/v1/jobs/{job}/result", headers={"X-API-Key": ""})
    assert bare.status_code == 401
    assert server.client.get(f"/v1/jobs/{job}/input", headers={"X-API-Key": ""}).status_code == 401


def test_the_input_route_returns_the_queued_spec(server, jobs):
    body = server.client.get(f"/v1/jobs/{jobs['inbetween']['id']}/input").json()
    assert body["kind"] == "inbetween" and body["options"]["iterations"] == 3
    assert body["inputs"]["keyframes"] == jobs["inbetween"]["input"]["keyframes"]
    assert server.client.get("/v1/jobs/feedface/input").status_code == 404


# --- dropped files --------------------------------------------------------------------------------


def panel_count(viewer) -> int:
    return viewer.js("window.nemfViewer.panels().length")


def test_a_bvh_opened_in_the_page_matches_the_forward_kinematics(viewer, server, jobs, tmp_path):
    job = jobs["inbetween"]
    path = tmp_path / "walk.bvh"
    path.write_text(server.client.get(f"/v1/jobs/{job['id']}/result", params={"format": "bvh"}).text)
    before = panel_count(viewer)
    viewer.page.set_input_files("#file", str(path))
    viewer.wait_until(f"window.nemfViewer.panels().length === {before + 1}")
    panel = viewer.js("window.nemfViewer.panels()")[before]
    assert panel["name"] == "walk.bvh" and panel["units"] == "cm"
    expected = world_positions(job["result"]) * unit_factor(job["result"]["units"], "cm")
    for frame in (0, 21):
        assert_close_mm(
            viewer.js(f"window.nemfViewer.jointPositions({before}, {frame})"), expected[frame], "cm"
        )


def test_a_json_motion_dropped_on_the_page_is_shown(viewer, jobs):
    doc = jobs["reconstruct"]["result"]
    before = panel_count(viewer)
    viewer.page.evaluate(
        """(text) => {
            const data = new DataTransfer();
            data.items.add(new File([text], "dropped.json", {type: "application/json"}));
            document.getElementById("stage").dispatchEvent(new DragEvent("drop", {dataTransfer: data, bubbles: true}));
        }""",
        json.dumps(doc),
    )
    viewer.wait_until(f"window.nemfViewer.panels().length === {before + 1}")
    assert_close_mm(
        viewer.js(f"window.nemfViewer.jointPositions({before}, 5)"), world_positions(doc)[5], doc["units"]
    )


def test_a_gltf_opened_in_the_page_plays(viewer, server, jobs, tmp_path):
    job = jobs["inbetween"]
    path = tmp_path / "walk.glb"
    path.write_bytes(server.client.get(f"/v1/jobs/{job['id']}/result", params={"format": "glb"}).content)
    before = panel_count(viewer)
    viewer.page.set_input_files("#file", str(path))
    viewer.wait_until(f"window.nemfViewer.panels().length === {before + 1}")
    panel = viewer.js("window.nemfViewer.panels()")[before]
    assert panel["kind"] == "gltf" and panel["frames"] == LENGTH
    expected = world_positions(job["result"]) * unit_factor(job["result"]["units"], "m")
    got = np.asarray(viewer.js(f"window.nemfViewer.jointPositions({before}, 20)"))
    assert got.shape[0] >= expected.shape[1]
    assert np.abs(got[: expected.shape[1]] - expected[20]).max() < MM
