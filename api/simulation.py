"""``GET /v1/jobs/{id}/simulation``: the physics rollout of a finished job's plan, run as a job.

The first GET of a done job with a motion stores a simulation job (its id derived
from the planning job's, so every later GET finds it) and answers 202; GETs answer
202 while it is queued or running, then 200 with the rollout report (the JSON of
:class:`planner.simulate.Report`, as ``gaitplan simulate`` writes it). The simulation
job is a job like the others: stored in SQLite before the answer, run by the same
worker pool, recovered after a restart, visible at ``/v1/jobs/{simulation id}``
(its ``plan`` field holds the report). A job that is not done, or whose plan has no
motion, answers 409; an unknown job 404.
"""

from __future__ import annotations

import json
import sqlite3
import uuid
from typing import Any

from fastapi.responses import JSONResponse

from .jobs import JobService
from .pool import QueueFull
from .problems import ApiProblem

_NAMESPACE = uuid.UUID("5b0e6f3c-2f7e-4a53-9d1e-6f1f4f3c9a10")
_BASE_BUDGET_S = 60.0
_BUDGET_PER_PLAN_S = 10.0  # wall seconds allowed per second of plan (rollouts run near real time)


def simulation_job_id(job_id: str) -> str:
    """The id of the simulation job of planning job ``job_id`` (32 hex digits, like every job id)."""
    return uuid.uuid5(_NAMESPACE, job_id).hex


def simulation_payload(job: dict[str, Any]) -> dict[str, Any]:
    """The worker payload of the rollout of ``job``'s plan on ``job``'s terrain."""
    plan = job["plan"]
    duration = float(plan["trajectory"]["time"][-1])
    return {"simulate": {"job": job["id"], "plan": plan}, "terrain": job["payload"]["terrain"],
            "options": {"time_limit_s": _BASE_BUDGET_S + _BUDGET_PER_PLAN_S * duration}}


def run_simulation(payload: dict[str, Any]) -> str:
    """Worker side: the report JSON text of the rollout a simulation payload asks for."""
    from planner.plan import plan_from_dict
    from planner.robot import load_robot
    from planner.simulate import simulate

    from .translate import terrain_of

    plan = plan_from_dict(payload["simulate"]["plan"], source="job plan")
    report = simulate(plan, terrain_of(payload), load_robot(plan.robot_name))
    return json.dumps(report.to_dict(), allow_nan=False)


def _pending(sim: dict[str, Any], job_id: str) -> JSONResponse:
    body = {"state": sim["state"], "job": job_id, "simulation_job": sim["id"], "created_at": sim["created_at"],
            "started_at": sim["started_at"],
            "links": {"self": f"/v1/jobs/{job_id}/simulation", "simulation_job": f"/v1/jobs/{sim['id']}"}}
    return JSONResponse(body, status_code=202, headers={"Location": f"/v1/jobs/{job_id}/simulation",
                                                          "Retry-After": "2"})


async def simulation_response(jobs: JobService, job_id: str, request_id: str) -> JSONResponse:
    """The answer of ``GET /v1/jobs/{job_id}/simulation`` (see the module docstring)."""
    job = await jobs.get(job_id)
    if job is None:
        raise ApiProblem(404, "not-found", f"no job {job_id!r}")
    if "simulate" in job["payload"]:
        raise ApiProblem(409, "conflict", f"job {job_id} is itself a simulation; ask its planning job "
                         f"/v1/jobs/{job['payload']['simulate']['job']}/simulation")
    plan = job.get("plan")
    if job["state"] != "done" or not plan or plan.get("trajectory") is None:
        why = f"the job is {job['state']}" if job["state"] != "done" else \
            f"the plan is {plan.get('status') if plan else 'missing'}, with no motion to simulate"
        raise ApiProblem(409, "conflict", f"nothing to simulate: {why}")
    sim_id = simulation_job_id(job_id)
    sim = await jobs.get(sim_id)
    if sim is None:
        try:
            sim = await jobs.submit(simulation_payload(job), request_id, job_id=sim_id)
        except sqlite3.IntegrityError:  # another GET created it just now
            sim = await jobs.get(sim_id)
        except QueueFull as exc:
            from .service import queue_full

            raise queue_full(exc) from None
        assert sim is not None
    if sim["state"] == "done" and sim.get("plan") is not None:
        return JSONResponse(sim["plan"])
    if sim["state"] in ("failed", "cancelled"):
        error = sim.get("error") or {}
        raise ApiProblem(int(error.get("status", 500)), str(error.get("type", "/problems/internal-error")).rsplit(
            "/", 1)[-1], f"the simulation job {sim_id} {sim['state']}: {error.get('detail', '')}")
    return _pending(sim, job_id)
