"""Replanning through the interfaces: ``gaitplan plan --replan``, HTTP ``replan``, the bench's replan suite."""

from __future__ import annotations

import contextlib
import io
import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from api_support import poll_job
from fastapi.testclient import TestClient

from api.app import create_app
from api.client import Client, InvalidInput, NotFound
from api.settings import Settings
from planner.cli import main
from planner.plan import load_plan
from planner.state import state_at

PROBLEM = "application/problem+json"


def _run(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(argv))
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def previous(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A flat trot plan written by ``gaitplan plan``."""
    path = tmp_path_factory.mktemp("replan") / "prev.json"
    code, out, err = _run("plan", "flat", "--gait", "trot", "-o", str(path))
    assert code == 0, out + err
    return path


# --------------------------------------------------------------------------- CLI


def test_cli_replan_end_to_end(previous: Path, tmp_path: Path) -> None:
    prev = load_plan(previous)
    out = tmp_path / "again.json"
    gx, gy = prev.goal["xy"]
    code, stdout, stderr = _run("plan", "flat", "--replan", str(previous), "--at", "1.0",
                                "--goal", str(gx + 0.05), str(gy), "-o", str(out))
    assert code == 0, stdout + stderr
    assert "Replan: from" in stdout and "path " in stdout and "plan written to" in stdout
    new = load_plan(out)
    assert new.status in ("optimal", "feasible")
    assert new.verification is not None and new.verification.passed
    assert new.stats["replan_path"] in ("fixed_integers", "milp")
    assert new.stats["replan_path"] in stdout
    assert "state" in new.start
    state, _ = state_at(prev, 1.0)
    assert new.trajectory is not None
    np.testing.assert_allclose(np.asarray(new.trajectory.com)[0], state.com_m, atol=1e-6)
    assert new.goal["xy"] == pytest.approx([gx + 0.05, gy])


def test_cli_replan_from_a_measured_state(previous: Path, tmp_path: Path) -> None:
    prev = load_plan(previous)
    planned, _ = state_at(prev, 1.0)
    measured = {**planned.to_dict(), "com_m": list(np.add(planned.com_m, (0.01, -0.01, 0.0)))}
    state_file = tmp_path / "state.json"
    state_file.write_text(json.dumps(measured))
    out = tmp_path / "again.json"
    code, stdout, stderr = _run("plan", "flat", "--replan", str(previous), "--at", "1.0",
                                "--state", str(state_file), "-o", str(out))
    assert code == 0, stdout + stderr
    assert f"Replan: from a measured state on {previous} at t = 1.00 s" in stdout, stdout
    new = load_plan(out)
    assert new.verification is not None and new.verification.passed
    assert new.stats["replan_state"] == "measured"
    assert new.trajectory is not None
    np.testing.assert_allclose(np.asarray(new.trajectory.com)[0], measured["com_m"], atol=1e-6)
    # a bad state names the state file and its field; a state file that is no JSON says so
    state_file.write_text(json.dumps({**measured, "in_stance": [True, False, False, True]}))
    code, stdout, stderr = _run("plan", "flat", "--replan", str(previous), "--at", "1.0",
                                "--state", str(state_file), "-o", str(tmp_path / "x.json"))
    assert code == 2 and f"{state_file}: swing_targets_m" in stderr, stdout + stderr
    state_file.write_text(json.dumps({**measured, "gait_phase": 1 - planned.gait_phase}))
    code, _, stderr = _run("plan", "flat", "--replan", str(previous), "--at", "1.0", "--state", str(state_file))
    assert code == 2 and f"{state_file}: gait_phase: the previous plan's gait phase" in stderr, stderr
    state_file.write_text("{not json")
    code, _, stderr = _run("plan", "flat", "--replan", str(previous), "--at", "1.0", "--state", str(state_file))
    assert code == 2 and f"{state_file}: not JSON" in stderr and "Traceback" not in stderr, stderr
    assert not (tmp_path / "x.json").exists()


def test_cli_replan_rejoins_the_previous_plan_unless_told_not_to(previous: Path, tmp_path: Path) -> None:
    # the goal unchanged: the next 4 footsteps, then the previous plan knot for knot; with
    # --replan-window 0 the whole rest is replanned
    prev = load_plan(previous)
    out = tmp_path / "rejoined.json"
    code, stdout, stderr = _run("plan", "flat", "--replan", str(previous), "--at", "1.0", "--replan-window", "4",
                                "-o", str(out))
    assert code == 0, stdout + stderr
    assert "rejoined the previous plan after 4 footsteps" in stdout, stdout
    new = load_plan(out)
    assert new.verification is not None and new.verification.passed
    window = new.stats["replan_window"]
    assert window["footsteps"] == 4
    assert new.trajectory is not None and prev.trajectory is not None
    k = int(np.argmin(np.abs(np.asarray(prev.trajectory.time) - window["previous_join_s"])))
    j = int(np.argmin(np.abs(np.asarray(new.trajectory.time) - window["join_s"])))
    np.testing.assert_array_equal(np.asarray(new.trajectory.com)[j:], np.asarray(prev.trajectory.com)[k:])
    whole = tmp_path / "whole.json"
    code, stdout, stderr = _run("plan", "flat", "--replan", str(previous), "--at", "1.0", "--replan-window", "0",
                                "-o", str(whole))
    assert code == 0, stdout + stderr
    assert "rejoined" not in stdout and "replan_window" not in load_plan(whole).stats
    code, stdout, stderr = _run("plan", "flat", "--replan", str(previous), "--at", "1.0", "--replan-window", "3",
                                "-o", str(tmp_path / "x.json"))
    assert code == 2 and "--replan-window" in stderr and "at least 4" in stderr, stdout + stderr


@pytest.mark.parametrize("argv, needle", [
    (["--replan-window", "8"], "--replan-window: only with --replan"),
    (["--replan", "PREV"], "--at"),
    (["--at", "1.0"], "--replan"),
    (["--replan", "PREV", "--at", "99"], "--at"),
    (["--replan", "PREV", "--at", "1.0", "--start", "0", "0"], "--start"),
    (["--replan", "PREV", "--at", "1.0", "--gait", "walk"], "--gait"),
    (["--state", "STATE.json"], "--state"),
])
def test_cli_replan_usage_errors(previous: Path, tmp_path: Path, argv: list[str], needle: str) -> None:
    argv = [str(previous) if a == "PREV" else a for a in argv]
    code, stdout, stderr = _run("plan", "flat", *argv, "-o", str(tmp_path / "x.json"))
    assert code == 2, stdout + stderr
    assert stderr.startswith("gaitplan: error:") and needle in stderr, stderr
    assert len(stderr.strip().splitlines()) == 1 and "Traceback" not in stderr
    assert not (tmp_path / "x.json").exists()


def test_cli_replan_broken_previous_file(previous: Path, tmp_path: Path) -> None:
    data = json.loads(previous.read_text())
    data["trajectory"]["com"] = "not a list"
    broken = tmp_path / "broken.json"
    broken.write_text(json.dumps(data))
    code, stdout, stderr = _run("plan", "flat", "--replan", str(broken), "--at", "1.0", "-o", str(tmp_path / "x.json"))
    assert code == 2, stdout + stderr
    assert str(broken) in stderr and "trajectory" in stderr, stderr
    assert "Traceback" not in stderr and len(stderr.strip().splitlines()) == 1
    (tmp_path / "half.json").write_text(previous.read_text()[:500])
    code, _, stderr = _run("plan", "flat", "--replan", str(tmp_path / "half.json"), "--at", "1.0")
    assert code == 2 and "half.json" in stderr and "Traceback" not in stderr, stderr
    code, _, stderr = _run("plan", "flat", "--replan", str(tmp_path / "missing.json"), "--at", "1.0")
    assert code == 2 and "missing.json" in stderr, stderr


# --------------------------------------------------------------------------- HTTP


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    tmp = tmp_path_factory.mktemp("api")
    settings = Settings.from_env({}, workers=1, queue_size=2, job_queue_size=3, db=str(tmp / "jobs.sqlite3"),
                                 max_time_limit_s=30.0, solve_grace_s=60.0)
    with TestClient(create_app(settings), raise_server_exceptions=False) as c:
        deadline = time.monotonic() + 60
        while c.get("/readyz").status_code != 200:
            assert time.monotonic() < deadline, c.get("/readyz").json()
            time.sleep(0.2)
        yield c


def _problem(r: Any, status: int, field: str) -> dict[str, Any]:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith(PROBLEM)
    body: dict[str, Any] = r.json()
    assert body["field"] == field, body
    assert "Traceback" not in r.text
    return body


def _check_replan(plan: dict[str, Any], previous: dict[str, Any], at: float = 1.0) -> None:
    assert plan["status"] in ("optimal", "feasible"), plan["message"]
    assert plan["verification"]["passed"]
    assert plan["stats"]["replan_path"] in ("fixed_integers", "milp")
    # the previous plan's reference travelled with it (inline or from the job store) and was continued
    assert previous["trajectory"]["reference_rpy"]
    assert plan["stats"]["replan_reference"] == "continued"
    assert "state" in plan["start"]
    k = int(np.argmin(np.abs(np.asarray(previous["trajectory"]["time"]) - at)))
    np.testing.assert_allclose(plan["trajectory"]["com"][0], previous["trajectory"]["com"][k], atol=1e-6)


def test_http_replan_inline_previous(client: TestClient, previous: Path) -> None:
    prev = json.loads(previous.read_text())
    goal = {"xy": [prev["goal"]["xy"][0] + 0.05, prev["goal"]["xy"][1]]}
    r = client.post("/v1/plans", json={"terrain": "flat", "goal": goal,
                                       "replan": {"previous": prev, "at_time_s": 1.0}})
    assert r.status_code == 200, r.text
    _check_replan(r.json(), prev)


def test_http_replan_with_the_goal_unchanged_rejoins_the_previous_plan(client: TestClient, previous: Path) -> None:
    prev = json.loads(previous.read_text())
    r = client.post("/v1/plans", json={"terrain": "flat", "replan": {"previous": prev, "at_time_s": 1.0},
                                       "options": {"replan_window_footsteps": 4}})
    assert r.status_code == 200, r.text
    plan = r.json()
    _check_replan(plan, prev)
    window = plan["stats"]["replan_window"]
    assert window["footsteps"] == 4
    k = int(np.argmin(np.abs(np.asarray(prev["trajectory"]["time"]) - window["previous_join_s"])))
    j = int(np.argmin(np.abs(np.asarray(plan["trajectory"]["time"]) - window["join_s"])))
    assert plan["trajectory"]["com"][j:] == prev["trajectory"]["com"][k:]
    r = client.post("/v1/plans", json={"terrain": "flat", "replan": {"previous": prev, "at_time_s": 1.0},
                                       "options": {"replan_window_footsteps": 0}})
    assert r.status_code == 200, r.text
    assert "replan_window" not in r.json()["stats"]


def test_http_replan_from_a_finished_job(client: TestClient) -> None:
    r = client.post("/v1/jobs", json={"terrain": "flat", "gait": "trot"})
    assert r.status_code == 202, r.text
    first = poll_job(client, r.json()["id"], timeout_s=120)
    assert first["state"] == "done", first
    r = client.post("/v1/jobs", json={"terrain": "flat", "replan": {"previous_job": first["id"], "at_time_s": 1.0}})
    assert r.status_code == 202, r.text
    again = poll_job(client, r.json()["id"], timeout_s=120)
    assert again["state"] == "done", again
    _check_replan(again["plan"], first["plan"])
    # the Python client, over the same app: a job id and a plan dict as the previous plan
    gp = Client("http://testserver", transport=client._transport, max_retries=0)
    plan = gp.replan(first["id"], 1.0, terrain="flat", goal=(1.05, 0.0))
    _check_replan(plan, first["plan"])
    with pytest.raises(InvalidInput) as exc:
        gp.replan(first["plan"], 50.0)
    assert exc.value.field == "replan.at_time_s"


def test_http_replan_from_a_measured_state(client: TestClient, previous: Path) -> None:
    prev = json.loads(previous.read_text())
    planned, _ = state_at(load_plan(previous), 1.0)
    measured = {**planned.to_dict(), "com_velocity_m_s": list(np.add(planned.com_velocity_m_s, (-0.05, 0.02, 0.0)))}
    r = client.post("/v1/plans", json={"terrain": "flat", "replan": {"previous": prev, "at_time_s": 1.0,
                                                                      "state": measured}})
    assert r.status_code == 200, r.text
    plan = r.json()
    assert plan["verification"]["passed"] and plan["stats"]["replan_state"] == "measured", plan["message"]
    np.testing.assert_allclose(plan["trajectory"]["com_velocity"][0], measured["com_velocity_m_s"], atol=1e-6)
    bad = {**measured, "gait_phase": 1 - planned.gait_phase}
    r = client.post("/v1/jobs", json={"terrain": "flat", "replan": {"previous": prev, "at_time_s": 1.0, "state": bad}})
    _problem(r, 422, "replan.state.gait_phase")
    gp = Client("http://testserver", transport=client._transport, max_retries=0)
    with pytest.raises(InvalidInput) as exc:
        gp.replan(prev, 1.0, terrain="flat", state={**measured, "com_m": [0, 0]})
    assert exc.value.field == "replan.state.com_m"


def test_http_replan_errors(client: TestClient, previous: Path) -> None:
    prev = json.loads(previous.read_text())
    for at in (99.0, -1.0):
        r = client.post("/v1/plans", json={"terrain": "flat", "replan": {"previous": prev, "at_time_s": at}})
        _problem(r, 422, "replan.at_time_s")
    r = client.post("/v1/jobs", json={"terrain": "flat", "replan": {"previous": prev, "at_time_s": 99.0}})
    _problem(r, 422, "replan.at_time_s")
    r = client.post("/v1/plans", json={"terrain": "flat", "replan": {"at_time_s": 1.0}})
    _problem(r, 422, "replan")
    r = client.post("/v1/plans", json={"terrain": "flat", "replan": {"previous": prev, "previous_job": "0" * 32,
                                                                      "at_time_s": 1.0}})
    _problem(r, 422, "replan")
    r = client.post("/v1/plans", json={"terrain": "flat", "replan": {"previous_job": "0" * 32, "at_time_s": 1.0}})
    _problem(r, 404, "replan.previous_job")
    r = client.post("/v1/plans", json={"terrain": "flat", "replan": {"previous_job": "nope", "at_time_s": 1.0}})
    _problem(r, 404, "replan.previous_job")
    broken = {**prev, "trajectory": {**prev["trajectory"], "com": "x"}}
    r = client.post("/v1/plans", json={"terrain": "flat", "replan": {"previous": broken, "at_time_s": 1.0}})
    assert _problem(r, 422, "replan.previous.trajectory.com")["status"] == 422
    r = client.post("/v1/plans", json={"terrain": "flat", "start": {"xy": [0, 0]},
                                       "replan": {"previous": prev, "at_time_s": 1.0}})
    _problem(r, 422, "start")
    gp = Client("http://testserver", transport=client._transport, max_retries=0)
    with pytest.raises(NotFound):
        gp.replan("f" * 32, 1.0, terrain="flat")


# --------------------------------------------------------------------------- bench


def test_bench_replan_suite_quick(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    code, stdout, stderr = _run("bench", "--suite", "replan", "--quick", "--json", str(out))
    assert code == 0, stdout + stderr
    report = json.loads(out.read_text())
    (row,) = report["suites"]["replan"]["rows"]
    assert row["scenario"] == "flat trot"
    cold, *replans = row["runs"]
    assert cold["cold"] and len(replans) == 1
    assert all(r["replan_path"] in ("fixed_integers", "milp") for r in replans)
    assert row["replan_paths"] and sum(row["replan_paths"].values()) == 1
    assert all(r["verified"] is True for r in row["runs"]) and row["verified"] is True
    assert row["plan_s"]["n"] == 1 and row["cold_s"] > 0
    assert "replan path" in stdout and "≤ 0.1 median, ≤ 0.2 worst" in stdout
    assert any("0.2 s worst" in t["target"] for t in report["targets"])
