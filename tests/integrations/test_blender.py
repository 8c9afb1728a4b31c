"""The add-on in a real, headless Blender (``blender -b``) against a real ``nemf serve``: installed from
its zip, it in-betweens a test armature's keys and cleans its motion up, each into a new action.

``blender_session.py`` runs inside Blender and writes what it found to a JSON file; the tests here
read it. Skipped where no ``blender`` is on PATH (Debian/Ubuntu: ``apt-get install blender``).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from tests.integrations.conftest import ADDON_DIR, LOCAL

BLENDER = shutil.which("blender")
SESSION = Path(__file__).with_name("blender_session.py")
FRAMES = 33  # the session's frame range, 1-33
KEY_TOLERANCE = 1e-4  # quaternion components (modulo sign) and metres

pytestmark = [
    pytest.mark.skipif(BLENDER is None, reason="blender is not installed (apt-get install blender)"),
    pytest.mark.slow,  # a real Blender and a real server: the full suite runs them, the local loop not
]


@pytest.fixture(scope="module")
def findings(service, tmp_path_factory) -> dict:
    """Run the Blender session once for the module; its findings."""
    import importlib.util

    work = tmp_path_factory.mktemp("blender")
    spec = importlib.util.spec_from_file_location("build_zip", ADDON_DIR / "build_zip.py")
    build = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(build)
    zip_path = build.build_zip(work / "nemf_blender.zip")
    out = work / "findings.json"
    env = {
        **os.environ,
        **LOCAL,
        "BLENDER_USER_SCRIPTS": str(work / "scripts"),  # the add-on installs here, not in ~/.config
        "BLENDER_USER_CONFIG": str(work / "config"),
        "HOME": str(work),
    }
    command = [BLENDER, "-b", "--factory-startup", "--python-exit-code", "1", "--python", str(SESSION), "--"]
    command += ["--zip", str(zip_path), "--url", service.url, "--key", service.api_key]
    command += ["--out", str(out), "--workdir", str(work)]
    run = subprocess.run(command, env=env, capture_output=True, text=True, timeout=180)
    assert run.returncode == 0 and out.is_file(), f"blender failed ({run.returncode}):\n{run.stdout[-4000:]}"
    return {**json.loads(out.read_text()), "work": str(work)}


def test_the_add_on_installs_from_its_zip(findings):
    assert Path(findings["installed_from"]) == Path(findings["work"]) / "scripts" / "addons" / "nemf_blender"
    assert findings["bl_info"] == "NeMF Motion"


def test_the_document_sent_poses_the_bones_where_blender_shows_them(findings):
    assert findings["document_fk_error"] < 1e-6


def test_in_betweening_makes_a_new_action_that_keeps_the_keys(findings):
    found = findings["inbetween"]
    assert found["outcome"] == ["FINISHED"], found["raised"]
    assert found["action"] == "Walk_nemf_inbetween" and not found["original_is_active"]
    assert found["max_key_quat_error"] < KEY_TOLERANCE
    assert found["max_key_location_error"] < KEY_TOLERANCE
    assert found["hips_frames"] == list(range(1, FRAMES + 1))  # every frame of the range, filled
    assert found["euler_frames"] == list(range(1, FRAMES + 1))  # an Euler bone keeps its rotation mode
    assert found["between_is_unit"]
    assert found["progress"] == 100.0 and found["status"] == "done: new action Walk_nemf_inbetween"


def test_clean_up_makes_a_new_action_over_the_frame_range(findings):
    found = findings["cleanup"]
    assert found["outcome"] == ["FINISHED"], found["raised"]
    assert found["action"] == "Walk_nemf_cleanup" and not found["original_is_active"]
    assert found["hips_frames"] == [*range(1, 26), FRAMES]  # frames 1-25 cleaned, the key at 33 kept
    assert found["last_key_error"] < 1e-6
    assert found["finite"]


def test_the_panels_background_job_shows_progress_and_can_be_cancelled(findings):
    found = findings["watched"]
    assert found["action"] == found["active"] == "Walk_nemf_inbetween.001"  # a second in-betweening
    assert found["max_key_error"] < KEY_TOLERANCE
    assert set(found["shown"]) <= {"submitting", "queued", "running", "succeeded"} | {
        f"running: iteration {i} of 10" for i in range(11)
    }
    assert found["shown"], "no progress was shown while the job ran"
    assert found["cancelled"] == "ServiceError: the job was cancelled"


def test_the_original_action_is_left_untouched(findings):
    assert findings["original_unchanged"]
    names = ["Walk", "Walk_nemf_cleanup", "Walk_nemf_inbetween", "Walk_nemf_inbetween.001"]
    assert findings["actions"] == names


def test_service_errors_reach_the_user_and_make_no_action(findings):
    errors = findings["errors"]
    assert errors["wrong_key"]["status"] == "error: 401 Unauthorized: a valid X-API-Key header is required"
    assert errors["bad_map"]["status"].startswith("error: 422 Rig not mapped:")
    assert "'NoSuchBone'" in errors["bad_map"]["status"]
    assert all(
        errors[k]["outcome"] is None and errors[k]["original_is_active"] for k in ("wrong_key", "bad_map")
    )
    assert errors["actions_after_errors"] == ["Walk"]


def test_the_add_on_registers_its_panel_and_operators_and_unregisters_them(findings):
    assert findings["registered"] == [
        "NEMF_PT_panel",
        "NEMF_OT_inbetween",
        "NEMF_OT_cleanup",
        "NEMF_OT_cancel",
        "NEMF_OT_fetch_rigs",
        "Scene.nemf",
    ]
    assert findings["registered_after_disable"] == []


def test_the_panel_draws_existing_settings_and_operators(findings):
    idle, running = findings["panel_idle"], findings["panel_running"]
    assert all(entry[2] for entry in idle + running if entry[0] != "label"), idle + running
    names = [entry[1] for entry in idle]
    for name in ("service_url", "api_key", "use_scene_range", "iterations", "rig_preset", "rig_map_path"):
        assert name in names
    assert {"nemf.inbetween", "nemf.cleanup", "nemf.fetch_rigs"} <= set(names)
    assert "nemf_progress" not in names and ["label", "running: iteration 3 of 10"] in idle
    assert {"nemf_progress", "nemf.cancel"} <= {entry[1] for entry in running}


def test_fetch_rigs_offers_the_services_presets(findings):
    assert findings["rigs"] == ["FINISHED"]
    assert findings["rig_presets"][0] == "auto" and "model" in findings["rig_presets"]
