"""Command-line interface: ``gaitplan terrains | robots | check | plan | guide | verify | simulate | plot | view |
export | batch | bench | serve``.

A thin shell over the library (:func:`planner.problem.make_problem`,
:func:`planner.solve.plan`, :func:`planner.verify.verify`). Exit codes, as in
the design notes' contract:

* 0: success (``plan``: a plan was found; ``verify``: every hard check passed),
* 1: no plan (infeasible or timeout; the plan JSON with its status is still
  written), or a plan that fails verification,
* 2: invalid input: one line on stderr, ``gaitplan: error: <message>``,
* 3: internal error (set ``GAITPLAN_DEBUG=1`` for the traceback),
* 130: interrupted (Ctrl-C); 141 when stdout is a closed pipe.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import re
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, NoReturn

from . import __version__
from .errors import InvalidInputError, PlanFileError

PROG = "gaitplan"
EXIT_OK, EXIT_NO_PLAN, EXIT_INPUT, EXIT_INTERNAL, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE, as a shell reports `gaitplan terrains | head -1`
_DESCRIPTION_WIDTH = 72  # characters of a terrain description shown by `gaitplan terrains`


class _UsageError(Exception):
    """A command-line usage error (argparse's, or a flag with a wrong arity)."""


class _Formatter(argparse.HelpFormatter):
    """Shows ``--goal X Y [YAW]`` (argparse cannot say "2 or 3 values" by itself)."""

    def _format_args(self, action: argparse.Action, default_metavar: str) -> str:
        if action.dest in ("start", "goal"):
            return "X Y [YAW]"
        return super()._format_args(action, default_metavar)


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error raises instead of printing the usage and exiting."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _Formatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        raise _UsageError(f"{message} (see '{self.prog} --help')")


# --------------------------------------------------------------------------- helpers


def _print_table(rows: list[list[str]]) -> None:
    """Print rows as left-aligned columns; the first row is the header."""
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for n, row in enumerate(rows):
        print("  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip())
        if n == 0:
            print("  ".join("-" * w for w in widths))


def _first_sentence(text: str, width: int = _DESCRIPTION_WIDTH) -> str:
    sentence = re.split(r"(?<=[.!?])\s+(?=[A-Z])", text.strip(), maxsplit=1)[0]
    if len(sentence) <= width:
        return sentence
    return sentence[: width - 3].rsplit(" ", 1)[0] + "..."


def _pose(values: list[float] | None, flag: str) -> tuple[float, ...] | None:
    if values is None:
        return None
    if len(values) not in (2, 3):
        raise _UsageError(f"argument {flag}: expected X Y [YAW], got {len(values)} numbers")
    if not all(math.isfinite(v) for v in values):
        raise _UsageError(f"argument {flag}: values must be finite numbers")
    return tuple(values)


@contextlib.contextmanager
def _solver_stdout_silenced() -> Iterator[None]:
    """Keep what C libraries write on file descriptor 1 (HiGHS's banner) off our stdout.

    stdout carries only the summary or the plan JSON, so ``--json > plan.json``
    works. With ``GAITPLAN_DEBUG=1`` the solver output goes to stderr instead.
    """
    try:
        fd = sys.__stdout__.fileno() if sys.__stdout__ is not None else 1
        saved = os.dup(fd)
    except (OSError, ValueError):  # no real stdout (embedded interpreter): nothing to guard
        yield
        return
    sys.stdout.flush()
    target = os.dup(2) if os.environ.get("GAITPLAN_DEBUG") else os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(target, fd)
        yield
    finally:
        with contextlib.suppress(OSError, ValueError):
            sys.stdout.flush()
        os.dup2(saved, fd)
        os.close(saved)
        os.close(target)


def _interruptible(func: Callable[[Any], Any], arg: Any) -> Any:
    """``func(arg)`` in a worker thread, so Ctrl-C stops the CLI at once.

    Python handles SIGINT only between bytecodes of the main thread, which would
    wait for HiGHS to return (up to the time limit). The worker is a daemon
    thread: it ends with the process.
    """
    box: dict[str, Any] = {}

    def run() -> None:
        try:
            box["result"] = func(arg)
        except BaseException as exc:  # re-raised in the main thread
            box["error"] = exc

    worker = threading.Thread(target=run, name="gaitplan-solve", daemon=True)
    worker.start()
    while worker.is_alive():
        worker.join(0.1)
    if "error" in box:
        raise box["error"]
    return box["result"]


def _fmt_s(stats: dict[str, Any], key: str) -> str | None:
    value = stats.get(key)
    if isinstance(value, int | float) and math.isfinite(value):
        return f"{value:.2f} s"
    return None


# --------------------------------------------------------------------------- subcommands


def cmd_terrains(args: argparse.Namespace) -> int:
    """Table of the bundled terrains."""
    from .terrain import bundled_terrains, load_terrain

    rows = [["name", "surfaces", "gait", "start->goal m", "description"]]
    status = EXIT_OK
    for name in bundled_terrains():
        try:
            terrain = load_terrain(name)
        except InvalidInputError as exc:
            _error(str(exc))
            rows.append([name, "-", "-", "-", "INVALID (see stderr)"])
            status = EXIT_INPUT
            continue
        task = terrain.task
        gait = (task.gait if task else None) or "-"
        dist = "-"
        if task is not None and task.start is not None and task.goal is not None:
            dist = f"{math.dist(task.start.xy, task.goal.xy):.2f}"
        rows.append(
            [name, str(len(terrain.surfaces)), gait, dist, _first_sentence(terrain.description)]
        )
    _print_table(rows)
    return status


def cmd_robots(args: argparse.Namespace) -> int:
    """Table of the bundled robots, every figure computed from the URDF."""
    from .robot import LEGS, MAX_BODY_PITCH_RAD, bundled_robots, load_robot

    pitch_deg = math.degrees(MAX_BODY_PITCH_RAD)
    rows = [["name", "mass kg", "CoM height m", "reach box XxYxZ m", "polytope faces", "step m",
             "riser m", f"riser {pitch_deg:.0f}deg m", "long-stride step m", "description"]]  # fmt: skip
    for name in bundled_robots():
        robot = load_robot(name)
        sizes = [
            "x".join(f"{s:.2f}" for s in size)
            for size in robot.reach_upper_m - robot.reach_lower_m
        ]
        boxes = sizes[0] if len(set(sizes)) == 1 else ", ".join(
            f"{leg} {s}" for leg, s in zip(LEGS, sizes, strict=True)
        )
        faces = {len(p.b) for p in robot.reach_polytopes}
        level, pitched = robot.reach_figures(0.0), robot.reach_figures(MAX_BODY_PITCH_RAD)
        long_step = float(robot.step_lengths_m(long_stride=True).min())
        rows.append(
            [name, f"{robot.mass_kg:.1f}", f"{robot.com_height_m:.3f}", boxes,
             "-".join(str(f) for f in sorted(faces)), f"{level.step_length_m:.2f}",
             f"{level.riser_m:.2f}", f"{pitched.riser_m:.2f}", f"{long_step:.2f}", robot.description]
        )  # fmt: skip
    _print_table(rows)
    print(
        f"\nstep: x-extent of the reach polytope through the nominal foot (smallest leg); riser: "
        f"front feet above hind feet, body level or pitched {pitch_deg:.0f} deg nose-up; long-stride step: "
        "the same x-extent of the long-stride polytopes, used for routes across a wide gap"
    )
    return EXIT_OK


def cmd_check(args: argparse.Namespace) -> int:
    """Validate a terrain file and describe it."""
    from .terrain import load_terrain, summarize

    print(summarize(load_terrain(args.terrain)))
    return EXIT_OK


def cmd_plan(args: argparse.Namespace) -> int:
    """Plan on a terrain, write the plan JSON, print a summary (or the JSON)."""
    from .problem import make_problem
    from .solve import plan as solve_plan
    from .terrain import load_terrain

    options: dict[str, Any] = {}
    if args.footsteps is not None:
        options["footsteps"] = args.footsteps
    if args.time_limit is not None:
        options["time_limit_s"] = args.time_limit
    if args.total_time_limit is not None:
        options["total_time_limit_s"] = args.total_time_limit
    if args.replan_window is not None:
        if args.replan is None:
            raise _UsageError(f"argument --replan-window: only with --replan PREVIOUS.json (see '{PROG} plan --help')")
        options["replan_window_footsteps"] = args.replan_window
    if args.payload is not None:
        options["payload_kg"] = args.payload
    if args.no_verify:
        options["verify"] = False
    if (args.replan is None) != (args.at is None):
        given, missing = ("--replan", "--at SECONDS") if args.at is None else ("--at", "--replan PREVIOUS.json")
        raise _UsageError(f"argument {given}: needs {missing} too (see '{PROG} plan --help')")
    if args.state is not None and args.replan is None:
        raise _UsageError(f"argument --state: needs --replan PREVIOUS.json and --at SECONDS too (see '{PROG} plan "
                          "--help')")
    terrain = load_terrain(args.terrain)
    if args.replan is not None:
        return _cmd_replan(args, terrain, options)
    problem = make_problem(
        terrain,
        robot=args.robot,
        start=_pose(args.start, "--start"),
        goal=_pose(args.goal, "--goal"),
        gait=args.gait,
        **options,
    )
    # fail now, not after the solve, if the plan cannot be written there
    out = _output_path(args, Path("out") / f"{terrain.name}_{problem.robot.name}_{problem.gait}.json")
    with _solver_stdout_silenced():
        result = _interruptible(solve_plan, problem)
    return _finish_plan(args, result, terrain, out)


def _output_path(args: argparse.Namespace, default: Path) -> Path:
    """``-o`` or the default, its folder created now (not after the solve)."""
    out = Path(args.output) if args.output else default
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        reason = f"cannot create the folder: {exc.strerror}"
        raise InvalidInputError(str(out), "-o", reason) from None
    if args.plot is not None:
        _check_figure_path(args.plot, "--plot")
    return out


def _finish_plan(args: argparse.Namespace, result: Any, terrain: Any, out: Path, previous: str | None = None) -> int:
    """Write the plan (and its figure), print its summary or JSON; the exit code of ``plan``."""
    from .plan import FEASIBLE

    _write_file(lambda: result.write(out), out, "plan")
    if args.plot is not None:
        from .plot import save_plot

        save_plot(result, args.plot, terrain)
    if args.json:
        print(result.to_json(indent=1))
    else:
        print(_plan_summary(result, out, previous) + (f"; figure written to {args.plot}" if args.plot else ""))
    return EXIT_OK if result.status in FEASIBLE else EXIT_NO_PLAN


_REPLAN_FLAGS = {"at_time_s": "--at", "goal": "--goal", "robot": "--robot", "footsteps": "--footsteps",
                 "time_limit_s": "--time-limit", "total_time_limit_s": "--total-time-limit", "payload_kg": "--payload",
                 "replan_window_footsteps": "--replan-window"}


def _cmd_replan(args: argparse.Namespace, terrain: Any, options: dict[str, Any]) -> int:
    """``gaitplan plan TERRAIN --replan PREVIOUS.json --at S``: plan again from the previous plan's state."""
    from .plan import load_plan
    from .solve import replan
    from .state import read_state_file

    if args.start is not None:
        raise _UsageError("argument --start: not with --replan (the replan starts from the previous plan's "
                          "state at --at)")
    if not math.isfinite(args.at):
        raise InvalidInputError(args.replan, "--at", f"must be a finite time in s, got {args.at}")
    previous = load_plan(args.replan)
    if args.gait is not None and args.gait != previous.gait:
        raise InvalidInputError(args.replan, "--gait", f"the previous plan is a {previous.gait} plan; a replan "
                                f"keeps its gait (leave --gait out or give {previous.gait})")
    if args.robot is not None:
        options["robot"] = args.robot
    goal = _pose(args.goal, "--goal")
    measured = None if args.state is None else read_state_file(args.state)
    robot_name = args.robot or previous.robot_name
    out = _output_path(args, Path("out") / f"{terrain.name}_{Path(robot_name).stem}_{previous.gait}_replan.json")

    def run(_: Any) -> Any:
        return replan(previous, args.at, goal=goal, terrain=terrain, start_state=measured, **options)

    try:
        with _solver_stdout_silenced():
            result = _interruptible(run, None)
    except PlanFileError:
        raise
    except InvalidInputError as exc:  # the library names its arguments; the user knows the flags and the file
        if exc.source == "<previous plan>":
            raise PlanFileError(args.replan, exc.field, exc.reason) from None
        if exc.source == "<arguments>" and exc.field.startswith("start_state") and args.state is not None:
            raise InvalidInputError(args.state, exc.field.removeprefix("start_state").lstrip("."),
                                    exc.reason) from None
        if exc.source in ("<arguments>", "<options>") and exc.field in _REPLAN_FLAGS:
            raise InvalidInputError(args.replan if exc.field == "at_time_s" else exc.source,
                                    _REPLAN_FLAGS[exc.field], exc.reason) from None
        raise
    return _finish_plan(args, result, terrain, out, previous=args.replan)


def _plan_summary(result: Any, out: Path, previous: str | None = None) -> str:
    """One paragraph about a plan: what was asked, what came out, how long it took (and, for a replan
    of the plan file ``previous``, where it started and which path it took)."""
    from .plan import FEASIBLE

    stats = result.stats
    what = f"{result.robot_name}, {result.gait} gait, terrain '{result.terrain}'"
    parts: list[str] = []
    if result.status in FEASIBLE:
        parts.append(f"{result.status}: {what}.")
        initial = sum(1 for f in result.footsteps if f.index == 0)
        parts.append(
            f"{len(result.footsteps) - initial} footsteps planned "
            f"({len(result.footsteps)} footholds incl. the {initial} initial), "
            f"duration {result.duration_s:.2f} s, min friction margin {result.min_margin:.1f} N."
        )
        if result.gait_pattern:
            parts.append(f"Gait pattern: {result.gait_pattern}.")
        if result.message:
            parts.append(result.message.rstrip(".") + ".")
    else:
        why = result.message.rstrip(".") or "the planner gave no reason"
        parts.append(f"{result.status}: no plan ({what}): {why}.")
    ver = result.verification
    if ver is None:
        if result.status in FEASIBLE:
            parts.append("Verification: skipped.")
    elif ver.passed:
        parts.append(f"Verification: passed ({len(ver.checks)} checks).")
    else:
        failed = ", ".join(f"{c.name} (worst {c.worst:.4g} {c.unit})".replace(" )", ")")
                           for c in ver.failed())
        parts.append(f"Verification: FAILED: {failed}.")
    times = [
        f"{label} {value}"
        for label, key in (("build", "build_s"), ("MILP", "milp_s"), ("conic", "conic_s"),
                           ("verify", "verify_s"), ("total", "total_s"))
        if (value := _fmt_s(stats, key)) is not None
    ]
    if times:
        parts.append("Times: " + ", ".join(times) + ".")
    if previous is not None or "replan_path" in stats:
        cut = stats.get("replan_from_s")
        at = f" at t = {cut:.2f} s" if isinstance(cut, int | float) and math.isfinite(cut) else ""
        why = str(stats.get("replan_reason") or "").rstrip(".")
        measured = "a measured state on " if stats.get("replan_state") == "measured" else ""
        window = stats.get("replan_window")
        rejoined = (f"; rejoined the previous plan after {window['footsteps']} footsteps, at its "
                    f"t = {window['previous_join_s']:.2f} s" if isinstance(window, dict) else "")
        parts.append(f"Replan: from {measured}{previous or 'the previous plan'}{at}, "
                     f"path {stats.get('replan_path', '?')}" + (f" ({why})" if why else "") + rejoined + ".")
    parts.append(f"plan written to {out}")
    return " ".join(parts)


def cmd_guide(args: argparse.Namespace) -> int:
    """Compute the root guide path alone: write its JSON, optionally draw it, print a summary."""
    from .errors import GuideInfeasibleError
    from .guide import find_guide
    from .robot import load_robot
    from .terrain import load_terrain

    terrain = load_terrain(args.terrain)
    task = terrain.task
    robot = load_robot(args.robot or (task.robot if task is not None and task.robot else "hyq"))
    start: Any = _pose(args.start, "--start") or (task.start if task is not None and task.start else (0.0, 0.0))
    goal: Any = _pose(args.goal, "--goal") or (task.goal if task is not None else None)
    if goal is None:
        raise InvalidInputError(terrain.source, "task.goal", "the terrain has no task goal: give --goal X Y [YAW]")
    out = Path(args.output) if args.output else Path("out") / f"{terrain.name}_{robot.name}_guide.json"
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InvalidInputError(str(out), "-o", f"cannot create the folder: {exc.strerror}") from None
    if args.plot is not None:
        _check_figure_path(args.plot, "--plot")
    began = time.perf_counter()
    try:
        guide = find_guide(terrain, robot, start, goal)
    except GuideInfeasibleError as exc:
        if args.plot is not None:
            from .guide import _as_pose
            from .plot import save_guide_plot

            save_guide_plot(None, args.plot, terrain, start=_as_pose(start, "start"), goal=_as_pose(goal, "goal"),
                            failure=exc)
        print(f"infeasible: no guide ({robot.name}, terrain '{terrain.name}'): {exc.reason} "
              f"(search {time.perf_counter() - began:.2f} s)"
              + (f"; figure written to {args.plot}" if args.plot else ""))
        return EXIT_NO_PLAN
    _write_file(lambda: guide.write(out), out, "guide")
    if args.plot is not None:
        from .plot import save_guide_plot

        save_guide_plot(guide, args.plot, terrain)
    st = guide.stats
    print(f"found: guide for {robot.name} on terrain '{terrain.name}': {len(guide)} poses, {guide.length_m:.2f} m, "
          f"{guide.duration_s:.2f} s at the motion bounds; search {st['total_s']:.2f} s "
          f"({st['evaluated_poses']} lattice poses tested, grid {st['grid_m']:g} m, {st['yaw_bins']} headings); "
          f"guide written to {out}" + (f"; figure written to {args.plot}" if args.plot else ""))
    return EXIT_OK


def cmd_batch(args: argparse.Namespace) -> int:
    """Plan every terrain file given, in parallel worker processes; print the summary table."""
    from .batch import BatchInterrupted, reason_lines, run_batch, table_rows

    interrupted = False
    try:
        summary = run_batch(
            args.paths, args.output, robot=args.robot, gait=args.gait, jobs=args.jobs,
            time_limit_s=args.time_limit, footsteps=args.footsteps, payload_kg=args.payload,
            force=args.force, retry_infeasible=args.retry_infeasible,
            progress="off" if args.quiet else "auto", scheduler=args.scheduler,
            total_time_limit_s=args.total_time_limit,
        )
    except BatchInterrupted as exc:
        summary, interrupted = exc.summary, True
    if summary.results:
        _print_table(table_rows(summary))
    reasons = reason_lines(summary)
    if reasons:
        print("\nwithout a verified plan:")
        for line in reasons:
            print(f"  {line}")
    c = summary.counts
    print(f"\n{c['terrains']} terrain(s): {c['done']} verified plan(s), {c['infeasible']} infeasible or timeout, "
          f"{c['failed']} failed, {c['pending']} not done; {c['reused']} kept from an earlier run; "
          f"{summary.wall_s:.1f} s on {summary.jobs} worker(s)"
          + (f" of the Dask cluster at {args.scheduler}" if args.scheduler else ""))
    print(f"summary written to {summary.summary_csv} and {summary.summary_json}")
    if interrupted:
        print(f"{PROG}: interrupted: {len(summary.pending)} terrain(s) not done; the plans written are kept "
              "and the same command resumes", file=sys.stderr)
        return EXIT_INTERRUPTED
    return EXIT_OK if summary.all_verified else EXIT_NO_PLAN


def cmd_verify(args: argparse.Namespace) -> int:
    """Re-check a plan file against the terrain and the robot's URDF."""
    from .robot import load_robot
    from .verify import format_report, verify

    plan, terrain = _plan_and_terrain(args.plan, args.terrain, "verify")
    robot = load_robot(args.robot or plan.robot_name)
    report = verify(plan, terrain, robot)
    print(f"plan {args.plan}: status {plan.status}, robot {robot.name}, gait {plan.gait}, "
          f"terrain {terrain.name!r}")
    print(format_report(report))
    return EXIT_OK if report.passed else EXIT_NO_PLAN


def _write_file(write: Callable[[], object], out: Path | str, what: str, flag: str = "-o") -> None:
    """Run ``write``; a file that cannot be written is invalid input naming the file and the flag."""
    try:
        write()
    except OSError as exc:
        raise InvalidInputError(str(out), flag, f"cannot write the {what}: {exc.strerror}") from None


def _check_figure_path(path: str, flag: str) -> None:
    from .plot import FORMATS

    if Path(path).suffix.lower() not in FORMATS:
        raise InvalidInputError(path, flag, f"unsupported figure type {Path(path).suffix or '(none)'!r}; "
                                f"use one of {', '.join(FORMATS)}")


def _plan_and_terrain(plan_path: str, terrain_arg: str | None, command: str) -> tuple[Any, Any]:
    """The plan file and its terrain: TERRAIN if given, else the bundled terrain the plan names."""
    from .plan import load_plan
    from .terrain import load_terrain

    plan = load_plan(plan_path)
    if terrain_arg is not None:
        terrain = load_terrain(terrain_arg)
    else:
        try:
            terrain = load_terrain(plan.terrain)
        except InvalidInputError:
            raise PlanFileError(
                plan_path, "terrain",
                f"{plan.terrain!r} is not a bundled terrain; give the terrain file: "
                f"{PROG} {command} {plan_path} TERRAIN.json",
            ) from None
    known = {s.id for s in terrain.surfaces}
    unknown = sorted({f.surface for f in plan.footsteps} - known)
    if unknown:
        print(f"{PROG}: warning: {plan_path}: footholds on surfaces {', '.join(map(repr, unknown))} that terrain "
              f"{terrain.name!r} does not have: is it the terrain the plan was made on?", file=sys.stderr)
    return plan, terrain


def _default_output(plan_path: str, suffix: str) -> Path:
    path = Path(plan_path)
    return path.with_suffix(suffix) if path.suffix.lower() == ".json" else path.with_name(path.name + suffix)


def cmd_plot(args: argparse.Namespace) -> int:
    """Draw a plan file: top view, side view, gait diagram, contact forces, margin."""
    from .plot import save_plot

    out = str(args.output) if args.output else str(_default_output(args.plan, ".png"))
    _check_figure_path(out, "-o")
    if not 10 <= args.dpi <= 1200:
        raise _UsageError(f"argument --dpi: {args.dpi} is not in 10..1200")
    if getattr(args, "simulation", None):
        return _plot_simulation(args.simulation, str(args.output) if args.output else None, args.dpi)
    plan, terrain = _plan_and_terrain(args.plan, args.terrain, "plot")
    guide = _plan_guide(args.guide, args.plan, plan, terrain, "plot")
    save_plot(plan, out, terrain, dpi=args.dpi, guide=guide)
    return _report_written(args.plan, plan, "figure", out)


def _plan_guide(guide_arg: str | None, plan_path: str, plan: Any, terrain: Any, command: str) -> Any:
    """The guide for ``plot`` / ``view --guide``: None, a guide file, or ``auto``.

    ``auto`` recomputes the guide of a long-course plan (``stats.long_course``) with
    :func:`planner.guide.find_guide` from the plan's terrain, robot, start and goal, as
    :func:`planner.long_course.plan_long_course` made it. A broken guide file is a
    :class:`GuideFileError` naming the file (exit 2).
    """
    if guide_arg is None:
        return None
    from .guide import find_guide, load_guide

    if guide_arg != "auto":
        return load_guide(guide_arg)
    if plan.stats.get("long_course") is not True:
        raise InvalidInputError(plan_path, "--guide auto",
                                "not a long-course plan (its stats have no 'long_course': true), so it has no guide "
                                f"to recompute; give the guide file: {PROG} {command} {plan_path} --guide GUIDE.json")
    from .errors import GuideInfeasibleError
    from .robot import load_robot

    def pose(record: Any, name: str) -> tuple[float, float, float]:
        try:
            return float(record["xy"][0]), float(record["xy"][1]), float(record.get("yaw", 0.0))
        except (KeyError, TypeError, ValueError, IndexError, AttributeError):
            raise InvalidInputError(plan_path, name, "expected {\"xy\": [x, y], \"yaw\": yaw} "
                                    "(needed by --guide auto)") from None

    start, goal = pose(plan.start, "start"), pose(plan.goal, "goal")
    robot = load_robot(plan.robot_name)
    try:
        guide = find_guide(terrain, robot, start, goal)
    except GuideInfeasibleError as exc:
        raise InvalidInputError(plan_path, "--guide auto", f"no guide from the plan's start to its goal on terrain "
                                f"{terrain.name!r}: {exc.reason}") from None
    planned = plan.stats.get("guide_length_m")
    if isinstance(planned, int | float) and abs(float(planned) - guide.length_m) > 1e-3:
        print(f"{PROG}: warning: {plan_path}: the recomputed guide is {guide.length_m:.3f} m long, the plan's was "
              f"{float(planned):.3f} m: is {terrain.name!r} the terrain the plan was made on?", file=sys.stderr)
    return guide


def _plot_simulation(report_path: str, output: str | None, dpi: int) -> int:
    """``gaitplan plot PLAN --simulation REPORT.json``: planned against simulated CoM and forces."""
    from .plot import save_simulation_plot

    out = output or str(_default_output(report_path, ".png"))
    _check_figure_path(out, "-o")
    try:
        report = json.loads(Path(report_path).read_text())
    except OSError as exc:
        raise InvalidInputError(report_path, "--simulation", f"cannot read file ({exc.strerror})") from None
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise InvalidInputError(report_path, "--simulation", "not a JSON simulation report") from None
    if not isinstance(report, dict) or "series" not in report:
        raise InvalidInputError(report_path, "series", "not a simulation report (gaitplan simulate writes one)")
    save_simulation_plot(report, out, dpi=dpi)
    print(f"figure written to {out}")
    return EXIT_OK


def _report_written(plan_path: str, plan: Any, what: str, out: Any, hint: str = "") -> int:
    """Say what was written; exit 1 (no plan) unless the plan is optimal or feasible, as ``plan`` does."""
    from .plan import FEASIBLE

    if plan.trajectory is None:
        print(f"{plan_path}: status {plan.status}, no motion: {what} of the terrain and the reason written to {out}")
    elif plan.status not in FEASIBLE:
        print(f"{plan_path}: status {plan.status}: {what} of the rejected motion written to {out}")
    else:
        print(f"{what} written to {out}{hint}")
    return EXIT_OK if plan.status in FEASIBLE else EXIT_NO_PLAN


def cmd_view(args: argparse.Namespace) -> int:
    """Write a standalone 3D HTML page of a plan file (opens offline)."""
    from .viewer import write_html

    out = Path(args.output) if args.output else _default_output(args.plan, ".html")
    plan, terrain = _plan_and_terrain(args.plan, args.terrain, "view")
    guide = _plan_guide(args.guide, args.plan, plan, terrain, "view")
    write_html(plan, terrain, out, guide=guide)
    return _report_written(args.plan, plan, "3D view", out, " (open it in a browser; it works offline)")


def cmd_export(args: argparse.Namespace) -> int:
    """Write a plan for a controller: an ocs2 mode schedule (.info) or a CSV of footsteps and CoM knots."""
    from .export import SUFFIXES, ExportError, mode_schedule, write_export
    from .plan import load_plan

    plan = load_plan(args.plan)
    out = Path(args.output) if args.output else _default_output(args.plan, SUFFIXES[args.format])
    try:
        write_export(plan, out, args.format, source=args.plan)
    except ExportError as exc:
        _error(str(exc))
        return EXIT_NO_PLAN
    if plan.verification is not None and not plan.verification.passed:
        failed = ", ".join(c.name for c in plan.verification.failed())
        print(f"{PROG}: warning: {args.plan}: the plan failed verification ({failed}); exported all the same",
              file=sys.stderr)
    if args.format == "ocs2":
        phases = len(mode_schedule(plan, args.plan).phases)
        print(f"mode schedule ({phases} phases, {phases - 1} event times) written to {out}")
    else:
        knots = 0 if plan.trajectory is None else len(plan.trajectory.time)
        print(f"{len(plan.footsteps)} footsteps and {knots} CoM knots written to {out}")
    return EXIT_OK
def cmd_simulate(args: argparse.Namespace) -> int:
    """Roll a plan out in MuJoCo under the whole-body controller; write the report."""
    from .plan import FEASIBLE
    from .robot import load_robot
    from .simulate import simulate
    from .simulate.render import check_rendering, ffmpeg_executable, render_frames, write_frames, write_video

    out = Path(args.output) if args.output else _default_output(args.plan, ".sim.json")
    if args.plot:
        _check_figure_path(args.plot, "--plot")
    if args.video and Path(args.video).suffix.lower() != ".mp4":
        raise InvalidInputError(args.video, "--video", "the video file must end in .mp4")
    media_flag = "--video" if args.video else "--frames"
    ffmpeg = ffmpeg_executable() if args.video else None  # fail before the rollout, not after it
    if args.video or args.frames:
        check_rendering(media_flag)
    plan, terrain = _plan_and_terrain(args.plan, args.terrain, "simulate")
    if plan.trajectory is None:
        raise PlanFileError(args.plan, "trajectory", f"the plan has no motion to simulate (status {plan.status})")
    robot = load_robot(args.robot or plan.robot_name)
    if robot.name != plan.robot_name:
        raise InvalidInputError(args.plan, "robot", f"the plan is for {plan.robot_name!r}; --robot gave "
                                f"{robot.name!r} (a plan can only be simulated with its own robot)")
    if plan.payload_kg > 0:
        raise InvalidInputError(args.plan, "robot.payload_kg", "plans with a payload cannot be simulated yet "
                                "(the simulated robot carries none)")
    if not 1 <= args.fps <= 240:
        raise _UsageError(f"argument --fps: {args.fps:g} is not in 1..240")
    if plan.status not in FEASIBLE:
        print(f"{PROG}: warning: {args.plan}: status {plan.status}: simulating the motion the planner rejected",
              file=sys.stderr)
    report = simulate(plan, terrain, robot, record_frames=bool(args.video or args.frames), frames_fps=args.fps)
    report.write(out)
    if args.json:
        print(json.dumps(report.to_dict(), allow_nan=False))
    else:
        print(report.summary())
        print(f"report written to {out}")
    if args.plot:
        from .plot import save_simulation_plot

        save_simulation_plot(report.to_dict(), args.plot)
        print(f"figure written to {args.plot}", file=sys.stderr if args.json else sys.stdout)
    if args.video or args.frames:
        images = render_frames(report.model, report.frames_qpos, media_flag)
        if args.frames:
            paths = write_frames(images, args.frames)
            print(f"{len(paths)} frames written to {args.frames}", file=sys.stderr if args.json else sys.stdout)
        if args.video:
            write_video(images, args.video, report.frames_fps, ffmpeg)
            print(f"video written to {args.video}", file=sys.stderr if args.json else sys.stdout)
    return EXIT_NO_PLAN if report.fell else EXIT_OK


def cmd_bench(args: argparse.Namespace) -> int:
    """Run the benchmark suites: a Markdown table on stdout, every run's raw stats in a JSON file."""
    from . import bench

    suites = [s.strip() for s in args.suite.split(",") if s.strip()]
    for s in suites:
        if s not in (*bench.SUITES, "all"):
            raise _UsageError(f"argument --suite: {s!r} is not one of {', '.join(bench.SUITES)}, all")
    if args.repeats < 1 or args.warmup < 0:
        raise _UsageError("argument --repeats must be >= 1 and --warmup >= 0")
    out = Path(args.json)
    try:  # fail now, not after the runs, if the report cannot be written there
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InvalidInputError(str(out), "--json", f"cannot create the folder: {exc.strerror}") from None

    def call(problem: Any) -> Any:
        from .solve import plan as solve_plan

        with _solver_stdout_silenced():
            return _interruptible(solve_plan, problem)

    def replan_call(previous: Any, at_time_s: float, **kwargs: Any) -> Any:
        from .solve import replan

        with _solver_stdout_silenced():
            return _interruptible(lambda _: replan(previous, at_time_s, **kwargs), None)

    report = bench.run_bench(
        suites, repeats=args.repeats, warmup=args.warmup, quick=args.quick, time_limit_s=args.time_limit,
        only=[o for o in (args.only or "").split(",") if o], call=call, replan_call=replan_call,
        progress=lambda line: print(line, file=sys.stderr, flush=True),
    )
    report["command"] = " ".join(
        [PROG, "bench", "--suite", args.suite, "--repeats", str(args.repeats), "--warmup", str(args.warmup)]
        + (["--time-limit", f"{args.time_limit:g}"] if args.time_limit is not None else [])
        + (["--only", args.only] if args.only else []) + ["--json", args.json] + (["--quick"] if args.quick else []))
    _write_file(lambda: bench.write_json(report, out), out, "report", "--json")
    print(bench.format_report(report))
    print(f"report written to {out}")
    return EXIT_OK


def cmd_serve(args: argparse.Namespace) -> int:
    """Run the HTTP planning service (the ``api`` package; settings from GAITPLAN_* variables)."""
    from api.server import serve

    return serve(host=args.host, port=args.port, workers=args.workers, db=args.db)


# --------------------------------------------------------------------------- parser and main


def build_parser() -> argparse.ArgumentParser:
    """The argparse parser of every subcommand."""
    parser = _Parser(
        prog=PROG,
        description="Contact, gait and motion planner for quadrupeds (HyQ, Go1) as a "
        "mixed-integer convex program.",
        epilog="Exit codes: 0 success, 1 no plan or verification failed, 2 invalid input, "
        "3 internal error (GAITPLAN_DEBUG=1 shows the traceback), 130 interrupted.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("terrains", help="list the bundled terrains")
    p.set_defaults(func=cmd_terrains)

    p = sub.add_parser("robots", help="list the bundled robots (figures from the URDF)")
    p.set_defaults(func=cmd_robots)

    p = sub.add_parser("check", help="validate a terrain file and describe it")
    p.add_argument("terrain", metavar="TERRAIN", help="terrain JSON file or bundled terrain name")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser(
        "plan",
        help="plan contacts, gait and motion on a terrain",
        description="Plan on TERRAIN; flags override the terrain's task. The plan JSON is "
        "always written, also when no plan was found (with its status).",
    )
    p.add_argument("terrain", metavar="TERRAIN", help="terrain JSON file or bundled terrain name")
    p.add_argument("--robot", metavar="ROBOT", help="hyq, go1 or a robot TOML file")
    p.add_argument("--gait", choices=("walk", "trot", "free"))
    p.add_argument("--start", nargs="+", type=float,
                   help="start pose of the CoM: x y in m, optional yaw in rad")
    p.add_argument("--goal", nargs="+", type=float,
                   help="goal pose of the CoM: x y in m, optional yaw in rad")
    p.add_argument("--footsteps", type=int, metavar="N", help="number of footsteps to plan")
    p.add_argument("--time-limit", type=float, metavar="S", help="MILP time limit, seconds")
    p.add_argument("--total-time-limit", type=float, metavar="S",
                   help="wall-clock limit for the whole plan or replan, seconds (every solve and retry; no plan "
                   "by then: status timeout, exit 1)")
    p.add_argument("--payload", type=float, metavar="KG", help="extra mass at the CoM, kg")
    p.add_argument("--no-verify", action="store_true", help="skip the independent verifier")
    p.add_argument("-o", "--output", metavar="PLAN.json",
                   help="output file (default: out/<terrain>_<robot>_<gait>.json)")
    p.add_argument("--json", action="store_true", help="print the plan JSON instead of a summary")
    p.add_argument("--plot", metavar="PLAN.png",
                   help="also draw the plan's figure (as 'gaitplan plot'; .png, .pdf or .svg)")
    p.add_argument("--replan", metavar="PREVIOUS.json",
                   help="plan again from the state of this plan at --at (walk and trot plans; TERRAIN is the "
                   "terrain it was planned on; --goal moves the goal)")
    p.add_argument("--at", type=float, metavar="SECONDS",
                   help="with --replan: the time in the previous plan to start from (its nearest knot)")
    p.add_argument("--state", metavar="STATE.json",
                   help="with --replan: the robot's measured state at --at (JSON, the form of a plan's "
                   "start.state), planned from instead of the previous plan's own; its feet in stance and "
                   "gait_phase must be the plan's there")
    p.add_argument("--replan-window", type=int, metavar="N",
                   help="with --replan and the goal unchanged: plan the next N footsteps and walk on as the previous "
                   "plan did after them (faster; default 4, one per leg; 0: replan the whole rest of the plan)")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser(
        "guide",
        help="compute the root guide path (reachability condition) from start to goal",
        description="Search a root guide from start to goal over TERRAIN: base poses (CoM, yaw, pitch, roll) with "
        "the body box clear of the terrain and every leg's reach polytope on a surface, smoothed and timed under "
        "the motion bounds. Writes the guide JSON; exit 1 with the reason when no guide exists.",
    )
    p.add_argument("terrain", metavar="TERRAIN", help="terrain JSON file or bundled terrain name")
    p.add_argument("--robot", metavar="ROBOT", help="hyq, go1 or a robot TOML file (default: the task's robot)")
    p.add_argument("--start", nargs="+", type=float, help="start pose of the CoM: x y in m, optional yaw in rad")
    p.add_argument("--goal", nargs="+", type=float, help="goal pose of the CoM: x y in m, optional yaw in rad")
    p.add_argument("-o", "--output", metavar="GUIDE.json",
                   help="output file (default: out/<terrain>_<robot>_guide.json; the folder is created)")
    p.add_argument("--plot", metavar="GUIDE.png", help="also draw the guide (.png, .pdf or .svg)")
    p.set_defaults(func=cmd_guide)

    p = sub.add_parser(
        "batch",
        help="plan every terrain file of folders or globs, in parallel, with a summary",
        description="Plan every terrain file given (a folder gives its *.json files, patterns expand like "
        "a shell glob, bundled names work too) in parallel worker processes. Writes one plan JSON per "
        "terrain into OUTDIR (<stem>_<robot>_<gait>.json), summary.csv and summary.json, and prints the "
        "summary table. Resumable: a rerun keeps plans already written for the same inputs. Exit code 0 "
        "only when every terrain got a verified plan; 1 otherwise; 2 invalid arguments; 130 on Ctrl-C.",
    )
    p.add_argument("paths", metavar="PATH", nargs="+", help="terrain file, folder, glob pattern or bundled name")
    p.add_argument("-o", "--output", metavar="OUTDIR", required=True, help="output folder (created if needed)")
    p.add_argument("--robot", metavar="ROBOT", help="hyq, go1 or a robot TOML file (default: each task's robot)")
    p.add_argument("--gait", choices=("walk", "trot", "free"), help="default: each task's gait, else walk")
    p.add_argument("--jobs", "-j", type=int, metavar="N", help="worker processes (default: the CPUs available)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="plan on a Dask cluster: the scheduler's address (tcp://HOST:PORT) or scheduler file, "
                   "instead of local worker processes")
    p.add_argument("--time-limit", type=float, metavar="S", help="MILP time limit per terrain, seconds")
    p.add_argument("--total-time-limit", type=float, metavar="S",
                   help="wall-clock limit of each terrain's whole plan, seconds (no plan by then: timeout)")
    p.add_argument("--footsteps", type=int, metavar="N", help="footsteps per plan (default: task's or estimated)")
    p.add_argument("--payload", type=float, metavar="KG", help="extra mass at the CoM, kg")
    p.add_argument("--force", action="store_true", help="re-plan every terrain, also those already planned")
    p.add_argument("--retry-infeasible", action="store_true",
                   help="re-plan terrains whose earlier result is infeasible (timeouts are always retried)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress display on stderr")
    p.set_defaults(func=cmd_batch)

    p = sub.add_parser("verify", help="check a plan file against exact physics")
    p.add_argument("plan", metavar="PLAN.json")
    p.add_argument("terrain", metavar="TERRAIN", nargs="?",
                   help="terrain JSON file or bundled name (default: the plan's terrain)")
    p.add_argument("--robot", metavar="ROBOT",
                   help="hyq, go1 or a robot TOML file (default: the plan's robot)")
    p.set_defaults(func=cmd_verify)

    p = sub.add_parser(
        "plot",
        help="draw a plan file (PNG/PDF/SVG): views, gait diagram, forces, margin",
        description="One figure of a plan: top view (surfaces, footholds per leg numbered in touchdown "
        "order, CoM path), side view (heights, swing arcs), gait diagram, contact forces per leg and the "
        "friction-cone margin over time. A plan without motion gives the terrain and the reason (exit 1).",
    )
    p.add_argument("plan", metavar="PLAN.json")
    p.add_argument("terrain", metavar="TERRAIN", nargs="?",
                   help="terrain JSON file or bundled name (default: the plan's terrain)")
    p.add_argument("-o", "--output", metavar="PLAN.png",
                   help="figure file, .png, .pdf or .svg (default: the plan's path with .png)")
    p.add_argument("--dpi", type=int, default=110, help="resolution of a PNG (default: 110)")
    p.add_argument("--simulation", metavar="REPORT.json",
                   help="draw planned against simulated CoM and contact forces from a `gaitplan simulate` report "
                   "instead (default output: the report's path with .png)")
    p.add_argument("--guide", metavar="GUIDE.json",
                   help="also draw this guide path (from 'gaitplan guide') under the plan; 'auto': recompute the "
                   "guide of a long-course plan from its terrain, robot, start and goal")
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser(
        "view",
        help="write a standalone 3D HTML view of a plan file (works offline)",
        description="One self-contained HTML page (no network needed): the terrain in 3D, the footholds, "
        "the CoM path and an animation of the feet and the CoM with play/pause and a time slider.",
    )
    p.add_argument("plan", metavar="PLAN.json")
    p.add_argument("terrain", metavar="TERRAIN", nargs="?",
                   help="terrain JSON file or bundled name (default: the plan's terrain)")
    p.add_argument("-o", "--output", metavar="PLAN.html",
                   help="page file (default: the plan's path with .html)")
    p.add_argument("--guide", metavar="GUIDE.json",
                   help="also draw this guide path (from 'gaitplan guide'): CoM path, headings, footholds, under "
                   "the plan; 'auto': recompute the guide of a long-course plan from its terrain, robot, start, goal")
    p.set_defaults(func=cmd_view)

    p = sub.add_parser(
        "export",
        help="write a plan for a controller: ocs2 mode schedule or CSV",
        description="ocs2: the contact phases as ocs2's ModeSchedule (eventTimes and modeSequence, boost INFO "
        "text that loadModeSchedule(file, \"initialModeSchedule\") reads, with a table of each phase's contact "
        "flags). csv: the footsteps and the CoM knots in one table (a 'record' column tells them apart). A plan "
        "without a usable motion (infeasible, timeout) exits 1 and writes nothing.",
    )
    p.add_argument("plan", metavar="PLAN.json")
    p.add_argument("--format", required=True, choices=("ocs2", "csv"), help="ocs2 (.info) or csv")
    p.add_argument("-o", "--output", metavar="FILE", help="output file (default: the plan's path with .info or .csv)")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser(
        "simulate",
        help="roll a plan out in MuJoCo physics with a whole-body controller; report the tracking",
        description="Physics rollout of a plan (MuJoCo, 1 kHz): the robot compiled from its URDF, the terrain's "
        "surfaces as thin collision prisms, a whole-body controller (virtual model, QP over accelerations and "
        "contact forces, joint PD) tracking the plan. Writes a JSON report (fall, CoM and orientation errors, "
        "slip, contact mismatch, touchdown timing, torques, real-time factor) and prints a summary line. "
        "Exit 0 tracked without a fall, 1 the robot fell.",
    )
    p.add_argument("plan", metavar="PLAN.json")
    p.add_argument("terrain", metavar="TERRAIN", nargs="?",
                   help="terrain JSON file or bundled name (default: the plan's terrain)")
    p.add_argument("--robot", metavar="ROBOT", help="hyq, go1 or a robot TOML file (default: the plan's robot)")
    p.add_argument("-o", "--output", metavar="REPORT.json",
                   help="report file (default: the plan's path with .sim.json)")
    p.add_argument("--plot", metavar="FIG.png", help="also draw planned against simulated CoM and forces")
    p.add_argument("--json", action="store_true", help="print the report JSON on stdout instead of the summary")
    media = p.add_mutually_exclusive_group()
    media.add_argument("--video", metavar="FILE.mp4", help="render an MP4 of the rollout (needs OpenGL and ffmpeg)")
    media.add_argument("--frames", metavar="DIR", help="render PNG frames of the rollout into DIR (needs OpenGL)")
    p.add_argument("--fps", type=float, default=30.0, metavar="N", help="frames per second of --video/--frames "
                   "(default 30)")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser(
        "bench",
        help="time the planner on fixed benchmark suites",
        description="Run fixed benchmark suites (seeds fixed): a Markdown table on stdout, every run's "
        "raw stats, the machine and the date in a JSON file. Times exclude verification.",
    )
    p.add_argument("--suite", default="paper", metavar="SUITE",
                   help="paper, scaling, replan, robots or all (comma-separated; default: paper)")
    p.add_argument("--repeats", type=int, default=3, metavar="N",
                   help="timed plans per row (replan: replans after the first plan); default 3")
    p.add_argument("--warmup", type=int, default=1, metavar="N", help="untimed plans per row first; default 1")
    p.add_argument("--time-limit", type=float, metavar="S", help="MILP time limit per plan, seconds")
    p.add_argument("--only", metavar="TEXT", help="keep rows whose label or terrain contains TEXT (comma-separated)")
    p.add_argument("--json", default="out/bench.json", metavar="OUT.json",
                   help="report file (default: out/bench.json; the folder is created)")
    p.add_argument("--quick", action="store_true",
                   help="one small row per suite, 1 repeat, no warm-up (a smoke test)")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser(
        "serve",
        help="run the HTTP planning service",
        description="Serve the HTTP JSON API (see README, 'HTTP service'). Flags override the GAITPLAN_HOST, "
        "GAITPLAN_PORT, GAITPLAN_WORKERS and GAITPLAN_DB environment variables.",
    )
    p.add_argument("--host", metavar="HOST", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, metavar="PORT", help="port (default 8000)")
    p.add_argument("--workers", type=int, metavar="N", help="solver worker processes (default: cores - 1)")
    p.add_argument("--db", metavar="PATH", help="SQLite file of the durable jobs")
    p.set_defaults(func=cmd_serve)
    return parser


def _error(message: str) -> None:
    print(f"{PROG}: error: {' '.join(message.split())}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI with ``argv`` (default: ``sys.argv[1:]``); returns the exit code."""
    debug = bool(os.environ.get("GAITPLAN_DEBUG"))
    try:
        args = build_parser().parse_args(argv)
        code: int = args.func(args)
        return code
    except SystemExit as exc:  # --help and --version
        return exc.code if isinstance(exc.code, int) else EXIT_OK
    except BrokenPipeError:  # the reader went away: stop quietly
        with contextlib.suppress(OSError, ValueError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (_UsageError, InvalidInputError) as exc:
        _error(str(exc))
        return EXIT_INPUT
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        where = getattr(exc, "filename", None)
        reason = getattr(exc, "strerror", None) or str(exc)
        _error(f"{where}: {reason}" if where else reason)
        return EXIT_INPUT
    except Exception as exc:  # the last line of defence: one line, no traceback
        if debug:
            traceback.print_exc()
        hint = "" if debug else f" (rerun with GAITPLAN_DEBUG=1 {PROG} ... for the traceback)"
        print(f"{PROG}: internal error: {type(exc).__name__}: {exc}{hint}".replace("\n", " "),
              file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
