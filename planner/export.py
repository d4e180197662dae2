"""Export a plan for a controller: an ocs2 mode schedule, or a CSV of footsteps and CoM knots.

``gaitplan export PLAN.json --format ocs2|csv [-o FILE]`` is the command; from Python::

    from planner.export import mode_schedule, write_export

    schedule = mode_schedule(plan)          # event times, modes, contact flags per phase
    write_export(plan, "out/plan.info", "ocs2")

**Mode schedule.** A phase is a stretch of time with the same feet on the
ground; its contact flags are taken from the footsteps (a leg is in stance
from a foothold's ``touchdown`` to its ``liftoff``), which match the plan's
``trajectory.contact`` at every knot. As ocs2's ``ModeSchedule``: ``n``
phases (``modeSequence``) are separated by ``n - 1`` event times
(``eventTimes``, seconds from the plan's start; the last phase runs to the
end of the plan). A mode is ocs2's legged-robot ``ModeNumber``, the contact
flags in the order ``{LF, RF, LH, RH}`` read as a binary number
(``8·LF + 4·RF + 2·LH + 1·RH``: 15 ``STANCE``, 0 ``FLY``, 11 ``LF_LH_RH`` = RF
in swing). The ``ocs2`` format is the boost INFO text ocs2's
``loadModeSchedule(file, "initialModeSchedule")`` reads, with a comment table
of every phase (start, end, mode, flags).

**CSV.** One table, a ``record`` column telling the rows apart: a
``footstep`` row per foothold (touchdown order; the initial stance has index
0) with its leg, index, surface, position, yaw, touchdown and liftoff times;
then a ``com`` row per knot of the trajectory with the CoM position, body
yaw, CoM velocity and acceleration and the four contact flags (1 stance, 0
swing). Units: metres, seconds, radians.
"""

from __future__ import annotations

import csv
import io
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from . import __version__
from .errors import InvalidInputError
from .plan import FEASIBLE

LEGS = ("LF", "RF", "LH", "RH")
FORMATS = ("ocs2", "csv")
SUFFIXES = {"ocs2": ".info", "csv": ".csv"}
CSV_COLUMNS = ("record", "time_s", "leg", "index", "surface", "x", "y", "z", "yaw", "touchdown_s", "liftoff_s",
               "vx", "vy", "vz", "ax", "ay", "az", "contact_LF", "contact_RF", "contact_LH", "contact_RH")
_TIME_DIGITS = 9  # event times are rounded to a nanosecond: equal times of two legs are one event


class ExportError(InvalidInputError):
    """A plan that cannot be exported (no motion, or a motion that is not a plan)."""


def mode_number(flags: tuple[bool, bool, bool, bool]) -> int:
    """ocs2's legged-robot ModeNumber of contact flags ``(LF, RF, LH, RH)``."""
    return sum(8 >> i for i, on in enumerate(flags) if on)


def mode_name(flags: tuple[bool, bool, bool, bool]) -> str:
    """ocs2's name of the mode: the legs in contact joined by ``_``, ``STANCE`` (all) or ``FLY`` (none)."""
    if all(flags):
        return "STANCE"
    if not any(flags):
        return "FLY"
    return "_".join(leg for leg, on in zip(LEGS, flags, strict=True) if on)


@dataclass(frozen=True)
class Phase:
    """A stretch of the plan with the same feet on the ground, ``start_s`` to ``end_s``."""

    start_s: float
    end_s: float
    contact: tuple[bool, bool, bool, bool]  # LF, RF, LH, RH

    @property
    def mode(self) -> int:
        return mode_number(self.contact)

    @property
    def name(self) -> str:
        return mode_name(self.contact)


@dataclass(frozen=True)
class ModeSchedule:
    """As ocs2's ModeSchedule: ``event_times`` (n - 1, s) between the ``phases`` (n)."""

    phases: tuple[Phase, ...]

    @property
    def event_times(self) -> list[float]:
        return [p.start_s for p in self.phases[1:]]

    @property
    def mode_sequence(self) -> list[int]:
        return [p.mode for p in self.phases]

    def phase_at(self, t: float) -> Phase:
        """The phase holding time ``t`` (``[start, end)``; the plan's end belongs to the last phase)."""
        for p in self.phases:
            if t < p.end_s:
                return p
        return self.phases[-1]


def _exportable(plan: Any, source: str) -> None:
    if plan.trajectory is None:
        raise ExportError(source, "status", f"the plan is {plan.status} and has no motion to export"
                          + (f" ({plan.message})" if plan.message else ""))
    if plan.status not in FEASIBLE:
        raise ExportError(source, "status", f"the plan is {plan.status}: the motion it holds is the rejected "
                          "stage-1 motion, kept for inspection, not one a controller should follow")


def mode_schedule(plan: Any, source: str = "<plan>") -> ModeSchedule:
    """The plan's contact phases (see the module docstring); ExportError for a plan without motion."""
    _exportable(plan, source)
    end = round(float(plan.trajectory.time[-1]), _TIME_DIGITS)
    stance: dict[str, list[tuple[float, float]]] = {leg: [] for leg in LEGS}
    for f in plan.footsteps:
        lift = end if f.liftoff is None else round(float(f.liftoff), _TIME_DIGITS)
        stance[f.leg].append((round(float(f.touchdown), _TIME_DIGITS), lift))
    events = sorted({t for spans in stance.values() for span in spans for t in span if 0.0 < t < end})
    bounds = [0.0, *events, end]
    phases: list[Phase] = []
    for start, stop in zip(bounds[:-1], bounds[1:], strict=True):
        mid = 0.5 * (start + stop)
        flags = tuple(any(a <= mid < b for a, b in stance[leg]) for leg in LEGS)
        contact = (flags[0], flags[1], flags[2], flags[3])
        if phases and phases[-1].contact == contact:  # no change of contact there: one phase
            phases[-1] = Phase(phases[-1].start_s, stop, contact)
        else:
            phases.append(Phase(start, stop, contact))
    return ModeSchedule(tuple(phases))


def _num(x: float, digits: int = 6) -> str:
    value = round(float(x), digits)
    return "0" if value == 0 else f"{value:.{digits}f}".rstrip("0").rstrip(".")


def ocs2_text(plan: Any, source: str = "<plan>") -> str:
    """The mode schedule as boost INFO text (the ``initialModeSchedule`` block ocs2 loads)."""
    schedule = mode_schedule(plan, source)
    lines = [
        f"; mode schedule of {Path(source).name}: {plan.robot_name}, {plan.gait} gait, terrain {plan.terrain!r}, "
        f"status {plan.status} (gaitplan {__version__})",
        "; ocs2 ModeSchedule: eventTimes (s from the plan's start) separate the phases of modeSequence;",
        "; a mode is ocs2's legged-robot ModeNumber, 8*LF + 4*RF + 2*LH + 1*RH over the feet in contact.",
        "; phase  start_s   end_s     mode  LF RF LH RH",
    ]
    for i, p in enumerate(schedule.phases):
        flags = "  ".join(str(int(c)) for c in p.contact)
        lines.append(f";  {i:3d}  {p.start_s:8.3f}  {p.end_s:8.3f}  {p.mode:3d}   {flags}   {p.name}")
    lines += ["", "initialModeSchedule", "{", "  modeSequence", "  {"]
    lines += [f"    [{i}]     {p.name}" for i, p in enumerate(schedule.phases)]
    lines += ["  }", "  eventTimes", "  {"]
    lines += [f"    [{i}]     {_num(t)}" for i, t in enumerate(schedule.event_times)]
    lines += ["  }", "}", ""]
    return "\n".join(lines)


def csv_text(plan: Any, source: str = "<plan>") -> str:
    """Footsteps and CoM knots as one CSV table (see the module docstring)."""
    _exportable(plan, source)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    blank = [""] * 6
    for f in sorted(plan.footsteps, key=lambda f: (f.touchdown, f.index, LEGS.index(f.leg))):
        x, y, z = f.position
        w.writerow(["footstep", _num(f.touchdown), f.leg, f.index, f.surface, _num(x), _num(y), _num(z),
                    _num(f.yaw), _num(f.touchdown), "" if f.liftoff is None else _num(f.liftoff), *blank,
                    "", "", "", ""])
    tr = plan.trajectory
    for k in range(len(tr.time)):
        com, vel, acc = tr.com[k], tr.com_velocity[k], tr.com_acceleration[k]
        w.writerow(["com", _num(tr.time[k]), "", "", "", *(_num(v) for v in com), _num(tr.yaw[k]), "", "",
                    *(_num(v) for v in vel), *(_num(v) for v in acc),
                    *(int(bool(tr.contact[leg][k])) for leg in LEGS)])
    return buf.getvalue()


def write_export(plan: Any, path: str | os.PathLike[str], fmt: str, source: str = "<plan>") -> Path:
    """Write the plan in ``fmt`` (``ocs2`` or ``csv``) to ``path`` (atomically); returns the path."""
    if fmt not in FORMATS:
        raise InvalidInputError("<arguments>", "--format", f"{fmt!r} is not one of {', '.join(FORMATS)}")
    text = ocs2_text(plan, source) if fmt == "ocs2" else csv_text(plan, source)
    out = Path(path)
    tmp = out.with_name(f".{out.name}.tmp")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(out)
    except OSError as exc:
        raise InvalidInputError(str(out), "-o", f"cannot write the file: {exc.strerror or exc}") from None
    return out

