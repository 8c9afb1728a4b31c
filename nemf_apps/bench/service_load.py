"""Load benchmark of the HTTP service (docs/benchmarks.md section 6, "Speed: service").

``benchmark_service`` starts ``nemf serve`` as a subprocess for each worker count (a fresh SQLite job
store each time; with the ``postgres`` backend, an API replica and ``nemf worker`` processes on a fresh
database of a throwaway PostgreSQL server, ``served_postgres``) and drives it from this process over loopback with ``concurrency`` closed-loop clients:
each submits one job, follows it until it is final, then submits the next, for a bounded time or number
of submissions. Job kinds follow a weighted mix of sampling (``POST /v1/sample``, count 1) and
in-betweening (``POST /v1/inbetween`` on keyframes taken from a motion the server sampled).

What one step measures:

- every submission's HTTP status: 202 accepted, 429 queue full, other 4xx, 5xx, or no response;
- every accepted job's latency ``finished_at - created_at`` as the job resource reports it (the server's
  clock, so the polling interval does not inflate it), in seconds;
- the queue depth, ``nemf_queue_depth`` read from ``/metrics`` every ``QUEUE_SAMPLE_S`` seconds;
- once the clients stop, every accepted job read again: succeeded, failed, cancelled, or *lost* (unknown
  to the server, or still not final ``LoadConfig.job_wait_s`` seconds after it was accepted).

A client that gets 429 waits the response's ``Retry-After``, capped at ``LoadConfig.retry_cap_s``, so a
bounded step keeps the queue under pressure. With closed-loop clients at most ``concurrency`` jobs are
outstanding, so the queue can fill only once ``concurrency > workers + queue_limit``.

With ``LoadConfig.hostile`` (``--hostile slow=20,invalid=4``) each step runs twice, without and then with
hostile clients beside the closed-loop ones (``nemf_apps.bench.hostile``: slow connections, large invalid
bodies), both times with a health prober timing ``GET /health/live`` every 0.2 s; the rows are labelled
``hostile`` (``none`` or the mix) and the ``all`` row carries the prober's percentiles and the hostile
clients' counts. With ``refusals=N`` in the mix, each fresh server first gets every input of
``nemf_apps.bench.refusals`` ``N`` times, each refusal timed and its answer measured.
"""

from __future__ import annotations

import asyncio
import itertools
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field, replace
from datetime import datetime
from pathlib import Path

import httpx
import numpy as np

from nemf_apps.bench.hostile import HostileMix, HostileStats, start_hostile, stop_hostile
from service.jobs.status import FINAL

KIND_PATHS = {"sample": "/v1/sample", "inbetween": "/v1/inbetween"}
QUEUE_SAMPLE_S = 0.25  # how often the queue depth is read
POLL_FIRST_S, POLL_MAX_S, POLL_GROWTH = 0.02, 0.25, 1.5  # job polling: first delay, cap, growth per poll
READY_TIMEOUT_S = 180.0
STOP_TIMEOUT_S = 30.0


# --- configuration -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class LoadConfig:
    """One step of load. It ends after ``duration_s`` seconds or ``requests`` submissions in all (when
    both are set, whichever comes first); jobs in flight then run to the end and are counted."""

    concurrency: int = 1
    duration_s: float | None = 30.0
    requests: int | None = None
    mix: tuple[tuple[str, int], ...] = (("sample", 1), ("inbetween", 1))  # (kind, weight)
    iterations: int | None = 50  # TTO iterations of each in-betweening job (None: the model's default)
    retry_cap_s: float = 1.0  # longest wait after a 429, in seconds
    job_wait_s: float = 600.0  # how long a client follows one accepted job, in seconds
    hostile: HostileMix | None = None  # hostile clients beside the closed-loop ones
    probe_health: bool = False  # time GET /health/live every 0.2 s (on whenever hostile is set)

    def __post_init__(self):
        if self.concurrency < 1:
            raise ValueError(f"concurrency must be at least 1, got {self.concurrency}")
        if self.duration_s is None and self.requests is None:
            raise ValueError("a step needs a bound: duration_s or requests")


def parse_mix(text: str) -> tuple[tuple[str, int], ...]:
    """``"sample=3,inbetween=1"`` -> ``(("sample", 3), ("inbetween", 1))``; a kind alone has weight 1."""
    mix = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        kind, _, weight = part.partition("=")
        kind = kind.strip()
        if kind not in KIND_PATHS:
            raise ValueError(f"unknown job kind {kind!r} in mix {text!r}; use {', '.join(KIND_PATHS)}")
        if not (weight.strip() or "1").isdigit():
            raise ValueError(f"weight of {kind!r} must be a whole number, got {weight!r}")
        mix.append((kind, int(weight.strip() or "1")))
    if not mix or sum(w for _, w in mix) == 0:
        raise ValueError(f"mix {text!r} has no job kind with a positive weight")
    return tuple(mix)


def kind_sequence(mix: tuple[tuple[str, int], ...]) -> list[str]:
    """One period of the kinds a client submits, weights interleaved: ``(("sample", 2), ("inbetween", 1))``
    -> ``["sample", "inbetween", "sample"]``."""
    rounds = max(w for _, w in mix)
    return [kind for r in range(rounds) for kind, w in mix if r < w]


# --- request bodies ----------------------------------------------------------------------------------


def keyframes_from_motion(doc: dict, count: int, frames: int | None = None) -> dict:
    """A keyframe document (docs/guide/formats.md#keyframe-json) holding ``count`` full poses of the JSON
    motion ``doc`` (``quat_wxyz``), at evenly spaced frames of its first ``frames`` frames (default:
    all)."""
    total = len(doc["rotations"]) if frames is None else frames
    if not 1 <= total <= len(doc["rotations"]):
        raise ValueError(f"frames must be 1..{len(doc['rotations'])}, got {total}")
    if not 1 <= count <= total:
        raise ValueError(f"keyframe count must be 1..{total}, got {count}")
    return _keyframe_document(
        doc, total, sorted({int(f) for f in np.round(np.linspace(0, total - 1, count))})
    )


def _keyframe_document(doc: dict, length: int, frames: list[int]) -> dict:
    """A keyframe document of ``length`` frames holding the JSON motion ``doc``'s full poses at ``frames``."""
    return {
        "fps": doc["fps"], "length": length, "joints": doc["joints"], "units": doc["units"],
        "rotation_format": doc["rotation_format"],
        "keyframes": [{"frame": f, "root_position": doc["root_positions"][f], "rotations": doc["rotations"][f]}
                      for f in frames],
    }  # fmt: skip


@dataclass
class RequestBodies:
    """The body of each submission: sampling with a fresh seed each time, in-betweening of fixed keyframes."""

    keyframes: dict
    iterations: int | None  # None: left out, so the service uses the model's default
    seeds: Iterator[int] = field(default_factory=itertools.count)

    def make(self, kind: str) -> dict:
        if kind == "sample":
            return {"count": 1, "seed": next(self.seeds)}
        body = {"keyframes": self.keyframes}
        return body if self.iterations is None else {**body, "iterations": self.iterations}


def run_job_blocking(http: httpx.Client, kind: str, body: dict, timeout_s: float = 300.0) -> dict:
    """Submit one job (again after each 429) and wait for it to succeed; returns the final job body.
    RuntimeError when it fails, another status answers, or ``timeout_s`` seconds pass."""
    deadline = time.monotonic() + timeout_s
    while (r := http.post(KIND_PATHS[kind], json=body)).status_code == 429 and time.monotonic() < deadline:
        time.sleep(0.2)
    if r.status_code != 202:
        raise RuntimeError(f"{kind} submission answered {r.status_code}: {r.text[:300]}")
    job = r.json()
    while job["status"] not in FINAL:
        if time.monotonic() > deadline:
            raise RuntimeError(f"{kind} job {job['id']} not finished after {timeout_s:g} s")
        time.sleep(0.05)
        job = http.get(f"/v1/jobs/{job['id']}").raise_for_status().json()
    if job["status"] != "succeeded":
        raise RuntimeError(f"{kind} job {job['id']} {job['status']}: {job['error']}")
    return job


def prepare_bodies(
    base_url: str, workers: int, keyframes: int = 4, frames: int | None = None, iterations: int | None = 50
) -> RequestBodies:
    """Sample one motion on the server, take ``keyframes`` poses of it for the in-betweening body, and warm
    the workers up with ``workers`` clients each running one sampling and one 2-iteration in-betweening job."""
    with httpx.Client(base_url=base_url, timeout=60.0) as http:
        job = run_job_blocking(http, "sample", {"count": 1, "seed": 12345})
        motion = http.get(f"/v1/jobs/{job['id']}/result").raise_for_status().json()["motions"][0]
    bodies = RequestBodies(keyframes_from_motion(motion, keyframes, frames), iterations)

    def warm_up(_):
        with httpx.Client(base_url=base_url, timeout=60.0) as http:
            run_job_blocking(http, "sample", {"count": 1})
            run_job_blocking(http, "inbetween", {"keyframes": bodies.keyframes, "iterations": 2})

    with ThreadPoolExecutor(workers) as pool:  # concurrent, so that every worker claims a job
        list(pool.map(warm_up, range(workers)))
    return bodies


# --- one step of load --------------------------------------------------------------------------------


@dataclass
class Submission:
    """One ``POST`` and, when accepted, what became of its job."""

    kind: str
    status: int  # HTTP status of the POST; 0: no response (connection error or timeout)
    job_id: str | None = None
    final: str | None = None  # the job's last status seen; "unknown": the server no longer knows it
    latency_s: float | None = None  # created_at -> finished_at on the server's clock
    poll_5xx: int = 0  # 5xx answers while following the job
    poll_errors: int = 0  # polls with no response


@dataclass
class StepResult:
    """Everything one step recorded; ``rows`` summarizes it."""

    config: LoadConfig
    elapsed_s: float  # first submission to the last job followed
    submissions: list[Submission]
    queue_depths: list[float]  # nemf_queue_depth samples
    metrics_5xx: int = 0
    hostile: HostileStats | None = None  # the health prober's and hostile clients' records, if they ran

    def rows(self, **labels) -> list[dict]:
        """One summary row per job kind of the mix and one for all (``kind == "all"``), each with ``labels``."""
        kinds = [k for k, w in self.config.mix if w > 0]
        out = [
            summarize([s for s in self.submissions if s.kind == k], self.elapsed_s) | {"kind": k}
            for k in kinds
        ]
        total = summarize(self.submissions, self.elapsed_s) | {"kind": "all"}
        total["http_5xx"] += self.metrics_5xx
        total["max_queue"] = max(self.queue_depths, default=float("nan"))
        total["mean_queue"] = float(np.mean(self.queue_depths)) if self.queue_depths else float("nan")
        if self.hostile is not None:
            total |= self.hostile.summary()
            hostile = self.config.hostile
            labels = labels | {"hostile": "none" if hostile is None else hostile.label()}
        return [labels | {"clients": self.config.concurrency} | row for row in out + [total]]


def summarize(subs: list[Submission], elapsed_s: float) -> dict:
    """Rates (per second of ``elapsed_s``), latency percentiles in seconds and counts of ``subs``."""
    accepted = [s for s in subs if s.status == 202]
    latencies = [s.latency_s for s in accepted if s.final == "succeeded" and s.latency_s is not None]
    p50, p95, p99 = np.percentile(latencies, [50, 95, 99]) if latencies else (float("nan"),) * 3
    completed = sum(s.final == "succeeded" for s in accepted)
    return {
        "elapsed_s": elapsed_s,
        "req_per_s": len(subs) / elapsed_s,
        "jobs_per_min": 60.0 * completed / elapsed_s,
        "p50_s": float(p50), "p95_s": float(p95), "p99_s": float(p99),
        "submitted": len(subs),
        "rejected_429": sum(s.status == 429 for s in subs),
        "http_5xx": sum(s.status >= 500 for s in subs) + sum(s.poll_5xx for s in subs),
        "other_errors": sum(s.status not in (202, 429) and s.status < 500 for s in subs) + sum(s.poll_errors for s in subs),
        "accepted": len(accepted),
        "completed": completed,
        "failed": sum(s.final in ("failed", "cancelled") for s in accepted),
        "lost": sum(s.final not in FINAL for s in accepted),
    }  # fmt: skip


class _Budget:
    """Submissions left to a step: none after the deadline (monotonic seconds) or after ``requests``."""

    def __init__(self, duration_s: float | None, requests: int | None):
        self.deadline = None if duration_s is None else time.monotonic() + duration_s
        self.left = requests

    def take(self) -> bool:
        if self.deadline is not None and time.monotonic() >= self.deadline:
            return False
        if self.left is not None:
            if self.left <= 0:
                return False
            self.left -= 1
        return True


def _seconds(stamp: str) -> float:
    return datetime.fromisoformat(stamp).timestamp()


def _record_final(sub: Submission, job: dict) -> None:
    sub.final = job["status"]
    if job["status"] in FINAL and job.get("finished_at"):
        sub.latency_s = _seconds(job["finished_at"]) - _seconds(job["created_at"])


async def _follow(http: httpx.AsyncClient, sub: Submission, wait_s: float) -> None:
    """Poll the job (growing delays) until it is final, unknown, or ``wait_s`` seconds have passed."""
    delay, give_up = POLL_FIRST_S, time.monotonic() + wait_s
    while time.monotonic() < give_up:
        await asyncio.sleep(delay)
        delay = min(delay * POLL_GROWTH, POLL_MAX_S)
        try:
            r = await http.get(f"/v1/jobs/{sub.job_id}")
        except httpx.TransportError:
            sub.poll_errors += 1
            continue
        if r.status_code >= 500:
            sub.poll_5xx += 1
        elif r.status_code == 404:
            sub.final = "unknown"
            return
        elif r.status_code == 200:
            _record_final(sub, r.json())
            if sub.final in FINAL:
                return
        else:
            sub.poll_errors += 1


def _retry_after(r: httpx.Response, cap_s: float) -> float:
    try:
        return min(float(r.headers.get("Retry-After", cap_s)), cap_s)
    except ValueError:
        return cap_s


async def _client(
    http: httpx.AsyncClient,
    kinds: Iterator[str],
    bodies: RequestBodies,
    budget: _Budget,
    cfg: LoadConfig,
    out: list[Submission],
) -> None:
    """One closed-loop client: submit, follow the job to its end, repeat while the budget lasts."""
    for kind in kinds:
        if not budget.take():
            return
        try:
            r = await http.post(KIND_PATHS[kind], json=bodies.make(kind))
        except httpx.TransportError:
            out.append(Submission(kind, 0))
            await asyncio.sleep(0.1)
            continue
        sub = Submission(kind, r.status_code)
        out.append(sub)
        if r.status_code == 202:
            sub.job_id = r.json()["id"]
            await _follow(http, sub, cfg.job_wait_s)
        elif r.status_code == 429:
            await asyncio.sleep(_retry_after(r, cfg.retry_cap_s))
        else:
            await asyncio.sleep(0.1)  # an error: do not spin


def queue_depth(exposition: str) -> float | None:
    """``nemf_queue_depth`` from a Prometheus text exposition (None when absent)."""
    for line in exposition.splitlines():
        if line.startswith("nemf_queue_depth "):
            return float(line.split()[1])
    return None


async def _watch_queue(
    http: httpx.AsyncClient, stop: asyncio.Event, depths: list[float], result: dict
) -> None:
    while not stop.is_set():
        try:
            r = await http.get("/metrics")
            if r.status_code >= 500:
                result["metrics_5xx"] += 1
            elif r.status_code == 200 and (depth := queue_depth(r.text)) is not None:
                depths.append(depth)
        except httpx.TransportError:
            pass
        try:
            await asyncio.wait_for(stop.wait(), QUEUE_SAMPLE_S)
        except TimeoutError:
            pass


async def _recheck(http: httpx.AsyncClient, subs: list[Submission]) -> None:
    """Read every accepted job once more, so that the counts reflect the store after the step."""
    for sub in subs:
        if sub.job_id is None:
            continue
        r = await http.get(f"/v1/jobs/{sub.job_id}")
        if r.status_code == 404:
            sub.final = "unknown"
        elif r.status_code == 200:
            _record_final(sub, r.json())


async def _run_step(base_url: str, bodies: RequestBodies, cfg: LoadConfig) -> StepResult:
    n = cfg.concurrency + 2  # the clients, the queue watcher, spare
    limits = httpx.Limits(max_connections=n, max_keepalive_connections=n)
    async with httpx.AsyncClient(base_url=base_url, timeout=60.0, limits=limits) as http:
        subs: list[Submission] = []
        depths: list[float] = []
        watch = {"metrics_5xx": 0}
        stop = asyncio.Event()
        watcher = asyncio.create_task(_watch_queue(http, stop, depths, watch))
        others = HostileStats() if cfg.hostile is not None or cfg.probe_health else None
        stop_others = asyncio.Event()
        other_tasks = [] if others is None else start_hostile(base_url, cfg.hostile, stop_others, others)
        budget, period = _Budget(cfg.duration_s, cfg.requests), kind_sequence(cfg.mix)
        start = time.monotonic()
        clients = [
            _client(http, itertools.islice(itertools.cycle(period), i, None), bodies, budget, cfg, subs)
            for i in range(cfg.concurrency)
        ]  # client i starts i kinds into the period
        await asyncio.gather(*clients)
        elapsed = time.monotonic() - start
        await stop_hostile(other_tasks, stop_others)
        stop.set()
        await watcher
        await _recheck(http, subs)
    return StepResult(cfg, elapsed, subs, depths, watch["metrics_5xx"], others)


def variants(load: LoadConfig) -> list[LoadConfig]:
    """The steps to run at one concurrency: ``load`` alone, or, with a hostile mix of clients, first
    without it and then with it (the health prober in both); a mix of refusals alone runs no client."""
    if load.hostile is None or not load.hostile.clients:
        return [replace(load, hostile=None)]
    return [replace(load, hostile=None, probe_health=True), replace(load, probe_health=True)]


def run_step(base_url: str, bodies: RequestBodies, cfg: LoadConfig) -> StepResult:
    """Drive the server at ``base_url`` for one bounded step of ``cfg.concurrency`` clients."""
    return asyncio.run(_run_step(base_url, bodies, cfg))


# --- the server under test ---------------------------------------------------------------------------


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def server_env(
    workers: int,
    queue_limit: int,
    database: Path | str,
    port: int,
    checkpoint: Path | None = None,
    threads_per_worker: int | None = None,
) -> dict:
    """This process's environment without its ``NEMF_*`` settings, plus the benchmark's (None: the
    server's default: the bundled model, one thread per worker)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("NEMF_")}
    env |= {
        "NEMF_WORKERS": str(workers),
        "NEMF_QUEUE_LIMIT": str(queue_limit),
        "NEMF_DATABASE": str(database),
        "NEMF_HOST": "127.0.0.1",
        "NEMF_PORT": str(port),
    }
    if checkpoint is not None:
        env["NEMF_CHECKPOINT"] = str(checkpoint)
    if threads_per_worker is not None:
        env["NEMF_THREADS_PER_WORKER"] = str(threads_per_worker)
    return env


def _wait_ready(base_url: str, proc: subprocess.Popen, log_path: Path, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"nemf serve exited with {proc.returncode}:\n{log_path.read_text()[-2000:]}")
        try:
            if httpx.get(f"{base_url}/health/ready", timeout=5.0).status_code == 200:
                return
        except httpx.TransportError:
            pass
        time.sleep(0.2)
    raise RuntimeError(f"nemf serve not ready after {timeout_s:g} s:\n{log_path.read_text()[-2000:]}")


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@contextmanager
def served(
    workers: int,
    queue_limit: int,
    checkpoint: Path | None = None,
    threads_per_worker: int | None = None,
    ready_timeout_s: float = READY_TIMEOUT_S,
    database: str | Path | None = None,
) -> Iterator[str]:
    """Run ``nemf serve`` in a subprocess with ``workers`` workers, a queue limit and a job store
    (``database``, default a SQLite file in a temporary folder); yields its base URL once
    ``/health/ready`` answers 200, stops it on exit."""
    with tempfile.TemporaryDirectory(prefix="nemf-bench-service-") as tmp:
        port, log_path = free_port(), Path(tmp) / "server.log"
        store = Path(tmp) / "jobs.sqlite3" if database is None else database
        env = server_env(workers, queue_limit, store, port, checkpoint, threads_per_worker)
        with open(log_path, "w") as log:
            proc = subprocess.Popen(
                [sys.executable, "-m", "nemf_apps", "serve"], env=env, stdout=log, stderr=subprocess.STDOUT
            )
            try:
                base_url = f"http://127.0.0.1:{port}"
                _wait_ready(base_url, proc, log_path, ready_timeout_s)
                yield base_url
            finally:
                _stop(proc)


BACKENDS = ("sqlite", "postgres")
WORKER_START_TIMEOUT_S = 120.0


def parse_backends(text: str) -> list[str]:
    """``"sqlite,postgres"`` -> ``["sqlite", "postgres"]``; ValueError for another name or none."""
    names = list(dict.fromkeys(p.strip() for p in text.split(",") if p.strip()))
    bad = [n for n in names if n not in BACKENDS]
    if bad or not names:
        raise ValueError(f"--backend takes {' and/or '.join(BACKENDS)}, comma-separated; got {text!r}")
    return names


def _live_workers(url: str) -> int:
    import psycopg

    with psycopg.connect(url) as db:
        (table,) = db.execute("SELECT to_regclass('procrastinate_workers')").fetchone()
        return 0 if table is None else db.execute(f"SELECT COUNT(*) FROM {table}").fetchone()[0]


@contextmanager
def served_postgres(
    workers: int,
    queue_limit: int,
    pg,
    checkpoint: Path | None = None,
    threads_per_worker: int | None = None,
    ready_timeout_s: float = READY_TIMEOUT_S,
) -> Iterator[str]:
    """The PostgreSQL deployment of ``served``: a fresh database on the server ``pg``
    (``service.jobs.pg_local.LocalPostgres``), an API replica (``nemf serve --no-workers``, which applies
    the migrations) and ``workers`` ``nemf worker`` processes (one job at once each); yields the replica's
    base URL once it is ready and every worker has registered, stops them all on exit."""
    url = pg.create_database(f"bench_{os.getpid()}_{time.monotonic_ns()}")
    with tempfile.TemporaryDirectory(prefix="nemf-bench-service-") as tmp:
        port, log_path = free_port(), Path(tmp) / "server.log"
        env = server_env(workers, queue_limit, url, port, checkpoint, threads_per_worker)
        del env["NEMF_WORKERS"]
        procs: list[subprocess.Popen] = []
        with ExitStack() as files:
            try:
                log = files.enter_context(open(log_path, "w"))
                cmd = [sys.executable, "-m", "nemf_apps", "serve", "--no-workers"]
                procs.append(subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT))
                base_url = f"http://127.0.0.1:{port}"
                _wait_ready(base_url, procs[0], log_path, ready_timeout_s)
                worker_env = env | {"NEMF_WORKER_CONCURRENCY": "1"}
                for i in range(workers):
                    wlog = files.enter_context(open(Path(tmp) / f"worker{i}.log", "w"))
                    cmd = [sys.executable, "-m", "nemf_apps", "worker"]
                    procs.append(subprocess.Popen(cmd, env=worker_env, stdout=wlog, stderr=subprocess.STDOUT))
                deadline = time.monotonic() + WORKER_START_TIMEOUT_S
                while _live_workers(url) < workers:  # Procrastinate registers a worker once it runs
                    dead = [i for i, p in enumerate(procs[1:]) if p.poll() is not None]
                    if dead:
                        tail = (Path(tmp) / f"worker{dead[0]}.log").read_text()[-2000:]
                        raise RuntimeError(
                            f"nemf worker exited with {procs[1 + dead[0]].returncode}:\n{tail}"
                        )
                    if time.monotonic() > deadline:
                        raise RuntimeError(
                            f"{workers} nemf worker(s) not registered after {WORKER_START_TIMEOUT_S:g} s"
                        )
                    time.sleep(0.2)
                yield base_url
            finally:
                for proc in reversed(procs):  # the workers first (SIGINT: they drain), then the replica
                    _stop(proc)


@contextmanager
def _backend_servers(backends: list[str]):
    """A ``served``-like factory per backend: ``(workers, queue_limit, checkpoint, threads) -> context``;
    with ``postgres``, one throwaway PostgreSQL server for the whole run."""
    factories = {"sqlite": served}
    pg = None
    try:
        if "postgres" in backends:
            from service.jobs.pg_local import LocalPostgres, PostgresUnavailable

            try:
                pg = LocalPostgres(max_connections=300).start()
            except PostgresUnavailable as exc:
                raise RuntimeError(f"the postgres backend needs a local PostgreSQL: {exc}") from None
            factories["postgres"] = lambda w, q, c, t: served_postgres(w, q, pg, c, t)
        yield factories
    finally:
        if pg is not None:
            pg.remove()


# --- one in-betweening as a client sees it ---------------------------------------------------------


def lafan_keyframes(doc: dict, frames: int = 41, context: int = 10) -> dict:
    """A LAFAN1-style keyframe document from the JSON motion ``doc``: full poses of its first ``context``
    frames and of frame ``frames - 1``."""
    if not context < frames <= len(doc["rotations"]):
        raise ValueError(f"frames must be {context + 1}..{len(doc['rotations'])}, got {frames}")
    return _keyframe_document(doc, frames, [*range(context), frames - 1])


def client_latency(
    repeats: int = 5,
    frames: int = 41,
    iterations: int | None = None,
    checkpoint: Path | None = None,
    threads_per_worker: int | None = None,
) -> dict:
    """Seconds of whole in-betweenings as an HTTP client sees them, on a fresh one-worker ``nemf serve``:
    POST of a LAFAN1-style keyframe body (:func:`lafan_keyframes` of a sampled motion; ``iterations``
    None: the model's default count), polling every 50 ms until the job ends, and GET of its result;
    ``repeats`` jobs one after another after a warm-up job. Returns the median and each run's client
    seconds, and the median of the server's own job time (created to finished)."""
    with (
        served(1, 4, checkpoint, threads_per_worker) as base_url,
        httpx.Client(base_url=base_url, timeout=60.0) as http,
    ):
        job = run_job_blocking(http, "sample", {"count": 1, "seed": 12345})
        motion = http.get(f"/v1/jobs/{job['id']}/result").raise_for_status().json()["motions"][0]
        body: dict = {"keyframes": lafan_keyframes(motion, frames)}
        if iterations is not None:
            body["iterations"] = iterations
        run_job_blocking(http, "inbetween", body)  # warm-up: the worker's first job loads lazily
        client, server = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            job = run_job_blocking(http, "inbetween", body)
            http.get(f"/v1/jobs/{job['id']}/result").raise_for_status()
            client.append(time.perf_counter() - t0)
            server.append(_seconds(job["finished_at"]) - _seconds(job["created_at"]))
    return {
        "frames": frames,
        "iterations": iterations,
        "client_s": statistics.median(client),
        "runs_s": client,
        "server_s": statistics.median(server),
    }


# --- the whole benchmark -----------------------------------------------------------------------------


def benchmark_service(
    workers: list[int],
    concurrencies: list[int],
    load: LoadConfig,
    queue_limit: int,
    checkpoint: Path | None = None,
    keyframes: int = 4,
    frames: int | None = None,
    threads_per_worker: int | None = None,
    progress: Callable[[str], None] | None = None,
    backends: list[str] | tuple[str, ...] = ("sqlite",),
) -> list[dict]:
    """For each backend and worker count a fresh deployment (``sqlite``: ``nemf serve`` with its local pool;
    ``postgres``: an API replica and ``nemf worker`` processes on a throwaway PostgreSQL, ``served_postgres``),
    then one step per concurrency (``load`` with its ``concurrency`` replaced). Returns the summary rows of
    every step (``StepResult.rows``), labelled with ``backend``, ``workers``, ``queue_limit`` and the
    in-betweening job's ``iterations``, ``keyframes`` and ``frames``; with ``load.hostile.refusals``,
    first a row per refusal input and deployment (``nemf_apps.bench.refusals``: a ``refusal`` key,
    ``backend`` and ``workers``), timed on the fresh server before its steps."""
    rows = []
    with _backend_servers(list(backends)) as factories:
        for backend in backends:
            for w in workers:
                with factories[backend](w, queue_limit, checkpoint, threads_per_worker) as base_url:
                    labels = {"backend": backend, "workers": w}
                    rows += [labels | r for r in _refusal_rows(base_url, load.hostile, progress)]
                    bodies = prepare_bodies(base_url, w, keyframes, frames, load.iterations)
                    for c in concurrencies:
                        if progress is not None:
                            progress(f"{backend}: {w} worker(s), {c} client(s)...")
                        for cfg in variants(replace(load, concurrency=c)):
                            step = _step_rows(base_url, bodies, cfg, w, queue_limit, threads_per_worker)
                            rows += [{"backend": backend} | r for r in step]
    return rows


def _refusal_rows(
    base_url: str, hostile: HostileMix | None, progress: Callable[[str], None] | None
) -> list[dict]:
    """``nemf_apps.bench.refusals.time_refusals`` on a fresh server, ``hostile.refusals`` posts of each
    input (none without a mix or refusals)."""
    if hostile is None or not hostile.refusals:
        return []
    from nemf_apps.bench.refusals import time_refusals

    return time_refusals(base_url, hostile.refusals, progress)


def _step_rows(
    base_url: str,
    bodies: RequestBodies,
    cfg: LoadConfig,
    workers: int,
    queue_limit: int,
    threads_per_worker: int | None,
) -> list[dict]:
    """One step's rows, labelled as ``benchmark_service`` documents."""
    step = run_step(base_url, bodies, cfg)
    return step.rows(
        workers=workers,
        queue_limit=queue_limit,
        threads_per_worker=threads_per_worker,
        iterations=cfg.iterations,
        keyframes=len(bodies.keyframes["keyframes"]),
        frames=bodies.keyframes["length"],
    )
