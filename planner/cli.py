"""Command-line interface: ``gaitplan terrains | robots | check | plan | verify``.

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
    from .robot import LEGS, bundled_robots, load_robot

    rows = [["name", "mass kg", "CoM height m", "reach box XxYxZ m", "description"]]
    for name in bundled_robots():
        robot = load_robot(name)
        sizes = [
            "x".join(f"{s:.2f}" for s in size)
            for size in robot.reach_upper_m - robot.reach_lower_m
        ]
        boxes = sizes[0] if len(set(sizes)) == 1 else ", ".join(
            f"{leg} {s}" for leg, s in zip(LEGS, sizes, strict=True)
        )
        rows.append(
            [name, f"{robot.mass_kg:.1f}", f"{robot.com_height_m:.3f}", boxes, robot.description]
        )
    _print_table(rows)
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
    if args.payload is not None:
        options["payload_kg"] = args.payload
    if args.no_verify:
        options["verify"] = False
    terrain = load_terrain(args.terrain)
    problem = make_problem(
        terrain,
        robot=args.robot,
        start=_pose(args.start, "--start"),
        goal=_pose(args.goal, "--goal"),
        gait=args.gait,
        **options,
    )
    default = Path("out") / f"{terrain.name}_{problem.robot.name}_{problem.gait}.json"
    out = Path(args.output) if args.output else default
    try:  # fail now, not after the solve, if the plan cannot be written there
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        reason = f"cannot create the folder: {exc.strerror}"
        raise InvalidInputError(str(out), "-o", reason) from None
    with _solver_stdout_silenced():
        result = _interruptible(solve_plan, problem)
    try:
        result.write(out)
    except OSError as exc:
        raise InvalidInputError(str(out), "-o", f"cannot write the plan: {exc.strerror}") from None
    if args.json:
        print(result.to_json(indent=1))
    else:
        print(_plan_summary(result, out))
    return EXIT_OK if result.status in ("optimal", "feasible") else EXIT_NO_PLAN


def _plan_summary(result: Any, out: Path) -> str:
    """One paragraph about a plan: what was asked, what came out, how long it took."""
    stats = result.stats
    what = f"{result.robot_name}, {result.gait} gait, terrain '{result.terrain}'"
    parts: list[str] = []
    if result.status in ("optimal", "feasible"):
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
        if result.status in ("optimal", "feasible"):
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
    parts.append(f"plan written to {out}")
    return " ".join(parts)


def cmd_verify(args: argparse.Namespace) -> int:
    """Re-check a plan file against the terrain and the robot's URDF."""
    from .plan import load_plan
    from .robot import load_robot
    from .terrain import load_terrain
    from .verify import format_report, verify

    try:
        plan = load_plan(args.plan)
    except UnicodeDecodeError:
        raise PlanFileError(args.plan, "", "not a text file (not UTF-8), so not a plan") from None
    if args.terrain is not None:
        terrain = load_terrain(args.terrain)
    else:
        try:
            terrain = load_terrain(plan.terrain)
        except InvalidInputError:
            raise PlanFileError(
                args.plan, "terrain",
                f"{plan.terrain!r} is not a bundled terrain; give the terrain file: "
                f"{PROG} verify {args.plan} TERRAIN.json",
            ) from None
    robot = load_robot(args.robot or plan.robot_name)
    report = verify(plan, terrain, robot)
    print(f"plan {args.plan}: status {plan.status}, robot {robot.name}, gait {plan.gait}, "
          f"terrain {terrain.name!r}")
    print(format_report(report))
    return EXIT_OK if report.passed else EXIT_NO_PLAN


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
    p.add_argument("--payload", type=float, metavar="KG", help="extra mass at the CoM, kg")
    p.add_argument("--no-verify", action="store_true", help="skip the independent verifier")
    p.add_argument("-o", "--output", metavar="PLAN.json",
                   help="output file (default: out/<terrain>_<robot>_<gait>.json)")
    p.add_argument("--json", action="store_true", help="print the plan JSON instead of a summary")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("verify", help="check a plan file against exact physics")
    p.add_argument("plan", metavar="PLAN.json")
    p.add_argument("terrain", metavar="TERRAIN", nargs="?",
                   help="terrain JSON file or bundled name (default: the plan's terrain)")
    p.add_argument("--robot", metavar="ROBOT",
                   help="hyq, go1 or a robot TOML file (default: the plan's robot)")
    p.set_defaults(func=cmd_verify)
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
