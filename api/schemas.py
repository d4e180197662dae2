"""Pydantic models of the HTTP API: the single source of its OpenAPI schema.

Requests are parsed strictly (no "1" for a number, no true for an integer, no
NaN or infinity) and refuse unknown keys, except inside an inline terrain,
whose contract ignores unknown keys. Responses mirror the library's
contracts (the terrain and plan JSON of the README); the routes send the
library's own ``to_dict()`` output, and ``tests/test_api.py`` checks that it
validates against these models.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag, field_validator, model_validator

_STRICT = ConfigDict(strict=True, allow_inf_nan=False, extra="forbid")
_CONTRACT = ConfigDict(strict=True, allow_inf_nan=False, extra="allow")

Point3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Gait = Literal["walk", "trot", "free"]
PlanStatus = Literal["optimal", "feasible", "infeasible", "timeout", "error"]
JobState = Literal["queued", "running", "done", "failed", "cancelled"]


# --------------------------------------------------------------------------- requests


class Pose(BaseModel):
    """A planar CoM pose: ``xy`` in metres, ``yaw`` in radians about +z."""

    model_config = _STRICT
    xy: list[float] = Field(min_length=2, max_length=2, description="x, y of the CoM (m)")
    yaw: float = Field(default=0.0, description="heading (rad)")


class PoseIn(Pose):
    """A pose inside an inline terrain's task (unknown keys ignored, as the terrain contract says)."""

    model_config = _CONTRACT


class SurfaceIn(BaseModel):
    """One convex planar polygon of the terrain contract."""

    model_config = _CONTRACT
    id: str = Field(description="unique name of the surface")
    friction: float = Field(description="Coulomb friction coefficient, in (0, 2]")
    vertices: list[Point3] = Field(
        min_length=3, description="[x, y, z] points (m), convex, coplanar, counter-clockwise seen from above, "
        "no repeated closing vertex")
    normal: Point3 | None = Field(default=None, description="optional unit normal, n_z > 0")


class TaskIn(BaseModel):
    """The optional task block of the terrain contract."""

    model_config = _CONTRACT
    robot: str | None = None
    gait: Gait | None = None
    start: PoseIn | None = None
    goal: PoseIn | None = None
    footsteps: int | None = Field(default=None, ge=1)


class TerrainIn(BaseModel):
    """A terrain in the terrain contract (``schema_version`` "1"), sent inline."""

    model_config = _CONTRACT
    schema_version: Literal["1"]
    name: str | None = None
    description: str | None = None
    surfaces: list[SurfaceIn] = Field(min_length=1)
    task: TaskIn | None = None


def _terrain_kind(value: Any) -> str:
    return "name" if isinstance(value, str) else "inline"


TerrainRef = Annotated[
    Annotated[str, Tag("name"), Field(min_length=1, max_length=200)] | Annotated[TerrainIn, Tag("inline")],
    Discriminator(_terrain_kind),
]
UNION_TAGS = ("name", "inline")  # union tags in validation error locations; not part of the JSON path


class PlanOptions(BaseModel):
    """Planner options; an omitted option takes the planner's default (see ``planner.problem.Options``)."""

    model_config = _STRICT
    footsteps: int | None = Field(default=None, ge=1, le=64, description="footsteps to plan, not counting the "
                                  "initial stance (even for trot, a multiple of 4 for free gait); default: the "
                                  "terrain task's, else estimated from the distance")
    time_limit_s: float | None = Field(default=None, gt=0, description="MILP time limit (s); default "
                                       "GAITPLAN_DEFAULT_TIME_LIMIT_S, capped at GAITPLAN_MAX_TIME_LIMIT_S")
    total_time_limit_s: float | None = Field(default=None, gt=0, description="wall-clock limit for the whole "
                                             "plan or replan (s): every solve and retry gets at most what is left; "
                                             "no plan by then: status timeout, with where it was reached")
    replan_window_footsteps: int | None = Field(default=None, ge=0, le=64, description="a replan with the goal "
                                                "unchanged plans this many footsteps (at least 4) and then follows "
                                                "the previous plan; default 4; 0: replan the whole rest")
    dt: float | None = Field(default=None, ge=0.005, le=0.2, description="knot spacing of the plan (s)")
    mip_gap: float | None = Field(default=None, ge=0, lt=1, description="relative MIP gap at which HiGHS stops")
    goal_tolerance_m: float | None = Field(default=None, gt=0, description="final CoM distance to the goal (m)")
    payload_kg: float | None = Field(default=None, ge=0, description="extra mass carried at the CoM (kg)")
    swing_height_m: float | None = Field(default=None, gt=0, description="swing apex above the higher foothold (m)")
    verify: bool = Field(default=True, description="run the independent verifier (its report is in the plan)")

    @field_validator("replan_window_footsteps")
    @classmethod
    def _window_of_every_leg(cls, value: int | None) -> int | None:
        if value is not None and 0 < value < 4:
            raise ValueError("at least 4 footsteps (every leg steps in the window), or 0 for none")
        return value


class ReplanIn(BaseModel):
    """Plan again from the state of a previous plan (walk or trot) at ``at_time_s``.

    Give exactly one of ``previous`` (the plan JSON, inline) and ``previous_job`` (the id of a
    done job whose plan has a motion). The request's ``terrain`` is the terrain to plan on (the
    one the previous plan was made on), its ``goal`` the new goal (default: the previous one).
    """

    model_config = _STRICT
    previous: dict[str, Any] | None = Field(default=None, description="the previous plan, in the plan "
                                            "contract (as POST /v1/plans answers it)")
    previous_job: str | None = Field(default=None, min_length=1, max_length=64,
                                     description="id of a done job whose plan to replan from")
    at_time_s: float = Field(ge=0, description="time in the previous plan to plan from (s); its nearest "
                             "knot is the new plan's time 0")
    state: dict[str, Any] | None = Field(default=None, description="the robot's measured state at at_time_s, in "
                                         "the form of a plan's start.state (feet_m, in_stance, com_m, "
                                         "com_velocity_m_s, rpy_rad, angular_momentum_nms, swing_targets_m, "
                                         "...), planned from instead of the previous plan's own state; its feet "
                                         "in stance and gait_phase must be the previous plan's there")

    @model_validator(mode="after")
    def _one_previous(self) -> ReplanIn:
        if (self.previous is None) == (self.previous_job is None):
            raise ValueError("give exactly one of previous (a plan, inline) and previous_job (a job id)")
        return self


class PlanRequest(BaseModel):
    """One planning query. Anything omitted comes from the terrain's ``task``."""

    model_config = _STRICT
    terrain: TerrainRef = Field(description="the name of a bundled terrain (GET /v1/terrains), or a terrain "
                                     "in the terrain contract, inline")
    robot: str | None = Field(default=None, description="a bundled robot name (GET /v1/robots); default: the "
                              "terrain task's robot")
    start: Pose | None = Field(default=None, description="start pose; the robot stands in its nominal stance there")
    goal: Pose | None = None
    gait: Gait | None = Field(default=None, description="walk (crawl), trot (diagonal pairs) or free (the "
                              "optimizer chooses); default: the task's, else walk")
    options: PlanOptions = Field(default_factory=PlanOptions)
    replan: ReplanIn | None = Field(default=None, description="plan again from the state of a previous walk "
                                    "or trot plan (then leave start out; gait and robot default to the "
                                    "previous plan's)")


PLAN_REQUEST_EXAMPLES: dict[str, dict[str, Any]] = {
    "bundled": {
        "summary": "A bundled terrain, short walk",
        "value": {"terrain": "flat", "robot": "hyq", "gait": "walk", "goal": {"xy": [0.2, 0.0]},
                  "options": {"footsteps": 4}},
    },
    "inline": {
        "summary": "An inline terrain (the terrain contract)",
        "value": {
            "terrain": {"schema_version": "1", "name": "floor_1m",
                        "surfaces": [{"id": "floor", "friction": 0.7,
                                      "vertices": [[-1, -0.6, 0], [1.5, -0.6, 0], [1.5, 0.6, 0], [-1, 0.6, 0]]}]},
            "robot": "hyq", "gait": "walk", "start": {"xy": [0, 0]}, "goal": {"xy": [0.2, 0], "yaw": 0},
            "options": {"footsteps": 4, "time_limit_s": 10},
        },
    },
}


# --------------------------------------------------------------------------- plan contract


class RobotRef(BaseModel):
    model_config = ConfigDict(extra="allow")
    name: str
    mass: float = Field(description="kg, from the URDF")


class PoseOut(BaseModel):
    model_config = ConfigDict(extra="allow")
    xy: list[float]
    yaw: float


class FootstepOut(BaseModel):
    model_config = ConfigDict(extra="allow")
    leg: Literal["LF", "RF", "LH", "RH"]
    index: int = Field(description="0 for the initial stance, then 1, 2, ... per leg")
    position: list[float] = Field(description="[x, y, z] (m), world frame")
    yaw: float = Field(description="body yaw at touchdown (rad)")
    surface: str = Field(description="id of the terrain surface")
    touchdown: float = Field(description="s")
    liftoff: float | None = Field(description="s, null if the foot stays to the end")


class LegSeries(BaseModel):
    model_config = ConfigDict(extra="allow")
    LF: list[Any]
    RF: list[Any]
    LH: list[Any]
    RH: list[Any]


class TrajectoryOut(BaseModel):
    """Knot-wise motion, K knots at time[k] = k·dt (SI units, world frame)."""

    model_config = ConfigDict(extra="allow")
    time: list[float]
    com: list[list[float]]
    com_velocity: list[list[float]]
    com_acceleration: list[list[float]]
    roll: list[float] | None = Field(default=None, description="body roll per knot (rad); "
                                     "R = Rz(yaw) Ry(pitch) Rx(roll), base axes to world; absent: 0")
    pitch: list[float] | None = Field(default=None, description="body pitch per knot (rad), "
                                      "positive nose down (about the base y axis); absent: 0")
    yaw: list[float] | None = Field(default=None, description="body yaw per knot (rad, about +z)")
    base_position: list[Point3] | None = Field(default=None, description="per knot, [x, y, z] (m) of the "
                                               "URDF base frame's origin: com − R·(the robot's CoM offset "
                                               "in the base frame); absent: at the CoM")
    reference_rpy: list[Point3] | None = Field(default=None, description="per knot, [roll, pitch, yaw] (rad) "
                                               "of the reference frame the body's orientation was planned "
                                               "about (the orientation is it times a small deviation); a "
                                               "replan with the same goal continues it; absent: not recorded")
    angular_momentum: list[list[float]]
    angular_momentum_rate: list[list[float]] | None = None
    feet: LegSeries
    contact: LegSeries
    forces: LegSeries = Field(description="N, ground on robot")
    margin: list[float] = Field(description="N, smallest friction-cone margin over the stance feet")


class CheckOut(BaseModel):
    model_config = ConfigDict(extra="allow")
    name: str
    passed: bool
    worst: float | None
    tolerance: float | None
    unit: str = ""
    hard: bool = True
    detail: str = ""


class VerificationOut(BaseModel):
    model_config = ConfigDict(extra="allow")
    passed: bool
    checks: list[CheckOut]


class PlanOut(BaseModel):
    """The plan contract (``schema_version`` "1"; see the README's "Plan files")."""

    model_config = ConfigDict(extra="allow")
    schema_version: str
    status: PlanStatus
    message: str
    robot: RobotRef
    gait: str
    gait_pattern: str
    terrain: str
    dt: float
    start: PoseOut | dict[str, Any]
    goal: PoseOut | dict[str, Any]
    footsteps: list[FootstepOut]
    trajectory: TrajectoryOut | None
    stats: dict[str, Any]
    verification: VerificationOut | None


# --------------------------------------------------------------------------- jobs, catalogue


class JobLinks(BaseModel):
    self: str
    view: str | None = Field(default=None, description="3D viewer page of the plan, when the job is done")


class JobOut(BaseModel):
    """A durable planning job."""

    id: str
    state: JobState = Field(description="queued, running, done (plan set, any plan status), failed (error set, "
                            "no plan) or cancelled")
    created_at: str = Field(description="RFC 3339, UTC")
    started_at: str | None = None
    finished_at: str | None = None
    attempts: int = Field(description="times a worker started it (a job interrupted by a restart runs again)")
    time_limit_s: float = Field(description="the MILP time limit applied")
    plan: PlanOut | None = None
    error: dict[str, Any] | None = Field(default=None, description="problem details, when failed")
    links: JobLinks


class RobotOut(BaseModel):
    name: str
    description: str
    mass_kg: float
    com_height_m: float
    reach_box_m: dict[str, list[float]] = Field(description="per leg: size x, y, z of the kinematic box (m)")
    reach_polytope_faces: dict[str, int] = Field(description="per leg: number of faces of the reach polytope")
    step_length_m: float = Field(description="x-extent of the reach polytopes through the nominal feet (m)")
    riser_level_m: float = Field(description="largest height of the front feet above the hind feet, body level (m)")
    riser_pitched_m: float = Field(
        description="as riser_level_m, body pitched nose-up by max_body_pitch_rad (m)")
    max_body_pitch_rad: float = Field(description="the planner's largest body pitch (rad)")


class TerrainSummary(BaseModel):
    name: str
    description: str
    surfaces: int
    task: dict[str, Any] | None


class Health(BaseModel):
    status: Literal["ok"]


class WorkerInfo(BaseModel):
    slot: int
    pid: int | None
    state: Literal["starting", "idle", "busy", "dead"]
    tasks_done: int


class Readiness(BaseModel):
    ready: bool
    detail: str
    workers: list[WorkerInfo]
    running: int
    waiting_requests: int
    queued_jobs: int
    database: str
