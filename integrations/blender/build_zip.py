"""Write ``nemf_blender.zip``, the add-on as Blender installs it (Edit > Preferences > Add-ons > Install).

    python integrations/blender/build_zip.py [OUT]      # default: ./nemf_blender.zip

The archive holds the ``nemf_blender/`` package's Python files and nothing else, with fixed timestamps,
so the same sources give the same bytes.
"""

from __future__ import annotations

import sys
import zipfile
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent / "nemf_blender"
FIXED_TIME = (2026, 1, 1, 0, 0, 0)


def members(package: Path = PACKAGE) -> list[Path]:
    """The package's files that go into the archive: its ``.py`` files, sorted."""
    return sorted(p for p in package.rglob("*.py") if "__pycache__" not in p.parts)


def build_zip(out: Path | str = "nemf_blender.zip", package: Path = PACKAGE) -> Path:
    """Write the add-on archive to ``out`` (its folders created); returns its path."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as archive:
        for path in members(package):
            name = f"{package.name}/{path.relative_to(package).as_posix()}"
            info = zipfile.ZipInfo(name, FIXED_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            archive.writestr(info, path.read_bytes())
    return out


def main(argv: list[str]) -> int:
    if len(argv) > 1:
        print("usage: python integrations/blender/build_zip.py [OUT]", file=sys.stderr)
        return 2
    out = build_zip(argv[0] if argv else "nemf_blender.zip")
    print(f"{out}: {len(members())} files")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
