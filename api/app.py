"""The FastAPI application: routes that translate HTTP to the library and back.

``create_app(settings)`` builds the app; the planning itself is
:func:`planner.solve.plan`, run in worker processes (``api.pool``). Status
codes (the README's "HTTP service" has the table):

* ``POST /v1/plans``: 200 with the plan contract for every valid request,
  whatever the plan's status: ``infeasible`` and ``timeout`` are answers about
  the terrain and the robot, not errors of the request or the server (the
  ``X-Plan-Status`` header repeats the status). 400 malformed JSON, 413 body
  too large, 415 not JSON, 422 invalid input, 404 / 409 a ``replan.previous_job``
  unknown / not done, 503 queue full (Retry-After), 504 solve deadline exceeded.
* ``POST /v1/jobs``: 202 with the job and a Location; ``GET``: 200 or 404;
  ``DELETE``: 200 (cancelled), 404, 409 (already finished).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import re
import time
import uuid
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Annotated, Any

from fastapi import APIRouter, Body, Depends, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.utils import get_openapi
from fastapi.responses import HTMLResponse, JSONResponse, PlainTextResponse, Response
from starlette.datastructures import Headers, MutableHeaders
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from planner import __version__

from .auth import ENV_VAR as KEYS_ENV_VAR
from .auth import ApiKeys, challenge, is_protected
from .logs import request_id_var
from .metrics import CONTENT_TYPE as METRICS_CONTENT_TYPE
from .metrics import Metrics
from .pool import QueueFull
from .problems import (
    PROBLEM_MEDIA_TYPE,
    PROBLEM_TYPES,
    ApiProblem,
    ProblemDetail,
    json_pointer,
    problem_body,
    problem_responses,
)
from .schemas import (
    PLAN_REQUEST_EXAMPLES,
    UNION_TAGS,
    Health,
    JobOut,
    PlanOut,
    PlanRequest,
    Readiness,
    RobotOut,
    TerrainIn,
    TerrainSummary,
)
from .service import Service, queue_full
from .settings import Settings

log = logging.getLogger("gaitplan.api")
access_log = logging.getLogger("gaitplan.api.access")

_REQUEST_ID = re.compile(r"^[A-Za-z0-9._:-]{1,64}$")
_JOB_ID = re.compile(r"^[0-9a-f]{32}$")
_BODY_METHODS = ("POST", "PUT", "PATCH")


# --------------------------------------------------------------------------- middleware


def _problem_response(status: int, slug: str, detail: str, instance: str | None = None,
                      headers: dict[str, str] | None = None, **extra: Any) -> JSONResponse:
    body = problem_body(status, slug, detail, instance=instance, request_id=request_id_var.get() or None, **extra)
    return JSONResponse(body, status_code=status, media_type=PROBLEM_MEDIA_TYPE, headers=headers)


def _is_json(content_type: str) -> bool:
    media = content_type.split(";", 1)[0].strip().lower()
    return media == "application/json" or (media.startswith("application/") and media.endswith("+json"))


_PLAIN_ROUTES = ("/openapi.json", "/docs", "/docs/oauth2-redirect", "/redoc", "/problems/{slug}")


def _route_matchers(app: Any) -> list[tuple[re.Pattern[str], str]]:
    """(regex, template) of every route: the OpenAPI paths and the pages outside the schema."""
    templates = [*list(app.openapi().get("paths", {})), *_PLAIN_ROUTES]
    return [(re.compile("^" + re.sub(r"\\\{[^/]+?\\\}", "[^/]+", re.escape(t)) + "$"), t) for t in templates]


def _route_of(scope: Scope, matchers: list[tuple[re.Pattern[str], str]]) -> str:
    """The route template of a request (``/v1/jobs/{job_id}``), for bounded metric labels."""
    path = getattr(scope.get("route"), "path", None)
    if isinstance(path, str):
        return path
    for pattern, template in matchers:
        if pattern.match(scope["path"]):
            return template
    return "unmatched"


def _unauthorized(reason: str, path: str) -> JSONResponse:
    detail = ("this server needs an API key: send 'Authorization: Bearer <key>'" if reason == "missing" else
              "the API key sent is not one this server accepts (mistyped or revoked?)")
    return _problem_response(401, "unauthorized", detail, instance=path,
                             headers={"WWW-Authenticate": challenge(reason)})


class Gatekeeper:
    """Pure ASGI middleware: request id, API keys (401), access log and request metrics, body size
    limit (413), JSON only (415).

    The API key is checked first (``/v1/...`` and ``/metrics``, when the server has keys), so an
    unauthenticated request's body is never read. The body is read here, at most ``max_body_bytes``
    of it, before any route sees it, then replayed to the app.
    """

    def __init__(self, app: ASGIApp, max_body_bytes: int, keys: ApiKeys | None = None,
                 metrics: Metrics | None = None) -> None:
        self.app = app
        self.max_body_bytes = max_body_bytes
        self.keys = keys
        self.metrics = metrics
        self._matchers: list[tuple[re.Pattern[str], str]] | None = None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = Headers(scope=scope)
        given = headers.get("x-request-id", "")
        rid = given if _REQUEST_ID.match(given) else uuid.uuid4().hex
        token = request_id_var.set(rid)
        started = time.perf_counter()
        status = [500]
        key, refused = "", ""

        async def send_with_id(message: Message) -> None:
            if message["type"] == "http.response.start":
                status[0] = message["status"]
                MutableHeaders(scope=message)["X-Request-ID"] = rid
            await send(message)

        try:
            if self.keys is not None and is_protected(scope["path"]):
                verdict = self.keys.check(headers.get("authorization"))
                if not verdict.ok:
                    refused = verdict.reason
                    await _unauthorized(verdict.reason, scope["path"])(scope, receive, send_with_id)
                    return
                key = verdict.key_id
            if scope["method"] in _BODY_METHODS:
                body, early = await self._read_body(scope, receive, headers)
                if early is not None:
                    await early(scope, receive, send_with_id)
                    return
                replayed = False

                async def replay() -> Message:
                    nonlocal replayed
                    if not replayed:
                        replayed = True
                        return {"type": "http.request", "body": body, "more_body": False}
                    return await receive()

                await self.app(scope, replay, send_with_id)
            else:
                await self.app(scope, receive, send_with_id)
        finally:
            seconds = time.perf_counter() - started
            access_log.info("request", extra={
                "method": scope["method"], "path": scope["path"], "status": status[0],
                "duration_ms": round(seconds * 1e3, 1), "client": (scope.get("client") or ("?",))[0],
                "key_id": key or None, "auth": refused or None})
            if self.metrics is not None:
                with contextlib.suppress(Exception):
                    if self._matchers is None:
                        self._matchers = _route_matchers(scope["app"])
                    self.metrics.request(_route_of(scope, self._matchers), scope["method"], status[0], seconds)
                    if refused:
                        self.metrics.auth_failures.labels(reason=refused).inc()
            request_id_var.reset(token)

    async def _read_body(self, scope: Scope, receive: Receive, headers: Headers) -> tuple[bytes, Any]:
        limit = self.max_body_bytes
        too_large = _problem_response(413, "too-large", f"the request body is over this server's limit of {limit} "
                                      "bytes (GAITPLAN_MAX_BODY_BYTES)", instance=scope["path"], limit=limit)
        length = headers.get("content-length")
        if length is not None and length.isdigit() and int(length) > limit:
            return b"", too_large
        chunks: list[bytes] = []
        size = 0
        more = True
        while more:
            message = await receive()
            if message["type"] == "http.disconnect":
                break
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > limit:
                return b"", too_large
            chunks.append(chunk)
            more = message.get("more_body", False)
        body = b"".join(chunks)
        content_type = headers.get("content-type", "")
        if body and not _is_json(content_type):
            return body, _problem_response(415, "unsupported-media-type", f"the body must be application/json, "
                                           f"got {content_type or 'no Content-Type'}", instance=scope["path"])
        return body, None


# --------------------------------------------------------------------------- errors


def _json_path(loc: tuple[Any, ...]) -> str:
    parts = list(loc)
    if parts and parts[0] in ("body", "path", "query"):
        parts = parts[1:]
    out = ""
    prev: Any = None
    for p in parts:
        if isinstance(p, int):
            out += f"[{p}]"
        elif prev == "terrain" and p in UNION_TAGS:
            pass
        else:
            out += f".{p}" if out else str(p)
        prev = p
    return out


def _validation_problem(request: Request, exc: RequestValidationError) -> JSONResponse:
    errors = list(exc.errors())
    bad_json = [e for e in errors if e.get("type") == "json_invalid"]
    if bad_json:
        ctx = bad_json[0].get("ctx") or {}
        why = ctx.get("error") or bad_json[0].get("msg", "invalid JSON")
        return _problem_response(400, "malformed-json", f"the body is not valid JSON: {why}",
                                 instance=request.url.path)
    listed = []
    for e in errors:
        field = _json_path(tuple(e.get("loc", ())))
        reason = str(e.get("msg", "invalid"))
        if e.get("type") == "missing" and not field:
            reason = "the request body is missing: send a JSON object"
        elif e.get("type") == "extra_forbidden":
            reason = "unknown field (check its spelling)"
        elif e.get("type") in ("finite_number",):
            reason = "must be a finite number (no NaN or infinity)"
        listed.append({"field": field, "pointer": json_pointer(field), "reason": reason})
    first = listed[0] if listed else {"field": "", "pointer": "", "reason": "invalid request"}
    more = f" (and {len(listed) - 1} more, see errors)" if len(listed) > 1 else ""
    detail = f"{first['field']}: {first['reason']}{more}" if first["field"] else f"{first['reason']}{more}"
    return _problem_response(422, "invalid-input", detail, instance=request.url.path, field=first["field"] or None,
                             pointer=first["pointer"] or None, source="request", errors=listed)


def _install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(RequestValidationError)
    async def on_validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        return _validation_problem(request, exc)

    @app.exception_handler(ApiProblem)
    async def on_problem(request: Request, exc: ApiProblem) -> JSONResponse:
        return _problem_response(exc.status, exc.slug, exc.detail, instance=request.url.path, headers=exc.headers,
                                 **exc.extra)

    @app.exception_handler(StarletteHTTPException)
    async def on_http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        slug = {404: "not-found", 405: "method-not-allowed"}.get(exc.status_code, "http-error")
        detail = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
        if exc.status_code == 404 and detail == "Not Found":
            detail = f"no resource at {request.url.path}"
        return _problem_response(exc.status_code, slug, detail, instance=request.url.path,
                                 headers=dict(exc.headers or {}))

    @app.exception_handler(Exception)
    async def on_error(request: Request, exc: Exception) -> JSONResponse:
        log.error("internal error", exc_info=exc, extra={"path": request.url.path})
        return _problem_response(500, "internal-error", f"unexpected {type(exc).__name__}; the server log has "
                                 "the traceback under this request_id", instance=request.url.path)


# --------------------------------------------------------------------------- routes


def get_service(request: Request) -> Service:
    service: Service = request.app.state.service
    return service


ServiceDep = Annotated[Service, Depends(get_service)]
PlanBody = Annotated[PlanRequest, Body(openapi_examples=PLAN_REQUEST_EXAMPLES)]  # type: ignore[arg-type]


def _job_out(job: dict[str, Any]) -> dict[str, Any]:
    plan = job.get("plan")
    links: dict[str, Any] = {"self": f"/v1/jobs/{job['id']}"}
    if job["state"] == "done" and plan and plan.get("trajectory") is not None:
        links["view"] = f"/v1/jobs/{job['id']}/view"
    return {"id": job["id"], "state": job["state"], "created_at": job["created_at"],
            "started_at": job["started_at"], "finished_at": job["finished_at"], "attempts": job["attempts"],
            "time_limit_s": job["time_limit_s"], "plan": plan, "error": job.get("error"), "links": links}


def _job_id(job_id: str) -> str:
    if not _JOB_ID.match(job_id):
        raise ApiProblem(404, "not-found", f"no job {job_id[:80]!r} (job ids are 32 hex digits)")
    return job_id


def build_router() -> APIRouter:
    v1 = APIRouter(prefix="/v1")

    @v1.post("/plans", response_model=PlanOut, tags=["plans"], summary="Plan and wait for the plan",
             description="Solves one problem and answers the plan contract, verification included. Every valid "
             "request gets 200, also when there is no plan: the plan's `status` (`infeasible`, `timeout`) and "
             "`message` say why (also in the `X-Plan-Status` header). Long problems: use `POST /v1/jobs`. With "
             "`replan`, plans again from the state of a previous walk or trot plan (inline, or a done job's: "
             "404 unknown job, 409 job not done or without a motion), or from the robot's measured "
             "`replan.state` at that time on the previous plan's contacts.",
             responses={200: {"headers": {"X-Plan-Status": {"schema": {"type": "string"},
                                                            "description": "the plan's status"}}},
                        **problem_responses(400, 404, 409, 413, 415, 422, 500, 503, 504)})
    async def create_plan(body: PlanBody, service: ServiceDep) -> Response:
        payload = await service.payload(body)
        plan_json = await service.solve(payload, request_id_var.get())
        status = _plan_status(plan_json)
        return Response(plan_json, media_type="application/json", headers={"X-Plan-Status": status})

    @v1.post("/jobs", status_code=202, response_model=JobOut, tags=["jobs"], summary="Submit a planning job",
             description="Accepts the same body as `POST /v1/plans` and answers 202 at once, with the job and its "
             "`Location`. The job is stored in SQLite before the answer: a restarted server still runs it.",
             responses={202: {"headers": {"Location": {"schema": {"type": "string"},
                                                       "description": "the job's URL"}}},
                        **problem_responses(400, 404, 409, 413, 415, 422, 503)})
    async def create_job(body: PlanBody, service: ServiceDep) -> JSONResponse:
        payload = await service.payload(body)
        assert service.jobs is not None
        try:
            job = await service.jobs.submit(payload, request_id_var.get())
        except QueueFull as exc:
            raise queue_full(exc) from None
        return JSONResponse(_job_out(job), status_code=202, headers={"Location": f"/v1/jobs/{job['id']}"})

    @v1.get("/jobs/{job_id}", response_model=JobOut, tags=["jobs"], summary="A job, with its plan when done",
            responses=problem_responses(404))
    async def get_job(job_id: str, service: ServiceDep) -> JSONResponse:
        assert service.jobs is not None
        job = await service.jobs.get(_job_id(job_id))
        if job is None:
            raise ApiProblem(404, "not-found", f"no job {job_id!r}")
        return JSONResponse(_job_out(job))

    @v1.delete("/jobs/{job_id}", response_model=JobOut, tags=["jobs"], summary="Cancel a job",
               description="A queued job leaves the queue; a running job's worker process is killed and replaced "
               "(HiGHS cannot be interrupted otherwise). The job then reads `cancelled`. Cancelling a cancelled "
               "job is a no-op; a finished one answers 409.",
               responses=problem_responses(404, 409))
    async def cancel_job(job_id: str, service: ServiceDep) -> JSONResponse:
        assert service.jobs is not None
        return JSONResponse(_job_out(await service.jobs.cancel(_job_id(job_id))))

    @v1.get("/jobs/{job_id}/view", response_class=HTMLResponse, tags=["jobs"],
            summary="3D viewer of a job's plan (standalone HTML page)",
            responses={200: {"content": {"text/html": {"schema": {"type": "string"}}}},
                       **problem_responses(404, 409)})
    async def view_job(job_id: str, service: ServiceDep) -> HTMLResponse:
        assert service.jobs is not None
        job = await service.jobs.get(_job_id(job_id))
        if job is None:
            raise ApiProblem(404, "not-found", f"no job {job_id!r}")
        plan = job.get("plan")
        if job["state"] != "done" or not plan or plan.get("trajectory") is None:
            why = f"the job is {job['state']}" if job["state"] != "done" else \
                f"the plan is {plan.get('status') if plan else 'missing'}, with no motion to show"
            raise ApiProblem(409, "conflict", f"nothing to view: {why}")
        page = await asyncio.to_thread(_render_view, plan, job["payload"])
        return HTMLResponse(page)

    @v1.get("/jobs/{job_id}/simulation", tags=["jobs"],
            summary="Physics rollout of a done job's plan (MuJoCo + whole-body controller), run as a job",
            description="The first GET of a done job with a motion starts the rollout as a job and answers 202 "
            "(`Location` and `Retry-After`); 202 while it runs; then 200 with the rollout report (as `gaitplan "
            "simulate` writes it). 409 when the job is not done or its plan has no motion.",
            responses={200: {"content": {"application/json": {"schema": {"type": "object"}}}},
                       202: {"content": {"application/json": {"schema": {"type": "object"}}}},
                       **problem_responses(404, 409, 503)})
    async def simulate_job(job_id: str, service: ServiceDep) -> JSONResponse:
        from .simulation import simulation_response

        assert service.jobs is not None
        return await simulation_response(service.jobs, _job_id(job_id), request_id_var.get())

    @v1.get("/robots", response_model=list[RobotOut], tags=["catalogue"], summary="The bundled robots")
    async def robots() -> list[dict[str, Any]]:
        return await asyncio.to_thread(_robots)

    @v1.get("/terrains", response_model=list[TerrainSummary], tags=["catalogue"], summary="The bundled terrains")
    async def terrains() -> list[dict[str, Any]]:
        return await asyncio.to_thread(_terrains)

    @v1.get("/terrains/{name}", response_model=TerrainIn, tags=["catalogue"],
            summary="A bundled terrain, in the terrain contract", responses=problem_responses(404))
    async def terrain(name: str) -> JSONResponse:
        from planner.terrain import bundled_terrains, load_terrain

        if name not in bundled_terrains():
            raise ApiProblem(404, "not-found", f"no bundled terrain {name[:80]!r}; see GET /v1/terrains")
        return JSONResponse((await asyncio.to_thread(load_terrain, name)).to_dict())

    return v1


def _plan_status(plan_json: str) -> str:
    m = re.search(r'"status"\s*:\s*"([a-z]+)"', plan_json)
    return m.group(1) if m else "unknown"


def _render_view(plan: dict[str, Any], payload: dict[str, Any]) -> str:
    from planner.plan import plan_from_dict
    from planner.viewer import plan_html

    from .translate import terrain_of

    return plan_html(plan_from_dict(plan, source="job"), terrain_of(payload))


def _robots() -> list[dict[str, Any]]:
    from planner.robot import LEGS, MAX_BODY_PITCH_RAD, bundled_robots, load_robot

    out = []
    for name in bundled_robots():
        r = load_robot(name)
        size = r.reach_upper_m - r.reach_lower_m
        level, pitched = r.reach_figures(0.0), r.reach_figures(MAX_BODY_PITCH_RAD)
        out.append({"name": r.name, "description": r.description, "mass_kg": float(r.mass_kg),
                    "com_height_m": float(r.com_height_m),
                    "reach_box_m": {leg: [float(v) for v in size[i]] for i, leg in enumerate(LEGS)},
                    "reach_polytope_faces": {leg: len(p.b) for leg, p in zip(LEGS, r.reach_polytopes, strict=True)},
                    "step_length_m": level.step_length_m, "riser_level_m": level.riser_m,
                    "riser_pitched_m": pitched.riser_m, "max_body_pitch_rad": float(MAX_BODY_PITCH_RAD)})
    return out


def _terrains() -> list[dict[str, Any]]:
    from planner.terrain import bundled_terrains, load_terrain

    out = []
    for name in bundled_terrains():
        t = load_terrain(name).to_dict()
        out.append({"name": name, "description": t.get("description", ""), "surfaces": len(t["surfaces"]),
                    "task": t.get("task")})
    return out


def _install_plain_routes(app: FastAPI) -> None:
    @app.get("/healthz", response_model=Health, tags=["health"], summary="Alive (the process answers)")
    async def healthz() -> dict[str, str]:
        return {"status": "ok"}

    @app.get("/readyz", response_model=Readiness, tags=["health"],
             summary="Ready: the database is open, the workers are up and have imported the solvers",
             responses={503: {"model": Readiness, "description": "not ready (yet)"}})
    async def readyz(service: ServiceDep) -> JSONResponse:
        info = service.readiness()
        return JSONResponse(info, status_code=200 if info["ready"] else 503)

    @app.get("/metrics", response_class=PlainTextResponse, tags=["health"],
             summary="Metrics in the Prometheus text format (every metric named gaitplan_...)",
             description="Requests by route and status, solve and queue-wait histograms, plans by status, queue "
             "depth, jobs by state (counted in the job database), worker restarts. Needs an API key when the "
             "server has keys.",
             responses={200: {"content": {"text/plain": {"schema": {"type": "string"}}}}})
    async def metrics(service: ServiceDep) -> Response:
        return Response(await service.metrics_text(), media_type=METRICS_CONTENT_TYPE)

    @app.get("/problems/{slug}", response_class=PlainTextResponse, include_in_schema=False)
    async def problem_type(slug: str) -> PlainTextResponse:
        if slug not in PROBLEM_TYPES:
            raise ApiProblem(404, "not-found", f"no problem type {slug[:80]!r}")
        title, text = PROBLEM_TYPES[slug]
        return PlainTextResponse(f"{title}\n\n{text}\n")


# --------------------------------------------------------------------------- the app


def _document_api_keys(schema: dict[str, Any]) -> None:
    """The bearer scheme and the 401 answer on every operation that needs a key."""
    schema["components"]["securitySchemes"] = {"apiKey": {
        "type": "http", "scheme": "bearer",
        "description": "an API key of the server's GAITPLAN_API_KEYS_FILE: Authorization: Bearer <key>"}}
    for path, operations in schema.get("paths", {}).items():
        if not is_protected(path):
            continue
        for operation in operations.values():
            operation["security"] = [{"apiKey": []}]
            operation.setdefault("responses", {}).update({str(k): v for k, v in problem_responses(401).items()})


def create_app(settings: Settings | None = None) -> FastAPI:
    """The gaitplan HTTP service (settings default: the environment)."""
    settings = settings or Settings.from_env()
    keys = ApiKeys(settings.api_keys_file) if settings.api_keys_file else None  # a bad file: InvalidInputError
    metrics = Metrics()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        service = Service(settings, metrics=metrics)
        app.state.service = service
        if keys is not None:
            log.info("API keys required on /v1 and /metrics", extra={
                "file": str(keys.path), "keys": len(keys.ids), "key_ids": keys.ids})
        else:
            log.warning(f"unauthenticated: {KEYS_ENV_VAR} is not set, so every client that reaches this port "
                        f"can plan, read and cancel jobs and read /metrics; set {KEYS_ENV_VAR} to a file of API "
                        "keys to require them")
        await service.start()
        try:
            yield
        finally:
            await service.stop()

    app = FastAPI(
        title="gaitplan",
        version=__version__,
        summary="Contact, gait and motion planning for quadrupeds over HTTP",
        description="Plans contacts, gait and motion for HyQ- and Go1-class quadrupeds on terrains of convex "
        "surfaces (a mixed-integer convex program, HiGHS + Clarabel, with an independent verifier). Errors are "
        "RFC 9457 problem details (`application/problem+json`).",
        lifespan=lifespan,
    )
    app.state.settings = settings
    _install_error_handlers(app)
    app.include_router(build_router())
    _install_plain_routes(app)
    app.add_middleware(Gatekeeper, max_body_bytes=settings.max_body_bytes, keys=keys, metrics=metrics)

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = get_openapi(title=app.title, version=app.version, summary=app.summary,
                                 description=app.description, routes=app.routes)
            schema.setdefault("components", {}).setdefault("schemas", {})["ProblemDetail"] = \
                ProblemDetail.model_json_schema(ref_template="#/components/schemas/{model}")
            if keys is not None:
                _document_api_keys(schema)
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
    return app
