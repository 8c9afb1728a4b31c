"""Copy the pinned three.js files that the /viewer page uses into the service package.

    cd tools/viewer && npm ci && python vendor.py

``package.json`` pins three.js (exact version) and ``package-lock.json`` its tarball's integrity; ``npm ci``
installs exactly that from the npm registry into ``node_modules/``. This script copies the module build,
the few add-ons the page imports (their relative imports kept: ``addons/loaders/GLTFLoader.js`` imports
``../utils/BufferGeometryUtils.js``) and three's LICENSE into ``service/viewer/static/vendor/``, and
writes ``manifest.json`` there: the version and the SHA-256 of every copied file. The copies are committed,
so that an installed service serves them with no node and no network; ``tests/service/viewer`` checks
that they are the pinned version.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
PACKAGE = HERE / "node_modules" / "three"
VENDOR = HERE.parents[1] / "service" / "viewer" / "static" / "vendor"
# source in the npm package -> destination under VENDOR
FILES = {
    "build/three.module.min.js": "three.module.min.js",
    "examples/jsm/controls/OrbitControls.js": "addons/controls/OrbitControls.js",
    "examples/jsm/loaders/GLTFLoader.js": "addons/loaders/GLTFLoader.js",
    "examples/jsm/utils/BufferGeometryUtils.js": "addons/utils/BufferGeometryUtils.js",
    "LICENSE": "LICENSE",
}


def pinned_version() -> str:
    return json.loads((HERE / "package.json").read_text(encoding="utf-8"))["dependencies"]["three"]


def main() -> int:
    pin = pinned_version()
    try:
        installed = json.loads((PACKAGE / "package.json").read_text(encoding="utf-8"))["version"]
    except FileNotFoundError:
        print(f"no {PACKAGE}: run `npm ci` in {HERE} first", file=sys.stderr)
        return 2
    if installed != pin:
        print(f"node_modules has three {installed}, package.json pins {pin}: run `npm ci`", file=sys.stderr)
        return 2
    if VENDOR.exists():
        shutil.rmtree(VENDOR)
    digests = {}
    for src, dst in FILES.items():
        target = VENDOR / dst
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(PACKAGE / src, target)
        digests[dst] = hashlib.sha256(target.read_bytes()).hexdigest()
    manifest = {"package": "three", "version": pin, "source": "npm registry", "files": digests}
    (VENDOR / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
    print(f"three {pin}: {len(FILES)} files in {VENDOR}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
