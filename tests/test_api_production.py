"""The service as an operator runs it: API keys, /metrics, bounded job storage, and the Python client.

One ``gaitplan serve`` (2 solver workers, API keys on, ``GAITPLAN_MAX_JOBS`` 6,
no waiting room for synchronous requests) serves the module's HTTP tests, in
file order; the job store's retention and file size are also tested on the
store alone.
"""

from __future__ import annotations

import concurrent.futures
import hashlib
import json
import os
import re
import sqlite3
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import httpx
import pytest
from api_support import LONG, MEDIUM, ROOT, WALK, Server
from prometheus_client.parser import text_string_to_metric_families

from api.client import (
    Client,
    Conflict,
    InvalidInput,
    NotFound,
    ServiceUnavailable,
    Unauthorized,
    WaitTimeout,
)
from api.store import JobStore

KEY_A = "a1" * 16  # 32 characters
KEY_B = "b2" * 16
KEY_C = "c3" * 16
WRONG = "ff" * 16
MAX_JOBS = 6


def key_id(key: str) -> str:
    return hashlib.sha256(key.encode()).hexdigest()[:12]


def bearer(key: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {key}"}


def write_keys(path: Path, *keys: str) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text("# one key a line; this file is read again when it changes\n"
                   + "".join(f"# key {i}\n{k}\n\n" for i, k in enumerate(keys)))
    os.replace(tmp, path)  # a new file, as an operator's editor or a secret mount would make


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    folder = tmp_path_factory.mktemp("prod")
    keys = folder / "api_keys"
    write_keys(keys, KEY_A, KEY_B)
    s = Server(folder / "jobs.sqlite3", workers=2, api_keys_file=keys, max_jobs=MAX_JOBS, queue_size=0,
               retry_after_s=1).start()
    s.keys_file = keys  # type: ignore[attr-defined]
    try:
        yield s
    finally:
        s.stop()


def full_log(server: Server) -> str:
    return server.log_path.read_text(errors="replace")


def log_records(server: Server) -> list[dict[str, Any]]:
    out = []
    for line in full_log(server).splitlines():
        if line.startswith("{"):
            out.append(json.loads(line))
    return out


def wait_ready(server: Server, timeout_s: float = 90.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while True:
        r = httpx.get(server.url + "/readyz", timeout=10)
        if r.status_code == 200:
            ready: dict[str, Any] = r.json()
            return ready
        assert time.monotonic() < deadline, r.text
        time.sleep(0.2)


def wait_idle(server: Server, timeout_s: float = 90.0) -> None:
    """Until every worker is up and idle (a replaced one has imported the solvers again)."""
    deadline = time.monotonic() + timeout_s
    while True:
        r = httpx.get(server.url + "/readyz", timeout=10)
        if r.status_code == 200 and all(w["state"] == "idle" for w in r.json()["workers"]):
            return
        assert time.monotonic() < deadline, r.text
        time.sleep(0.2)


def scrape(server: Server) -> dict[tuple[str, tuple[tuple[str, str], ...]], float]:
    r = httpx.get(server.url + "/metrics", headers=bearer(KEY_A), timeout=10)
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("text/plain; version=0.0.4")
    samples = {}
    for family in text_string_to_metric_families(r.text):
        assert family.name.startswith("gaitplan_"), family.name
        for s in family.samples:
            samples[(s.name, tuple(sorted(s.labels.items())))] = s.value
    return samples


def sample(samples: dict[tuple[str, tuple[tuple[str, str], ...]], float], name: str, **labels: str) -> float:
    return samples.get((name, tuple(sorted(labels.items()))), 0.0)


# --------------------------------------------------------------------------- API keys


def test_api_keys_guard_v1_and_metrics_and_are_never_logged(server: Server) -> None:
    url = server.url
    assert httpx.get(url + "/healthz").status_code == 200  # open: probes carry no key
    assert httpx.get(url + "/readyz").status_code == 200
    r = httpx.post(url + "/v1/plans", json=WALK)
    assert r.status_code == 401 and r.headers["content-type"].startswith("application/problem+json")
    assert r.headers["www-authenticate"] == 'Bearer realm="gaitplan"'
    body = r.json()
    assert body["type"] == "/problems/unauthorized" and body["status"] == 401
    assert "Authorization: Bearer" in body["detail"] and body["instance"] == "/v1/plans"
    r = httpx.get(url + "/metrics", headers=bearer(WRONG))
    assert r.status_code == 401 and 'error="invalid_token"' in r.headers["www-authenticate"]
    assert "not one this server accepts" in r.json()["detail"]
    assert httpx.get(url + "/v1/robots", headers={"Authorization": f"Basic {KEY_A}"}).status_code == 401
    r = httpx.get(url + "/v1/robots", headers={**bearer(KEY_B), "X-Request-ID": "key-b-robots"})
    assert r.status_code == 200 and {x["name"] for x in r.json()} == {"hyq", "go1"}
    schema = httpx.get(url + "/openapi.json").json()  # open, and says what needs a key
    assert schema["components"]["securitySchemes"]["apiKey"]["scheme"] == "bearer"
    assert "401" in schema["paths"]["/v1/plans"]["post"]["responses"]
    assert schema["paths"]["/v1/plans"]["post"]["security"] == [{"apiKey": []}]
    assert "security" not in schema["paths"]["/readyz"]["get"]

    # the keys file is read again when it changes: B revoked, C added, no restart
    write_keys(server.keys_file, KEY_A, KEY_C)  # type: ignore[attr-defined]
    assert httpx.get(url + "/v1/robots", headers=bearer(KEY_C)).status_code == 200
    assert httpx.get(url + "/v1/robots", headers=bearer(KEY_B)).status_code == 401

    records = log_records(server)
    started = [r for r in records if r["msg"] == "API keys required on /v1 and /metrics"]
    assert started and started[0]["key_ids"] == [key_id(KEY_A), key_id(KEY_B)] and started[0]["keys"] == 2
    line = [r for r in records if r.get("request_id") == "key-b-robots" and r["msg"] == "request"]
    assert line and line[0]["key_id"] == key_id(KEY_B) and line[0]["status"] == 200
    refused = [r for r in records if r["msg"] == "request" and r.get("status") == 401]
    assert {r["auth"] for r in refused} == {"missing", "invalid"} and not any(r.get("key_id") for r in refused)
    text = full_log(server)
    for key in (KEY_A, KEY_B, KEY_C, WRONG):
        assert key not in text  # never a key, valid or not, in the log


@pytest.mark.slow
def test_bad_keys_file_stops_serve_and_no_file_says_unauthenticated(tmp_path: Path) -> None:
    bad = tmp_path / "keys"
    bad.write_text("# the second key is too short\n" + KEY_A + "\nshort-key-123\n")
    for path, message in ((bad, f"{bad}: line 3: a key must have at least 16 characters, this one has 13"),
                          (tmp_path / "missing", "cannot read the API keys file")):
        env = {**os.environ, "GAITPLAN_API_KEYS_FILE": str(path)}
        r = subprocess.run([sys.executable, "-m", "planner.cli", "serve", "--port", "0", "--db",
                            str(tmp_path / "jobs.sqlite3")], cwd=ROOT, env=env, capture_output=True, text=True,
                           timeout=60)
        assert r.returncode == 2, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and message in lines[0] and "short-key-123" not in lines[0], lines
    s = Server(tmp_path / "open.sqlite3", workers=1).start(ready=False)  # no variable: as before, and it says so
    try:
        assert httpx.post(s.url + "/v1/jobs", json={"terrain": "nope"}).status_code == 422  # no key needed
        warned = [json.loads(x) for x in s.log().splitlines() if "unauthenticated" in x]
        assert warned and warned[0]["level"] == "warning"
        assert "GAITPLAN_API_KEYS_FILE is not set" in warned[0]["msg"]
    finally:
        s.stop()


# --------------------------------------------------------------------------- the client


def test_client_plans_submits_waits_cancels_with_typed_errors(server: Server) -> None:
    wait_ready(server)
    with Client(server.url) as anonymous, pytest.raises(Unauthorized) as err:
        anonymous.plan("flat")
    assert err.value.status == 401 and err.value.type == "/problems/unauthorized"
    with Client(server.url, api_key=KEY_A) as c:
        plan = c.plan("flat", robot="hyq", gait="walk", goal=(0.2, 0.0), options={"footsteps": 4})
        assert plan["status"] == "optimal" and plan["verification"]["passed"], plan["message"]
        assert len([f for f in plan["footsteps"] if f["index"] > 0]) == 4
        with pytest.raises(InvalidInput) as bad:
            c.plan("no_such_terrain", robot="hyq")
        assert bad.value.status == 422 and bad.value.field == "terrain" and "unknown terrain" in bad.value.detail
        assert bad.value.request_id and bad.value.problem["pointer"] == "/terrain"
        with pytest.raises(NotFound) as missing:
            c.job("0" * 32)
        assert missing.value.type == "/problems/not-found"

        job = c.submit(**WALK)
        assert job["state"] in ("queued", "running") and job["links"]["self"] == f"/v1/jobs/{job['id']}"
        done = c.wait(job["id"], timeout_s=120, poll_s=0.2)
        assert done["state"] == "done" and done["plan"]["status"] == "optimal" and done["attempts"] == 1
        with pytest.raises(Conflict) as finished:
            c.cancel(job["id"])
        assert "already finished" in finished.value.detail

        long = c.submit(**LONG)
        with pytest.raises(WaitTimeout) as late:
            c.wait(long["id"], timeout_s=0.5, poll_s=0.1)
        assert late.value.job["id"] == long["id"] and late.value.job["state"] in ("queued", "running")
        assert c.cancel(long["id"])["state"] == "cancelled"
        assert c.wait(long["id"], timeout_s=5)["state"] == "cancelled"


@pytest.mark.slow
def test_client_retries_503_after_retry_after_and_stops_at_its_bound(server: Server) -> None:
    wait_idle(server)  # the cancel above replaced a worker
    with Client(server.url, api_key=KEY_A) as busy, concurrent.futures.ThreadPoolExecutor(2) as pool:
        running = [pool.submit(busy.plan, **MEDIUM) for _ in range(2)]  # both workers, no waiting room
        deadline = time.monotonic() + 60
        while httpx.get(server.url + "/readyz").json()["running"] < 2:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        waits: list[float] = []
        with Client(server.url, api_key=KEY_A, max_retries=2, max_retry_wait_s=0.5, sleep=waits.append) as c0:
            with pytest.raises(ServiceUnavailable) as full:
                c0.plan(**WALK)
        assert full.value.type == "/problems/queue-full" and full.value.retry_after_s is not None
        assert full.value.retry_after_s >= 1
        assert waits == [0.5, 0.5]  # two retries, each after Retry-After capped at max_retry_wait_s
        slept: list[float] = []

        def sleep(s: float) -> None:
            slept.append(s)
            time.sleep(s)

        with Client(server.url, api_key=KEY_A, max_retries=100, max_retry_wait_s=1.0, sleep=sleep) as c1:
            plan = c1.plan(**WALK)  # waits for a free worker by retrying
            retries = c1.retries
        assert plan["status"] == "optimal"
        assert retries >= 1 and len(slept) == retries and all(s == 1.0 for s in slept), slept
        assert all(f.result()["status"] == "optimal" for f in running)


# --------------------------------------------------------------------------- metrics


def test_metrics_count_across_worker_processes(server: Server) -> None:
    wait_idle(server)
    before = scrape(server)
    with Client(server.url, api_key=KEY_A) as c, concurrent.futures.ThreadPoolExecutor(2) as pool:
        plans = list(pool.map(lambda _: c.plan(**WALK), range(2)))
    assert [p["status"] for p in plans] == ["optimal", "optimal"]
    after = scrape(server)

    def delta(name: str, **labels: str) -> float:
        return sample(after, name, **labels) - sample(before, name, **labels)

    assert delta("gaitplan_plans_total", status="optimal") == 2
    assert delta("gaitplan_solve_duration_seconds_count", kind="request") == 2
    assert delta("gaitplan_queue_wait_seconds_count", kind="request") == 2
    assert delta("gaitplan_solves_total", kind="request", outcome="plan") == 2
    assert delta("gaitplan_http_requests_total", route="/v1/plans", method="POST", status="200") == 2
    assert delta("gaitplan_solve_duration_seconds_sum", kind="request") > 0
    assert sample(after, "gaitplan_workers", state="idle") == 2
    assert sample(after, "gaitplan_queue_depth", queue="jobs") == 0
    assert sample(after, "gaitplan_build_info", version="0.1.0") == 1
    # everything the server saw so far, whichever worker process solved it
    pids = {r["worker_pid"] for r in log_records(server) if r["msg"] == "solve finished" and r.get("worker_pid")}
    assert len(pids) >= 2
    solved = [r for r in log_records(server) if r["msg"] == "solve finished" and r.get("plan_status") == "optimal"]
    assert sample(after, "gaitplan_plans_total", status="optimal") == len(solved)
    stopped = [r for r in log_records(server) if r["msg"] == "worker stopped" and r.get("reason") == "cancel"]
    assert sample(after, "gaitplan_worker_restarts_total", reason="cancel") == len(stopped) >= 1
    assert sample(after, "gaitplan_auth_failures_total", reason="missing") >= 2
    assert sample(after, "gaitplan_http_requests_total", route="/v1/plans", method="POST", status="401") >= 1
    with sqlite3.connect(server.db) as con:
        states = dict(con.execute("SELECT state, COUNT(*) FROM jobs GROUP BY state").fetchall())
    for state in ("queued", "running", "done", "failed", "cancelled"):
        assert sample(after, "gaitplan_jobs", state=state) == states.get(state, 0), (state, states)
    assert sample(after, "gaitplan_job_store_bytes") > 0


# --------------------------------------------------------------------------- bounded storage


def test_finished_jobs_past_max_jobs_are_deleted_oldest_first_never_running_ones(server: Server) -> None:
    wait_idle(server)
    with sqlite3.connect(server.db) as con:
        before = con.execute("SELECT COUNT(*) FROM jobs").fetchone()[0]
    deleted_before = sample(scrape(server), "gaitplan_jobs_deleted_total", reason="max_jobs")
    with Client(server.url, api_key=KEY_A) as c:
        runners = [c.submit(**LONG)["id"] for _ in range(2)]  # the oldest jobs now, and running
        deadline = time.monotonic() + 60
        while any(c.job(i)["state"] != "running" for i in runners):
            assert time.monotonic() < deadline
            time.sleep(0.1)
        quick = []
        for _ in range(2 * MAX_JOBS):  # more jobs than the cap, each finished (cancelled while queued)
            job = c.submit(**WALK)
            assert c.cancel(job["id"])["state"] == "cancelled"
            quick.append(job["id"])
        expected = before + 2 + len(quick) - MAX_JOBS
        deadline = time.monotonic() + 30  # retention runs after each finish, on the store's thread
        while sample(scrape(server), "gaitplan_jobs_deleted_total", reason="max_jobs") - deleted_before < expected:
            assert time.monotonic() < deadline
            time.sleep(0.1)
        with sqlite3.connect(server.db) as con:
            kept = dict(con.execute("SELECT id, state FROM jobs").fetchall())
        assert kept == {**{i: "running" for i in runners}, **{i: "cancelled" for i in quick[-(MAX_JOBS - 2):]}}
        for gone in quick[:-(MAX_JOBS - 2)]:
            with pytest.raises(NotFound):
                c.job(gone)
        for i in runners:
            assert c.cancel(i)["state"] == "cancelled"
    log = [r for r in log_records(server) if r["msg"] == "jobs deleted"]
    assert log and all(r["max_jobs"] == MAX_JOBS for r in log)


def _finish(store: JobStore, state: str = "done", pad: int = 20_000) -> str:
    job_id = uuid.uuid4().hex
    store.insert(job_id, {"terrain": {"name": "flat"}, "pad": "p" * pad}, 1.0, 2.0, "test")
    if state in ("running", "done", "failed"):
        store.mark_running(job_id)
    if state in ("done", "failed", "cancelled"):
        store.finish(job_id, state, json.dumps({"status": "optimal", "pad": "q" * pad}) if state == "done" else None,
                     None if state == "done" else {"status": 409})
    return job_id


def test_store_retention_by_age_and_count_and_the_file_stays_bounded(tmp_path: Path) -> None:
    store = JobStore(tmp_path / "jobs.sqlite3")
    try:
        with sqlite3.connect(tmp_path / "jobs.sqlite3") as con:
            assert con.execute("PRAGMA auto_vacuum").fetchone()[0] == 2  # incremental
        queued, running = _finish(store, "queued"), _finish(store, "running")
        old = [_finish(store, s) for s in ("done", "failed", "cancelled")]
        # by age: everything finished is past a one-hour TTL two hours from now; queued and running stay
        assert store.prune(3600, 100, now=datetime.now(UTC) + timedelta(hours=2)) == {"ttl": 3, "max_jobs": 0}
        assert store.get(queued) is not None and store.get(running) is not None
        assert all(store.get(i) is None for i in old)
        assert store.prune(3600, 1) == {"ttl": 0, "max_jobs": 0}  # over the cap, but nothing finished to delete

        sizes = []
        for _ in range(4):  # 120 jobs of ~40 kB through a cap of 10: about 5 MB without retention
            for _ in range(30):
                _finish(store)
                store.prune(7 * 86400, 10)
            sizes.append(store.size_bytes())
        assert store.counts() == {"queued": 1, "running": 1, "done": 8}
        assert max(sizes) < 1_500_000, sizes
        assert sizes[-1] <= sizes[0] * 1.2, sizes  # flat, not growing with the jobs that went through
    finally:
        store.close()


def test_an_older_database_is_converted_to_give_space_back(tmp_path: Path) -> None:
    from api.store import _SCHEMA

    path = tmp_path / "old.sqlite3"
    with sqlite3.connect(path) as con:
        con.executescript(_SCHEMA)
        con.execute("INSERT INTO jobs (id, state, payload, time_limit_s, deadline_s, created_at) "
                    "VALUES ('x', 'queued', '{}', 1, 2, '2026-01-01T00:00:00.000Z')")
    with sqlite3.connect(path) as con:
        assert con.execute("PRAGMA auto_vacuum").fetchone()[0] == 0
    store = JobStore(path)
    try:
        assert store.get("x") is not None and store.counts() == {"queued": 1}
    finally:
        store.close()
    with sqlite3.connect(path) as con:
        assert con.execute("PRAGMA auto_vacuum").fetchone()[0] == 2


def test_retention_settings_are_checked() -> None:
    from api.settings import Settings
    from planner.errors import InvalidInputError

    s = Settings.from_env({"GAITPLAN_DB": "x.sqlite3"})
    assert s.job_ttl_s == 7 * 86400 and s.max_jobs == 10_000 and s.api_keys_file == ""
    for env, message in (({"GAITPLAN_MAX_JOBS": "0"}, "GAITPLAN_MAX_JOBS: must be at least 1"),
                         ({"GAITPLAN_JOB_TTL_S": "-5"}, "GAITPLAN_JOB_TTL_S: must be a positive number"),
                         ({"GAITPLAN_MAX_JOBS": "many"}, "GAITPLAN_MAX_JOBS: expected an integer")):
        with pytest.raises(InvalidInputError, match=re.escape(message)):
            Settings.from_env({"GAITPLAN_DB": "x.sqlite3", **env})
