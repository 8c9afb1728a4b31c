"""In-between the example keyframe file with the Python client (``pip install -e "clients/python[progress]"``)
and download the motion as BVH and as binary glTF; print the viewer's address for the job.

    nemf serve &                                  # the bundled model on http://127.0.0.1:8000
    python examples/client_inbetween.py [BASE_URL] [OUT_DIR]

The base URL is the first argument, else ``$NEMF_URL``, else http://127.0.0.1:8000; ``$NEMF_API_KEY`` is
sent when set. The files go to OUT_DIR (default: the current folder). The viewer address is
``BASE_URL/viewer?job=ID``, with ``#key=...`` only when ``$NEMF_API_KEY`` is set (the fragment stays in
the browser: it is never sent to a server).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from urllib.parse import quote

from nemf_client import Client, NemfError, ValidationError

KEYFRAMES = Path(__file__).resolve().parent / "keyframes_walk.json"


def viewer_url(base_url: str, job_id: str, api_key: str | None) -> str:
    """The viewer page for a job; the API key, where there is one, goes in the fragment."""
    url = f"{base_url.rstrip('/')}/viewer?job={job_id}"
    return f"{url}#key={quote(api_key, safe='')}" if api_key else url


def main(base_url: str, out: Path) -> int:
    out.mkdir(parents=True, exist_ok=True)
    with Client(base_url) as nemf:
        try:
            job = nemf.submit("inbetween", keyframes=KEYFRAMES, foot_lock=True)
            print(f"job {job.id} {job.status}")
            done = nemf.wait(job)  # a progress bar of the iterations (tqdm)
            motion = nemf.result(done)["motion"]
            bvh_path = nemf.download(done, out / "filled.bvh")
            glb_path = nemf.download(done, out / "filled.glb")
        except ValidationError as exc:
            for error in exc.errors:
                print(f"invalid {error.field}: {error.message}", file=sys.stderr)
            return 1
        except NemfError as exc:
            print(f"failed: {exc}", file=sys.stderr)
            return 1
    frames, joints = len(motion["rotations"]), len(motion["joints"])
    print(f"{done.status} in {(done.finished_at - done.started_at).total_seconds():.1f} s: "
          f"{frames} frames at {motion['fps']:g} fps, {joints} joints, loss {done.progress.loss:.4g}")  # fmt: skip
    for path in (bvh_path, glb_path):
        print(f"wrote {path} ({path.stat().st_size} bytes)")
    print(f"viewer: {viewer_url(nemf.base_url, done.id, os.environ.get('NEMF_API_KEY'))}")
    return 0


if __name__ == "__main__":
    url = sys.argv[1] if len(sys.argv) > 1 else os.environ.get("NEMF_URL", "http://127.0.0.1:8000")
    sys.exit(main(url, Path(sys.argv[2]) if len(sys.argv) > 2 else Path.cwd()))
