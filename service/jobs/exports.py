"""Downloads built from a job's result: one motion as binary glTF (``glb``) or as BVH text (``bvh``).

Each is built once per job, motion and format, kept in the job store beside the result
(``BaseJobStore.export`` / ``put_export``, under ``export_name``; purged with the job) and sent from there
on every later download. Builds run in helper processes (``python -m service.jobs.exports``), never in the
server's: decoding a 50 MB result and encoding its glTF holds a core, and Python's interpreter lock, for
seconds to a minute, and in the server that would stall every other request, ``/health/live`` included.

``Exporter`` keeps up to ``BUILD_PROCESSES`` helpers, each building one export at a time; a download
whose export is not built waits for a free one without holding a thread of the request pool, and
downloads of an export already building wait for that build. A build over ``BUILD_TIMEOUT_S`` is
killed (with its helper) and answered as failed.

A helper reads requests ``{"database", "job_id", "format", "index"}`` (one JSON line each) on stdin and
answers each with one JSON line on stdout: ``{"name": "glb/0", "built": true}`` (built and stored; false:
found stored),
``{"gone": true}`` (no succeeded job with a result), ``{"field": "index", "detail": ...}`` (an index out of
range) or ``{"error": ...}``. It exits at the end of its input, or within ``PARENT_CHECK_S`` of its
server's end.
"""

from __future__ import annotations

import json
import logging
import os
import select
import subprocess
import sys
import threading
import time
import traceback
from concurrent.futures import Future
from pathlib import Path
from typing import IO

from nemf_core.io import bvh, gltf, json_motion
from service.jobs.status import JobStatus
from service.jobs.store import BaseJobStore, StoredResult, StoreUnavailableError
from service.jobs.stores import open_store

FORMATS = ("glb", "bvh")
BUILD_PROCESSES = 2
"""Helper processes building downloads at once (each one export at a time, about a core while it runs)."""
BUILD_TIMEOUT_S = 300.0
"""The longest one build may take before it is killed."""
PARENT_CHECK_S = 1.0
READ_PIECE_BYTES = 1 << 20

log = logging.getLogger(__name__)


class ExportGone(Exception):
    """The job has no result to build from (unknown, not succeeded, or purged meanwhile)."""


class ExportRefused(ValueError):
    """The download asks for what the result does not hold; ``field`` names the query parameter."""

    def __init__(self, field: str, detail: str):
        super().__init__(f"{field}: {detail}")
        self.field, self.detail = field, detail


class ExportFailed(Exception):
    """The build did not finish: its helper failed, died or took over ``BUILD_TIMEOUT_S``."""


def export_name(fmt: str, index: int) -> str:
    """The store's name of a download: ``"glb/0"`` is motion 0 as binary glTF."""
    return f"{fmt}/{index}"


def pick(index: int | None, count: int) -> int:
    """Which of ``count`` motions a download takes: ``index``, or 0 where the result holds one motion;
    ExportRefused (field ``index``) for none given among several, or one out of range."""
    if index is None and count > 1:
        raise ExportRefused("index", f"this job has {count} motions; pick one with index=0..{count - 1}")
    i = index or 0
    if i >= count:
        raise ExportRefused("index", f"this job has {count} motion(s)")
    return i


def motion_documents(result: dict) -> list[dict]:
    """The JSON motion documents of a result: ``{"motions": [doc, ...]}`` or ``{"motion": doc}``."""
    if isinstance(result.get("motions"), list):
        return result["motions"]
    return [result["motion"]] if "motion" in result else []


def encode(doc: dict, fmt: str) -> bytes:
    """One JSON motion document as a download: binary glTF (metres, Y up) or BVH text (centimetres)."""
    motion = json_motion.from_dict(doc)
    if fmt == "glb":
        return gltf.to_glb(motion)
    return bvh.dumps(motion.to_units("cm")).encode()


def read_all(stored: StoredResult) -> bytes:
    """The whole stored text of a result (closes ``stored``)."""
    with stored:
        pieces = []
        while piece := stored.read(READ_PIECE_BYTES):
            pieces.append(piece)
    return b"".join(pieces)


def build(store: BaseJobStore, job_id: str, fmt: str, index: int | None) -> tuple[str, bool]:
    """Build download ``fmt`` of motion ``index`` of the job's result and keep it in ``store``, unless it is
    kept already; returns its name (``export_name``) and whether it was built now. ExportGone without a
    result, ExportRefused for an index the result does not hold. Runs in a helper process: it decodes the
    whole result."""
    job = store.summary(job_id)
    if job is None or job.status != JobStatus.SUCCEEDED:
        raise ExportGone(job_id)
    if job.motions is not None:
        name = export_name(fmt, pick(index, job.motions))
        if store.export(job_id, name) is not None:
            return name, False
    stored = store.open_result(job_id)
    if stored is None:
        raise ExportGone(job_id)
    docs = motion_documents(json.loads(read_all(stored)))
    i = pick(index, len(docs))
    store.put_export(job_id, export_name(fmt, i), encode(docs[i], fmt))
    return export_name(fmt, i), True


# --- the helper process ------------------------------------------------------------------------------


def answer(request: dict) -> dict:
    """A helper's answer to one request (see the module's docstring); never raises."""
    try:
        store = open_store(request["database"], migrate=False)
        try:
            name, built = build(store, request["job_id"], request["format"], request["index"])
            return {"name": name, "built": built}
        finally:
            close = getattr(store, "close", None)
            if close is not None:
                close()
    except ExportGone:
        return {"gone": True}
    except ExportRefused as exc:
        return {"field": exc.field, "detail": exc.detail}
    except StoreUnavailableError as exc:
        return {"error": str(exc)}
    except Exception as exc:
        traceback.print_exc(file=sys.stderr)
        return {"error": f"{type(exc).__name__}: {exc}"}


def _exit_with_parent(parent: int) -> None:
    """End this process within ``PARENT_CHECK_S`` of its parent's end (a build left running otherwise
    holds a core for nobody)."""

    def watch():
        while os.getppid() == parent:
            time.sleep(PARENT_CHECK_S)
        os._exit(1)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def serve(requests: IO[str], answers: IO[str]) -> None:
    """Answer requests, one JSON line each, until the end of ``requests``."""
    for line in requests:
        if line.strip():
            answers.write(json.dumps(answer(json.loads(line))) + "\n")
            answers.flush()


# --- the server's side -------------------------------------------------------------------------------


class _Helper:
    """One helper process, kept between builds; ``ask`` sends one request and waits for its answer."""

    def __init__(self, command: list[str]):
        self.proc = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def ask(self, request: dict, timeout_s: float) -> dict:
        """The answer to ``request``; TimeoutError after ``timeout_s``, EOFError or OSError if the helper
        died."""
        self.proc.stdin.write((json.dumps(request) + "\n").encode())
        self.proc.stdin.flush()
        return json.loads(_read_line(self.proc.stdout.fileno(), time.monotonic() + timeout_s))

    def kill(self) -> None:
        self.proc.kill()
        self.proc.wait()
        for pipe in (self.proc.stdin, self.proc.stdout):
            pipe.close()


def _read_line(fd: int, deadline: float) -> bytes:
    """Bytes read from ``fd`` up to a newline, by ``deadline`` (``time.monotonic()``)."""
    data = b""
    while not data.endswith(b"\n"):
        left = deadline - time.monotonic()
        if left <= 0:
            raise TimeoutError
        if select.select([fd], [], [], left)[0]:
            piece = os.read(fd, 65536)
            if not piece:
                raise EOFError("the export helper exited")
            data += piece
    return data


class Exporter:
    """Builds downloads in up to ``processes`` helper processes (started on first use, kept afterwards),
    one build per export at a time. ``asked``: requests handed to a helper; ``built``: exports a helper
    encoded (the others it found stored); both for tests and metrics."""

    def __init__(
        self,
        processes: int = BUILD_PROCESSES,
        timeout_s: float = BUILD_TIMEOUT_S,
        command: list[str] | None = None,
    ):
        self.timeout_s = timeout_s
        self.command = command or [sys.executable, "-m", "service.jobs.exports"]
        self.asked = self.built = 0
        self._slots = threading.BoundedSemaphore(processes)
        self._lock = threading.Lock()
        self._idle: list[_Helper] = []
        self._building: dict[tuple, Future] = {}

    def build(self, database: str | Path, job_id: str, fmt: str, index: int | None) -> Future:
        """A future of the name of download ``fmt`` of motion ``index`` of job ``job_id`` of ``database``
        once built and stored (``build``'s); it raises ExportGone, ExportRefused or ExportFailed. A
        request for an export already building gets that build's future; cancelling it cancels nothing."""
        key = (str(database), job_id, fmt, index)
        with self._lock:
            future = self._building.get(key)
            if future is None:
                future = self._building[key] = Future()
                future.set_running_or_notify_cancel()  # a waiter that leaves cancels its own wait only
                threading.Thread(
                    target=self._run, args=(key, future), name="nemf-export", daemon=True
                ).start()
        return future

    def close(self) -> None:
        """Stop the idle helpers (those building stop after their build)."""
        with self._lock:
            idle, self._idle = self._idle, []
        for helper in idle:
            helper.kill()

    def _run(self, key: tuple, future: Future) -> None:
        try:
            with self._slots:
                name = self._ask(*key)
        except BaseException as exc:
            future.set_exception(exc)
        else:
            future.set_result(name)
        finally:
            with self._lock:
                self._building.pop(key, None)

    def _helper(self) -> _Helper:
        """An idle helper still running, or a new one."""
        with self._lock:
            self.asked += 1
            while self._idle:
                helper = self._idle.pop()
                if helper.alive():
                    return helper
        try:
            return _Helper(self.command)
        except OSError as exc:
            raise ExportFailed(f"the export helper could not start: {exc}") from exc

    def _ask(self, database: str, job_id: str, fmt: str, index: int | None) -> str:
        """Build on a helper; the export's name, or the exception its answer means."""
        helper = self._helper()
        request = {"database": database, "job_id": job_id, "format": fmt, "index": index}
        try:
            reply = helper.ask(request, self.timeout_s)
        except TimeoutError:
            helper.kill()
            raise ExportFailed(f"building the {fmt} took over {self.timeout_s:g} s") from None
        except (EOFError, OSError, ValueError) as exc:
            helper.kill()
            raise ExportFailed(f"the export helper failed: {exc}") from None
        with self._lock:
            self._idle.append(helper)
            self.built += bool(reply.get("built"))
        return _name_of(reply, fmt)


def _name_of(reply: dict, fmt: str) -> str:
    """The export name a helper's answer gives, or the exception it means."""
    if "name" in reply:
        return reply["name"]
    if reply.get("gone"):
        raise ExportGone()
    if "field" in reply:
        raise ExportRefused(reply["field"], reply["detail"])
    log.warning("building a %s failed: %s", fmt, reply.get("error"))
    raise ExportFailed(f"building the {fmt} failed: {reply.get('error')}")


EXPORTS = Exporter()
"""The server's exporter (one per process: its helpers serve every app and store of the process)."""


def main() -> None:
    """The helper process: answers on the stdout it was given, anything else printed goes to stderr."""
    _exit_with_parent(os.getppid())
    answers = os.fdopen(os.dup(sys.stdout.fileno()), "w")
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())
    sys.stdout = sys.stderr
    serve(sys.stdin, answers)


if __name__ == "__main__":
    main()
