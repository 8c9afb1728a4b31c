"""Status reads of a job with a very large result, and downloads, through a real ``nemf serve`` (#27, items 4
and 6): ``python -m nemf_apps.bench.status_reads [--megabytes 50] [--pollers 10] [--backend sqlite,postgres]``.

For each backend it writes three succeeded jobs straight into a fresh job store (a ``--megabytes`` MB
result, a small one, and a ``--download-frames`` frame one whose glTF is about 1.5 MB), starts
``nemf serve`` on that store, and measures:

- ``status``: ``--pollers`` clients reading ``GET /v1/jobs/{big}`` every ``--poll-s`` (0.5 s: the Python
  client's interval) for ``--seconds``, beside one reading ``/v1/jobs?limit=10`` as often and one
  ``/health/live`` every 0.1 s: each route's latency (p50, p95, max, in ms); ``status_flat_out``: the same
  with every client reading back to back (a load test, not a poll); ``status_small_alone`` and
  ``status_big_alone``: one client reading the small or the big job's status ``--reads`` times, alone;
- ``result``: one ``GET /v1/jobs/{big}/result`` (the JSON as stored): seconds and MB;
- ``downloads``: ``--downloads`` concurrent ``?format=glb`` downloads of the medium job while the pollers
  read and one client reads ``/health/live``: the downloads' seconds, the status and health latencies; once
  while its glTF is built (``cold``), once after (``warm``).

It prints one line per measurement; ``--json PATH`` also writes them all.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import ExitStack, contextmanager
from pathlib import Path

import httpx
import numpy as np

from nemf_apps.bench.service_load import served

READY_TIMEOUT_S = 180.0


def motion_result(frames: int, seed: int = 0) -> dict:
    """``{"motion": doc}``: ``frames`` frames of random rotations on the bundled model's skeleton, a JSON
    motion document as a job's result holds one (7 decimals)."""
    from nemf_core.io import json_motion
    from nemf_core.model.checkpoint import DEFAULT_CHECKPOINT, read_metadata
    from nemf_core.motion.motion import Motion
    from nemf_core.motion.skeleton import Skeleton

    skeleton = Skeleton.from_dict(read_metadata(DEFAULT_CHECKPOINT)["skeleton"])
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(frames, skeleton.num_joints, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    root = np.cumsum(rng.normal(scale=0.5, size=(frames, 3)), axis=0)
    doc = json_motion.to_dict(Motion(skeleton, q, root, 30.0))
    return {"motion": doc}


def frames_for(megabytes: float) -> int:
    """About how many frames make a ``motion_result`` of ``megabytes`` MB of JSON text."""
    per_frame = len(json.dumps(motion_result(200))) / 200
    return max(1, round(megabytes * 1e6 / per_frame))


def seed_jobs(store, results: dict[str, dict]) -> dict[str, str]:
    """One succeeded job per ``results`` entry, written through ``store``; their ids by name."""
    ids = {}
    for name, result in results.items():
        job, _ = store.create("sample", {"kind": "sample", "inputs": {}, "options": {}}, queue_limit=1000)
        claimed = store.claim(worker_pid=os.getpid())
        assert claimed is not None and claimed.id == job.id, "the fresh store held another queued job"
        store.succeed(job.id, result)
        ids[name] = job.id
    return ids


@contextmanager
def serving(database: str | Path) -> Iterator[str]:
    """``nemf serve`` (one worker) on ``database``; yields its base URL once ready, stops it after."""
    with served(1, 64, ready_timeout_s=READY_TIMEOUT_S, database=database) as url:
        yield url


@contextmanager
def databases(backends: list[str]) -> Iterator[dict[str, Callable[[], str | Path]]]:
    """A factory of fresh job databases per backend (one throwaway PostgreSQL server for all)."""
    with ExitStack() as stack:
        tmp = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="nemf-bench-status-")))
        made = {"sqlite": lambda: tmp / f"jobs-{time.monotonic_ns()}.sqlite3"}
        if "postgres" in backends:
            from service.jobs.pg_local import LocalPostgres

            pg = stack.enter_context(LocalPostgres())  # started on entering
            made["postgres"] = lambda: pg.create_database(f"bench_{time.monotonic_ns()}")
        yield made


def summary_ms(seconds: list[float]) -> dict:
    """``{"n", "p50_ms", "p95_ms", "max_ms"}`` of latencies in seconds."""
    if not seconds:
        return {"n": 0}
    ms = sorted(s * 1e3 for s in seconds)
    p95 = ms[min(len(ms) - 1, round(0.95 * (len(ms) - 1)))]
    return {
        "n": len(ms),
        "p50_ms": round(statistics.median(ms), 1),
        "p95_ms": round(p95, 1),
        "max_ms": round(ms[-1], 1),
    }


def poll(url: str, stop: threading.Event, pause_s: float = 0.0) -> list[float]:
    """Latencies (s) of GETs of ``url`` back to back (``pause_s`` apart), the first at once, the last
    when ``stop`` is set; each must be 200."""
    out = []
    with httpx.Client(timeout=600.0) as http:
        while True:
            start = time.perf_counter()
            r = http.get(url)
            out.append(time.perf_counter() - start)
            r.raise_for_status()
            if stop.wait(pause_s) if pause_s else stop.is_set():
                return out


@contextmanager
def pollers(targets: dict[str, tuple[str, int, float]]) -> Iterator[dict[str, list[float]]]:
    """Poll while the block runs: ``{name: (url, clients, pause_s)}``; yields, then fills, each name's
    latencies (s)."""
    stop, found = threading.Event(), {name: [] for name in targets}
    jobs = [(name, url, pause) for name, (url, n, pause) in targets.items() for _ in range(n)]
    with ThreadPoolExecutor(len(jobs)) as pool:
        futures = [(name, pool.submit(poll, url, stop, pause)) for name, url, pause in jobs]
        try:
            yield found
        finally:
            stop.set()
            for name, future in futures:
                found[name] += future.result()


def measure_status(base: str, ids: dict[str, str], clients: int, seconds: float, poll_s: float) -> dict:
    """Latencies of the big job's status, the list and health while ``clients`` poll every ``poll_s``."""
    targets = {
        "status": (f"{base}/v1/jobs/{ids['big']}", clients, poll_s),
        "list": (f"{base}/v1/jobs?limit=10", 1, poll_s),
        "health": (f"{base}/health/live", 1, 0.1),
    }
    with pollers(targets) as found:
        time.sleep(seconds)
    return {name: summary_ms(lat) for name, lat in found.items()}


def measure_alone(url: str, reads: int = 40) -> dict:
    """Latencies of ``reads`` GETs of ``url`` by one client, one after another."""
    with httpx.Client(timeout=600.0) as http:
        seconds = []
        for _ in range(reads):
            start = time.perf_counter()
            http.get(url).raise_for_status()
            seconds.append(time.perf_counter() - start)
    return summary_ms(seconds)


def measure_result(base: str, job_id: str) -> dict:
    start = time.perf_counter()
    r = httpx.get(f"{base}/v1/jobs/{job_id}/result", timeout=600.0)
    r.raise_for_status()
    return {"seconds": round(time.perf_counter() - start, 2), "megabytes": round(len(r.content) / 1e6, 1)}


def measure_downloads(base: str, ids: dict[str, str], downloads: int, clients: int, poll_s: float) -> dict:
    """Seconds of ``downloads`` concurrent glTF downloads, and the status and health latencies meanwhile."""
    url = f"{base}/v1/jobs/{ids['medium']}/result?format=glb"

    def one(_) -> tuple[float, int]:
        start = time.perf_counter()
        r = httpx.get(url, timeout=600.0)
        r.raise_for_status()
        return time.perf_counter() - start, len(r.content)

    targets = {
        "status": (f"{base}/v1/jobs/{ids['big']}", clients, poll_s),
        "health": (f"{base}/health/live", 1, 0.1),
    }
    with pollers(targets) as found, ThreadPoolExecutor(downloads) as pool:
        done = list(pool.map(one, range(downloads)))
    seconds = [s for s, _ in done]
    return {
        "glb_megabytes": round(done[0][1] / 1e6, 2),
        "download_s": {"p50": round(statistics.median(seconds), 2), "max": round(max(seconds), 2)},
    } | {name: summary_ms(lat) for name, lat in found.items()}


def run_backend(database: str | Path, results: dict[str, dict], args) -> dict:
    """Every measurement on a fresh ``database`` seeded with ``results``."""
    from service.jobs.stores import open_store

    store = open_store(database)
    ids = seed_jobs(store, results)
    if hasattr(store, "close"):
        store.close()
    with serving(database) as base:
        out = {"status": measure_status(base, ids, args.pollers, args.seconds, args.poll_s)}
        out["status_flat_out"] = measure_status(base, ids, args.pollers, args.seconds, 0.0)
        out["status_small_alone"] = measure_alone(f"{base}/v1/jobs/{ids['small']}", args.reads)
        out["status_big_alone"] = measure_alone(f"{base}/v1/jobs/{ids['big']}", args.reads)
        out["result"] = measure_result(base, ids["big"])
        if args.downloads:
            out["downloads_cold"] = measure_downloads(base, ids, args.downloads, args.pollers, args.poll_s)
            out["downloads_warm"] = measure_downloads(base, ids, args.downloads, args.pollers, args.poll_s)
    return out


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--megabytes", type=float, default=50.0, help="the big job's result, MB of JSON text")
    parser.add_argument("--pollers", type=int, default=10)
    parser.add_argument("--poll-s", type=float, default=0.5, help="each poller's interval (0: back to back)")
    parser.add_argument("--seconds", type=float, default=10.0, help="how long the pollers read the status")
    parser.add_argument("--reads", type=int, default=40, help="status reads of one client alone, per job")
    parser.add_argument("--downloads", type=int, default=30, help="concurrent glTF downloads (0: none)")
    parser.add_argument("--download-frames", type=int, default=4000, help="frames of the downloaded motion")
    parser.add_argument("--backend", default="sqlite", help="sqlite and/or postgres, comma-separated")
    parser.add_argument("--json", type=Path, help="also write the figures here")
    args = parser.parse_args(argv)
    backends = [b.strip() for b in args.backend.split(",") if b.strip()]
    big = motion_result(frames_for(args.megabytes), seed=1)
    results = {
        "big": big,
        "small": motion_result(10, seed=2),
        "medium": motion_result(args.download_frames, seed=3),
    }
    print(f"big result: {len(json.dumps(big)) / 1e6:.1f} MB of JSON; {args.pollers} pollers", flush=True)
    figures = {}
    with databases(backends) as made:
        for backend in backends:
            figures[backend] = run_backend(made[backend](), results, args)
            for name, value in figures[backend].items():
                print(f"{backend} {name}: {json.dumps(value)}", flush=True)
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2))
    return figures


if __name__ == "__main__":
    main()
