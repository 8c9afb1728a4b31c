"""A real ``nemf serve`` subprocess on a free loopback port, for the tests that talk to the service as its
users do (the Python client, the viewer in a browser, the Blender add-on): one worker of one thread, an
SQLite database in ``workdir``, its output in ``workdir/server.log``, its own process group (killed whole
by ``close``). The chaos tests keep their own servers (``tests/service/chaos/conftest.py``), which they
kill and restart."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

READY_TIMEOUT_S = 120.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ServeProcess:
    """``nemf serve`` on ``checkpoint``; ``env`` adds or overrides environment variables (``NEMF_*`` settings)."""

    def __init__(self, checkpoint: Path, workdir: Path, env: dict[str, str] | None = None):
        self.port, self.log_path = free_port(), workdir / "server.log"
        self.url = f"http://127.0.0.1:{self.port}"
        self.env = {
            "NEMF_CHECKPOINT": str(checkpoint),
            "NEMF_DATABASE": str(workdir / "jobs.sqlite3"),
            "NEMF_WORKERS": "1",
            "NEMF_THREADS_PER_WORKER": "1",
            "NEMF_PORT": str(self.port),
            "NEMF_HOST": "127.0.0.1",
            "HOME": str(workdir),
            **(env or {}),
        }
        with open(self.log_path, "wb") as log:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "nemf_apps", "serve"],
                env={**os.environ, **self.env},
                cwd=workdir,
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )

    @property
    def api_key(self) -> str | None:
        return self.env.get("NEMF_API_KEY")

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def wait_ready(self, timeout: float = READY_TIMEOUT_S) -> None:
        """Until ``/health/ready`` answers 200 (no proxy, whatever the environment names); fails with the
        server's log if it exits or is not ready in ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while True:
            assert self.proc.poll() is None, f"the server exited:\n{self.log()[-3000:]}"
            try:
                if httpx.get(f"{self.url}/health/ready", timeout=5, trust_env=False).status_code == 200:
                    return
            except httpx.TransportError:
                pass
            assert time.monotonic() < deadline, f"server not ready in {timeout} s:\n{self.log()[-3000:]}"
            time.sleep(0.1)

    def close(self) -> None:
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait(timeout=30)
