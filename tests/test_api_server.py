"""The HTTP service as deployed: ``gaitplan serve`` (uvicorn) in a subprocess on 127.0.0.1.

Concurrency (503 beyond workers + queue), durability across a SIGKILL, a clean
SIGTERM, and the start-up checks of ``gaitplan serve``.
"""

from __future__ import annotations

import concurrent.futures
import sqlite3
import subprocess
import sys
from pathlib import Path

import httpx
from api_support import MEDIUM, ROOT, WALK, Server, poll_job, running


def test_more_requests_than_workers_plus_queue_get_503(tmp_path: Path) -> None:
    """1 worker + 1 waiting place, 5 requests at once: 2 plans, 3 × 503 with Retry-After, nothing else."""
    with running(tmp_path / "jobs.sqlite3", workers=1, queue_size=1) as server:
        def post(_: int) -> httpx.Response:
            return httpx.post(server.url + "/v1/plans", json=WALK, timeout=120)

        with concurrent.futures.ThreadPoolExecutor(5) as pool:
            responses = list(pool.map(post, range(5)))
        codes = sorted(r.status_code for r in responses)
        assert codes == [200, 200, 503, 503, 503], [r.text[:300] for r in responses]
        for r in responses:
            if r.status_code == 200:
                plan = r.json()
                assert plan["status"] == "optimal" and plan["verification"]["passed"], plan["message"]
            else:
                assert r.headers["content-type"].startswith("application/problem+json")
                assert r.json()["type"] == "/problems/queue-full"
                assert int(r.headers["retry-after"]) >= 1
        # the queue drains: the next request is served
        assert httpx.post(server.url + "/v1/plans", json=WALK, timeout=120).status_code == 200
        # a second server on the same database is refused (exit code 2, one line, no traceback)
        r = subprocess.run([sys.executable, "-m", "planner.cli", "serve", "--port", "0", "--db", str(server.db)],
                           cwd=ROOT, capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and "in use by another gaitplan server" in r.stderr, r.stderr
        assert "Traceback" not in r.stderr
        log = server.log()
    assert '"msg": "solve finished"' in log and '"milp_s"' in log and '"request_id"' in log


def test_killed_server_loses_no_job_and_runs_each_once(tmp_path: Path) -> None:
    """SIGKILL with one job running and others queued; the restarted server finishes all, each once."""
    db = tmp_path / "jobs.sqlite3"
    first = Server(db, workers=1).start()
    try:
        with httpx.Client(base_url=first.url, timeout=30) as c:
            done_before = c.post("/v1/jobs", json=WALK).json()["id"]
            finished = poll_job(c, done_before)
            assert finished["state"] == "done"
            ids = [c.post("/v1/jobs", json=body).json()["id"] for body in (MEDIUM, WALK, WALK, WALK)]
            poll_job(c, ids[0], until=("running",), timeout_s=30)
        first.kill()
    finally:
        first.stop()
    with sqlite3.connect(db) as con:  # what the dead server left behind
        left = dict(con.execute("SELECT id, state FROM jobs").fetchall())
        attempts_left = dict(con.execute("SELECT id, attempts FROM jobs").fetchall())
    assert left[done_before] == "done"
    assert [left[i] for i in ids].count("running") == 1, left  # killed mid-solve
    assert "queued" in [left[i] for i in ids], left

    with running(db, workers=1) as second, httpx.Client(base_url=second.url, timeout=30) as c:
        jobs = {i: poll_job(c, i, timeout_s=120) for i in ids}
        again = c.get(f"/v1/jobs/{done_before}").json()
        code = second.stop()  # SIGTERM, as docker stop: a clean exit
    assert code in (0, -15), second.log()
    assert all(j["state"] == "done" for j in jobs.values()), {i: j["state"] for i, j in jobs.items()}
    for i in ids:  # the interrupted job ran once more, the others once in all
        expected = attempts_left[i] + 1 if left[i] in ("running", "queued") else attempts_left[i]
        assert jobs[i]["attempts"] == expected, (left[i], attempts_left[i], jobs[i]["attempts"])
        assert jobs[i]["plan"]["status"] == "optimal" and jobs[i]["plan"]["verification"]["passed"]
    # the result finished before the kill is served as it was, not computed again
    assert again["state"] == "done" and again["attempts"] == 1
    assert again["finished_at"] == finished["finished_at"] and again["plan"] == finished["plan"]
    with sqlite3.connect(db) as con:
        assert con.execute("SELECT COUNT(*) FROM jobs").fetchone()[0] == 5  # no duplicates


def test_serve_refuses_bad_settings() -> None:
    r = subprocess.run([sys.executable, "-m", "planner.cli", "serve", "--workers", "0"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "GAITPLAN_WORKERS: must be at least 1" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
