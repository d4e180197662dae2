"""Batch planning: every terrain file of a list of paths, in parallel worker processes.

:func:`run_batch` is the library call behind ``gaitplan batch``::

    from planner.batch import run_batch

    if __name__ == "__main__":  # workers are spawned: guard the script's entry point
        summary = run_batch(["terrains/"], "out/batch", robot="hyq", jobs=2)
        print(summary.counts, summary.all_verified)

What it does, for each terrain file (folders and glob patterns expand):

* The terrain is loaded and the problem built in the parent process (fast): a
  terrain that fails validation, or has no task and no robot/start/goal given,
  is recorded ``failed`` with the validation message and never reaches a worker.
* Resume: the plan file ``OUTDIR/<stem>_<robot>_<gait>.json`` is kept, not
  re-planned, when it loads with :func:`planner.plan.load_plan`, is for the same
  robot, gait and terrain name, records the same ``stats.input_sha256`` (a
  SHA-256 of the terrain file's bytes, the robot, the gait, start, goal, every
  planner option and the gaitplan version, see :func:`input_key`), and its
  status is a final one: ``optimal`` or ``feasible`` with a passed verification,
  or ``infeasible``. A ``timeout`` depends on the machine's load, so it is
  re-planned; so is everything when ``force`` is set, and infeasible results
  when ``retry_infeasible`` is set.
* The others are planned by ``jobs`` long-lived worker processes (``spawn``
  start method: each worker is a fresh interpreter with its own HiGHS; no HiGHS
  ``threads`` option is passed). Each worker writes its plan atomically. A
  worker's stdout (HiGHS's banner) goes to /dev/null and its stderr (warnings,
  and the Python stack of a fatal crash via :mod:`faulthandler`) to
  ``OUTDIR/batch.log``. A worker that dies (segfault, ``os._exit``, killed for
  memory) is seen through its process sentinel: its terrain is recorded
  ``failed`` with the exit code or signal, a new worker replaces it and the
  batch goes on.
* The summary ``OUTDIR/summary.csv`` and ``OUTDIR/summary.json`` is rewritten
  atomically after every terrain, so it is always up to date with what is done.
* Ctrl-C (``KeyboardInterrupt``) terminates the workers, keeps every plan
  written so far, writes the summary of what is done (``complete`` false, the
  rest listed as ``pending``) and raises :class:`BatchInterrupted`, a
  ``KeyboardInterrupt`` that carries that summary.

Statuses in the summary: the plan's status (``optimal``, ``feasible``,
``infeasible``, ``timeout``) or ``failed`` (invalid input, a crashed worker, an
error inside the planner). Only ``optimal``/``feasible`` plans whose
verification passed count as verified.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import datetime as _dt
import faulthandler
import glob
import hashlib
import io
import json
import math
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any

from . import __version__
from .errors import InvalidInputError

SUMMARY_SCHEMA_VERSION = "1"
SUMMARY_CSV = "summary.csv"
SUMMARY_JSON = "summary.json"
WORKER_LOG = "batch.log"
VERIFIED_STATUSES = ("optimal", "feasible")
FAILED = "failed"
COLUMNS: tuple[str, ...] = (
    "terrain", "file", "robot", "gait", "status", "verified", "footsteps", "duration_s",
    "min_margin_n", "build_s", "solve_s", "verify_s", "total_s", "wall_s", "reused", "plan", "reason", "worker",
)
"""Columns of ``summary.csv`` (and keys of each ``results`` entry of ``summary.json``)."""

_POLL_S = 0.25  # how often the parent wakes up to refresh the progress display, seconds
_TERMINATE_GRACE_S = 3.0  # how long a terminated worker may take before it is killed, seconds
_GLOB_CHARS = frozenset("*?[")


# --------------------------------------------------------------------------- results


@dataclass(frozen=True)
class TerrainResult:
    """One row of the batch summary: what became of one terrain file.

    Attributes:
        terrain: terrain name (the file's ``name``; the file stem if it could not be read).
        file: the terrain file, as found from the paths given.
        robot, gait: robot name and gait planned ("" when the input was refused first).
        status: the plan's status, or ``failed`` (see the module docstring).
        verified: the plan passed every hard check of the verifier; None when there
            is no verification (no motion was planned, or the terrain failed).
        footsteps: footsteps planned (N_f, not counting the initial stance), or None.
        duration_s: duration of the planned motion, seconds (None without a plan).
        min_margin_n: smallest friction-cone margin over the plan, newtons (None without a plan).
        build_s, solve_s, verify_s, total_s: the planner's model building, solver
            (MILP + conic), verification and total times, seconds.
        wall_s: wall time of this terrain in its worker (loading included), seconds;
            None for a plan kept from an earlier run.
        reused: the plan file was kept from an earlier run (not re-planned).
        plan: the plan file name, inside the output folder ("" when none was written).
        reason: why there is no verified plan (the planner's message, the validation
            error or the crash), or a note on a feasible plan.
        worker: where it was planned: ``local:<pid>`` for a worker process of this
            machine, the Dask worker's address (``tcp://host:port``) for a batch on a
            cluster; "" when nothing ran (kept from an earlier run, refused input).
    """

    terrain: str
    file: str
    robot: str = ""
    gait: str = ""
    status: str = FAILED
    verified: bool | None = None
    footsteps: int | None = None
    duration_s: float | None = None
    min_margin_n: float | None = None
    build_s: float | None = None
    solve_s: float | None = None
    verify_s: float | None = None
    total_s: float | None = None
    wall_s: float | None = None
    reused: bool = False
    plan: str = ""
    reason: str = ""
    worker: str = ""

    @property
    def ok(self) -> bool:
        """A verified plan: status optimal or feasible and verification passed."""
        return self.status in VERIFIED_STATUSES and self.verified is True

    @property
    def category(self) -> str:
        """``done`` (verified plan), ``failed``, or ``infeasible`` (any other: no usable plan)."""
        if self.ok:
            return "done"
        return FAILED if self.status == FAILED else "infeasible"

    def to_dict(self) -> dict[str, Any]:
        return {name: getattr(self, name) for name in COLUMNS}


@dataclass(frozen=True)
class BatchSummary:
    """What a batch did.

    Attributes:
        results: one row per terrain that is done, in the order the files were given.
        pending: terrain files not done (only after an interruption).
        outdir: the output folder.
        jobs: worker processes used.
        wall_s: wall time of the whole batch, seconds.
        interrupted: the batch was stopped by Ctrl-C before the end.
        options: the options the batch ran with (robot, gait, footsteps, ...).
    """

    results: tuple[TerrainResult, ...]
    pending: tuple[str, ...]
    outdir: Path
    jobs: int
    wall_s: float
    interrupted: bool = False
    options: dict[str, Any] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        return not self.interrupted and not self.pending

    @property
    def all_verified(self) -> bool:
        """Every terrain got a verified plan (the condition for exit code 0)."""
        return self.complete and all(r.ok for r in self.results)

    @property
    def counts(self) -> dict[str, int]:
        cats = [r.category for r in self.results]
        return {
            "terrains": len(self.results) + len(self.pending),
            "done": cats.count("done"),
            "infeasible": cats.count("infeasible"),
            "failed": cats.count(FAILED),
            "reused": sum(r.reused for r in self.results),
            "planned": sum(not r.reused and r.wall_s is not None for r in self.results),
            "pending": len(self.pending),
        }

    @property
    def summary_csv(self) -> Path:
        return self.outdir / SUMMARY_CSV

    @property
    def summary_json(self) -> Path:
        return self.outdir / SUMMARY_JSON

    def to_dict(self) -> dict[str, Any]:
        return {
            "schema_version": SUMMARY_SCHEMA_VERSION,
            "gaitplan_version": __version__,
            "written": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "complete": self.complete,
            "interrupted": self.interrupted,
            "all_verified": self.all_verified,
            "jobs": self.jobs,
            "wall_s": round(self.wall_s, 3),
            "options": self.options,
            "counts": self.counts,
            "results": [r.to_dict() for r in self.results],
            "pending": list(self.pending),
        }


class BatchInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`run_batch`; ``summary`` holds what was done (also written to disk)."""

    def __init__(self, summary: BatchSummary) -> None:
        super().__init__("batch interrupted")
        self.summary = summary


# --------------------------------------------------------------------------- inputs


def expand_paths(paths: Iterable[str | os.PathLike[str]], outdir: str | os.PathLike[str] | None = None) -> list[Path]:
    """The terrain files named by ``paths``, in order, each once.

    A folder gives the ``*.json`` files directly inside it (sorted); a pattern with
    ``*``, ``?`` or ``[`` is expanded like a shell glob (``**`` recurses); a file is
    taken as it is; a name that is none of these but a bundled terrain (``flat``)
    gives the bundled file. Files inside ``outdir`` found through a folder or a
    pattern are skipped (they are plans and summaries, not terrains).

    Raises:
        InvalidInputError: a path that gives no terrain file (missing file, empty
            folder, pattern without a match); the message names it.
    """
    from .terrain import bundled_terrain_dir, bundled_terrains

    out_resolved = Path(outdir).resolve() if outdir is not None else None
    found: list[Path] = []
    seen: set[Path] = set()

    def add(path: Path, explicit: bool) -> None:
        real = path.resolve()
        if real in seen:
            return
        if not explicit and out_resolved is not None and real.parent == out_resolved:
            return
        seen.add(real)
        found.append(path)

    for raw in paths:
        text = os.fspath(raw)
        path = Path(text)
        if any(c in text for c in _GLOB_CHARS) and not path.exists():
            matches = [Path(m) for m in sorted(glob.glob(text, recursive=True))]
            files = [m for m in matches if m.is_file()]
            if not files:
                raise InvalidInputError(text, "PATHS", "the pattern matches no file")
            for m in files:
                add(m, explicit=False)
        elif path.is_dir():
            files = sorted(p for p in path.glob("*.json") if p.is_file())
            files = [p for p in files if out_resolved is None or p.resolve().parent != out_resolved]
            if not files:
                raise InvalidInputError(text, "PATHS", "the folder holds no .json terrain file")
            for p in files:
                add(p, explicit=False)
        elif path.is_file():
            add(path, explicit=True)
        else:
            stem = text.removesuffix(".json")
            if os.sep in text or "/" in text or stem not in bundled_terrains():
                raise InvalidInputError(text, "PATHS", "no such file, folder or bundled terrain")
            add(bundled_terrain_dir() / f"{stem}.json", explicit=True)
    if not found:
        raise InvalidInputError("<arguments>", "PATHS", "no terrain files given")
    return found


def input_key(terrain_bytes: bytes, problem: Any, robot_ref: str | None = None) -> str:
    """SHA-256 (hex) of what a plan depends on: the terrain file's bytes, the robot
    (name, mass, URDF bytes, and the robot TOML's bytes when ``robot_ref`` is a
    file), the gait, the start and goal poses, every planner option and the
    gaitplan version.

    Stored in the plan as ``stats.input_sha256``; a plan whose key differs from the
    current inputs' is re-planned.
    """
    robot = problem.robot
    robot_id: dict[str, Any] = {"name": robot.name, "mass_kg": round(float(robot.mass_kg), 9)}
    for label, source in (("urdf_sha256", getattr(robot, "urdf_path", None)), ("toml_sha256", robot_ref)):
        if source and Path(source).is_file():
            with contextlib.suppress(OSError):
                robot_id[label] = hashlib.sha256(Path(source).read_bytes()).hexdigest()
    payload = {
        "terrain_sha256": hashlib.sha256(terrain_bytes).hexdigest(),
        "robot": robot_id,
        "gait": problem.gait,
        "start": [*problem.start.xy, problem.start.yaw],
        "goal": [*problem.goal.xy, problem.goal.yaw],
        "options": dataclasses.asdict(problem.options),
        "gaitplan": __version__,
    }
    text = json.dumps(payload, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()


@dataclass
class _Task:
    """One terrain to plan (sent to a worker; plain data so it pickles)."""

    index: int
    file: str
    terrain: str
    robot_ref: str | None
    robot: str
    gait: str
    options: dict[str, Any]
    plan_path: str
    key: str


def _check_options(jobs: int, footsteps: int | None, time_limit_s: float | None,
                   payload_kg: float | None, total_time_limit_s: float | None = None) -> None:
    def bad(flag: str, why: str) -> None:
        raise InvalidInputError("<arguments>", flag, why)

    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        bad("--jobs", f"must be a positive integer, got {jobs!r}")
    if footsteps is not None and (isinstance(footsteps, bool) or not isinstance(footsteps, int) or footsteps < 1):
        bad("--footsteps", f"must be a positive integer, got {footsteps!r}")
    if time_limit_s is not None and not (math.isfinite(time_limit_s) and time_limit_s > 0):
        bad("--time-limit", f"must be a positive number of seconds, got {time_limit_s!r}")
    if total_time_limit_s is not None and not (math.isfinite(total_time_limit_s) and total_time_limit_s > 0):
        bad("--total-time-limit", f"must be a positive number of seconds, got {total_time_limit_s!r}")
    if payload_kg is not None and not (math.isfinite(payload_kg) and payload_kg >= 0):
        bad("--payload", f"must be a non-negative mass in kg, got {payload_kg!r}")


def _prepare_outdir(outdir: Path) -> None:
    """Create ``outdir`` and make sure files can be written there (else InvalidInputError)."""
    try:
        outdir.mkdir(parents=True, exist_ok=True)
        probe = outdir / f".gaitplan-write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise InvalidInputError(str(outdir), "-o", f"cannot write there: {exc.strerror or exc}") from None


def default_jobs() -> int:
    """Worker processes by default: the CPUs this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


# --------------------------------------------------------------------------- rows


def _num(value: Any, digits: int = 3) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return None
    return round(float(value), digits)


def _row_from_plan(task: _Task, plan: Any, reused: bool, wall_s: float | None, worker: str = "") -> TerrainResult:
    stats = plan.stats or {}
    has_motion = plan.trajectory is not None
    solve = [stats.get(k) for k in ("milp_s", "conic_s")]
    solve_s = sum(v for v in solve if isinstance(v, int | float)) if any(
        isinstance(v, int | float) for v in solve) else None
    footsteps = stats.get("footsteps")
    return TerrainResult(
        terrain=task.terrain, file=task.file, robot=plan.robot_name, gait=plan.gait, status=plan.status,
        verified=None if plan.verification is None else bool(plan.verification.passed),
        footsteps=int(footsteps) if isinstance(footsteps, int | float) and math.isfinite(footsteps) else None,
        duration_s=_num(plan.duration_s) if has_motion else None,
        min_margin_n=_num(plan.min_margin, 2) if has_motion else None,
        build_s=_num(stats.get("build_s")), solve_s=_num(solve_s), verify_s=_num(stats.get("verify_s")),
        total_s=_num(stats.get("total_s")), wall_s=_num(wall_s), reused=reused,
        plan=Path(task.plan_path).name, reason=" ".join(str(plan.message).split()), worker=worker,
    )


def _failed_row(task: _Task, reason: str, wall_s: float | None = None, worker: str = "") -> TerrainResult:
    return TerrainResult(terrain=task.terrain, file=task.file, robot=task.robot, gait=task.gait,
                         status=FAILED, wall_s=_num(wall_s), reason=" ".join(reason.split()), worker=worker)


def _reusable(task: _Task, retry_infeasible: bool) -> Any:
    """The plan already written for ``task`` if it is valid for resume (see the module docstring), else None."""
    from .plan import load_plan

    path = Path(task.plan_path)
    if not path.is_file():
        return None
    try:
        plan = load_plan(path)
    except (InvalidInputError, UnicodeDecodeError, ValueError, RecursionError):
        return None
    if plan.stats.get("input_sha256") != task.key:
        return None
    if (plan.robot_name, plan.gait, plan.terrain) != (task.robot, task.gait, task.terrain):
        return None
    if plan.status in VERIFIED_STATUSES:
        return plan if plan.verification is not None and plan.verification.passed else None
    if plan.status == "infeasible" and not retry_infeasible:
        return plan
    return None


# --------------------------------------------------------------------------- worker side


def _plan_task(task: _Task) -> TerrainResult:
    """Plan one terrain and write its plan (runs in a worker process)."""
    from dataclasses import replace

    from . import solve
    from .problem import make_problem

    t0 = time.perf_counter()
    here = f"local:{os.getpid()}"
    try:
        problem = make_problem(task.file, robot=task.robot_ref, gait=task.gait, **task.options)
        result = solve.plan(problem)
        result = replace(result, stats={**result.stats, "input_sha256": task.key})
        result.write(task.plan_path)
    except InvalidInputError as exc:
        return _failed_row(task, str(exc), time.perf_counter() - t0, worker=here)
    except OSError as exc:
        return _failed_row(task, f"cannot write the plan {task.plan_path}: {exc.strerror or exc}",
                           time.perf_counter() - t0, worker=here)
    except Exception as exc:  # an error inside the planner: this terrain fails, the batch goes on
        return _failed_row(task, f"internal error: {type(exc).__name__}: {exc}", time.perf_counter() - t0,
                           worker=here)
    return _row_from_plan(task, result, reused=False, wall_s=time.perf_counter() - t0, worker=here)


def _worker_main(conn: Connection, log_path: str, debug: bool) -> None:
    """A worker: plan the tasks the parent sends until it sends None or goes away."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides when to stop
    with contextlib.suppress(OSError):
        if debug:  # solver output to the terminal's stderr
            os.dup2(2, 1)
        else:
            null_fd = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null_fd, 1)  # HiGHS's banner and log: off the progress display
            os.close(null_fd)
            log_fd = os.open(log_path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
            os.dup2(log_fd, 2)  # warnings and crash stacks: to OUTDIR/batch.log
            os.close(log_fd)
    faulthandler.enable()  # a segfault leaves the Python stack in the log
    from . import problem, solve  # noqa: F401  (import the solvers once, before the first task)
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        stamp = _dt.datetime.now().isoformat(timespec="seconds")
        print(f"== {stamp} worker {os.getpid()}: planning {task.file}", file=sys.stderr, flush=True)
        row = _plan_task(task)
        sys.stderr.flush()
        try:
            conn.send(row)
        except (BrokenPipeError, OSError):
            return


class _Worker:
    """A worker process, its pipe and the task it is running."""

    def __init__(self, ctx: Any, log_path: Path, debug: bool) -> None:
        parent_conn, child_conn = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_worker_main, args=(child_conn, str(log_path), debug),
                                name="gaitplan-batch-worker", daemon=True)
        with _sigint_ignored():  # inherited through exec: Ctrl-C reaches only the parent
            self.proc.start()
        child_conn.close()
        self.conn: Connection = parent_conn
        self.task: _Task | None = None
        self.started = 0.0
        self.started_epoch = 0.0

    def send(self, task: _Task) -> bool:
        self.task, self.started, self.started_epoch = task, time.perf_counter(), time.time()
        try:
            self.conn.send(task)
        except (BrokenPipeError, OSError):
            return False
        return True

    def death_reason(self) -> str:
        self.proc.join(1.0)
        code = self.proc.exitcode
        if code is None:
            self.proc.kill()
            self.proc.join(1.0)
            return "the worker process stopped answering"
        if code < 0:
            try:
                name = signal.Signals(-code).name
            except ValueError:
                name = f"signal {-code}"
            hint = " (out of memory?)" if -code == signal.SIGKILL else ""
            return f"the worker process was killed by {name}{hint}"
        return f"the worker process exited with code {code}"

    def stop(self, terminate: bool) -> None:
        if terminate and self.proc.is_alive():
            self.proc.terminate()
        else:
            with contextlib.suppress(BrokenPipeError, OSError):
                self.conn.send(None)
        self.proc.join(_TERMINATE_GRACE_S)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join(1.0)
        with contextlib.suppress(OSError):
            self.conn.close()


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """Ignore SIGINT while the block runs (only possible from the main thread)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


# --------------------------------------------------------------------------- progress


def _fmt_clock(seconds: float | None) -> str:
    if seconds is None or not math.isfinite(seconds):
        return "-:--:--"
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def _describe(row: TerrainResult) -> str:
    if row.ok:
        what = f"{row.status}, verified"
    elif row.status == FAILED:
        what = f"FAILED: {row.reason}"
    else:
        what = row.status + (", verification failed" if row.verified is False else "")
    took = f" ({row.wall_s:.1f} s)" if row.wall_s is not None else ""
    return f"{Path(row.file).name}: {what}{took}"


class _Progress:
    """Progress on stderr: a rich bar on a terminal, plain lines otherwise, or nothing."""

    def __init__(self, mode: str, total: int) -> None:
        self.mode = mode
        self.total = total
        self.counts = {"done": 0, "infeasible": 0, FAILED: 0}
        self.finished = 0
        self.planned_here = 0
        self.t0 = time.perf_counter()
        self._bar: Any = None
        self._task: Any = None

    def start(self, known: Sequence[TerrainResult], refused: int, to_plan: int, jobs: int) -> None:
        for row in known:
            self.counts[row.category] += 1
        self.finished = len(known)
        head = (f"batch: {self.total} terrain(s): {len(known) - refused} kept from an earlier run, "
                f"{refused} refused (invalid input), {to_plan} to plan"
                + (f" on {jobs} worker(s)" if to_plan else ""))
        if self.mode == "bar":
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            console = Console(stderr=True)
            self._bar = Progress(
                TextColumn("[bold]batch"), BarColumn(bar_width=20), MofNCompleteColumn(),
                TextColumn("[green]{task.fields[done]} done[/] [yellow]{task.fields[infeasible]} infeasible[/]"
                           " [red]{task.fields[failed]} failed[/]"),
                TimeElapsedColumn(), TextColumn("elapsed,"), TimeRemainingColumn(), TextColumn("left"),
                console=console, speed_estimate_period=3600.0, transient=False,
            )
            self._bar.start()
            self._bar.console.print(head, highlight=False)
            self._task = self._bar.add_task("batch", total=self.total, completed=self.finished,
                                            **self._fields())
        elif self.mode == "lines":
            print(head, file=sys.stderr, flush=True)
        for row in known:
            if row.status == FAILED:
                self._line(row, refused=True)

    def _line(self, row: TerrainResult, refused: bool = False) -> None:
        if self._bar is not None:
            from rich.markup import escape

            mark = {"done": "[green]✓[/]", "infeasible": "[yellow]∅[/]", FAILED: "[red]✗[/]"}[row.category]
            self._bar.console.print(f"{mark} {escape(_describe(row))}", highlight=False)
        elif self.mode == "lines" and refused:
            print(f"batch refused {_describe(row)}", file=sys.stderr, flush=True)
        elif self.mode == "lines":
            c = self.counts
            print(f"batch [{self.finished}/{self.total}] {_describe(row)} | done {c['done']}, infeasible "
                  f"{c['infeasible']}, failed {c[FAILED]} | elapsed {_fmt_clock(time.perf_counter() - self.t0)}, "
                  f"remaining ~{_fmt_clock(self._remaining_s())}", file=sys.stderr, flush=True)

    def _fields(self) -> dict[str, int]:
        return {"done": self.counts["done"], "infeasible": self.counts["infeasible"], "failed": self.counts[FAILED]}

    def _remaining_s(self) -> float | None:
        left = self.total - self.finished
        if left == 0:
            return 0.0
        if self.planned_here == 0:
            return None
        return (time.perf_counter() - self.t0) / self.planned_here * left

    def advance(self, row: TerrainResult) -> None:
        self.counts[row.category] += 1
        self.finished += 1
        self.planned_here += 1
        self._line(row)
        if self._bar is not None:
            self._bar.update(self._task, advance=1, **self._fields())

    def stop(self) -> None:
        if self._bar is not None:
            with contextlib.suppress(Exception):
                self._bar.stop()
            self._bar = None


# --------------------------------------------------------------------------- summary files


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def write_summary(summary: BatchSummary) -> tuple[Path, Path]:
    """Write ``summary.csv`` and ``summary.json`` into the output folder, each atomically."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(COLUMNS)
    for row in summary.results:
        writer.writerow([_cell(getattr(row, c)) for c in COLUMNS])
    _atomic_write(summary.summary_csv, buf.getvalue())
    _atomic_write(summary.summary_json, json.dumps(summary.to_dict(), indent=1, allow_nan=False) + "\n")
    return summary.summary_csv, summary.summary_json


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


# --------------------------------------------------------------------------- the batch


def _plan_names(files: Sequence[Path], robots: Sequence[str], gaits: Sequence[str]) -> list[str]:
    """Plan file names ``<stem>_<robot>_<gait>.json``; a stem shared by several files gets a hash of its path."""
    stems = [f.stem for f in files]
    names = []
    for f, stem, robot, gait in zip(files, stems, robots, gaits, strict=True):
        if stems.count(stem) > 1:
            stem = f"{stem}-{hashlib.sha256(str(f.resolve()).encode()).hexdigest()[:8]}"
        names.append(f"{stem}_{robot}_{gait}.json")
    return names


def run_batch(
    paths: Iterable[str | os.PathLike[str]],
    outdir: str | os.PathLike[str],
    robot: str | None = None,
    gait: str | None = None,
    jobs: int | None = None,
    time_limit_s: float | None = None,
    footsteps: int | None = None,
    payload_kg: float | None = None,
    force: bool = False,
    retry_infeasible: bool = False,
    progress: str = "auto",
    scheduler: str | None = None,
    total_time_limit_s: float | None = None,
) -> BatchSummary:
    """Plan every terrain file of ``paths`` into ``outdir``; returns the summary (also written there).

    Args:
        paths: terrain files, folders (their ``*.json``), glob patterns or bundled names.
        outdir: output folder for the plans, ``summary.csv``, ``summary.json`` and ``batch.log``.
        robot, gait: override each terrain's task (``None``: the task's; gait default walk).
        jobs: worker processes (default: the CPUs available).
        time_limit_s: MILP time limit per terrain, seconds (default: the planner's).
        total_time_limit_s: wall-clock limit of each terrain's whole plan, seconds (default:
            none; ``Options.total_time_limit_s``): a terrain without a plan by then is ``timeout``.
        footsteps: footsteps per plan (default: the task's, else the planner's estimate).
        payload_kg: extra mass at the CoM, kg.
        force: re-plan every terrain, also those with a valid plan from an earlier run.
        retry_infeasible: re-plan terrains whose earlier result is ``infeasible``.
        progress: ``"auto"`` (a bar when stderr is a terminal, else lines), ``"bar"``,
            ``"lines"`` or ``"off"``.
        scheduler: a Dask scheduler's address (``tcp://host:port``) or scheduler file: plan
            on that cluster instead of local worker processes (see :mod:`planner.dask_batch`);
            ``jobs`` must then be None.

    Raises:
        InvalidInputError: no terrain file found, an unwritable ``outdir``, an
            unknown robot or a bad option (nothing is planned then).
        BatchInterrupted: Ctrl-C; the summary of what was done is written and attached.
    """
    from .robot import load_robot

    if scheduler is not None:
        if jobs is not None:
            raise InvalidInputError("<arguments>", "--jobs", "sets local worker processes; with --scheduler the "
                                    "cluster's workers plan (leave --jobs out)")
        from .dask_batch import run_dask_batch

        return run_dask_batch(paths, outdir, scheduler, robot=robot, gait=gait, time_limit_s=time_limit_s,
                              footsteps=footsteps, payload_kg=payload_kg, force=force,
                              retry_infeasible=retry_infeasible, progress=progress,
                              total_time_limit_s=total_time_limit_s)
    t_start = time.perf_counter()
    out = Path(outdir)
    n_jobs = default_jobs() if jobs is None else jobs
    _check_options(n_jobs, footsteps, time_limit_s, payload_kg, total_time_limit_s)
    if progress not in ("auto", "bar", "lines", "off"):
        raise InvalidInputError("<arguments>", "progress", f"{progress!r} is not one of auto, bar, lines, off")
    files = expand_paths(paths, out)
    _prepare_outdir(out)
    if robot is not None:
        load_robot(robot)  # an unknown robot is a bad argument, not a failure of every terrain
    options = _planner_options(footsteps, time_limit_s, payload_kg, total_time_limit_s)
    batch_options = {"robot": robot, "gait": gait, "footsteps": footsteps, "time_limit_s": time_limit_s,
                     "total_time_limit_s": total_time_limit_s, "payload_kg": payload_kg, "force": force,
                     "retry_infeasible": retry_infeasible}

    results: dict[int, TerrainResult] = {}
    queue: deque[_Task] = deque()
    workers: list[_Worker] = []
    interrupted = False
    bar: _Progress | None = None

    def summary() -> BatchSummary:
        done = tuple(results[i] for i in sorted(results))
        pending = tuple(str(files[i]) for i in range(len(files)) if i not in results)
        return BatchSummary(results=done, pending=pending, outdir=out, jobs=n_jobs,
                            wall_s=time.perf_counter() - t_start, interrupted=interrupted,
                            options=batch_options)

    try:
        # 1. load and validate each terrain here (fast); resume what is already planned
        refused = _prepare_tasks(files, out, robot, gait, options, force, retry_infeasible, results, queue)
        write_summary(summary())

        # 2. plan the rest in worker processes
        mode = progress if progress != "auto" else ("bar" if sys.stderr.isatty() else "lines")
        bar = _Progress(mode, len(files))
        bar.start(list(results.values()), refused, len(queue), min(n_jobs, len(queue)))
        ctx = multiprocessing.get_context("spawn")
        log_path = out / WORKER_LOG
        debug = bool(os.environ.get("GAITPLAN_DEBUG"))
        n_workers = min(n_jobs, len(queue))

        def finish(worker: _Worker, row: TerrainResult) -> None:
            task = worker.task
            assert task is not None
            worker.task = None
            if row.status == FAILED:
                _drop_stale_plan(task)
                _drop_temp_plan(task)
            results[task.index] = row
            bar.advance(row)
            write_summary(summary())

        while queue or any(w.task is not None for w in workers):
            while queue and len(workers) < n_workers:
                workers.append(_Worker(ctx, log_path, debug))
            for w in workers:
                if w.task is None and queue:
                    w.send(queue.popleft())  # a failed send shows below as a dead worker
            busy = [w for w in workers if w.task is not None]
            ready = set(wait([w.conn for w in busy] + [w.proc.sentinel for w in busy], timeout=_POLL_S))
            for w in busy:
                if w.conn in ready or (w.proc.sentinel in ready and w.conn.poll()):
                    try:
                        row: TerrainResult | None = w.conn.recv()
                    except (EOFError, OSError):
                        row = None  # the worker died
                    if row is not None:
                        finish(w, row)
                        continue
                elif w.proc.sentinel not in ready:
                    continue
                dead = w.task
                assert dead is not None
                wall = time.perf_counter() - w.started
                reason = (f"{w.death_reason()} while planning {dead.file}; the batch went on "
                          f"(see {log_path} for its last output)")
                finish(w, _failed_row(dead, reason, wall, worker=f"local:{w.proc.pid}"))
                w.stop(terminate=True)
                workers.remove(w)
        for w in workers:
            w.stop(terminate=False)
        workers.clear()
    except KeyboardInterrupt:
        interrupted = True
        with _sigint_ignored():
            for w in workers:
                running = w.task
                last: TerrainResult | None = None
                with contextlib.suppress(EOFError, OSError):
                    if running is not None and w.conn.poll():  # finished, not yet collected
                        last = w.conn.recv()
                w.stop(terminate=True)
                if running is None:
                    continue
                _drop_temp_plan(running)
                if last is None and _written_since(running, w.started_epoch):  # complete, not yet reported
                    plan = _reusable(running, retry_infeasible=False)
                    if plan is not None:
                        last = _row_from_plan(running, plan, reused=False, wall_s=time.perf_counter() - w.started,
                                              worker=f"local:{w.proc.pid}")
                if last is not None:
                    results[running.index] = last
            workers.clear()
            if bar is not None:
                bar.stop()
            result = summary()
            with contextlib.suppress(OSError):
                write_summary(result)
        raise BatchInterrupted(result) from None
    finally:
        for w in workers:  # an unexpected error: leave no worker behind
            w.stop(terminate=True)
        if bar is not None:
            bar.stop()
    result = summary()
    write_summary(result)
    return result


def _planner_options(footsteps: int | None, time_limit_s: float | None, payload_kg: float | None,
                     total_time_limit_s: float | None = None) -> dict[str, Any]:
    """The planner options every terrain of a batch gets (only those given)."""
    options: dict[str, Any] = {}
    if footsteps is not None:
        options["footsteps"] = footsteps
    if time_limit_s is not None:
        options["time_limit_s"] = float(time_limit_s)
    if total_time_limit_s is not None:
        options["total_time_limit_s"] = float(total_time_limit_s)
    if payload_kg is not None:
        options["payload_kg"] = float(payload_kg)
    return options


def _prepare_tasks(files: Sequence[Path], out: Path, robot: str | None, gait: str | None, options: dict[str, Any],
                   force: bool, retry_infeasible: bool, results: dict[int, TerrainResult],
                   queue: deque[_Task]) -> int:
    """Load and validate every terrain file (fast, in this process) and sort them out.

    A file that cannot be read or refuses validation gets its ``failed`` row in
    ``results``; a plan already written for the same inputs (see :func:`_reusable`)
    gets its ``reused`` row; every other file becomes a :class:`_Task` appended to
    ``queue``. Returns the number of files refused.
    """
    from .problem import make_problem
    from .terrain import load_terrain

    prepared: list[tuple[int, Path, Any, bytes]] = []
    for i, f in enumerate(files):
        stub = _Task(i, str(f), f.stem, robot, robot or "", gait or "", options, "", "")
        try:
            blob = f.read_bytes()
            terrain = load_terrain(f)
            stub.terrain = terrain.name
            problem = make_problem(terrain, robot=robot, gait=gait, **options)
        except InvalidInputError as exc:
            results[i] = _failed_row(stub, str(exc))
            continue
        except OSError as exc:
            results[i] = _failed_row(stub, f"{f}: cannot read the file: {exc.strerror or exc}")
            continue
        prepared.append((i, f, problem, blob))
    plan_names = _plan_names([p[1] for p in prepared], [p[2].robot.name for p in prepared],
                             [p[2].gait for p in prepared])
    names = {p[0]: name for p, name in zip(prepared, plan_names, strict=True)}
    refused = len(results)
    for i, f, problem, blob in prepared:
        task = _Task(index=i, file=str(f), terrain=problem.terrain.name, robot_ref=robot,
                     robot=problem.robot.name, gait=problem.gait, options=options,
                     plan_path=str(out / names[i]), key=input_key(blob, problem, robot))
        old = None if force else _reusable(task, retry_infeasible)
        if old is not None:
            results[i] = _row_from_plan(task, old, reused=True, wall_s=None)
        else:
            queue.append(task)
    return refused


def _drop_stale_plan(task: _Task) -> None:
    """Remove a plan file left by an earlier run for different inputs, once re-planning it failed."""
    from .plan import load_plan

    path = Path(task.plan_path)
    if not path.is_file():
        return
    try:
        stale = load_plan(path).stats.get("input_sha256") != task.key
    except (InvalidInputError, UnicodeDecodeError, ValueError):
        stale = True
    if stale:
        with contextlib.suppress(OSError):
            path.unlink()


def _drop_temp_plan(task: _Task) -> None:
    """Remove the temporary file of a plan write that a dead or stopped worker left behind."""
    path = Path(task.plan_path)
    with contextlib.suppress(OSError):
        path.with_name(path.name + ".tmp").unlink(missing_ok=True)


def table_rows(summary: BatchSummary) -> list[list[str]]:
    """The summary as text rows for a table (the first row is the header)."""

    def fmt(value: float | None, digits: int) -> str:
        return "-" if value is None else f"{value:.{digits}f}"

    rows = [["terrain file", "robot", "gait", "status", "verified", "footsteps", "duration s", "min margin N",
             "build s", "solve s", "total s", "note"]]
    for r in summary.results:
        verified = "-" if r.verified is None else ("pass" if r.verified else "FAIL")
        note = "kept from an earlier run" if r.reused else ""
        rows.append([r.file, r.robot or "-", r.gait or "-", r.status, verified,
                     "-" if r.footsteps is None else str(r.footsteps), fmt(r.duration_s, 2),
                     fmt(r.min_margin_n, 0), fmt(r.build_s, 2), fmt(r.solve_s, 2), fmt(r.total_s, 2), note])
    return rows


def reason_lines(summary: BatchSummary) -> list[str]:
    """One line per terrain without a verified plan: the file, its status and why."""
    return [f"{r.file} ({r.status}): {r.reason or 'no reason given'}" for r in summary.results if not r.ok]


def _written_since(task: _Task, epoch_s: float) -> bool:
    """The task's plan file was (re)written at or after ``epoch_s`` (seconds since the epoch)."""
    try:
        return Path(task.plan_path).stat().st_mtime >= epoch_s - 1.0
    except OSError:
        return False
