"""The robot's state at the start of a plan: plan from where a walking robot is.

A :class:`StartState` is what a robot measures (or what a previous plan says
at some time): each foot's position and whether it is in stance, the CoM
position and velocity, the body orientation, the centroidal angular momentum,
and, for feet in swing, where they land and when. ``make_problem(...,
start_state=...)`` plans from it; the plan's first knot equals it (the
verifier's ``start_state`` check).

The gait clock is part of the state: ``gait_phase`` says which slot of the
gait cycle comes next (walk: the position in the crawl order LF, RH, RF, LH of
the leg that steps next, or is stepping; trot: 0 for the pair LF+RH, 1 for
RF+LH), ``shift_remaining_s`` how much of the current four-leg support phase is
left before that slot's swing, and ``swing_remaining_s`` how long the feet in
swing still fly. :func:`state_at` reads all of it from a plan.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from .body_reference import angular_velocity, rotation_zyx
from .errors import InvalidInputError
from .plan import LEGS, Plan

CRAWL_ORDER = (0, 3, 1, 2)  # LF, RH, RF, LH (as planner.model.gait)
TROT_PAIRS = ((0, 3), (1, 2))


@dataclass(frozen=True)
class StartState:
    """A measured robot state (world frame, SI units).

    Attributes:
        feet_m: (4, 3) foot positions LF, RF, LH, RH, m.
        in_stance: (4,) True for a foot on the ground.
        com_m: (3,) CoM position, m.
        com_velocity_m_s: (3,) CoM velocity, m/s.
        rpy_rad: (3,) body roll, pitch, yaw (Z-Y-X), rad.
        angular_momentum_nms: (3,) centroidal angular momentum about the CoM, N·m·s.
        angular_velocity_rad_s: (3,) body angular velocity, world frame, rad/s (None: not
            measured). Given, the plan's body reference starts turning at that rate (and
            fades into the terrain's or the guide's), so a body that pitches or turns at the
            start is not asked to stop at once.
        swing_targets_m: (4, 3) where each foot in swing touches down, m (rows of stance
            feet are ignored); required when a foot is in swing.
        swing_remaining_s: flight time left for the feet in swing, s (0 when all stand).
        shift_remaining_s: four-leg support time left before the next swing, s (None: a
            full support phase; ignored while a foot is in swing).
        gait_phase: the slot of the gait cycle that comes next or is under way (see the
            module docstring).
    """

    feet_m: tuple[tuple[float, float, float], ...]
    in_stance: tuple[bool, bool, bool, bool]
    com_m: tuple[float, float, float]
    com_velocity_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    angular_momentum_nms: tuple[float, float, float] = (0.0, 0.0, 0.0)
    angular_velocity_rad_s: tuple[float, float, float] | None = None
    swing_targets_m: tuple[tuple[float, float, float], ...] | None = None
    swing_remaining_s: float = 0.0
    shift_remaining_s: float | None = None
    gait_phase: int = 0

    @property
    def feet(self) -> np.ndarray:
        return np.asarray(self.feet_m, float)

    @property
    def swinging(self) -> list[int]:
        return [leg for leg in range(4) if not self.in_stance[leg]]

    @property
    def yaw_rad(self) -> float:
        return float(self.rpy_rad[2])

    def to_dict(self) -> dict[str, Any]:
        return {
            "feet_m": [list(map(float, p)) for p in self.feet_m],
            "in_stance": [bool(b) for b in self.in_stance],
            "com_m": list(map(float, self.com_m)),
            "com_velocity_m_s": list(map(float, self.com_velocity_m_s)),
            "rpy_rad": list(map(float, self.rpy_rad)),
            "angular_momentum_nms": list(map(float, self.angular_momentum_nms)),
            "angular_velocity_rad_s": None if self.angular_velocity_rad_s is None
            else list(map(float, self.angular_velocity_rad_s)),
            "swing_targets_m": None if self.swing_targets_m is None else [list(map(float, p))
                                                                            for p in self.swing_targets_m],
            "swing_remaining_s": float(self.swing_remaining_s),
            "shift_remaining_s": None if self.shift_remaining_s is None else float(self.shift_remaining_s),
            "gait_phase": int(self.gait_phase),
        }


def _vec(value: Any, n: int, where: str, field: str) -> tuple[float, ...]:
    try:
        arr = np.asarray(value, float).reshape(-1)
    except (TypeError, ValueError):
        raise InvalidInputError(where, field, f"expected {n} numbers") from None
    if arr.shape != (n,):
        raise InvalidInputError(where, field, f"expected {n} numbers, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(where, field, "contains NaN or infinite values")
    return tuple(float(v) for v in arr)


def _rows(value: Any, where: str, field: str) -> tuple[tuple[float, float, float], ...]:
    try:
        arr = np.asarray(value, float)
    except (TypeError, ValueError):
        raise InvalidInputError(where, field, "expected 4 rows of (x, y, z) in metres") from None
    if arr.shape != (4, 3):
        raise InvalidInputError(where, field, f"expected 4 rows of (x, y, z) in metres, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(where, field, "contains NaN or infinite values")
    return tuple(tuple(float(v) for v in row) for row in arr)  # type: ignore[return-value, misc]


def start_state_from(value: Any, gait: str, where: str = "<arguments>") -> StartState:
    """A validated :class:`StartState` from a StartState or its dict form.

    Errors name ``where`` and the field (``start_state.feet_m`` ...) with the reason.
    """
    if isinstance(value, StartState):
        d = value.to_dict()
    elif isinstance(value, dict):
        d = value
    else:
        raise InvalidInputError(where, "start_state", "expected a StartState or an object with feet_m, "
                                "in_stance and com_m")
    unknown = set(d) - set(StartState.__dataclass_fields__)
    if unknown:
        raise InvalidInputError(where, f"start_state.{sorted(unknown)[0]}", "unknown field")
    for key in ("feet_m", "in_stance", "com_m"):
        if key not in d:
            raise InvalidInputError(where, f"start_state.{key}", "missing")
    stance_raw = d["in_stance"]
    if not (isinstance(stance_raw, (list, tuple)) and len(stance_raw) == 4
            and all(isinstance(b, (bool, np.bool_)) for b in stance_raw)):
        raise InvalidInputError(where, "start_state.in_stance", "expected 4 booleans (LF, RF, LH, RH)")
    stance = tuple(bool(b) for b in stance_raw)
    swinging = [leg for leg in range(4) if not stance[leg]]
    targets = None
    swing_left = float(d.get("swing_remaining_s", 0.0) or 0.0)
    if swinging:
        if d.get("swing_targets_m") is None:
            raise InvalidInputError(where, "start_state.swing_targets_m",
                                    f"{'+'.join(LEGS[i] for i in swinging)} in swing: say where it lands")
        targets = _rows(d["swing_targets_m"], where, "start_state.swing_targets_m")
        if not (math.isfinite(swing_left) and swing_left > 0):
            raise InvalidInputError(where, "start_state.swing_remaining_s",
                                    f"a foot is in swing: its flight time left must be positive, got {swing_left}")
    phase = d.get("gait_phase", 0)
    if not isinstance(phase, (int, np.integer)) or isinstance(phase, bool) or phase < 0:
        raise InvalidInputError(where, "start_state.gait_phase", f"expected a non-negative integer, got {phase!r}")
    if gait == "walk":
        phase = int(phase) % 4
        if swinging and swinging != [CRAWL_ORDER[phase]]:
            raise InvalidInputError(where, "start_state.in_stance",
                                    f"walk swings one leg at a time in the order LF, RH, RF, LH; gait_phase {phase} "
                                    f"swings {LEGS[CRAWL_ORDER[phase]]}, not {'+'.join(LEGS[i] for i in swinging)}")
    elif gait == "trot":
        phase = int(phase) % 2
        if swinging and sorted(swinging) != sorted(TROT_PAIRS[phase]):
            raise InvalidInputError(where, "start_state.in_stance",
                                    f"trot swings the pairs LF+RH and RF+LH; gait_phase {phase} swings "
                                    f"{'+'.join(LEGS[i] for i in TROT_PAIRS[phase])}, not "
                                    f"{'+'.join(LEGS[i] for i in swinging)}")
    else:
        raise InvalidInputError(where, "start_state", f"planning from a state is built for walk and trot, not {gait}")
    if not any(stance):
        raise InvalidInputError(where, "start_state.in_stance", "no foot in stance: a flight phase is not planned")
    shift_left = d.get("shift_remaining_s")
    if shift_left is not None:
        shift_left = float(shift_left)
        if not (math.isfinite(shift_left) and shift_left >= 0):
            raise InvalidInputError(where, "start_state.shift_remaining_s", f"must be >= 0 s, got {shift_left}")
    return StartState(
        feet_m=_rows(d["feet_m"], where, "start_state.feet_m"), in_stance=stance,  # type: ignore[arg-type]
        com_m=_vec(d["com_m"], 3, where, "start_state.com_m"),  # type: ignore[arg-type]
        com_velocity_m_s=_vec(d.get("com_velocity_m_s", (0, 0, 0)), 3, where,  # type: ignore[arg-type]
                              "start_state.com_velocity_m_s"),
        rpy_rad=_vec(d.get("rpy_rad", (0, 0, 0)), 3, where, "start_state.rpy_rad"),  # type: ignore[arg-type]
        angular_momentum_nms=_vec(d.get("angular_momentum_nms", (0, 0, 0)), 3, where,  # type: ignore[arg-type]
                                  "start_state.angular_momentum_nms"),
        angular_velocity_rad_s=None if d.get("angular_velocity_rad_s") is None  # type: ignore[arg-type]
        else _vec(d["angular_velocity_rad_s"], 3, where, "start_state.angular_velocity_rad_s"),
        swing_targets_m=targets, swing_remaining_s=swing_left if swinging else 0.0,
        shift_remaining_s=None if swinging else shift_left, gait_phase=int(phase))


def knot_index(plan: Plan, at_time_s: float) -> int:
    """The knot of ``plan`` nearest to ``at_time_s`` (a plan's state is known at its knots)."""
    tr = plan.trajectory
    if tr is None:
        raise InvalidInputError("<previous plan>", "trajectory", f"the plan has no motion (status {plan.status})")
    t = np.asarray(tr.time, float)
    if not (math.isfinite(at_time_s) and -1e-9 <= at_time_s <= t[-1] + 1e-9):
        raise InvalidInputError("<arguments>", "at_time_s",
                                f"{at_time_s} s is outside the previous plan's 0–{t[-1]:.2f} s")
    return int(np.argmin(np.abs(t - at_time_s)))


def state_at(plan: Plan, at_time_s: float) -> tuple[StartState, float]:
    """(the state of ``plan`` at its knot nearest ``at_time_s``, that knot's time s).

    Walk and trot plans only: the gait phase is read from the order of the plan's
    footsteps.
    """
    if plan.gait not in ("walk", "trot"):
        raise InvalidInputError("<previous plan>", "gait",
                                f"replanning is built for walk and trot plans, not {plan.gait}")
    k = knot_index(plan, at_time_s)
    tr = plan.trajectory
    assert tr is not None
    t = np.asarray(tr.time, float)
    tk = float(t[k])
    rpy_all = tr.orientation_rpy()
    rpy = rpy_all[k]
    feet = np.array([np.asarray(tr.feet[name])[k] for name in LEGS])
    stance = [bool(np.asarray(tr.contact[name])[k]) for name in LEGS]
    # the footsteps still to come (touch-down after the cut), in time order
    eps = 1e-9
    future = sorted((s for s in plan.footsteps if s.touchdown > tk + eps),
                    key=lambda s: (s.touchdown, LEGS.index(s.leg)))
    targets = feet.copy()
    swing_left = 0.0
    for leg in range(4):
        if not stance[leg]:
            nxt = [s for s in future if s.leg == LEGS[leg]]
            if not nxt:
                raise InvalidInputError("<previous plan>", "footsteps", f"{LEGS[leg]} is in swing at {tk:.3f} s "
                                        "but the plan has no later footstep for it")
            targets[leg] = nxt[0].position
            swing_left = float(nxt[0].touchdown - tk)
    # the next slot's legs: the earliest footstep to come
    if future:
        first_leg = LEGS.index(future[0].leg)
        if plan.gait == "walk":
            phase = CRAWL_ORDER.index(first_leg)
        else:
            phase = 0 if first_leg in TROT_PAIRS[0] else 1
    else:
        phase = 0
    shift_left = None
    if all(stance):
        lifts = [s.liftoff for s in plan.footsteps if s.liftoff is not None and s.liftoff > tk + eps]
        shift_left = float(min(lifts) - tk) if lifts else None
    # the body's angular velocity at the knot, by central differences as the plan's own
    # angular momentum is tied to it (one-sided at the ends)
    omega = angular_velocity(rotation_zyx(rpy_all[:, 2], rpy_all[:, 1], rpy_all[:, 0]), t)[k]
    state = StartState(
        angular_velocity_rad_s=tuple(map(float, omega)),  # type: ignore[arg-type]
        feet_m=tuple(tuple(map(float, p)) for p in feet),  # type: ignore[arg-type, misc]
        in_stance=tuple(stance),  # type: ignore[arg-type]
        com_m=tuple(map(float, np.asarray(tr.com)[k])),  # type: ignore[arg-type]
        com_velocity_m_s=tuple(map(float, np.asarray(tr.com_velocity)[k])),  # type: ignore[arg-type]
        rpy_rad=tuple(map(float, rpy)),  # type: ignore[arg-type]
        angular_momentum_nms=tuple(map(float, np.asarray(tr.angular_momentum)[k])),  # type: ignore[arg-type]
        swing_targets_m=None if all(stance) else tuple(tuple(map(float, p)) for p in targets),  # type: ignore[arg-type, misc]
        swing_remaining_s=swing_left, shift_remaining_s=shift_left, gait_phase=phase)
    return state, tk


def measured_at(plan: Plan, at_time_s: float, measured: Any) -> tuple[StartState, float]:
    """(the measured state ``measured`` on the gait clock of ``plan`` at its knot nearest
    ``at_time_s``, that knot's time s): a replan from where the robot is, with the contacts of
    ``plan`` continued.

    From ``measured`` (a :class:`StartState` or its dict form): the feet, CoM position and
    velocity, orientation, angular momentum, angular velocity and, for feet in swing, where they
    land. From ``plan``'s state at the knot: the gait clock (``shift_remaining_s``,
    ``swing_remaining_s``). Which feet are in stance and ``gait_phase`` must be the plan's
    there, or its contact sequence cannot be continued (errors name ``start_state.<field>``).
    """
    planned, t_cut = state_at(plan, at_time_s)
    m = start_state_from(measured, plan.gait)
    if m.in_stance != planned.in_stance:
        def names(flags: tuple[bool, ...]) -> str:
            return "+".join(LEGS[i] for i in range(4) if flags[i]) or "none"

        raise InvalidInputError("<arguments>", "start_state.in_stance",
                                f"the previous plan has {names(planned.in_stance)} in stance at {t_cut:.3f} s, the "
                                f"state {names(m.in_stance)}: a replan continues the plan's contacts (plan from "
                                "a state with other contacts with plan(make_problem(..., start_state=...)))")
    if m.gait_phase != planned.gait_phase:
        raise InvalidInputError("<arguments>", "start_state.gait_phase",
                                f"the previous plan's gait phase at {t_cut:.3f} s is {planned.gait_phase}, the "
                                f"state's {m.gait_phase}: a replan continues the plan's step order")
    # (start_state_from has left swing_targets_m None when every foot stands)
    state = replace(m, swing_remaining_s=planned.swing_remaining_s, shift_remaining_s=planned.shift_remaining_s)
    return state, t_cut


def read_state_file(path: str) -> dict[str, Any]:
    """The JSON object of a state file (the form of a plan's ``start.state``), unvalidated: it is
    checked against the plan it is replanned on (:func:`measured_at`). Errors name the file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InvalidInputError(path, "", "no such file") from None
    except UnicodeDecodeError:
        raise InvalidInputError(path, "", "not a text file (not UTF-8), so not a state") from None
    except OSError as exc:
        raise InvalidInputError(path, "", f"cannot be read: {exc.strerror}") from None
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InvalidInputError(path, "", f"not JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}") from None
    if not isinstance(value, dict):
        raise InvalidInputError(path, "", "expected a JSON object with feet_m, in_stance and com_m (the form "
                                "of a plan's start.state)")
    return value
