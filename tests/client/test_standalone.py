"""The client stands alone: every module imports, and a request is built and progress shown, in a
Python where torch, numpy, the library (nemf_core) and the service cannot be imported, and tqdm neither
(no bar, no error)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

CLIENT_SOURCE = Path(__file__).resolve().parents[2] / "clients" / "python"
BLOCKED = ("torch", "numpy", "nemf_core", "nemf_apps", "service", "tests", "tqdm")

SCRIPT = textwrap.dedent(
    """
    import importlib, pkgutil, sys

    BLOCKED = set(sys.argv[1].split(","))

    class Blocker:
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in BLOCKED:
                raise ImportError(f"blocked: {name}")
            return None

    sys.meta_path.insert(0, Blocker())
    import nemf_client
    assert nemf_client.__file__.startswith(sys.argv[2]), nemf_client.__file__
    names = [m.name for m in pkgutil.walk_packages(nemf_client.__path__, "nemf_client.")]
    for name in names:
        importlib.import_module(name)
    from nemf_client.endpoints import task_call
    from nemf_client.models import ProgressEvent
    from nemf_client.progress import Reporter, tqdm_class
    call = task_call("fit", {"motion": "HIERARCHY\\nROOT Hips\\n"}, {"iterations": 3, "fps": None})
    assert call.content.startswith("HIERARCHY") and call.params == {"iterations": "3"}, call
    assert tqdm_class() is None
    Reporter(True).update(ProgressEvent(status="running", iteration=1, total=3))
    loaded = sorted({m.split(".")[0] for m in sys.modules} & BLOCKED)
    print(len(names), "modules;", "loaded:", loaded)
    """
)


def test_every_module_imports_without_torch_numpy_the_library_or_the_service(tmp_path):
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT, ",".join(BLOCKED), str(CLIENT_SOURCE)],
        cwd=tmp_path,
        env={"PYTHONPATH": str(CLIENT_SOURCE), "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    count = int(done.stdout.split()[0])
    assert count >= 10 and done.stdout.strip().endswith("loaded: []"), done.stdout
