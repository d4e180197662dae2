"""Request <-> library: a :class:`PlanRequest` to a stored payload, a payload to a Problem.

The payload is the request made canonical and JSON-able: the terrain is a
bundled name or the inline terrain contract, the robot a bundled name, the
time limit the one applied (capped by the server). It is what a job stores in
SQLite and what a worker process receives; both the web process (to answer
422 before accepting work) and the worker build the Problem from it with
:func:`build_problem`, i.e. with :func:`planner.problem.make_problem`.

Only bundled robots and terrains can be named: a request never makes the
server read a file path.
"""

from __future__ import annotations

from typing import Any

from planner.errors import InvalidInputError, RobotError, TerrainError
from planner.problem import Problem, make_problem
from planner.robot import bundled_robots
from planner.terrain import Terrain, bundled_terrains, load_terrain, terrain_from_dict

from .problems import ApiProblem, json_pointer
from .schemas import PlanRequest
from .settings import Settings

REQUEST_SOURCE = "<request>"


def to_payload(req: PlanRequest, settings: Settings) -> dict[str, Any]:
    """The canonical, JSON-able form of a request (limits checked, time limit applied)."""
    if isinstance(req.terrain, str):
        terrain: dict[str, Any] = {"name": req.terrain}
    else:
        inline = req.terrain.model_dump(exclude_none=True)
        _check_limits(inline, settings)
        terrain = {"inline": inline}
    options = req.options.model_dump(exclude_none=True)
    requested = options.get("time_limit_s", settings.default_time_limit_s)
    options["time_limit_s"] = min(float(requested), settings.max_time_limit_s)
    payload: dict[str, Any] = {
        "terrain": terrain,
        "robot": req.robot,
        "start": None if req.start is None else req.start.model_dump(),
        "goal": None if req.goal is None else req.goal.model_dump(),
        "gait": req.gait,
        "options": options,
    }
    if req.replan is not None:  # a previous_job's plan is filled in by the service (it reads the job store)
        payload["replan"] = {"at_time_s": float(req.replan.at_time_s), "previous": req.replan.previous,
                             "previous_job": req.replan.previous_job, "state": req.replan.state}
    return payload


def _check_limits(terrain: dict[str, Any], settings: Settings) -> None:
    surfaces = terrain.get("surfaces", [])
    if len(surfaces) > settings.max_surfaces:
        raise ApiProblem(422, "limit-exceeded", f"terrain.surfaces: {len(surfaces)} surfaces, more than this "
                         f"server's limit of {settings.max_surfaces}", field="terrain.surfaces",
                         pointer="/terrain/surfaces", source="request", limit=settings.max_surfaces)
    for i, s in enumerate(surfaces):
        n = len(s.get("vertices", []))
        if n > settings.max_vertices:
            where = f"terrain.surfaces[{i}].vertices (id {s.get('id')!r})"
            raise ApiProblem(422, "limit-exceeded", f"{where}: {n} vertices, more than this server's limit of "
                             f"{settings.max_vertices} per surface", field=where,
                             pointer=f"/terrain/surfaces/{i}/vertices", source="request",
                             limit=settings.max_vertices)


def terrain_of(payload: dict[str, Any]) -> Terrain:
    """The validated Terrain of a payload (TerrainError naming the request's JSON path)."""
    ref = payload["terrain"]
    if "name" in ref:
        name = ref["name"]
        stem = name[:-5] if name.endswith(".json") else name
        if stem not in bundled_terrains():
            raise TerrainError(REQUEST_SOURCE, "terrain", f"unknown terrain {name!r}; bundled terrains: "
                               f"{', '.join(bundled_terrains())} (or send a terrain inline)")
        return load_terrain(stem)
    return terrain_from_dict(ref["inline"], source=REQUEST_SOURCE)


def build_problem(payload: dict[str, Any]) -> Problem:
    """The library Problem of a payload; raises InvalidInputError as the library does."""
    terrain = terrain_of(payload)
    robot = payload.get("robot") or (terrain.task.robot if terrain.task else None)
    if robot is None:
        raise RobotError(REQUEST_SOURCE, "robot", "no robot given and the terrain's task names none; "
                         f"bundled robots: {', '.join(bundled_robots())}")
    if robot not in bundled_robots():
        where = "robot" if payload.get("robot") else "terrain.task.robot"
        raise RobotError(REQUEST_SOURCE, where, f"unknown robot {robot!r}; bundled robots: "
                         f"{', '.join(bundled_robots())}")
    return make_problem(terrain, robot=robot, start=payload.get("start"), goal=payload.get("goal"),
                        gait=payload.get("gait"), **payload.get("options", {}))


PREVIOUS_SOURCE = "<previous plan>"  # as planner.state and planner.solve.replan name the previous plan


def replan_arguments(payload: dict[str, Any]) -> dict[str, Any]:
    """The keyword arguments of :func:`planner.solve.replan` for a payload with ``replan``, checked.

    Raises InvalidInputError as the library does (the previous plan's errors have the source
    ``<previous plan>``, a bad ``at_time_s`` the source ``<arguments>``); :func:`describe_input_error`
    puts them in the request's terms.
    """
    from planner.plan import plan_from_dict
    from planner.state import measured_at, state_at

    r = payload["replan"]
    try:
        previous = plan_from_dict(r.get("previous"), source=PREVIOUS_SOURCE)
    except InvalidInputError:
        raise
    except Exception as exc:  # a value of the wrong shape deep inside: still the client's input
        raise InvalidInputError(PREVIOUS_SOURCE, "", f"not a plan in the plan contract ({type(exc).__name__}: "
                                f"{exc})") from None
    if payload.get("start") is not None:
        raise InvalidInputError(REQUEST_SOURCE, "start", "a replan starts from the previous plan's state at "
                                "replan.at_time_s: leave start out")
    if payload.get("gait") is not None and payload["gait"] != previous.gait:
        raise InvalidInputError(REQUEST_SOURCE, "gait", f"the previous plan is a {previous.gait} plan and a "
                                f"replan keeps its gait (leave gait out or send {previous.gait!r})")
    robot = payload.get("robot")
    if robot is not None and robot != previous.robot_name:
        raise RobotError(REQUEST_SOURCE, "robot", f"the previous plan is for {previous.robot_name!r}, not "
                         f"{robot!r} (leave robot out)")
    if previous.robot_name not in bundled_robots():
        raise InvalidInputError(PREVIOUS_SOURCE, "robot.name", f"unknown robot {previous.robot_name!r}; bundled "
                                f"robots: {', '.join(bundled_robots())}")
    terrain = terrain_of(payload)
    # walk or trot, with a motion, at_time_s inside it (and a measured state it can continue):
    # checked now, a 422 rather than a failed job
    if r.get("state") is None:
        state_at(previous, float(r["at_time_s"]))
    else:
        measured_at(previous, float(r["at_time_s"]), r["state"])
    goal = payload.get("goal")
    options = dict(payload.get("options", {}))
    return {"previous": previous, "at_time_s": float(r["at_time_s"]), "terrain": terrain,
            "goal": None if goal is None else (*goal["xy"], goal.get("yaw", 0.0)),
            "start_state": r.get("state"), **options}


def describe_input_error(exc: InvalidInputError, payload: dict[str, Any] | None = None) -> dict[str, Any]:
    """``{field, source, reason, detail}`` of a library input error, in the request's terms.

    The library names files and arguments; the client knows the JSON fields of
    its request. Server paths never appear.
    """
    field = exc.field
    source = "request"
    replan = (payload or {}).get("replan") or {}
    if exc.source == "<options>":
        field = f"options.{field}"
    elif exc.source == PREVIOUS_SOURCE:
        if replan.get("previous_job"):
            field = "replan.previous_job"
        else:
            field = f"replan.previous.{field}" if field else "replan.previous"
    elif exc.source == "<arguments>":
        if replan and field == "at_time_s":
            field = "replan.at_time_s"
        elif replan and field.startswith("start_state"):
            field = "replan.state" + field[len("start_state"):]
    elif exc.source == REQUEST_SOURCE:
        if isinstance(exc, TerrainError) and field != "terrain":
            field = f"terrain.{field}" if field else "terrain"
    else:  # a bundled terrain's file (its task lacks a start, a goal or a robot)
        name = (payload or {}).get("terrain", {}).get("name", "")
        source = f"bundled terrain {name!r}" if name else "terrain"
        if field.startswith("task."):
            field = field[len("task."):]
    detail = f"{field}: {exc.reason}" if field else exc.reason
    return {"field": field or None, "pointer": json_pointer(field) or None, "source": source,
            "reason": exc.reason, "detail": detail}


def input_problem(exc: InvalidInputError, payload: dict[str, Any] | None = None) -> ApiProblem:
    """A 422 problem for a library input error."""
    d = describe_input_error(exc, payload)
    return ApiProblem(422, "invalid-input", d["detail"], field=d["field"], pointer=d["pointer"], source=d["source"])
