"""The service behind the routes: settings, worker pool, job store, in one object.

:class:`Service` is created by the app's lifespan and handed to routes as a
FastAPI dependency. It validates a request in the web process (the same
:func:`api.translate.build_problem` the worker runs, so bad input is a 422
before any work is accepted), runs synchronous solves on the pool and
delegates jobs to :class:`api.jobs.JobService`.
"""

from __future__ import annotations

import asyncio
import logging
import re
import uuid
from typing import Any

from planner.errors import InvalidInputError

from .jobs import JobService, outcome_problem
from .metrics import Metrics
from .pool import Outcome, Pool, QueueFull, Task
from .problems import ApiProblem
from .schemas import PlanRequest
from .settings import Settings
from .store import JobStore
from .translate import input_problem, to_payload

log = logging.getLogger("gaitplan.api")
_JOB_ID = re.compile(r"^[0-9a-f]{32}$")


class Service:
    """Everything a route needs; ``start()`` and ``stop()`` bracket the app's life."""

    def __init__(self, settings: Settings, metrics: Metrics | None = None) -> None:
        self.settings = settings
        self.store: JobStore | None = None
        self.pool = Pool(settings.workers, settings.queue_size, settings.retry_after_s)
        self.metrics = metrics or Metrics()
        self.pool.on_outcome = self._observe
        self.pool.on_restart = self.metrics.restart
        self.jobs: JobService | None = None
        self._warm: asyncio.Task[None] | None = None

    def _observe(self, task: Task, outcome: Outcome, plan_status: str | None) -> None:
        self.metrics.outcome(task.kind, outcome.kind, plan_status, task.started is not None, outcome.wait_s,
                             outcome.run_s)

    async def metrics_text(self) -> bytes:
        """The Prometheus exposition, jobs by state counted in the database now."""
        counts: dict[str, int] = {}
        size: int | None = None
        if self.jobs is not None and self.store is not None:
            counts = await self.jobs.counts()
            size = self.store.size_bytes()
        return self.metrics.render(self.pool, counts, size)

    async def start(self) -> None:
        self.store = JobStore(self.settings.db)
        await self.pool.start()
        self.jobs = JobService(self.store, self.pool, self.settings, metrics=self.metrics)
        await self.jobs.start()
        self._warm = asyncio.create_task(asyncio.to_thread(_warm_up))  # not awaited: start answering now
        log.info("service started", extra={"workers": self.settings.workers, "db": str(self.store.path),
                                           "queue_size": self.settings.queue_size,
                                           "job_queue_size": self.settings.job_queue_size,
                                           "job_ttl_s": self.settings.job_ttl_s,
                                           "max_jobs": self.settings.max_jobs})

    async def stop(self) -> None:
        await self.pool.close()
        if self._warm is not None:
            await asyncio.gather(self._warm, return_exceptions=True)
        if self.jobs is not None:
            await self.jobs.close()
        if self.store is not None:
            self.store.close()
        log.info("service stopped")

    # ---------------------------------------------------------------- requests
    async def payload(self, req: PlanRequest) -> dict[str, Any]:
        """The canonical payload of a request, validated like the worker will (422 otherwise)."""
        payload = to_payload(req, self.settings)
        from .translate import build_problem, replan_arguments

        if payload.get("replan") and payload["replan"].get("previous_job"):
            payload["replan"]["previous"] = await self._previous_job_plan(payload["replan"]["previous_job"])
        try:
            await asyncio.to_thread(replan_arguments if payload.get("replan") else build_problem, payload)
        except InvalidInputError as exc:
            raise input_problem(exc, payload) from None
        return payload

    async def _previous_job_plan(self, job_id: str) -> dict[str, Any]:
        """The plan of a done job, for ``replan.previous_job`` (404 unknown job, 409 no plan with motion)."""
        where: dict[str, Any] = {"field": "replan.previous_job", "pointer": "/replan/previous_job",
                                 "source": "request"}
        job = None
        if self.jobs is not None and _JOB_ID.match(job_id):
            job = await self.jobs.get(job_id)
        if job is None:
            raise ApiProblem(404, "not-found", f"replan.previous_job: no job {job_id[:80]!r}", **where)
        plan = job.get("plan")
        if job["state"] != "done" or not plan:
            raise ApiProblem(409, "conflict", f"replan.previous_job: job {job_id} is {job['state']}, not done: "
                             "wait for it (GET /v1/jobs/{id}) before replanning from it", **where)
        if plan.get("trajectory") is None:
            raise ApiProblem(409, "conflict", f"replan.previous_job: job {job_id}'s plan is {plan.get('status')}, "
                             "with no motion to replan from", **where)
        result: dict[str, Any] = plan
        return result

    async def solve(self, payload: dict[str, Any], request_id: str) -> str:
        """Solve on the pool; returns the plan JSON text, or raises ApiProblem."""
        limit = float(payload["options"]["time_limit_s"])
        task = self.pool.new_task(uuid.uuid4().hex, payload, limit + self.settings.solve_grace_s, "request",
                                  request_id=request_id)
        try:
            self.pool.submit_request(task)
        except QueueFull as exc:
            raise queue_full(exc) from None
        try:
            outcome: Outcome = await asyncio.shield(task.future)
        except asyncio.CancelledError:  # the client went away: free the worker
            self.pool.cancel(task.id)
            raise
        if outcome.kind == "plan" and outcome.plan_json is not None:
            return outcome.plan_json
        status, slug, detail = outcome_problem(outcome)
        info = outcome.info or {}
        raise ApiProblem(status, slug, detail, field=info.get("field"), pointer=info.get("pointer"),
                         source=info.get("source"))

    def readiness(self) -> dict[str, Any]:
        ready, why = self.pool.ready()
        database = self.store.ping() if self.store is not None else "not open"
        if database != "ok":
            ready, why = False, f"database {database}"
        return {"ready": ready, "detail": why, "workers": self.pool.workers(), "running": self.pool.running,
                "waiting_requests": self.pool.waiting_requests, "queued_jobs": self.pool.waiting_jobs,
                "database": database}


def queue_full(exc: QueueFull) -> ApiProblem:
    return ApiProblem(503, "queue-full", f"the server is at capacity ({exc.what}); retry in "
                      f"{exc.retry_after_s} s", headers={"Retry-After": str(exc.retry_after_s)},
                      retry_after_s=exc.retry_after_s)


def _warm_up() -> None:
    """Load the bundled robots once, so the first request's validation is not slow."""
    from planner.robot import bundled_robots, load_robot

    for name in bundled_robots():
        try:
            load_robot(name)
        except InvalidInputError:
            log.exception("bundled robot does not load", extra={"robot": name})
