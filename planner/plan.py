"""The Plan: what the planner returns, and its JSON contract (schema_version "1").

A plan is plain data: arrays in SI units (metres, seconds, newtons, N·m·s),
legs always named LF, RF, LH, RH. It is written and read as JSON by
:meth:`Plan.to_dict` / :func:`plan_from_dict`; the verifier, the plots, the
HTTP service and the batch runner all read this form and nothing else.

Body orientation: ``roll[k]``, ``pitch[k]``, ``yaw[k]`` (rad) with the base
rotation ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (base axes to world, ZYX Euler);
a foot relative to the CoM in base axes is ``Rᵀ (p − r)``.
``base_position[k]`` is the origin of the URDF's base frame, ``r − R c`` with
``c`` the robot's CoM offset in base axes at the nominal configuration.

Time grid: knot ``k`` is at ``time[k] = k·dt``. Between knots the CoM follows
constant acceleration (``com[k+1] = com[k] + dt·v[k] + dt²/2·a[k]``,
``v[k+1] = v[k] + dt·a[k]``) and the angular momentum about the CoM follows
``L[k+1] = L[k] + dt·Ldot[k]``, with ``Ldot[k] = Σ (p_l − r) × λ_l`` at knot k.
Forces are those the ground applies on the robot, world frame.

Footsteps: every foothold a leg uses, in order, the initial stance included
(``index`` 0, ``touchdown`` 0). ``touchdown`` is the time the foot lands on it,
``liftoff`` the time it leaves it (``None`` when it stays until the end).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import PlanFileError

SCHEMA_VERSION = "1"
LEGS: tuple[str, ...] = ("LF", "RF", "LH", "RH")
STATUSES = ("optimal", "feasible", "infeasible", "timeout", "error")
FEASIBLE = ("optimal", "feasible")  # the statuses of a plan with an executable motion


@dataclass(frozen=True)
class Footstep:
    """One foothold of one leg.

    Attributes:
        leg: LF, RF, LH or RH.
        index: 0 for the initial stance, then 1, 2, ... in the order the leg steps.
        position: (3,) foot position on the surface, metres, world frame.
        yaw: body yaw at touchdown, rad.
        surface: id of the terrain surface the foot stands on.
        touchdown: time the foot lands, seconds.
        liftoff: time the foot leaves, seconds, or None if it stays to the end.
    """

    leg: str
    index: int
    position: tuple[float, float, float]
    yaw: float
    surface: str
    touchdown: float
    liftoff: float | None


@dataclass(frozen=True)
class Trajectory:
    """Knot-wise motion. Arrays have K rows (one per knot)."""

    time: np.ndarray  # (K,) s
    com: np.ndarray  # (K,3) m
    com_velocity: np.ndarray  # (K,3) m/s
    com_acceleration: np.ndarray  # (K,3) m/s²
    yaw: np.ndarray  # (K,) rad, body yaw
    angular_momentum: np.ndarray  # (K,3) N·m·s about the CoM
    angular_momentum_rate: np.ndarray  # (K,3) N·m
    feet: dict[str, np.ndarray]  # leg -> (K,3) m
    contact: dict[str, np.ndarray]  # leg -> (K,) bool
    forces: dict[str, np.ndarray]  # leg -> (K,3) N, ground on robot, world frame
    margin: np.ndarray  # (K,) N, friction-cone margin α at each knot
    roll: np.ndarray | None = None  # (K,) rad, body roll (None: 0, plans written before it existed)
    pitch: np.ndarray | None = None  # (K,) rad, body pitch (None: 0)
    base_position: np.ndarray | None = None  # (K,3) m, base frame origin: com − R(rpy)·robot CoM offset
    # (K,3) rad, roll, pitch, yaw of the reference frame R_ref the model wrote the body's orientation
    # about (the orientation is R_ref times a deviation within the plan's bounds); a replan from this
    # plan linearizes about the same frames. None: not recorded (plans written before it existed).
    reference_rpy: np.ndarray | None = None

    def orientation_rpy(self) -> np.ndarray:
        """(K,3) roll, pitch, yaw per knot, rad (ZYX: R = Rz(yaw) Ry(pitch) Rx(roll))."""
        k = self.n_knots
        roll = np.zeros(k) if self.roll is None else np.asarray(self.roll, float)
        pitch = np.zeros(k) if self.pitch is None else np.asarray(self.pitch, float)
        return np.column_stack([roll, pitch, np.asarray(self.yaw, float)])

    @property
    def n_knots(self) -> int:
        return int(self.time.shape[0])


@dataclass(frozen=True)
class Check:
    """One line of a verification report."""

    name: str
    passed: bool
    worst: float
    tolerance: float
    unit: str = ""
    hard: bool = True
    detail: str = ""


@dataclass(frozen=True)
class Verification:
    passed: bool
    checks: tuple[Check, ...]

    def failed(self) -> list[Check]:
        return [c for c in self.checks if c.hard and not c.passed]


@dataclass(frozen=True)
class Plan:
    """A contact, gait and motion plan (see the module docstring for conventions)."""

    status: str
    message: str
    robot_name: str
    robot_mass_kg: float
    gait: str
    terrain: str
    dt: float
    footsteps: tuple[Footstep, ...]
    trajectory: Trajectory | None
    stats: dict[str, Any] = field(default_factory=dict)
    gait_pattern: str = ""
    start: dict[str, Any] = field(default_factory=dict)
    goal: dict[str, Any] = field(default_factory=dict)
    verification: Verification | None = None
    payload_kg: float = 0.0  # extra mass carried at the CoM; the dynamics use robot_mass_kg + payload_kg

    @property
    def total_mass_kg(self) -> float:
        """Robot mass plus payload, kg: the mass in Newton's law of this plan."""
        return float(self.robot_mass_kg + self.payload_kg)

    @property
    def has_motion(self) -> bool:
        return self.trajectory is not None

    @property
    def duration_s(self) -> float:
        if self.trajectory is None:
            return 0.0
        return float(self.trajectory.time[-1])

    @property
    def min_margin(self) -> float:
        if self.trajectory is None:
            return float("nan")
        return float(np.min(self.trajectory.margin))

    def footsteps_of(self, leg: str) -> list[Footstep]:
        return sorted((f for f in self.footsteps if f.leg == leg), key=lambda f: f.index)

    def with_verification(self, verification: Verification, status: str | None = None,
                          message: str | None = None) -> Plan:
        from dataclasses import replace

        return replace(self, verification=verification,
                       status=self.status if status is None else status,
                       message=self.message if message is None else message)

    def __repr__(self) -> str:
        return (f"Plan(status={self.status!r}, robot={self.robot_name!r}, gait={self.gait!r}, "
                f"terrain={self.terrain!r}, footsteps={len(self.footsteps)}, "
                f"duration={self.duration_s:.2f} s, min_margin={self.min_margin:.1f} N)")

    # ---- JSON -------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        traj = self.trajectory
        out: dict[str, Any] = {
            "schema_version": SCHEMA_VERSION,
            "status": self.status,
            "message": self.message,
            "robot": {"name": self.robot_name, "mass": self.robot_mass_kg, "payload_kg": self.payload_kg},
            "gait": self.gait,
            "gait_pattern": self.gait_pattern,
            "terrain": self.terrain,
            "dt": self.dt,
            "start": self.start,
            "goal": self.goal,
            "footsteps": [
                {"leg": f.leg, "index": f.index, "position": [float(v) for v in f.position],
                 "yaw": float(f.yaw), "surface": f.surface, "touchdown": float(f.touchdown),
                 "liftoff": None if f.liftoff is None else float(f.liftoff)}
                for f in self.footsteps
            ],
            "trajectory": None,
            "stats": _jsonable(self.stats),
            "verification": None,
        }
        if traj is not None:
            out["trajectory"] = {
                "time": _round(traj.time),
                "com": _round(traj.com),
                "com_velocity": _round(traj.com_velocity),
                "com_acceleration": _round(traj.com_acceleration),
                "roll": _round(traj.orientation_rpy()[:, 0]),
                "pitch": _round(traj.orientation_rpy()[:, 1]),
                "yaw": _round(traj.yaw),
                "angular_momentum": _round(traj.angular_momentum),
                "angular_momentum_rate": _round(traj.angular_momentum_rate),
                "feet": {leg: _round(traj.feet[leg]) for leg in LEGS},
                "contact": {leg: [bool(c) for c in traj.contact[leg]] for leg in LEGS},
                "forces": {leg: _round(traj.forces[leg]) for leg in LEGS},
                "margin": _round(traj.margin),
            }
            if traj.base_position is not None:
                out["trajectory"]["base_position"] = _round(traj.base_position)
            if traj.reference_rpy is not None:
                out["trajectory"]["reference_rpy"] = _round(traj.reference_rpy)
        if self.verification is not None:
            out["verification"] = {
                "passed": self.verification.passed,
                "checks": [
                    {"name": c.name, "passed": c.passed, "worst": _num(c.worst),
                     "tolerance": _num(c.tolerance), "unit": c.unit, "hard": c.hard,
                     "detail": c.detail}
                    for c in self.verification.checks
                ],
            }
        return out

    def to_json(self, indent: int | None = None) -> str:
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    def write(self, path: str | Path) -> Path:
        """Write the plan JSON atomically (temp file then rename); returns the path."""
        return write_text_atomically(path, self.to_json(indent=1))


def write_text_atomically(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file and a rename (no half-written file); the
    folder is created."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)
    return path


def _num(x: float) -> float | None:
    x = float(x)
    return None if not math.isfinite(x) else x


def _round(a: np.ndarray, digits: int = 9) -> list[Any]:
    arr = np.asarray(a, dtype=float)
    return np.round(arr, digits).tolist()  # type: ignore[no-any-return]


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return _num(float(obj))
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    return obj


# ---- reading ----------------------------------------------------------------------------
def _arr(src: str, data: dict[str, Any], key: str, shape_tail: tuple[int, ...], k: int | None,
         dtype: type = float) -> np.ndarray:
    if key not in data:
        raise PlanFileError(src, f"trajectory.{key}", "missing")
    try:
        arr: np.ndarray = np.asarray(data[key], dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise PlanFileError(src, f"trajectory.{key}", f"not a numeric array ({exc})") from None
    if arr.ndim != 1 + len(shape_tail) or arr.shape[1:] != shape_tail:
        raise PlanFileError(src, f"trajectory.{key}",
                            f"shape {arr.shape}, expected (K{''.join(', ' + str(s) for s in shape_tail)})")
    if k is not None and arr.shape[0] != k:
        raise PlanFileError(src, f"trajectory.{key}", f"{arr.shape[0]} rows, expected {k} (one per knot)")
    if dtype is float and not np.all(np.isfinite(arr)):
        raise PlanFileError(src, f"trajectory.{key}", "contains NaN or infinite values")
    return arr


def plan_from_dict(data: Any, source: str = "<dict>") -> Plan:
    """Build a Plan from its JSON form; raises PlanFileError naming the field."""
    src = source
    if not isinstance(data, dict):
        raise PlanFileError(src, "", "a plan must be a JSON object")
    if str(data.get("schema_version")) != SCHEMA_VERSION:
        raise PlanFileError(src, "schema_version",
                            f"unsupported {data.get('schema_version')!r}, expected {SCHEMA_VERSION!r}")
    status = data.get("status")
    if status not in STATUSES:
        raise PlanFileError(src, "status", f"{status!r} is not one of {', '.join(STATUSES)}")
    robot = data.get("robot")
    if not isinstance(robot, dict) or not isinstance(robot.get("name"), str):
        raise PlanFileError(src, "robot", "expected {\"name\": str, \"mass\": number}")
    try:
        mass = float(robot.get("mass"))  # type: ignore[arg-type]  # None raises TypeError, caught below
        dt = float(data.get("dt"))  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise PlanFileError(src, "robot.mass / dt", "not numbers") from None
    if not (math.isfinite(dt) and dt > 0):
        raise PlanFileError(src, "dt", f"must be a positive number of seconds, got {dt}")
    try:
        payload = float(robot.get("payload_kg", 0.0))
    except (TypeError, ValueError):
        raise PlanFileError(src, "robot.payload_kg", "not a number") from None
    if not (math.isfinite(payload) and payload >= 0):
        raise PlanFileError(src, "robot.payload_kg", f"must be a non-negative mass in kg, got {payload}")
    steps_in = data.get("footsteps", [])
    if not isinstance(steps_in, list):
        raise PlanFileError(src, "footsteps", "expected a list")
    steps: list[Footstep] = []
    for i, s in enumerate(steps_in):
        where = f"footsteps[{i}]"
        try:
            leg = s["leg"]
            if leg not in LEGS:
                raise PlanFileError(src, f"{where}.leg", f"{leg!r} is not one of {', '.join(LEGS)}")
            pos = tuple(float(v) for v in s["position"])
            if len(pos) != 3 or not all(math.isfinite(v) for v in pos):
                raise PlanFileError(src, f"{where}.position", "expected 3 finite numbers")
            lo = s.get("liftoff")
            steps.append(Footstep(leg=leg, index=int(s["index"]), position=pos,  # type: ignore[arg-type]
                                  yaw=float(s.get("yaw", 0.0)), surface=str(s["surface"]),
                                  touchdown=float(s["touchdown"]),
                                  liftoff=None if lo is None else float(lo)))
        except PlanFileError:
            raise
        except (KeyError, TypeError, ValueError) as exc:
            raise PlanFileError(src, where, f"malformed footstep ({exc!r})") from None
    traj_in = data.get("trajectory")
    traj = None
    if traj_in is not None:
        if not isinstance(traj_in, dict):
            raise PlanFileError(src, "trajectory", "expected an object or null")
        t = _arr(src, traj_in, "time", (), None)
        k = t.shape[0]
        feet: dict[str, np.ndarray] = {}
        contact: dict[str, np.ndarray] = {}
        forces: dict[str, np.ndarray] = {}
        for group, store in (("feet", feet), ("forces", forces), ("contact", contact)):
            g = traj_in.get(group)
            if not isinstance(g, dict):
                raise PlanFileError(src, f"trajectory.{group}", "expected an object keyed by leg")
            for leg in LEGS:
                if group == "contact":
                    store[leg] = _arr(src, g, leg, (), k, dtype=bool)
                else:
                    store[leg] = _arr(src, g, leg, (3,), k)
        yaw = (_arr(src, traj_in, "yaw", (), k) if "yaw" in traj_in else np.zeros(k))
        zeros3 = np.zeros((k, 3))
        traj = Trajectory(
            time=t,
            com=_arr(src, traj_in, "com", (3,), k),
            com_velocity=_arr(src, traj_in, "com_velocity", (3,), k),
            com_acceleration=_arr(src, traj_in, "com_acceleration", (3,), k),
            yaw=yaw,
            angular_momentum=(_arr(src, traj_in, "angular_momentum", (3,), k)
                              if "angular_momentum" in traj_in else zeros3),
            angular_momentum_rate=(_arr(src, traj_in, "angular_momentum_rate", (3,), k)
                                   if "angular_momentum_rate" in traj_in else zeros3),
            feet=feet, contact=contact, forces=forces,
            margin=_arr(src, traj_in, "margin", (), k),
            roll=_arr(src, traj_in, "roll", (), k) if "roll" in traj_in else None,
            pitch=_arr(src, traj_in, "pitch", (), k) if "pitch" in traj_in else None,
            base_position=(_arr(src, traj_in, "base_position", (3,), k)
                           if "base_position" in traj_in else None),
            reference_rpy=(_arr(src, traj_in, "reference_rpy", (3,), k)
                           if "reference_rpy" in traj_in else None),
        )
    ver_in = data.get("verification")
    ver = None
    if isinstance(ver_in, dict) and isinstance(ver_in.get("checks"), list):
        checks = []
        for c in ver_in["checks"]:
            try:
                checks.append(Check(name=str(c["name"]), passed=bool(c["passed"]),
                                    worst=float("nan") if c.get("worst") is None else float(c["worst"]),
                                    tolerance=float("nan") if c.get("tolerance") is None
                                    else float(c["tolerance"]),
                                    unit=str(c.get("unit", "")), hard=bool(c.get("hard", True)),
                                    detail=str(c.get("detail", ""))))
            except (KeyError, TypeError, ValueError):
                raise PlanFileError(src, "verification.checks", "malformed check") from None
        ver = Verification(passed=bool(ver_in.get("passed")), checks=tuple(checks))
    return Plan(
        status=status, message=str(data.get("message", "")), robot_name=robot["name"],
        robot_mass_kg=mass, gait=str(data.get("gait", "")), terrain=str(data.get("terrain", "")),
        dt=dt, footsteps=tuple(steps), trajectory=traj, stats=dict(data.get("stats") or {}),
        gait_pattern=str(data.get("gait_pattern", "")), start=dict(data.get("start") or {}),
        goal=dict(data.get("goal") or {}), verification=ver, payload_kg=payload,
    )


def load_plan(path: str | Path) -> Plan:
    """Read a plan JSON file; raises PlanFileError naming the file and field."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise PlanFileError(str(path), "", f"cannot read file ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise PlanFileError(str(path), "", "not a text file (not UTF-8), so not a plan") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        where = f"line {exc.lineno}, column {exc.colno}"
        raise PlanFileError(str(path), "", f"not valid JSON ({where}: {exc.msg})") from None
    return plan_from_dict(data, source=str(path))
