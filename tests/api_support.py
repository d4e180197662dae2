"""Helpers for the HTTP service tests: request bodies, a real server in a subprocess."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx

ROOT = Path(__file__).resolve().parents[1]

# about 1.5-3 s per plan on a 2-core machine: HyQ walks 0.2 m on the flat terrain
WALK = {"terrain": "flat", "robot": "hyq", "gait": "walk", "goal": {"xy": [0.2, 0.0]},
        "options": {"footsteps": 4, "time_limit_s": 20}}
# about 3-5 s: long enough to be caught running, short enough to run again
MEDIUM = {"terrain": "flat", "robot": "hyq", "gait": "walk", "goal": {"xy": [0.45, 0.0]},
          "options": {"footsteps": 8, "time_limit_s": 20}}
# a long one (many seconds), to have a job still running when it is cancelled or the server is killed
LONG = {"terrain": "flat", "robot": "hyq", "gait": "free", "goal": {"xy": [0.6, 0.0]},
        "options": {"footsteps": 12, "time_limit_s": 60}}

FLOOR = {"schema_version": "1", "name": "floor",
         "surfaces": [{"id": "floor", "friction": 0.7,
                       "vertices": [[-1, -0.6, 0], [1.5, -0.6, 0], [1.5, 0.6, 0], [-1, 0.6, 0]]}]}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Server:
    """``gaitplan serve`` in a subprocess on 127.0.0.1 (its stderr, the JSON log, goes to a file)."""

    def __init__(self, db: Path, workers: int = 1, log: Path | None = None, argv: list[str] | None = None,
                 **env: Any) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.db = db
        self.log_path = log or db.with_suffix(".log")
        self.env = {**os.environ, "GAITPLAN_LOG_LEVEL": "INFO",
                    **{f"GAITPLAN_{k.upper()}": str(v) for k, v in env.items()}}
        self.argv = argv or [sys.executable, "-m", "planner.cli", "serve"]
        self.argv = [*self.argv, "--host", "127.0.0.1", "--port", str(self.port), "--workers", str(workers),
                     "--db", str(db)]
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self, ready: bool = True, timeout_s: float = 60.0) -> Server:
        log = open(self.log_path, "ab")  # noqa: SIM115 (closed in stop)
        self._log = log
        self.proc = subprocess.Popen(self.argv, cwd=ROOT, env=self.env, stdout=log, stderr=log,
                                     start_new_session=True)
        self.wait("/readyz" if ready else "/healthz", timeout_s)
        return self

    def wait(self, path: str, timeout_s: float) -> None:
        assert self.proc is not None
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise AssertionError(f"server exited with {self.proc.returncode}:\n{self.log()}")
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(self.url + path, timeout=2).status_code == 200:
                    return
            time.sleep(0.2)
        raise AssertionError(f"{path} not 200 after {timeout_s} s:\n{self.log()}")

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")[-4000:] if self.log_path.exists() else ""

    def kill(self) -> None:
        """SIGKILL the server process alone, like a crash (its workers die with it: PR_SET_PDEATHSIG)."""
        if self.proc is not None and self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)

    def kill_group(self) -> None:
        """Whatever is left of the server's process group (a safety net for the tests)."""
        if self.proc is not None:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.proc.pid, signal.SIGKILL)

    def stop(self) -> int | None:
        """SIGTERM, as ``docker stop`` does; returns the exit code."""
        code = None
        if self.proc is not None:
            if self.proc.poll() is None:
                self.proc.send_signal(signal.SIGTERM)
                try:
                    self.proc.wait(20)
                except subprocess.TimeoutExpired:
                    self.kill()
            code = self.proc.returncode
        self.kill_group()
        with contextlib.suppress(Exception):
            self._log.close()
        return code

    def __enter__(self) -> Server:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


@contextlib.contextmanager
def running(db: Path, **kwargs: Any) -> Iterator[Server]:
    server = Server(db, **kwargs).start()
    try:
        yield server
    finally:
        server.stop()


def poll_job(client: httpx.Client | Any, job_id: str, until: tuple[str, ...] = ("done", "failed", "cancelled"),
             timeout_s: float = 90.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while True:
        job: dict[str, Any] = client.get(f"/v1/jobs/{job_id}").json()
        if job["state"] in until:
            return job
        if time.monotonic() > deadline:
            raise AssertionError(f"job {job_id} still {job['state']} after {timeout_s} s")
        time.sleep(0.2)
