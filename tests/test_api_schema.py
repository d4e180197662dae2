"""Schemathesis over the service's OpenAPI schema: no 5xx, every response as documented.

Runs the schemathesis CLI (the published entry point, stable across its
versions) against ``gaitplan serve`` on 127.0.0.1, with small solver limits so
that generated requests that do reach a worker stay cheap. Bounded by
``--max-examples`` per operation and ``--max-time``.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from api_support import running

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
            [_schemathesis(), "run", f"{server.url}/openapi.json", "--checks", CHECKS, "--max-examples", "10",
             "--max-time", "25", "--phases", "examples,coverage,fuzzing", "--workers", "1", "--seed", "5",
             "--request-timeout", "60", "--suppress-health-check", "all", "--no-color",
             "--generation-database", "none", "--report-dir", str(tmp_path / "report")],
            cwd=tmp_path, capture_output=True, text=True, timeout=240)
        log = server.log()
    out = r.stdout[-6000:] + r.stderr[-2000:]
    print(out)
    assert r.returncode == 0, out
    assert "passed" in out.lower() or "no issues found" in out.lower(), out
    assert '"status": 500' not in log, log
    assert "Traceback" not in log, log
