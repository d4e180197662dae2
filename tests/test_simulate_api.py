"""GET /v1/jobs/{id}/simulation: a physics rollout of a done job's plan, run as a job."""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import pytest
from api_support import WALK, poll_job
from fastapi.testclient import TestClient

from api.app import create_app
from api.settings import Settings
from api.simulation import simulation_job_id


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    tmp = tmp_path_factory.mktemp("api_sim")
    settings = Settings.from_env({}, workers=1, queue_size=2, job_queue_size=3, db=str(tmp / "jobs.sqlite3"),
                                 max_time_limit_s=30.0, solve_grace_s=60.0)
    with TestClient(create_app(settings), raise_server_exceptions=False) as c:
        deadline = time.monotonic() + 60
        while c.get("/readyz").status_code != 200:
            assert time.monotonic() < deadline, c.get("/readyz").json()
            time.sleep(0.2)
        yield c


def _problem(r: Any, status: int) -> dict[str, Any]:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    body: dict[str, Any] = r.json()
    return body


def test_simulation_of_a_done_job(client: TestClient) -> None:
    job = client.post("/v1/jobs", json=WALK).json()
    done = poll_job(client, job["id"])
    assert done["state"] == "done" and done["plan"]["trajectory"] is not None
    url = f"/v1/jobs/{job['id']}/simulation"
    first = client.get(url)
    assert first.status_code == 202, first.text
    assert first.headers["location"] == url and "retry-after" in first.headers
    assert first.json()["simulation_job"] == simulation_job_id(job["id"])
    deadline = time.monotonic() + 120
    while True:
        r = client.get(url)
        if r.status_code != 202:
            break
        assert time.monotonic() < deadline, r.json()
        time.sleep(0.3)
    assert r.status_code == 200, r.text
    report = r.json()
    assert report["fell"] is False and report["com_error_max_m"] <= 0.05
    assert report["robot"] == "hyq" and report["terrain"] == "flat" and "series" in report
    # the rollout is a stored job: asking again answers the same report, it is not run twice
    again = client.get(url)
    assert again.status_code == 200 and again.json()["wall_s"] == report["wall_s"]
    sim_job = client.get(f"/v1/jobs/{simulation_job_id(job['id'])}").json()
    assert sim_job["state"] == "done" and sim_job["attempts"] == 1


def test_simulation_refused(client: TestClient) -> None:
    _problem(client.get("/v1/jobs/0123456789abcdef0123456789abcdef/simulation"), 404)
    job = client.post("/v1/jobs", json={**WALK, "goal": {"xy": [40.0, 0.0]}}).json()
    poll_job(client, job["id"])
    assert "no motion" in _problem(client.get(f"/v1/jobs/{job['id']}/simulation"), 409)["detail"]
