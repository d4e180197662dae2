"""Batch planning on a Dask distributed cluster: ``gaitplan batch PATH... -o OUTDIR --scheduler ADDRESS``.

The same batch as :func:`planner.batch.run_batch` (same inputs, plan files,
``summary.csv`` / ``summary.json``, resume by ``stats.input_sha256``, Ctrl-C
and crash handling), but every terrain to plan is one task on a running Dask
cluster (a ``dask scheduler`` and any number of ``dask worker`` processes with
gaitplan installed) instead of a process of this machine::

    from planner.batch import run_batch

    summary = run_batch(["scenes/"], "out/b", scheduler="tcp://10.0.0.5:8786")

How it works:

* This process (the client) expands the paths, validates every terrain, builds
  the problems and decides what is reused, exactly as the local batch does.
* Each task carries the terrain file's content, not its path, and returns the
  plan JSON as text: the workers need no shared file system, and the client
  writes every plan file (atomically) into OUTDIR, then the summary.
* A worker that dies while planning (segfault, OOM kill, node lost) loses only
  its tasks: the scheduler runs them again on another worker, up to its
  ``distributed.scheduler.allowed-failures`` setting (3 by default: a task is
  tried on at most 4 workers); after that the terrain is recorded ``failed``
  with the number of workers it killed, and the batch goes on. A plan that ran
  again after such a death says so in its ``reason``.
* Each summary row names the Dask worker that planned it (``worker``).
* The client keeps one task per worker thread on the cluster (the thread count
  is read again while the batch runs, so workers may join or leave): a task is
  handed to a worker when that worker can start it, never queued there.
  Scale the cluster to the size wanted (``cluster.scale(...)``): an adaptive
  cluster sees no backlog to grow on.
* Ctrl-C cancels the cluster's outstanding tasks of this batch, keeps every
  plan received, writes the summary (``complete`` false, the rest ``pending``)
  and raises :class:`planner.batch.BatchInterrupted`; the same command resumes.
  Dask cannot stop a task already running in a worker thread: it finishes
  there and its result is dropped.
* Workers are checked for the same gaitplan version as the client (the plan's
  input hash includes it); a worker with another version fails its tasks
  with a message saying so. A robot must be a bundled one (``hyq``, ``go1``):
  a robot file would need the shared file system the cluster does not have.

Run workers with one thread each (``dask worker ADDRESS --nthreads 1
--nworkers N``): a plan keeps a core busy and HiGHS adds its own threads;
inside one worker process, plans run one at a time in any case.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import json
import os
import threading
import time
import uuid
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from . import __version__
from .batch import (
    FAILED,
    WORKER_LOG,
    BatchInterrupted,
    BatchSummary,
    TerrainResult,
    _atomic_write,
    _check_options,
    _drop_stale_plan,
    _failed_row,
    _planner_options,
    _prepare_outdir,
    _prepare_tasks,
    _Progress,
    _row_from_plan,
    _sigint_ignored,
    _Task,
    expand_paths,
    write_summary,
)
from .errors import InvalidInputError

_POLL_S = 0.1  # how often the client looks for finished tasks, seconds
_SCHEMES = ("tcp://", "tls://", "ws://", "wss://", "ucx://")
_PLAN_LOCK = threading.Lock()  # one plan at a time per worker process, whatever its --nthreads


@dataclass
class DaskTask:
    """What one Dask task gets: the terrain to plan and the terrain file's content (plain data, it pickles)."""

    task: _Task
    terrain_text: str
    client_version: str


@dataclass
class DaskOutcome:
    """What one Dask task returns: the summary row and, when a plan was made, its JSON text."""

    row: TerrainResult
    plan_json: str | None
    worker: str


# --------------------------------------------------------------------------- worker side


def plan_on_worker(job: DaskTask) -> DaskOutcome:
    """Plan one terrain on a Dask worker (from the terrain's content: no file is read or written there)."""
    from dataclasses import replace

    from . import solve
    from .problem import make_problem
    from .terrain import terrain_from_dict

    task = job.task
    worker = _worker_address()
    t0 = time.perf_counter()
    if job.client_version != __version__:
        reason = (f"the Dask worker {worker} runs gaitplan {__version__} and the client {job.client_version}; "
                  "install the same gaitplan version on the workers")
        return DaskOutcome(_failed_row(task, reason, 0.0, worker=worker), None, worker)
    with _PLAN_LOCK:
        try:
            data = json.loads(job.terrain_text)
            terrain = terrain_from_dict(data, source=task.file)
            problem = make_problem(terrain, robot=task.robot_ref, gait=task.gait, **task.options)
            result = solve.plan(problem)
            result = replace(result, stats={**result.stats, "input_sha256": task.key})
            plan_json = result.to_json(indent=1)
        except InvalidInputError as exc:
            return DaskOutcome(_failed_row(task, str(exc), time.perf_counter() - t0, worker=worker), None, worker)
        except Exception as exc:  # an error inside the planner: this terrain fails, the batch goes on
            reason = f"internal error on {worker}: {type(exc).__name__}: {exc}"
            return DaskOutcome(_failed_row(task, reason, time.perf_counter() - t0, worker=worker), None, worker)
    row = _row_from_plan(task, result, reused=False, wall_s=time.perf_counter() - t0, worker=worker)
    return DaskOutcome(row, plan_json, worker)


def _worker_address() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):  # not inside a Dask worker (called directly)
        return f"local:{os.getpid()}"


# --------------------------------------------------------------------------- client side


def check_scheduler(scheduler: str) -> dict[str, str]:
    """The ``distributed.Client`` argument for ``scheduler``: an address (``tcp://host:port``) or the
    path of a scheduler file (``dask scheduler --scheduler-file``). InvalidInputError otherwise."""
    text = str(scheduler).strip()
    if text.startswith(_SCHEMES):
        rest = text.split("://", 1)[1]
        host, _, port = rest.rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise InvalidInputError(text, "--scheduler", "expected tcp://HOST:PORT (the address `dask scheduler` "
                                    "prints), e.g. tcp://10.0.0.5:8786")
        return {"address": text}
    if "://" in text:
        raise InvalidInputError(text, "--scheduler", f"unsupported protocol; use one of "
                                f"{', '.join(s.rstrip(':/') for s in _SCHEMES)}")
    if Path(text).is_file():
        return {"scheduler_file": text}
    raise InvalidInputError(text, "--scheduler", "neither a scheduler address (tcp://HOST:PORT) nor an existing "
                            "scheduler file (dask scheduler --scheduler-file)")


def _connect(scheduler: str) -> Any:
    try:
        from distributed import Client
    except ImportError:
        raise InvalidInputError("<arguments>", "--scheduler", "the Dask client is not installed: "
                                "pip install distributed") from None
    target = check_scheduler(scheduler)
    try:
        return Client(**target, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        why = " ".join(str(exc).split()) or type(exc).__name__
        raise InvalidInputError(scheduler, "--scheduler", f"cannot connect to the Dask scheduler: {why}") from None


def _allowed_failures(client: Any) -> int | None:
    """The scheduler's ``allowed-failures`` (deaths of workers a task may survive), if it says."""
    def get(dask_scheduler: Any) -> int:
        return int(dask_scheduler.allowed_failures)

    try:
        return int(client.run_on_scheduler(get))
    except Exception:
        return None


def _deaths(client: Any, keys: list[str]) -> dict[str, int]:
    """How many workers died while running each task (the scheduler's ``suspicious`` count)."""
    def get(dask_scheduler: Any, keys: list[str]) -> dict[str, int]:
        return {k: int(dask_scheduler.tasks[k].suspicious) for k in keys if k in dask_scheduler.tasks}

    if not keys:
        return {}
    try:
        return dict(client.run_on_scheduler(get, keys=keys))
    except Exception:
        return {}


class _Log:
    """Client-side notes in ``OUTDIR/batch.log``: the cluster, deaths of workers, failed tasks."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def write(self, text: str) -> None:
        stamp = _dt.datetime.now().isoformat(timespec="seconds")
        with contextlib.suppress(OSError), open(self.path, "a", encoding="utf-8") as fh:
            fh.write(f"== {stamp} client {os.getpid()}: {text}\n")


def run_dask_batch(
    paths: Iterable[str | os.PathLike[str]],
    outdir: str | os.PathLike[str],
    scheduler: str,
    robot: str | None = None,
    gait: str | None = None,
    time_limit_s: float | None = None,
    footsteps: int | None = None,
    payload_kg: float | None = None,
    force: bool = False,
    retry_infeasible: bool = False,
    progress: str = "auto",
    total_time_limit_s: float | None = None,
) -> BatchSummary:
    """:func:`planner.batch.run_batch` on the Dask cluster at ``scheduler`` (see the module docstring).

    Raises:
        InvalidInputError: as ``run_batch``, and a bad or unreachable scheduler, or a robot file.
        BatchInterrupted: Ctrl-C; the summary of what was done is written and attached.
    """
    import sys

    from .robot import bundled_robots, load_robot

    t_start = time.perf_counter()
    out = Path(outdir)
    _check_options(1, footsteps, time_limit_s, payload_kg, total_time_limit_s)
    if progress not in ("auto", "bar", "lines", "off"):
        raise InvalidInputError("<arguments>", "progress", f"{progress!r} is not one of auto, bar, lines, off")
    check_scheduler(scheduler)
    files = expand_paths(paths, out)
    _prepare_outdir(out)
    if robot is not None:
        if robot not in bundled_robots():
            raise InvalidInputError(robot, "--robot", "a batch on a Dask cluster plans bundled robots only "
                                    f"({', '.join(bundled_robots())}): the workers share no file system")
        load_robot(robot)
    options = _planner_options(footsteps, time_limit_s, payload_kg, total_time_limit_s)
    batch_options: dict[str, Any] = {
        "robot": robot, "gait": gait, "footsteps": footsteps, "time_limit_s": time_limit_s,
        "total_time_limit_s": total_time_limit_s, "payload_kg": payload_kg, "force": force,
        "retry_infeasible": retry_infeasible, "scheduler": scheduler}
    log = _Log(out / WORKER_LOG)
    client = _connect(scheduler)
    results: dict[int, TerrainResult] = {}
    queue: deque[_Task] = deque()
    pending: dict[Any, _Task] = {}
    interrupted = False
    bar: _Progress | None = None
    n_threads = 0

    def summary() -> BatchSummary:
        done = tuple(results[i] for i in sorted(results))
        left = tuple(str(files[i]) for i in range(len(files)) if i not in results)
        return BatchSummary(results=done, pending=left, outdir=out, jobs=n_threads,
                            wall_s=time.perf_counter() - t_start, interrupted=interrupted, options=batch_options)

    def record(task: _Task, row: TerrainResult) -> None:
        if row.status == FAILED:
            _drop_stale_plan(task)
            log.write(f"{task.file}: failed: {row.reason}")
        results[task.index] = row
        if bar is not None:
            bar.advance(row)
        write_summary(summary())

    def collect(futures: list[Any]) -> None:
        deaths = _deaths(client, [f.key for f in futures])
        for f in futures:
            task = pending.pop(f)
            record(task, _outcome_row(f, task, deaths.get(f.key, 0), log))
            f.release()

    try:
        workers = client.scheduler_info().get("workers", {})
        n_threads = sum(int(w.get("nthreads", 0)) for w in workers.values())
        allowed = _allowed_failures(client)
        batch_options["allowed_failures"] = allowed
        refused = _prepare_tasks(files, out, robot, gait, options, force, retry_infeasible, results, queue)
        for task in list(queue):  # a robot the terrain's task names by file: not on the workers
            if task.robot not in bundled_robots():
                queue.remove(task)
                results[task.index] = _failed_row(task, f"{task.file}: task.robot: {task.robot!r} is not a bundled "
                                                  "robot; a batch on a Dask cluster plans bundled robots only")
                refused += 1
        write_summary(summary())
        mode = progress if progress != "auto" else ("bar" if sys.stderr.isatty() else "lines")
        bar = _Progress(mode, len(files))
        bar.start(list(results.values()), refused, len(queue), n_threads)
        retries = "?" if allowed is None else str(allowed)
        note = (f"batch: Dask scheduler {client.scheduler.address}: {len(workers)} worker(s), {n_threads} "
                f"thread(s); a task whose worker dies is run again up to {retries} time(s)")
        log.write(note)
        if mode != "off":
            print(note + ("" if workers else "; no worker yet: the tasks wait for one"), file=sys.stderr,
                  flush=True)
        threads = n_threads
        while queue or pending:
            # one task per worker thread on the cluster, no more: a worker that dies then takes only the
            # task it was running with it (Dask would otherwise hand tasks to workers ahead of time)
            while queue and len(pending) < max(1, threads):
                task = queue.popleft()
                try:
                    job = DaskTask(task, _terrain_text(task), __version__)
                except (OSError, UnicodeDecodeError) as exc:  # changed since it was validated
                    record(task, _failed_row(task, f"{task.file}: cannot read the file: {exc}"))
                    continue
                key = f"gaitplan-{Path(task.file).stem}-{uuid.uuid4().hex[:12]}"
                pending[client.submit(plan_on_worker, job, key=key, pure=False)] = task
            done = [f for f in pending if f.done()]
            if done:
                collect(done)
                continue
            time.sleep(_POLL_S)
            with contextlib.suppress(Exception):  # workers come and go
                threads = sum(client.nthreads().values())
    except KeyboardInterrupt:
        interrupted = True
        with _sigint_ignored():
            with contextlib.suppress(Exception):
                finished = [f for f in pending if f.status == "finished"]
                if finished:
                    collect(finished)
            with contextlib.suppress(Exception):
                client.cancel(list(pending))
            pending.clear()
            if bar is not None:
                bar.stop()
            result = summary()
            log.write(f"interrupted: {len(result.pending)} terrain(s) not done, their tasks cancelled")
            with contextlib.suppress(OSError):
                write_summary(result)
            with contextlib.suppress(Exception):
                client.close(timeout=5)
        raise BatchInterrupted(result) from None
    finally:
        if bar is not None:
            bar.stop()
        if pending:  # an unexpected error: leave no task of ours on the cluster
            with contextlib.suppress(Exception):
                client.cancel(list(pending))
        with contextlib.suppress(Exception):
            client.close(timeout=5)
    result = summary()
    write_summary(result)
    return result


def _terrain_text(task: _Task) -> str:
    blob = Path(task.file).read_bytes()
    return blob.decode("utf-8-sig")


def _outcome_row(future: Any, task: _Task, deaths: int, log: _Log) -> TerrainResult:
    """The summary row of a finished task; writes its plan file (the workers write nothing)."""
    from distributed import KilledWorker

    status = future.status
    if status == "finished":
        try:
            outcome: DaskOutcome = future.result()
        except Exception as exc:  # the result could not be fetched (worker gone with it)
            return _failed_row(task, f"its result was lost: {type(exc).__name__}: {exc}")
        row = outcome.row
        if outcome.plan_json is not None:
            try:
                _atomic_write(Path(task.plan_path), outcome.plan_json + "\n")
            except OSError as exc:
                return _failed_row(task, f"cannot write the plan {task.plan_path}: {exc.strerror or exc}",
                                   row.wall_s, worker=outcome.worker)
        if deaths:
            note = f"planned on {outcome.worker} after {deaths} worker(s) it was given to died"
            log.write(f"{task.file}: {note}")
            row = dataclasses.replace(row, reason="; ".join(p for p in (row.reason, note) if p))
        return row
    if status == "error":
        error = future.exception()
        if isinstance(error, KilledWorker):
            last = getattr(getattr(error, "last_worker", None), "address", "")
            reason = (f"{error.allowed_failures + 1} Dask workers died while planning {task.file} (the scheduler's "
                      f"allowed-failures is {error.allowed_failures}); the last was {last}: see its log")
            return _failed_row(task, reason, worker=str(last))
        if isinstance(error, ModuleNotFoundError | ImportError):
            return _failed_row(task, f"the Dask worker cannot run gaitplan ({type(error).__name__}: {error}); "
                               f"install gaitplan {__version__} on every worker")
        return _failed_row(task, f"the Dask task failed: {type(error).__name__}: {error}")
    return _failed_row(task, f"the Dask task was {status} on the cluster (scheduler restarted or connection lost?)")
