"""``GET /metrics``: the service's metrics in the Prometheus text format (prometheus-client).

Every metric is named ``gaitplan_...``. Why no multiprocess mode: the solver
workers are child processes that only plan; every observation is made in the
one server process (each outcome reaches it through the worker's pipe), and
the state gauges (queue depth, workers, jobs by state) are read at scrape
time from the pool and from the job database, so they are right however many
``--workers`` there are and across restarts (jobs by state count the
database's rows, not events seen since start-up). A second uvicorn process
on the same database is refused (its lock file), so one registry per server
is the whole truth. Each app has its own :class:`CollectorRegistry`.
"""

from __future__ import annotations

from typing import Any

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, generate_latest
from prometheus_client.exposition import CONTENT_TYPE_PLAIN_0_0_4

from planner import __version__

CONTENT_TYPE = CONTENT_TYPE_PLAIN_0_0_4  # the text format every Prometheus reads
PLAN_STATUSES = ("optimal", "feasible", "infeasible", "timeout")
OUTCOMES = ("plan", "invalid", "error", "cancelled", "deadline", "crashed", "shutdown")
JOB_STATES = ("queued", "running", "done", "failed", "cancelled")
WORKER_STATES = ("starting", "idle", "busy", "dead")
RESTART_REASONS = ("crash", "cancel", "deadline")
DELETE_REASONS = ("ttl", "max_jobs")
_SOLVE_BUCKETS = (0.1, 0.25, 0.5, 1.0, 2.0, 3.0, 5.0, 7.5, 10.0, 15.0, 20.0, 30.0, 60.0, 120.0, 300.0)
_WAIT_BUCKETS = (0.001, 0.01, 0.05, 0.1, 0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 30.0, 60.0, 300.0, 1800.0)
_HTTP_BUCKETS = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 180.0)


class Metrics:
    """The service's metrics, in their own registry."""

    def __init__(self) -> None:
        r = self.registry = CollectorRegistry(auto_describe=True)
        self.requests = Counter("gaitplan_http_requests", "HTTP requests answered, by route template, method "
                                "and status code", ["route", "method", "status"], registry=r)
        self.request_seconds = Histogram("gaitplan_http_request_duration_seconds", "time to answer an HTTP "
                                         "request, by route template and method", ["route", "method"],
                                         buckets=_HTTP_BUCKETS, registry=r)
        self.solve_seconds = Histogram("gaitplan_solve_duration_seconds", "wall time of a solve on a worker "
                                       "(model, MILP, conic stage, verifier), by kind (request or job)", ["kind"],
                                       buckets=_SOLVE_BUCKETS, registry=r)
        self.queue_wait_seconds = Histogram("gaitplan_queue_wait_seconds", "time a solve waited for a worker "
                                            "before it started, by kind (request or job)", ["kind"],
                                            buckets=_WAIT_BUCKETS, registry=r)
        self.plans = Counter("gaitplan_plans", "plans made, by plan status", ["status"], registry=r)
        self.solves = Counter("gaitplan_solves", "solves ended, by kind and outcome (plan, invalid, error, "
                              "cancelled, deadline, crashed, shutdown)", ["kind", "outcome"], registry=r)
        self.worker_restarts = Counter("gaitplan_worker_restarts", "solver worker processes replaced, by reason "
                                       "(crash: died by itself; cancel: a running job was cancelled; deadline: a "
                                       "solve ran past its time limit plus grace)", ["reason"], registry=r)
        self.jobs_deleted = Counter("gaitplan_jobs_deleted", "finished jobs deleted from the job database, by "
                                    "reason (ttl: older than GAITPLAN_JOB_TTL_S; max_jobs: over GAITPLAN_MAX_JOBS)",
                                    ["reason"], registry=r)
        self.auth_failures = Counter("gaitplan_auth_failures", "requests refused with 401, by reason (missing "
                                     "or invalid API key)", ["reason"], registry=r)
        self.queue_depth = Gauge("gaitplan_queue_depth", "solves waiting for a worker, by queue (requests, jobs)",
                                 ["queue"], registry=r)
        self.running = Gauge("gaitplan_running_solves", "solves running on a worker now", registry=r)
        self.workers = Gauge("gaitplan_workers", "solver worker processes, by state", ["state"], registry=r)
        self.jobs = Gauge("gaitplan_jobs", "jobs in the job database, by state", ["state"], registry=r)
        self.store_bytes = Gauge("gaitplan_job_store_bytes", "size of the job database on disk (with its "
                                 "write-ahead log), bytes", registry=r)
        self.info = Gauge("gaitplan_build_info", "the gaitplan version serving", ["version"], registry=r)
        self.info.labels(version=__version__).set(1)
        for status in PLAN_STATUSES:  # every series exists from the start (a rate of 0 is a rate)
            self.plans.labels(status=status)
        for kind in ("request", "job"):
            self.solve_seconds.labels(kind=kind)
            self.queue_wait_seconds.labels(kind=kind)
            for outcome in OUTCOMES:
                self.solves.labels(kind=kind, outcome=outcome)
        for reason in RESTART_REASONS:
            self.worker_restarts.labels(reason=reason)
        for reason in DELETE_REASONS:
            self.jobs_deleted.labels(reason=reason)
        for reason in ("missing", "invalid"):
            self.auth_failures.labels(reason=reason)

    # ---------------------------------------------------------------- observations
    def request(self, route: str, method: str, status: int, seconds: float) -> None:
        self.requests.labels(route=route, method=method, status=str(status)).inc()
        self.request_seconds.labels(route=route, method=method).observe(seconds)

    def outcome(self, kind: str, outcome: str, plan_status: str | None, started: bool, wait_s: float,
                run_s: float) -> None:
        """A solve ended (called by the pool)."""
        self.solves.labels(kind=kind, outcome=outcome).inc()
        if started:
            self.queue_wait_seconds.labels(kind=kind).observe(wait_s)
            if outcome not in ("cancelled", "shutdown"):
                self.solve_seconds.labels(kind=kind).observe(run_s)
        if outcome == "plan" and plan_status:
            self.plans.labels(status=plan_status).inc()

    def restart(self, reason: str) -> None:
        self.worker_restarts.labels(reason=reason).inc()

    def deleted(self, counts: dict[str, int]) -> None:
        for reason, n in counts.items():
            if n:
                self.jobs_deleted.labels(reason=reason).inc(n)

    # ---------------------------------------------------------------- scrape
    def render(self, pool: Any, job_counts: dict[str, int], store_bytes: int | None) -> bytes:
        """The exposition text, with the state gauges read now."""
        self.queue_depth.labels(queue="requests").set(pool.waiting_requests)
        self.queue_depth.labels(queue="jobs").set(pool.waiting_jobs)
        self.running.set(pool.running)
        states = [w["state"] for w in pool.workers()]
        for state in WORKER_STATES:
            self.workers.labels(state=state).set(states.count(state))
        for state in JOB_STATES:
            self.jobs.labels(state=state).set(job_counts.get(state, 0))
        if store_bytes is not None:
            self.store_bytes.set(store_bytes)
        return generate_latest(self.registry)
