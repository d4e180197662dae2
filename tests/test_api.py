"""HTTP service endpoint tests with the real app (FastAPI TestClient, real worker processes)."""

from __future__ import annotations

import copy
import json
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
from api_support import FLOOR, WALK, poll_job
from fastapi.testclient import TestClient

from api.app import create_app
from api.schemas import JobOut, PlanOut
from api.settings import Settings

PROBLEM = "application/problem+json"


def _settings(tmp: Path, **kw: Any) -> Settings:
    base: dict[str, Any] = {"workers": 1, "queue_size": 2, "job_queue_size": 3, "db": str(tmp / "jobs.sqlite3"),
                            "max_body_bytes": 200_000, "max_surfaces": 5, "max_vertices": 8,
                            "max_time_limit_s": 30.0, "solve_grace_s": 60.0}
    base.update(kw)
    return Settings.from_env({}, **base)


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    app = create_app(_settings(tmp_path_factory.mktemp("api")))
    with TestClient(app, raise_server_exceptions=False) as c:
        deadline = time.monotonic() + 60
        while c.get("/readyz").status_code != 200:
            assert time.monotonic() < deadline, c.get("/readyz").json()
            time.sleep(0.2)
        yield c


@pytest.fixture(scope="module")
def walk_plan(client: TestClient) -> dict[str, Any]:
    r = client.post("/v1/plans", json=WALK)
    assert r.status_code == 200, r.text
    plan: dict[str, Any] = r.json()
    return plan


def _problem(r: Any, status: int, slug: str) -> dict[str, Any]:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith(PROBLEM), r.headers
    body: dict[str, Any] = r.json()
    assert body["type"] == f"/problems/{slug}", body
    assert body["status"] == status
    assert body["title"] and body["detail"]
    assert "Traceback" not in r.text
    return body


# --------------------------------------------------------------------------- health and catalogue


def test_health_ready_and_request_id(client: TestClient) -> None:
    r = client.get("/healthz", headers={"X-Request-ID": "robot-42"})
    assert r.status_code == 200 and r.json() == {"status": "ok"}
    assert r.headers["x-request-id"] == "robot-42"
    ready = client.get("/readyz").json()
    assert ready["ready"] and ready["database"] == "ok"
    assert [w["state"] for w in ready["workers"]] in (["idle"], ["busy"])
    assert client.get("/healthz", headers={"X-Request-ID": "bad id\x7f"}).headers["x-request-id"] != "bad id\x7f"


def test_robots_and_terrains(client: TestClient) -> None:
    robots = {r["name"]: r for r in client.get("/v1/robots").json()}
    assert set(robots) >= {"hyq", "go1"}
    assert robots["hyq"]["mass_kg"] == pytest.approx(86.8, abs=0.1)
    terrains = {t["name"]: t for t in client.get("/v1/terrains").json()}
    assert "flat" in terrains and terrains["flat"]["surfaces"] >= 1
    flat = client.get("/v1/terrains/flat").json()
    assert flat["schema_version"] == "1" and flat["surfaces"][0]["vertices"]
    body = _problem(client.get("/v1/terrains/nowhere"), 404, "not-found")
    assert "nowhere" in body["detail"]


def test_openapi_documents_endpoints_and_examples(client: TestClient) -> None:
    schema = client.get("/openapi.json").json()
    paths = schema["paths"]
    for path in ("/v1/plans", "/v1/jobs", "/v1/jobs/{job_id}", "/v1/robots", "/v1/terrains", "/v1/terrains/{name}",
                 "/healthz", "/readyz"):
        assert path in paths, path
    post = paths["/v1/plans"]["post"]
    assert {"200", "400", "413", "415", "422", "503", "504"} <= set(post["responses"])
    assert post["requestBody"]["content"]["application/json"]["examples"]["bundled"]["value"]["terrain"] == "flat"
    assert PROBLEM in post["responses"]["422"]["content"]
    assert set(paths["/v1/jobs"]["post"]["responses"]) >= {"202", "503"}
    assert "ProblemDetail" in schema["components"]["schemas"]


def test_problem_type_pages(client: TestClient) -> None:
    r = client.get("/problems/queue-full")
    assert r.status_code == 200 and "Retry-After" in r.text
    _problem(client.get("/problems/nope"), 404, "not-found")


# --------------------------------------------------------------------------- plans


def test_plan_is_the_plan_contract_with_verification(walk_plan: dict[str, Any]) -> None:
    PlanOut.model_validate(walk_plan)
    assert walk_plan["status"] in ("optimal", "feasible"), walk_plan["message"]
    assert walk_plan["robot"]["name"] == "hyq" and walk_plan["terrain"] == "flat"
    assert walk_plan["verification"]["passed"] is True
    assert len(walk_plan["footsteps"]) == 8  # 4 initial + 4 planned
    assert walk_plan["trajectory"]["com"]


def test_plan_carries_the_body_orientation(client: TestClient, walk_plan: dict[str, Any]) -> None:
    traj = walk_plan["trajectory"]
    k = len(traj["time"])
    for key in ("roll", "pitch", "yaw"):
        assert len(traj[key]) == k and all(isinstance(a, float) for a in traj[key]), key
    assert len(traj["base_position"]) == k and all(len(p) == 3 for p in traj["base_position"])
    props = client.get("/openapi.json").json()["components"]["schemas"]["TrajectoryOut"]["properties"]
    for key in ("roll", "pitch", "yaw", "base_position"):
        assert key in props and props[key].get("description"), key
    assert "rad" in props["pitch"]["description"] and "(m)" in props["base_position"]["description"]


def test_plan_inline_terrain_and_status_header(client: TestClient) -> None:
    body = {**WALK, "terrain": FLOOR, "start": {"xy": [0.0, 0.0]}}
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 200, r.text
    assert r.headers["x-plan-status"] == r.json()["status"] == "optimal"
    assert r.json()["terrain"] == "floor"


def test_no_plan_is_an_answer_not_an_error(client: TestClient) -> None:
    """Valid request, goal out of reach for 4 footsteps: 200 with status infeasible and the reason."""
    r = client.post("/v1/plans", json={**WALK, "goal": {"xy": [1.2, 0.0]}})
    assert r.status_code == 200, r.text
    plan = r.json()
    assert plan["status"] == "infeasible" and plan["trajectory"] is None
    assert "footsteps" in plan["message"]
    PlanOut.model_validate(plan)


def test_goal_outside_every_surface(client: TestClient) -> None:
    """A goal off the terrain is the planner's answer (fast pre-check), naming the goal; not a server error."""
    r = client.post("/v1/plans", json={**WALK, "goal": {"xy": [40.0, 3.0]}, "options": {"footsteps": 4}})
    assert r.status_code == 200, r.text
    plan = r.json()
    assert plan["status"] == "infeasible"
    assert "goal (40.00, 3.00) is not over a usable surface" in plan["message"]


def test_time_limit_is_capped_by_the_server(client: TestClient) -> None:
    r = client.post("/v1/jobs", json={**WALK, "goal": {"xy": [5.0, 0.0]}, "options": {"time_limit_s": 1e6}})
    assert r.status_code == 202, r.text
    assert r.json()["time_limit_s"] == 30.0
    poll_job(client, r.json()["id"])


def test_total_time_limit_reached_is_a_timeout_answer(client: TestClient) -> None:
    """A plan whose total time limit is spent before any solve: 200, status timeout, saying so."""
    r = client.post("/v1/plans", json={**WALK, "options": {"total_time_limit_s": 1e-6}})
    assert r.status_code == 200, r.text
    plan = r.json()
    assert r.headers["x-plan-status"] == plan["status"] == "timeout" and plan["trajectory"] is None
    assert "total time limit of 1e-06 s (total_time_limit_s) was reached" in plan["message"]
    assert plan["stats"]["total_time_limit_reached"] is True
    PlanOut.model_validate(plan)


# --------------------------------------------------------------------------- bad input

_BAD_POLYGON = copy.deepcopy(FLOOR)
_BAD_POLYGON["surfaces"].append({"id": "bowtie", "friction": 0.7,
                                 "vertices": [[2, 0, 0], [3, 1, 0], [3, 0, 0], [2, 1, 0]]})
_CLOCKWISE = copy.deepcopy(FLOOR)
_CLOCKWISE["surfaces"][0]["vertices"].reverse()
_MANY_SURFACES = {**FLOOR, "surfaces": [{"id": f"s{i}", "friction": 0.7,
                                         "vertices": [[i, 0, 0], [i + 0.5, 0, 0], [i + 0.5, 0.5, 0]]}
                                        for i in range(6)]}
_MANY_VERTICES = {**FLOOR, "surfaces": [{"id": "round", "friction": 0.7,
                                         "vertices": [[float(i), float(i * i), 0.0] for i in range(9)]}]}


@pytest.mark.parametrize(("body", "status", "slug", "field", "in_detail"), [
    ({**WALK, "robot": "spot"}, 422, "invalid-input", "robot", "unknown robot 'spot'"),
    ({**WALK, "robot": "/etc/passwd"}, 422, "invalid-input", "robot", "unknown robot"),
    ({**WALK, "terrain": "moon"}, 422, "invalid-input", "terrain", "unknown terrain 'moon'"),
    ({**WALK, "terrain": "../../etc/passwd"}, 422, "invalid-input", "terrain", "unknown terrain"),
    ({**WALK, "terrain": _BAD_POLYGON}, 422, "invalid-input", "terrain.surfaces[1] (id 'bowtie')",
     "self-intersect"),
    ({**WALK, "terrain": _CLOCKWISE}, 422, "invalid-input", "terrain.surfaces[0].vertices (id 'floor')", "clockwise"),
    ({**WALK, "terrain": _MANY_SURFACES}, 422, "limit-exceeded", "terrain.surfaces", "limit of 5"),
    ({**WALK, "terrain": _MANY_VERTICES}, 422, "limit-exceeded", "terrain.surfaces[0].vertices (id 'round')",
     "limit of 8"),
    ({**WALK, "goal": {"xy": ["1", 0]}}, 422, "invalid-input", "goal.xy[0]", "valid number"),
    ({**WALK, "goal": {"xy": [1.0]}}, 422, "invalid-input", "goal.xy", "at least 2"),
    ({**WALK, "options": {"footsteps": True}}, 422, "invalid-input", "options.footsteps", "valid integer"),
    ({**WALK, "options": {"footsteps": 5}, "gait": "trot"}, 422, "invalid-input", "options.footsteps", "even"),
    ({**WALK, "options": {"footstep": 4}}, 422, "invalid-input", "options.footstep", "unknown field"),
    ({**WALK, "options": {"total_time_limit_s": 0}}, 422, "invalid-input", "options.total_time_limit_s",
     "greater than 0"),
    ({**WALK, "options": {"replan_window_footsteps": 2}}, 422, "invalid-input", "options.replan_window_footsteps",
     "at least 4 footsteps"),
    ({**WALK, "options": {"replan_window_footsteps": -1}}, 422, "invalid-input", "options.replan_window_footsteps",
     "greater than or equal to 0"),
    ({**WALK, "gait": "gallop"}, 422, "invalid-input", "gait", "'walk', 'trot' or 'free'"),
    ({**WALK, "terrain": {**FLOOR, "schema_version": "2"}}, 422, "invalid-input", "terrain.schema_version", "'1'"),
    ({"robot": "hyq"}, 422, "invalid-input", "terrain", "Field required"),
])
def test_bad_input(client: TestClient, body: dict[str, Any], status: int, slug: str, field: str,
                   in_detail: str) -> None:
    problem = _problem(client.post("/v1/plans", json=body), status, slug)
    assert problem["field"] == field, problem
    assert in_detail in problem["detail"], problem
    assert problem["instance"] == "/v1/plans" and problem["request_id"]
    # jobs validate the same way, before accepting anything
    _problem(client.post("/v1/jobs", json=body), status, slug)


def test_bad_polygon_carries_the_validators_message_and_pointer(client: TestClient) -> None:
    problem = _problem(client.post("/v1/plans", json={**WALK, "terrain": _BAD_POLYGON}), 422, "invalid-input")
    assert problem["pointer"] == "/terrain/surfaces/1"
    assert problem["detail"].startswith("terrain.surfaces[1] (id 'bowtie'): ")
    assert problem["source"] == "request"


@pytest.mark.parametrize("text", [
    '{"terrain": "flat", "goal": {"xy": [NaN, 0]}}',
    '{"terrain": "flat", "goal": {"xy": [Infinity, 0]}}',
    '{"terrain": "flat", "goal": {"xy": [1e999, 0]}}',
])
def test_non_finite_numbers(client: TestClient, text: str) -> None:
    problem = _problem(client.post("/v1/plans", content=text, headers={"content-type": "application/json"}),
                       422, "invalid-input")
    assert problem["field"] == "goal.xy[0]" and "finite" in problem["detail"]


def test_non_finite_number_in_inline_terrain(client: TestClient) -> None:
    text = json.dumps({**WALK, "terrain": FLOOR}).replace("1.5, -0.6, 0", "NaN, -0.6, 0")
    problem = _problem(client.post("/v1/plans", content=text, headers={"content-type": "application/json"}),
                       422, "invalid-input")
    assert problem["field"] == "terrain.surfaces[0].vertices[1][0]"


@pytest.mark.parametrize("text", ['{"terrain": "flat",', "", "[1, 2", '{"terrain": "flat"} trailing'])
def test_malformed_json(client: TestClient, text: str) -> None:
    r = client.post("/v1/plans", content=text, headers={"content-type": "application/json"})
    if text == "":
        _problem(r, 422, "invalid-input")  # no body at all: the body is missing
    else:
        assert "not valid JSON" in _problem(r, 400, "malformed-json")["detail"]


def test_wrong_top_level_type(client: TestClient) -> None:
    problem = _problem(client.post("/v1/plans", json=[1, 2]), 422, "invalid-input")
    assert "valid dictionary" in problem["detail"]


def test_body_over_the_size_limit(client: TestClient) -> None:
    big = json.dumps({**WALK, "padding": "x" * 300_000})
    problem = _problem(client.post("/v1/plans", content=big, headers={"content-type": "application/json"}),
                       413, "too-large")
    assert "200000 bytes" in problem["detail"]

    def chunks() -> Iterator[bytes]:  # no Content-Length: counted while reading
        for _ in range(30):
            yield b" " * 10_000

    _problem(client.post("/v1/plans", content=chunks(), headers={"content-type": "application/json"}),
             413, "too-large")


def test_not_json_media_type(client: TestClient) -> None:
    r = client.post("/v1/plans", content=json.dumps(WALK), headers={"content-type": "text/plain"})
    assert "application/json" in _problem(r, 415, "unsupported-media-type")["detail"]


def test_unknown_route_and_method(client: TestClient) -> None:
    _problem(client.get("/v2/plans"), 404, "not-found")
    _problem(client.put("/v1/robots", json={}), 405, "method-not-allowed")


# --------------------------------------------------------------------------- jobs


def test_job_lifecycle_and_view(client: TestClient, walk_plan: dict[str, Any]) -> None:
    r = client.post("/v1/jobs", json=WALK)
    assert r.status_code == 202, r.text
    job = r.json()
    assert r.headers["location"] == f"/v1/jobs/{job['id']}" == job["links"]["self"]
    assert job["state"] in ("queued", "running") and job["plan"] is None
    done = poll_job(client, job["id"])
    JobOut.model_validate(done)
    assert done["state"] == "done" and done["attempts"] == 1
    assert done["plan"]["status"] == walk_plan["status"]
    assert done["plan"]["footsteps"] == walk_plan["footsteps"]  # same problem, same plan
    assert done["links"]["view"] == f"/v1/jobs/{job['id']}/view"
    page = client.get(done["links"]["view"])
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    assert page.text.lstrip().lower().startswith("<!doctype html") and "floor" in page.text
    # a finished job cannot be cancelled
    assert "already finished" in _problem(client.delete(f"/v1/jobs/{job['id']}"), 409, "conflict")["detail"]


def test_job_unknown_ids(client: TestClient) -> None:
    for method in ("get", "delete"):
        _problem(getattr(client, method)("/v1/jobs/0123456789abcdef0123456789abcdef"), 404, "not-found")
        _problem(getattr(client, method)("/v1/jobs/not-an-id"), 404, "not-found")
    _problem(client.get("/v1/jobs/0123456789abcdef0123456789abcdef/view"), 404, "not-found")


def test_view_of_a_job_without_motion(client: TestClient) -> None:
    job = client.post("/v1/jobs", json={**WALK, "goal": {"xy": [40.0, 0.0]}}).json()
    done = poll_job(client, job["id"])
    assert done["state"] == "done" and done["plan"]["status"] == "infeasible"
    assert "view" not in done["links"] or done["links"]["view"] is None
    assert "infeasible" in _problem(client.get(f"/v1/jobs/{job['id']}/view"), 409, "conflict")["detail"]


def test_cancel_running_and_queued_jobs(client: TestClient) -> None:
    from api_support import LONG

    running = client.post("/v1/jobs", json=LONG).json()
    queued = client.post("/v1/jobs", json=WALK).json()
    poll_job(client, running["id"], until=("running",), timeout_s=30)
    pid_before = client.get("/readyz").json()["workers"][0]["pid"]
    r = client.delete(f"/v1/jobs/{queued['id']}")
    assert r.status_code == 200 and r.json()["state"] == "cancelled" and r.json()["attempts"] == 0
    r = client.delete(f"/v1/jobs/{running['id']}")
    assert r.status_code == 200 and r.json()["state"] == "cancelled" and r.json()["attempts"] == 1
    assert client.delete(f"/v1/jobs/{running['id']}").json()["state"] == "cancelled"  # idempotent
    # the worker running it was killed and replaced, and the replacement works
    deadline = time.monotonic() + 60
    while not (ready := client.get("/readyz").json())["ready"]:
        assert time.monotonic() < deadline, ready
        time.sleep(0.2)
    assert ready["workers"][0]["pid"] != pid_before
    after = client.post("/v1/plans", json=WALK)
    assert after.status_code == 200 and after.json()["status"] == "optimal"
    for job_id in (running["id"], queued["id"]):
        final = client.get(f"/v1/jobs/{job_id}").json()
        assert final["state"] == "cancelled" and final["plan"] is None


def test_job_queue_bound(client: TestClient) -> None:
    """job_queue_size 3: with one job running and 3 queued, the next is refused with 503 + Retry-After."""
    from api_support import LONG

    ids = [client.post("/v1/jobs", json=LONG).json()["id"]]
    poll_job(client, ids[0], until=("running",), timeout_s=30)
    for _ in range(3):
        r = client.post("/v1/jobs", json=WALK)
        assert r.status_code == 202, r.text
        ids.append(r.json()["id"])
    r = client.post("/v1/jobs", json=WALK)
    problem = _problem(r, 503, "queue-full")
    assert int(r.headers["retry-after"]) >= 1 and problem["retry_after_s"] == int(r.headers["retry-after"])
    for job_id in ids:
        assert client.delete(f"/v1/jobs/{job_id}").status_code == 200


def test_deadline_stops_the_solve(client: TestClient, monkeypatch: pytest.MonkeyPatch) -> None:
    """A solve still running time_limit_s + solve_grace_s after it started: 504 (a job: failed), its worker
    replaced."""
    service = client.app.state.service  # type: ignore[attr-defined]
    tight = replace(service.settings, solve_grace_s=0.05, max_time_limit_s=0.05)
    monkeypatch.setattr(service, "settings", tight)
    monkeypatch.setattr(service.jobs, "settings", tight)
    r = client.post("/v1/plans", json={**WALK, "options": {"footsteps": 8}})
    problem = _problem(r, 504, "solve-deadline")
    assert "0.1 s" in problem["detail"]
    job = client.post("/v1/jobs", json={**WALK, "options": {"footsteps": 8}}).json()  # its deadline is stored
    monkeypatch.undo()
    failed = poll_job(client, job["id"])
    assert failed["state"] == "failed" and failed["plan"] is None and failed["attempts"] == 1
    assert failed["error"]["type"] == "/problems/solve-deadline" and failed["error"]["status"] == 504
    r = client.post("/v1/plans", json=WALK)  # waits for the replacement worker
    assert r.status_code == 200 and r.json()["status"] == "optimal"
