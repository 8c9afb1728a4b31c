"""The Khronos glTF Validator for tests: ``node tools/gltf-validator/validate.mjs`` on written files.

The validator is the npm package pinned in ``tools/gltf-validator`` (``npm ci --prefix tools/gltf-validator``
installs it, as ``.ci/run`` does); a test that needs it is skipped, saying why, where node or the package
is missing.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

TOOL = Path(__file__).resolve().parents[2] / "tools" / "gltf-validator"
SCRIPT = TOOL / "validate.mjs"
PACKAGE = TOOL / "node_modules" / "gltf-validator" / "package.json"
TIMEOUT_S = 120


def reports(paths: list[Path]) -> list[dict]:
    """The validator's JSON report of each file (``issues.numErrors``, ``issues.messages``, ``info``...),
    from one node process."""
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not on PATH: the glTF Validator (tools/gltf-validator) needs Node.js")
    if not PACKAGE.is_file():
        pytest.skip("the glTF Validator is not installed: run `npm ci --prefix tools/gltf-validator`")
    run = subprocess.run(
        [node, str(SCRIPT), *map(str, paths)], capture_output=True, text=True, timeout=TIMEOUT_S
    )
    if run.returncode not in (0, 1):  # 1: some report has errors, which the caller asserts on
        raise RuntimeError(f"validate.mjs exited {run.returncode}: {run.stderr.strip()}")
    out = json.loads(run.stdout)
    return out if len(paths) > 1 else [out]


def report(path: Path) -> dict:
    """The validator's JSON report of one file."""
    return reports([path])[0]


def assert_valid(report: dict) -> None:
    """Print the report's warnings (allowed) and assert it has no errors, listing them if it has."""
    issues = report["issues"]
    for m in issues["messages"]:
        if m["severity"] == 1:
            print(
                f"glTF Validator warning in {report['uri']}: {m['code']} at {m.get('pointer')}: {m['message']}"
            )
    errors = [
        f"{m['code']} at {m.get('pointer')}: {m['message']}" for m in issues["messages"] if m["severity"] == 0
    ]
    assert issues["numErrors"] == 0, f"{report['uri']}: " + "; ".join(errors)
