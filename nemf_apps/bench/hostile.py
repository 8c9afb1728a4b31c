"""Hostile clients for ``nemf bench service --hostile slow=20,invalid=4``, run beside the closed-loop
clients of one step, and the health prober that measures what they cost the service.

- **slow**: each opens a connection and sends a request head a byte every ``byte_every_s`` seconds (the
  head is 128 bytes, so at a byte a second it outlasts a step if the server waits); when the server
  closes the connection it reconnects at once. Counted: connections opened, cut by the server (and
  after how many seconds), answered (the head completed and a response came).
- **invalid**: each posts, back to back, a body of about 1 MB that the service must refuse: a JSON motion
  naming one joint ``DUPLICATE_JOINTS`` times, or the same text cut short (invalid JSON). Counted: posts,
  4xx and 5xx answers, posts with no answer (a connection error, or none by the end of the step), and
  the seconds each answer took.
- **health prober**: ``GET /health/live`` on a fresh connection every ``HEALTH_EVERY_S`` seconds;
  latencies of the 200 answers in milliseconds, and the probes that got another status or none.
- **refusals** (not a client): each input of ``nemf_apps.bench.refusals`` (rig maps, results, End Sites
  that the service must refuse at the door) posted that many times to each fresh server before its
  steps, each refusal timed and its answer measured.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import time
from dataclasses import dataclass, field

import httpx
import numpy as np

HEALTH_EVERY_S = 0.2
HEALTH_TIMEOUT_S = 5.0
DUPLICATE_JOINTS = 30_000  # with two frames of rotations: about 1.1 MB of JSON
SLOW_HEAD = b"GET /health/live HTTP/1.1\r\nHost: nemf-bench\r\nX-Slow-Client: " + b"a" * 64 + b"\r\n\r\n"
KINDS = ("slow", "invalid", "refusals")


@dataclass(frozen=True)
class HostileMix:
    """How many hostile clients of each kind run beside the closed-loop clients."""

    slow: int = 0
    invalid: int = 0
    refusals: int = 0  # posts of each refusal input per server (nemf_apps.bench.refusals), not clients
    byte_every_s: float = 1.0  # a slow client's pace

    @property
    def clients(self) -> int:
        """Hostile clients that run beside the closed-loop ones (the refusals are posted apart)."""
        return self.slow + self.invalid

    def label(self) -> str:
        return f"slow={self.slow},invalid={self.invalid}"


def parse_hostile(text: str) -> HostileMix:
    """``"slow=20,invalid=4,refusals=3"`` -> ``HostileMix(slow=20, invalid=4, refusals=3)``; a kind left
    out has none."""
    counts = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        kind, _, count = (s.strip() for s in part.partition("="))
        if kind not in KINDS:
            raise ValueError(f"unknown hostile client kind {kind!r} in {text!r}; use {', '.join(KINDS)}")
        if not count.isdigit():
            raise ValueError(f"the count of {kind!r} hostile clients must be a whole number, got {count!r}")
        counts[kind] = int(count)
    if sum(counts.values()) == 0:
        raise ValueError(f"hostile mix {text!r} has no client; e.g. slow=20,invalid=4,refusals=3")
    return HostileMix(**counts)


@dataclass
class HostileStats:
    """What the hostile clients and the health prober recorded during one step."""

    slow_opened: int = 0
    slow_cut_s: list[float] = field(default_factory=list)  # seconds from connect to the server's close
    slow_answered: int = 0
    slow_connect_errors: int = 0
    invalid_started: int = 0  # posts sent (answered or not)
    invalid_statuses: list[int] = field(default_factory=list)  # of the answered posts; 0: connection error
    invalid_s: list[float] = field(default_factory=list)  # seconds to each answer
    health_ms: list[float] = field(default_factory=list)  # latencies of 200 answers
    health_failures: int = 0  # another status, or no answer

    def summary(self) -> dict:
        """Counts and percentiles for the step's ``all`` row (latencies of the prober in ms)."""
        statuses = np.asarray(self.invalid_statuses, dtype=int)
        return (
            _percentiles("health", self.health_ms, "ms")
            | {"health_probes": len(self.health_ms) + self.health_failures}
            | {"health_failures": self.health_failures, "slow_opened": self.slow_opened}
            | {"slow_cut": len(self.slow_cut_s), "slow_answered": self.slow_answered}
            | {"slow_cut_p50_s": _median(self.slow_cut_s), "invalid_posts": self.invalid_started}
            | {"invalid_4xx": int(((statuses >= 400) & (statuses < 500)).sum())}
            | {"invalid_5xx": int((statuses >= 500).sum())}
            | {"invalid_no_answer": self.invalid_started - int((statuses > 0).sum())}
            | {"invalid_p50_s": _median(self.invalid_s)}
        )


def _median(values: list[float]) -> float:
    return float(np.median(values)) if values else float("nan")


def _percentiles(name: str, values: list[float], unit: str) -> dict:
    """``{name}_p50_{unit}``, p95, p99 and max of ``values`` (NaN when there are none)."""
    qs = np.percentile(values, [50, 95, 99, 100]) if values else [float("nan")] * 4
    return {f"{name}_{q}_{unit}": float(v) for q, v in zip(("p50", "p95", "p99", "max"), qs)}


# --- request bodies ----------------------------------------------------------------------------------


def duplicate_joints_motion(joints: int = DUPLICATE_JOINTS) -> bytes:
    """A raw JSON motion of two frames whose ``joints`` name ``Hips`` ``joints`` times (about 1.1 MB)."""
    doc = {
        "fps": 30,
        "joints": ["Hips"] * joints,
        "units": "m",
        "rotation_format": "quat_wxyz",
        "root_positions": [[0.0, 0.9, 0.0]] * 2,
        "rotations": [[[1, 0, 0, 0]] * joints] * 2,
    }
    return json.dumps(doc).encode()


def invalid_bodies() -> list[bytes]:
    """The bodies the invalid clients alternate: duplicate joints, then the same text cut short."""
    motion = duplicate_joints_motion()
    return [motion, motion[: len(motion) - 3]]


# --- the clients -------------------------------------------------------------------------------------


async def _wait(stop: asyncio.Event, seconds: float) -> None:
    """Sleep ``seconds`` or until ``stop`` is set."""
    try:
        await asyncio.wait_for(stop.wait(), seconds)
    except TimeoutError:
        pass


async def _read_within(reader: asyncio.StreamReader, seconds: float) -> bytes | None:
    """What the server sent within ``seconds`` (``b""``: it closed the connection; None: nothing)."""
    try:
        return await asyncio.wait_for(reader.read(65536), seconds)
    except TimeoutError:
        return None
    except ConnectionError:
        return b""


async def _send_slowly(reader, writer, pace_s: float, stop: asyncio.Event) -> str:
    """The head a byte every ``pace_s`` seconds, then wait for the answer: ``"cut"`` (the server closed the
    connection), ``"answered"`` (it sent something) or ``"stopped"``."""
    for i in range(len(SLOW_HEAD)):
        if stop.is_set():
            return "stopped"
        writer.write(SLOW_HEAD[i : i + 1])
        if (data := await _read_within(reader, pace_s)) is not None:
            return "answered" if data else "cut"
    return await _answer(reader, pace_s, stop)


async def _answer(reader, pace_s: float, stop: asyncio.Event) -> str:
    """Wait for the answer to a complete head, until ``stop``."""
    while not stop.is_set():
        data = await _read_within(reader, pace_s)
        if data is not None:
            return "answered" if data else "cut"
    return "stopped"


async def _dribble(host: str, port: int, pace_s: float, stop: asyncio.Event, stats: HostileStats) -> None:
    """One slow connection, recorded in ``stats``."""
    reader, writer = await asyncio.open_connection(host, port)
    stats.slow_opened += 1
    start = time.monotonic()
    try:
        outcome = await _send_slowly(reader, writer, pace_s, stop)
    except ConnectionError:
        outcome = "cut"
    finally:
        writer.close()
    if outcome == "cut":
        stats.slow_cut_s.append(time.monotonic() - start)
    stats.slow_answered += outcome == "answered"


async def slow_client(base_url: str, pace_s: float, stop: asyncio.Event, stats: HostileStats) -> None:
    """Slow connections one after another until ``stop`` is set."""
    url = httpx.URL(base_url)
    while not stop.is_set():
        try:
            await _dribble(url.host, url.port, pace_s, stop, stats)
        except OSError:
            stats.slow_connect_errors += 1
            await _wait(stop, pace_s)


async def invalid_client(
    base_url: str, bodies: list[bytes], stop: asyncio.Event, stats: HostileStats
) -> None:
    """Posts the invalid ``bodies`` in turn, back to back, until ``stop`` is set."""
    headers = {"Content-Type": "application/json"}
    async with httpx.AsyncClient(base_url=base_url, timeout=60.0) as http:
        for i in itertools.count():
            if stop.is_set():
                return
            start = time.monotonic()
            stats.invalid_started += 1
            try:
                r = await http.post("/v1/reconstruct", content=bodies[i % len(bodies)], headers=headers)
                stats.invalid_statuses.append(r.status_code)
            except httpx.TransportError:
                stats.invalid_statuses.append(0)
                await _wait(stop, 0.1)
                continue
            stats.invalid_s.append(time.monotonic() - start)


async def health_prober(base_url: str, stop: asyncio.Event, stats: HostileStats) -> None:
    """``GET /health/live`` on a fresh connection every ``HEALTH_EVERY_S`` seconds until ``stop``."""
    limits = httpx.Limits(max_keepalive_connections=0)
    async with httpx.AsyncClient(base_url=base_url, timeout=HEALTH_TIMEOUT_S, limits=limits) as http:
        while not stop.is_set():
            start = time.monotonic()
            try:
                ok = (await http.get("/health/live")).status_code == 200
            except httpx.TransportError:
                ok = False
            took = time.monotonic() - start
            if ok:
                stats.health_ms.append(1000.0 * took)
            else:
                stats.health_failures += 1
            await _wait(stop, max(0.0, HEALTH_EVERY_S - took))


def start_hostile(
    base_url: str, mix: HostileMix | None, stop: asyncio.Event, stats: HostileStats
) -> list[asyncio.Task]:
    """The health prober and the hostile clients of ``mix`` (none when None), as running tasks."""
    clients = [health_prober(base_url, stop, stats)]
    if mix is not None:
        bodies = invalid_bodies() if mix.invalid else []
        clients += [slow_client(base_url, mix.byte_every_s, stop, stats) for _ in range(mix.slow)]
        clients += [invalid_client(base_url, bodies, stop, stats) for _ in range(mix.invalid)]
    return [asyncio.create_task(c) for c in clients]


async def stop_hostile(tasks: list[asyncio.Task], stop: asyncio.Event, grace_s: float = 5.0) -> None:
    """Set ``stop``, give the tasks ``grace_s`` seconds to end, then cancel the rest."""
    stop.set()
    if not tasks:
        return
    _, pending = await asyncio.wait(tasks, timeout=grace_s)
    for task in pending:
        task.cancel()
    await asyncio.gather(*pending, return_exceptions=True)
