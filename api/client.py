"""A Python client of the gaitplan HTTP service (httpx).

::

    from api.client import Client

    with Client("http://robot.local:8000", api_key="...") as gp:
        plan = gp.plan("flat", robot="hyq", gait="walk", goal=(0.4, 0.0), options={"footsteps": 8})
        print(plan["status"], plan["verification"]["passed"])

        again = gp.replan(plan, 1.0, terrain="flat", goal=(0.45, 0.0))   # or a done job's id
        print(again["stats"]["replan_path"])

        job = gp.submit("roof", gait="free")
        done = gp.wait(job["id"], timeout_s=120)   # the job, once done, failed or cancelled
        print(done["state"], done["plan"]["status"] if done["plan"] else done["error"]["detail"])

Every error answer raises an :class:`ApiError` subclass chosen by its status
code (:class:`InvalidInput` for 422, :class:`NotFound` for 404, ...) that
carries the server's RFC 9457 problem details (``problem``, and ``type``,
``title``, ``detail``, ``field``, ``request_id`` as attributes). A 503 (queue
full, server starting or shutting down) is retried after its ``Retry-After``
seconds, at most ``max_retries`` times and never waiting more than
``max_retry_wait_s`` at once; a 503 is an answer given before any work was
accepted, so retrying it never plans twice. The API key, when given (or in
``GAITPLAN_API_KEY``), is sent as ``Authorization: Bearer <key>``.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import httpx

FINISHED = ("done", "failed", "cancelled")
Pose = Sequence[float] | Mapping[str, Any]


class ApiError(Exception):
    """An error answer of the service, with its problem details."""

    def __init__(self, status: int, problem: dict[str, Any], method: str = "", url: str = "") -> None:
        self.status = status
        self.problem = problem
        self.type = str(problem.get("type", ""))
        self.title = str(problem.get("title", ""))
        self.detail = str(problem.get("detail", ""))
        self.field: str | None = problem.get("field")
        self.request_id: str | None = problem.get("request_id")
        self.method, self.url = method, url
        where = f" ({self.field})" if self.field and self.field not in self.detail else ""
        super().__init__(f"{status} {self.title or 'error'}: {self.detail}{where}")


class BadRequest(ApiError):
    """400: the body is not valid JSON."""


class Unauthorized(ApiError):
    """401: no API key, or one the server does not accept."""


class NotFound(ApiError):
    """404: no such job, terrain or resource."""


class Conflict(ApiError):
    """409: e.g. cancelling a finished job, viewing a job without a plan."""


class PayloadTooLarge(ApiError):
    """413: the body is over the server's size limit."""


class UnsupportedMediaType(ApiError):
    """415: the body is not application/json."""


class InvalidInput(ApiError):
    """422: a value cannot be used; ``field`` names it, ``detail`` says why."""


class ServiceUnavailable(ApiError):
    """503 after the retries: the queue stayed full (``retry_after_s`` is the server's last advice)."""

    def __init__(self, status: int, problem: dict[str, Any], method: str = "", url: str = "",
                 retry_after_s: float | None = None) -> None:
        super().__init__(status, problem, method, url)
        self.retry_after_s = retry_after_s


class SolveDeadline(ApiError):
    """504: the solve ran past the server's time limit plus grace and was stopped."""


class ServerError(ApiError):
    """500 or another 5xx: the server failed; ``request_id`` finds it in the server's log."""


class WaitTimeout(TimeoutError):
    """:meth:`Client.wait` ran out of time; ``job`` is the job as last seen."""

    def __init__(self, job: dict[str, Any], timeout_s: float) -> None:
        super().__init__(f"job {job.get('id')} still {job.get('state')} after {timeout_s:g} s")
        self.job = job


_ERRORS: dict[int, type[ApiError]] = {400: BadRequest, 401: Unauthorized, 404: NotFound, 409: Conflict,
                                      413: PayloadTooLarge, 415: UnsupportedMediaType, 422: InvalidInput,
                                      503: ServiceUnavailable, 504: SolveDeadline}


def _pose(value: Pose | None) -> dict[str, Any] | None:
    if value is None:
        return None
    if isinstance(value, Mapping):
        return dict(value)
    values = [float(v) for v in value]
    if len(values) not in (2, 3):
        raise ValueError(f"a pose is (x, y) or (x, y, yaw), got {len(values)} numbers")
    return {"xy": values[:2], "yaw": values[2] if len(values) == 3 else 0.0}


def request_body(terrain: str | Mapping[str, Any], robot: str | None = None, gait: str | None = None,
                 start: Pose | None = None, goal: Pose | None = None,
                 options: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The JSON body of ``POST /v1/plans`` and ``POST /v1/jobs`` (what is None is left out: the terrain's
    task gives it). ``terrain`` is a bundled name or a terrain in the terrain contract; poses are
    ``(x, y[, yaw])`` or ``{"xy": [x, y], "yaw": yaw}``."""
    body: dict[str, Any] = {"terrain": terrain if isinstance(terrain, str) else dict(terrain)}
    for name, value in (("robot", robot), ("gait", gait), ("start", _pose(start)), ("goal", _pose(goal)),
                        ("options", None if options is None else dict(options))):
        if value is not None:
            body[name] = value
    return body


class Client:
    """The gaitplan service at ``base_url`` (e.g. ``http://127.0.0.1:8000``).

    Args:
        api_key: sent as ``Authorization: Bearer <key>``; default ``GAITPLAN_API_KEY`` from the
            environment, if set.
        timeout_s: HTTP timeout of one request, seconds; ``plan`` waits for the solve, so keep it
            above the server's time limit plus grace.
        max_retries: how many times a 503 is retried (0: never).
        max_retry_wait_s: the longest wait before one retry, whatever ``Retry-After`` says.
        transport: an httpx transport (tests, or a Unix socket).
        sleep: the function that waits between retries and polls (``time.sleep``).
    """

    def __init__(self, base_url: str = "http://127.0.0.1:8000", api_key: str | None = None,
                 timeout_s: float = 300.0, max_retries: int = 3, max_retry_wait_s: float = 30.0,
                 transport: httpx.BaseTransport | None = None, sleep: Callable[[float], None] = time.sleep) -> None:
        if max_retries < 0:
            raise ValueError("max_retries must be 0 or more")
        key = api_key if api_key is not None else os.environ.get("GAITPLAN_API_KEY") or None
        headers = {"Accept": "application/json"}
        if key:
            headers["Authorization"] = f"Bearer {key}"
        self.max_retries = max_retries
        self.max_retry_wait_s = max_retry_wait_s
        self.retries = 0  # 503 answers retried over this client's life
        self._sleep = sleep
        self._http = httpx.Client(base_url=base_url.rstrip("/"), headers=headers, timeout=timeout_s,
                                  transport=transport)

    # ---------------------------------------------------------------- plumbing
    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _request(self, method: str, path: str, json: Any = None) -> httpx.Response:
        attempt = 0
        while True:
            r = self._http.request(method, path, json=json)
            if r.status_code != 503 or attempt >= self.max_retries:
                break
            attempt += 1
            self.retries += 1
            self._sleep(min(self.max_retry_wait_s, _retry_after(r)))
        if r.status_code >= 400:
            raise _error(r)
        return r

    # ---------------------------------------------------------------- the API
    def plan(self, terrain: str | Mapping[str, Any], robot: str | None = None, gait: str | None = None,
             start: Pose | None = None, goal: Pose | None = None,
             options: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """``POST /v1/plans``: solve and return the plan (the plan contract), whatever its status
        (``infeasible`` and ``timeout`` are plans too, with a ``message``)."""
        body = request_body(terrain, robot, gait, start, goal, options)
        result: dict[str, Any] = self._request("POST", "/v1/plans", json=body).json()
        return result

    def submit(self, terrain: str | Mapping[str, Any], robot: str | None = None, gait: str | None = None,
               start: Pose | None = None, goal: Pose | None = None,
               options: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """``POST /v1/jobs``: accept a planning job (stored before the answer); returns the job."""
        body = request_body(terrain, robot, gait, start, goal, options)
        job: dict[str, Any] = self._request("POST", "/v1/jobs", json=body).json()
        return job

    def replan(self, previous: str | Mapping[str, Any] | Any, at_time_s: float,
               terrain: str | Mapping[str, Any] | None = None, goal: Pose | None = None,
               robot: str | None = None, gait: str | None = None, options: Mapping[str, Any] | None = None,
               state: Mapping[str, Any] | Any = None, **more_options: Any) -> dict[str, Any]:
        """``POST /v1/plans`` with ``replan``: plan again from the state of ``previous`` at ``at_time_s``
        (or from ``state``, the robot's measured state there: a :class:`planner.state.StartState`
        or its dict form).

        ``previous`` is a :class:`planner.plan.Plan`, a plan dict (the plan contract, e.g. what
        :meth:`plan` returned) or the id of a done job. ``terrain`` is the terrain to plan on
        (default: the one the previous plan names; only bundled names can be sent that way, an
        inline terrain must be given). ``goal`` moves the goal; options go in ``options`` or as
        keywords (``time_limit_s=5``). Returns the new plan; its ``stats.replan_path`` says how it
        was found."""
        body = request_body(terrain if terrain is not None else _previous_terrain(previous), robot, gait,
                            None, goal, {**(options or {}), **more_options} or None)
        body["replan"] = {"at_time_s": float(at_time_s), **_previous_ref(previous)}
        if state is not None:
            body["replan"]["state"] = state.to_dict() if hasattr(state, "to_dict") else dict(state)
        result: dict[str, Any] = self._request("POST", "/v1/plans", json=body).json()
        return result

    def job(self, job_id: str) -> dict[str, Any]:
        """``GET /v1/jobs/{id}``: the job (``state``, ``attempts``, times, ``plan`` when done, ``error``)."""
        job: dict[str, Any] = self._request("GET", f"/v1/jobs/{job_id}").json()
        return job

    def wait(self, job_id: str, timeout_s: float = 300.0, poll_s: float = 0.5) -> dict[str, Any]:
        """Poll the job until it is done, failed or cancelled; returns it. :class:`WaitTimeout` after
        ``timeout_s`` seconds (the job goes on on the server)."""
        deadline = time.monotonic() + timeout_s
        while True:
            job = self.job(job_id)
            if job["state"] in FINISHED:
                return job
            left = deadline - time.monotonic()
            if left <= 0:
                raise WaitTimeout(job, timeout_s)
            self._sleep(min(poll_s, left))

    def cancel(self, job_id: str) -> dict[str, Any]:
        """``DELETE /v1/jobs/{id}``: cancel a queued or running job; returns it, now ``cancelled``.
        :class:`Conflict` if it already finished."""
        job: dict[str, Any] = self._request("DELETE", f"/v1/jobs/{job_id}").json()
        return job

    def ready(self) -> bool:
        """``GET /readyz`` answers 200 (never raises for a 503: that means "not yet")."""
        return self._http.get("/readyz").status_code == 200


def _previous_ref(previous: Any) -> dict[str, Any]:
    """``{"previous": plan dict}`` or ``{"previous_job": id}`` of a Plan, a plan dict or a job id."""
    if isinstance(previous, str):
        return {"previous_job": previous}
    if isinstance(previous, Mapping):
        return {"previous": dict(previous)}
    to_json = getattr(previous, "to_json", None)
    if callable(to_json):  # a planner.plan.Plan: its JSON form, as the plan contract says
        return {"previous": json.loads(to_json())}
    raise TypeError(f"previous must be a Plan, a plan dict or a job id, not {type(previous).__name__}")


def _previous_terrain(previous: Any) -> str:
    name = previous.get("terrain") if isinstance(previous, Mapping) else getattr(previous, "terrain", None)
    if not isinstance(name, str) or not name:
        raise ValueError("give terrain= (the terrain the previous plan was made on)")
    return name


def _retry_after(r: httpx.Response) -> float:
    value = r.headers.get("retry-after", "")
    try:
        return max(0.0, float(value))
    except ValueError:
        return 1.0  # no (or an HTTP-date) Retry-After: a short pause


def _error(r: httpx.Response) -> ApiError:
    try:
        body = r.json()
    except ValueError:
        body = None
    problem: dict[str, Any] = body if isinstance(body, dict) else {
        "status": r.status_code, "title": r.reason_phrase, "detail": r.text[:500]}
    method, url = r.request.method, str(r.request.url)
    if r.status_code == 503:
        return ServiceUnavailable(r.status_code, problem, method, url, retry_after_s=_retry_after(r))
    kind = _ERRORS.get(r.status_code, ServerError if r.status_code >= 500 else ApiError)
    return kind(r.status_code, problem, method, url)
