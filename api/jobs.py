"""Durable jobs: the job store (SQLite) and the worker pool, kept in step.

A job's life: ``POST /v1/jobs`` commits a ``queued`` row, then queues a pool
task; the pool starting it marks it ``running`` (attempts + 1); its outcome
writes ``done`` (a plan, whatever its status) or ``failed`` (no plan: deadline,
crash, planner error), once, by a guarded update. ``DELETE`` writes
``cancelled`` first, then stops the task: dropped from the queue, or its
worker process killed and replaced. A server stopped (killed or shut down)
leaves ``running`` rows; the next start puts them back in the queue, with
the ``queued`` ones, oldest first. So every accepted job finishes exactly
once, and a finished result is never computed again.

All store calls run on one thread, in submission order.
"""

from __future__ import annotations

import asyncio
import functools
import logging
import uuid
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from .pool import Outcome, Pool, QueueFull, Task
from .problems import ApiProblem, problem_body
from .settings import Settings
from .store import FINISHED, JobStore

log = logging.getLogger("gaitplan.api.jobs")


def outcome_problem(outcome: Outcome) -> tuple[int, str, str]:
    """(status, problem slug, detail) of an outcome that has no plan."""
    if outcome.kind == "invalid":
        return 422, "invalid-input", outcome.message
    if outcome.kind == "deadline":
        return 504, "solve-deadline", f"the solve was stopped: {outcome.message}"
    if outcome.kind == "crashed":
        return 500, "worker-crashed", outcome.message
    if outcome.kind == "shutdown":
        return 503, "shutting-down", "the server shut down before the solve finished"
    if outcome.kind == "cancelled":
        return 409, "conflict", outcome.message or "cancelled"
    return 500, "internal-error", "the planner raised an unexpected error; the server log has it under this " \
        "request's request_id"


class JobService:
    """Jobs over a :class:`JobStore` and a :class:`Pool`."""

    def __init__(self, store: JobStore, pool: Pool, settings: Settings, metrics: Any = None) -> None:
        self.store = store
        self.pool = pool
        self.settings = settings
        self.metrics = metrics
        self._db_thread = ThreadPoolExecutor(1, thread_name_prefix="gaitplan-db")
        self._pending_writes: set[asyncio.Future[Any]] = set()
        self._pruner: asyncio.Task[None] | None = None

    async def _db(self, fn: Any, *args: Any) -> Any:
        return await asyncio.get_running_loop().run_in_executor(self._db_thread, fn, *args)

    def _db_later(self, fn: Any, *args: Any) -> None:
        """Run a store write on the store thread without waiting (its order is kept)."""
        fut = asyncio.get_running_loop().run_in_executor(self._db_thread, fn, *args)
        self._pending_writes.add(fut)

        def done(f: asyncio.Future[Any]) -> None:
            self._pending_writes.discard(f)
            if not f.cancelled() and f.exception() is not None:
                log.error("job store write failed", exc_info=f.exception())

        fut.add_done_callback(done)

    async def start(self) -> int:
        """Queue what a previous server left unfinished; returns how many."""
        jobs = await self._db(self.store.recover)
        for job in jobs:
            self._enqueue(job)
        if jobs:
            log.info("jobs recovered", extra={"jobs": len(jobs)})
        await self._db(self._prune)
        self._pruner = asyncio.create_task(self._prune_every(min(60.0, max(1.0, self.settings.job_ttl_s / 10))))
        return len(jobs)

    # ---------------------------------------------------------------- retention
    def _prune(self) -> dict[str, int]:
        """Delete the finished jobs past GAITPLAN_JOB_TTL_S or GAITPLAN_MAX_JOBS (runs on the store thread)."""
        deleted = self.store.prune(self.settings.job_ttl_s, self.settings.max_jobs)
        if any(deleted.values()):
            log.info("jobs deleted", extra={"expired": deleted["ttl"], "over_max_jobs": deleted["max_jobs"],
                                            "job_ttl_s": self.settings.job_ttl_s,
                                            "max_jobs": self.settings.max_jobs})
            if self.metrics is not None:
                self.metrics.deleted(deleted)
        return deleted

    async def _prune_every(self, interval_s: float) -> None:
        """Finished jobs also expire while nothing happens."""
        while True:
            await asyncio.sleep(interval_s)
            try:
                await self._db(self._prune)
            except Exception:
                log.exception("job retention failed")

    async def close(self) -> None:
        if self._pruner is not None:
            self._pruner.cancel()
            await asyncio.gather(self._pruner, return_exceptions=True)
        if self._pending_writes:
            await asyncio.gather(*list(self._pending_writes), return_exceptions=True)
        self._db_thread.shutdown(wait=True)

    async def submit(self, payload: dict[str, Any], request_id: str, job_id: str | None = None) -> dict[str, Any]:
        """Accept a job (commit it, then queue it), or raise QueueFull; ``job_id`` default: a new uuid4."""
        if self.pool.waiting_jobs >= self.settings.job_queue_size:
            raise QueueFull(f"{self.pool.waiting_jobs} jobs queued, the limit is {self.settings.job_queue_size}",
                            self.pool.estimate_retry_after(self.pool.waiting_jobs))
        time_limit = float(payload["options"]["time_limit_s"])
        job = await self._db(self.store.insert, job_id or uuid.uuid4().hex, payload, time_limit,
                             time_limit + self.settings.solve_grace_s, request_id)
        self._enqueue(job)
        log.info("job accepted", extra={"job_id": job["id"], "time_limit_s": time_limit})
        self._db_later(self._prune)  # over GAITPLAN_MAX_JOBS now? the oldest finished job goes
        return job

    async def counts(self) -> dict[str, int]:
        """Jobs in the database by state (for the metrics)."""
        counts: dict[str, int] = await self._db(self.store.counts)
        return counts

    async def get(self, job_id: str) -> dict[str, Any] | None:
        return await self._db(self.store.get, job_id)

    async def cancel(self, job_id: str) -> dict[str, Any]:
        """Cancel a queued or running job; 404 if unknown, 409 if it already finished."""
        job = await self._db(self.store.get, job_id, False)
        if job is None:
            raise ApiProblem(404, "not-found", f"no job {job_id!r}")
        if job["state"] != "cancelled":
            error = problem_body(409, "conflict", "the job was cancelled (DELETE) before it finished")
            changed = job["state"] not in FINISHED and await self._db(self.store.finish, job_id, "cancelled",
                                                                      None, error)
            if not changed:
                job = await self._db(self.store.get, job_id, False)
                raise ApiProblem(409, "conflict", f"job {job_id} already finished ({job['state']}); "
                                 "nothing to cancel")
            stopped = self.pool.cancel(job_id)
            log.info("job cancelled", extra={"job_id": job_id, "was": job["state"], "task_stopped": stopped})
            self._db_later(self._prune)
        out = await self.get(job_id)
        assert out is not None
        return out

    def _enqueue(self, job: dict[str, Any]) -> None:
        task = self.pool.new_task(job["id"], job["payload"], float(job["deadline_s"]), "job",
                                  request_id=job.get("request_id") or "", on_start=self._on_start)
        task.future.add_done_callback(functools.partial(self._on_done, job["id"]))
        self.pool.submit_job(task)

    def _on_start(self, task: Task) -> None:
        self._db_later(self.store.mark_running, task.id)

    def _on_done(self, job_id: str, fut: asyncio.Future[Outcome]) -> None:
        if fut.cancelled():
            return
        outcome = fut.result()
        if outcome.kind == "shutdown":  # left queued/running: the next start runs it again
            return
        if outcome.kind == "cancelled":  # the DELETE already wrote it
            return
        if outcome.kind == "plan":
            self._db_later(self.store.finish, job_id, "done", outcome.plan_json, None)
        else:
            status, slug, detail = outcome_problem(outcome)
            extra = {k: v for k, v in (outcome.info or {}).items() if k in ("field", "pointer", "source")}
            self._db_later(self.store.finish, job_id, "failed", None, problem_body(status, slug, detail, **extra))
        self._db_later(self._prune)
