"""The tree shows the pipeline: each room of ``nemf_core`` imports only rooms below it, the library never
reaches the applications or the service, and the docs' layout page names what is there."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# nemf_core's rooms by floor: a room may import its own floor's lower neighbours and anything below.
FLOORS = [
    {"errors", "cpu", "rotations"},
    {"motion"},
    {"io", "adapters", "features"},
    {"data", "model", "rig"},
    {"optimization", "training"},
    {"tasks"},
]
ENTRY_POINTS = {"__init__.py", "errors.py", "cpu.py"}  # the only modules loose at the top of nemf_core/
OUTSIDE_THE_LIBRARY = {"service", "nemf_apps", "uvicorn", "httpx", "fastapi", "pydantic", "typer"}


def _floor(room: str) -> int:
    return next(k for k, rooms in enumerate(FLOORS) if room in rooms)


def _imports(path: Path) -> list[str]:
    """Every module ``path`` imports, at the top or inside functions."""
    names = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.append(node.module)
        elif isinstance(node, ast.Import):
            names.extend(a.name for a in node.names)
    return names


def _library_modules() -> list[Path]:
    return sorted((ROOT / "nemf_core").rglob("*.py"))


def test_the_top_of_nemf_core_holds_only_entry_points_and_rooms():
    loose = {p.name for p in (ROOT / "nemf_core").glob("*.py")}
    assert loose == ENTRY_POINTS
    rooms = {p.name for p in (ROOT / "nemf_core").iterdir() if p.is_dir() and any(p.glob("*.py"))}
    assert rooms == set().union(*FLOORS) - {"errors", "cpu"}


def test_each_room_imports_only_rooms_on_lower_floors():
    wrong = []
    for path in _library_modules():
        rel = path.relative_to(ROOT / "nemf_core")
        room = rel.parts[0].removesuffix(".py")
        if room == "__init__":
            continue
        for name in _imports(path):
            parts = name.split(".")
            lateral = parts[0] == "nemf_core" and len(parts) > 1 and parts[1] != room
            if lateral and _floor(parts[1]) >= _floor(room):
                wrong.append(f"{rel}: {name}")
    assert wrong == []


def test_the_library_never_imports_the_applications_the_service_or_http():
    wrong = [
        f"{path.relative_to(ROOT)}: {name}"
        for path in _library_modules()
        for name in _imports(path)
        if name.split(".")[0] in OUTSIDE_THE_LIBRARY
    ]
    assert wrong == []


def test_importing_the_command_line_does_not_import_torch():
    code = "import sys, nemf_apps.cli; sys.exit('torch' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], cwd=ROOT).returncode == 0


def _layout_block() -> list[str]:
    page = (ROOT / "docs" / "development" / "layout.md").read_text()  # the docs site's Layout page
    block = re.search(r"```\n(.*?)```", page, re.S).group(1)
    return [line.split()[0] for line in block.splitlines() if line.strip() and not line.startswith(" ")]


def test_the_layout_page_names_existing_paths_and_every_package():
    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True).stdout.split()
    folders = {str(Path(f).parent) + "/" for f in tracked}
    named = _layout_block()
    assert [p for p in named if p not in tracked and p not in folders] == []
    packages = {
        str(Path(f).parent) + "/"
        for f in tracked
        if f.endswith(".py") and f.split("/")[0] in ("nemf_core", "nemf_apps", "service")
    }
    assert sorted(packages - set(named)) == []
