"""Screenshot the viewer playing an in-betweening (the picture in docs/guide/viewer.md).

    NEMF_DATABASE=$(mktemp -d)/jobs.sqlite3 NEMF_PORT=8765 nemf serve &
    python tools/viewer/screenshot.py --url http://127.0.0.1:8765 \
        --keyframes examples/keyframes_walk.json --frame 45 --out docs/viewer.png

Posts the keyframes to ``/v1/inbetween`` (the model's default iterations unless ``--iterations``), waits for
the job, opens ``/viewer?job=ID&play=0`` in headless Chromium (the system browser) at ``--frame`` and saves a
PNG of the page. ``--key`` sends an API key (to the API, and to the page in the URL fragment).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

import httpx


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--url", default="http://127.0.0.1:8000")
    parser.add_argument("--keyframes", default="examples/keyframes_walk.json")
    parser.add_argument("--iterations", type=int, default=None)
    parser.add_argument("--frame", type=int, default=45)
    parser.add_argument("--key", default=None)
    parser.add_argument("--size", default="1280x720", help="viewport, WIDTHxHEIGHT")
    parser.add_argument("--out", default="docs/viewer.png")
    args = parser.parse_args()

    from playwright.sync_api import sync_playwright

    headers = {"X-API-Key": args.key} if args.key else {}
    client = httpx.Client(base_url=args.url, headers=headers, timeout=60)
    body = {"keyframes": json.loads(Path(args.keyframes).read_text(encoding="utf-8"))}
    if args.iterations is not None:
        body["iterations"] = args.iterations
    r = client.post("/v1/inbetween", json=body)
    r.raise_for_status()
    job_id = r.json()["id"]
    started = time.monotonic()
    while (job := client.get(f"/v1/jobs/{job_id}").json())["status"] in ("queued", "running"):
        time.sleep(0.5)
    if job["status"] != "succeeded":
        print(f"job {job_id} {job['status']}: {job.get('error')}", file=sys.stderr)
        return 1
    print(f"job {job_id} succeeded in {time.monotonic() - started:.1f} s")

    width, height = (int(v) for v in args.size.split("x"))
    fragment = f"#key={args.key}" if args.key else ""
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=shutil.which("chromium"))
        page = browser.new_page(viewport={"width": width, "height": height})
        page.goto(f"{args.url}/viewer?job={job_id}&play=0{fragment}")
        page.evaluate("window.nemfViewer.ready")
        errors = page.evaluate("window.nemfViewer.errors")
        if errors:
            print("\n".join(errors), file=sys.stderr)
            return 1
        page.evaluate(f"window.nemfViewer.setFrame({args.frame})")
        page.screenshot(path=args.out)
        browser.close()
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
