"""``integrations/blender/build_zip.py``: the zip Blender installs holds the add-on package and nothing else."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import zipfile

from tests.integrations.conftest import ADDON_DIR


def _build_zip_module():
    spec = importlib.util.spec_from_file_location("build_zip", ADDON_DIR / "build_zip.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_zip_holds_the_package_and_builds_the_same_bytes(tmp_path):
    build = _build_zip_module()
    out = build.build_zip(tmp_path / "a" / "nemf_blender.zip")
    names = zipfile.ZipFile(out).namelist()
    expected = sorted(f"nemf_blender/{p.name}" for p in (ADDON_DIR / "nemf_blender").glob("*.py"))
    assert sorted(names) == expected
    assert {"nemf_blender/__init__.py", "nemf_blender/convert.py", "nemf_blender/client.py"} <= set(names)
    assert build.build_zip(tmp_path / "b.zip").read_bytes() == out.read_bytes()


def test_the_zip_is_an_add_on_whose_bpy_free_modules_import(tmp_path):
    out = tmp_path / "nemf_blender.zip"
    run = subprocess.run(
        [sys.executable, str(ADDON_DIR / "build_zip.py"), str(out)], capture_output=True, text=True
    )
    assert run.returncode == 0, run.stderr
    code = (
        "import sys; sys.path.insert(0, sys.argv[1]); import nemf_blender, nemf_blender.convert;"
        "import nemf_blender.client; print(nemf_blender.__file__, nemf_blender.bl_info['blender'])"
    )
    probe = subprocess.run([sys.executable, "-c", code, str(out)], capture_output=True, text=True)
    assert probe.returncode == 0, probe.stderr
    assert probe.stdout.split() == [f"{out}/nemf_blender/__init__.py", "(3,", "4,", "0)"]
