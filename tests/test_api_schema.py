"""Schemathesis over the service's OpenAPI schema: no 5xx, every response as documented.

Runs the schemathesis CLI (the published entry point, stable across its
versions) against ``gaitplan serve`` on 127.0.0.1, with small solver limits so
that generated requests that do reach a worker stay cheap. Bounded by
``--max-examples`` per operation and ``--max-time``.

``tests/schemathesis.toml`` declares the 5xx that are answers and not errors:
``/readyz``'s documented 503 while no worker is ready, and the documented 503
"queue full" (with Retry-After) of ``POST /v1/jobs`` and ``POST /v1/plans`` when
their bounded queues are full, which the small queues here make happen whenever
the generated jobs arrive faster than one worker finishes them (timing-dependent:
a slower machine fills them sooner). It happens in
this run because a generated job may ask for far more work than its time
limit plus grace (64 footsteps at dt 0.005 s solve for about two minutes);
the server stops it at its deadline and replaces the worker, as it must, and
/readyz reads 503 until the new worker has imported the solvers. A worker
that *crashes* is never accepted: the test reads the whole server log for it.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from api_support import running

CONFIG = Path(__file__).resolve().parent / "schemathesis.toml"
CHECKS = ("not_a_server_error,status_code_conformance,content_type_conformance,response_headers_conformance,"
          "response_schema_conformance")


def _schemathesis() -> str:
    exe = shutil.which("schemathesis", path=str(Path(sys.executable).parent)) or shutil.which("schemathesis")
    if exe is None:
        pytest.fail("schemathesis is not installed: pip install -e '.[dev]'")
    return exe


def test_schemathesis_finds_no_server_error_and_no_schema_violation(tmp_path: Path) -> None:
    with running(tmp_path / "jobs.sqlite3", workers=1, queue_size=2, job_queue_size=4, max_time_limit_s=1,
                 solve_grace_s=20, default_time_limit_s=1) as server:
        r = subprocess.run(
            [_schemathesis(), "--config-file", str(CONFIG), "run", f"{server.url}/openapi.json", "--checks", CHECKS,
             "--max-examples", "10",
             "--max-time", "25", "--phases", "examples,coverage,fuzzing", "--workers", "1", "--seed", "5",
             "--request-timeout", "60", "--suppress-health-check", "all", "--no-color",
             "--generation-database", "none", "--report-dir", str(tmp_path / "report")],
            cwd=tmp_path, capture_output=True, text=True, timeout=240)
        log = server.log_path.read_text(errors="replace")  # the whole log, not its tail
    out = r.stdout[-6000:] + r.stderr[-2000:]
    print(out)
    assert r.returncode == 0, out
    assert "passed" in out.lower() or "no issues found" in out.lower(), out
    assert f"Configuration:    {CONFIG}" in out, out  # the 503 exceptions above are in force, nothing more
    assert '"status": 500' not in log, log[-4000:]
    assert "Traceback" not in log, log[-4000:]
    assert '"msg": "worker died"' not in log, log[-4000:]  # a replaced worker, yes; a crashed one, never
