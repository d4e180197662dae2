"""A pool of solver worker processes, driven from the asyncio event loop.

Why not ``concurrent.futures.ProcessPoolExecutor``: a cancelled or overdue
solve must really stop, and HiGHS cannot be interrupted from outside, so the
pool must be able to kill *one* worker and start a replacement; an executor
cannot. Each slot here holds one process (``spawn`` context: a fresh
interpreter, no forked HiGHS scheduler threads) and one pipe; the loop watches
the pipes with ``add_reader``, so nothing blocks it while solves run.

Two queues feed the slots, synchronous requests first (a client is waiting),
then jobs, each in arrival order:

* requests are bounded: at most ``size + queue_size`` in flight (running or
  waiting); the next one raises :class:`QueueFull`, which the app answers
  503 with Retry-After;
* jobs are bounded by the job service (they are durable; see ``api.jobs``);
  jobs recovered after a restart are queued whatever the bound.

A task ends with exactly one :class:`Outcome`: ``plan``, ``invalid``,
``error`` (the library raised), ``cancelled``, ``deadline`` (still running
``deadline_s`` after it started: the worker is killed), ``crashed`` (the
worker died on its own) or ``shutdown`` (the pool closed first).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import multiprocessing
import os
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from typing import Any, Literal

from .worker import worker_main

log = logging.getLogger("gaitplan.api.pool")

OutcomeKind = Literal["plan", "invalid", "error", "cancelled", "deadline", "crashed", "shutdown"]


class QueueFull(Exception):
    """No room for more work; retry after ``retry_after_s`` seconds."""

    def __init__(self, what: str, retry_after_s: int) -> None:
        super().__init__(what)
        self.what = what
        self.retry_after_s = retry_after_s


@dataclass
class Outcome:
    """How a task ended. ``plan_json`` is the plan contract as JSON text; ``info`` describes an input error."""

    kind: OutcomeKind
    plan_json: str | None = None
    info: dict[str, Any] | None = None
    message: str = ""
    wait_s: float = 0.0
    run_s: float = 0.0
    worker_pid: int | None = None


@dataclass(eq=False)
class Task:
    """One solve. ``kind`` is "request" (a client waits on it) or "job"."""

    id: str
    payload: dict[str, Any]
    deadline_s: float
    kind: Literal["request", "job"]
    future: asyncio.Future[Outcome]
    request_id: str = ""
    on_start: Callable[[Task], None] | None = None
    submitted: float = field(default_factory=time.monotonic)
    started: float | None = None
    resolved: bool = False


@dataclass(eq=False)
class _Slot:
    index: int
    process: Any = None
    conn: Connection | None = None
    state: Literal["starting", "idle", "busy", "dead"] = "dead"
    pid: int | None = None
    task: Task | None = None
    deadline: asyncio.TimerHandle | None = None
    tasks_done: int = 0
    failures: int = 0  # consecutive deaths before "ready": backs off restarts


class Pool:
    """``size`` worker processes; see the module docstring."""

    def __init__(self, size: int, queue_size: int, retry_after_s: int = 2, start_method: str = "spawn") -> None:
        self.size = size
        self.queue_size = queue_size
        self.retry_after_s = retry_after_s
        self._ctx: Any = multiprocessing.get_context(start_method)
        self._slots = [_Slot(i) for i in range(size)]
        self._requests: deque[Task] = deque()
        self._jobs: deque[Task] = deque()
        self._requests_in_flight = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._closing = False
        self._run_s_avg = 5.0  # running mean of solve times, for Retry-After
        self.fatal_error: str | None = None
        # observers (the metrics): a task ended (with the plan's status, if a plan); a worker was replaced
        self.on_outcome: Callable[[Task, Outcome, str | None], None] | None = None
        self.on_restart: Callable[[str], None] | None = None

    # ---------------------------------------------------------------- public
    async def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        for slot in self._slots:
            self._spawn(slot)

    def new_task(self, task_id: str, payload: dict[str, Any], deadline_s: float, kind: Literal["request", "job"],
                 request_id: str = "", on_start: Callable[[Task], None] | None = None) -> Task:
        assert self._loop is not None, "Pool.start() first"
        return Task(id=task_id, payload=payload, deadline_s=deadline_s, kind=kind,
                    future=self._loop.create_future(), request_id=request_id, on_start=on_start)

    def submit_request(self, task: Task) -> None:
        """Queue a synchronous request, or raise QueueFull."""
        if self._closing:
            raise QueueFull("the server is shutting down", self.retry_after_s)
        if self._requests_in_flight >= self.size + self.queue_size:
            raise QueueFull(f"{self._requests_in_flight} requests in flight, the limit is {self.size} workers "
                            f"+ {self.queue_size} waiting", self.estimate_retry_after(len(self._requests)))
        self._requests_in_flight += 1
        self._requests.append(task)
        self._kick()

    def submit_job(self, task: Task) -> None:
        """Queue a job (the job service bounds them)."""
        self._jobs.append(task)
        self._kick()

    def cancel(self, task_id: str) -> bool:
        """Stop a task: drop it from its queue, or kill the worker running it (a new one starts)."""
        for queue in (self._requests, self._jobs):
            for task in queue:
                if task.id == task_id:
                    queue.remove(task)
                    self._resolve(task, Outcome("cancelled", message="cancelled while queued"))
                    return True
        for slot in self._slots:
            if slot.task is not None and slot.task.id == task_id:
                task = slot.task
                self._resolve(task, Outcome("cancelled", message="cancelled while running: its worker process "
                                            f"(pid {slot.pid}) was stopped", worker_pid=slot.pid))
                self._kill(slot, "cancel")
                return True
        return False

    @property
    def waiting_requests(self) -> int:
        return len(self._requests)

    @property
    def waiting_jobs(self) -> int:
        return len(self._jobs)

    @property
    def running(self) -> int:
        return sum(1 for s in self._slots if s.task is not None)

    def estimate_retry_after(self, waiting: int) -> int:
        """Seconds until a slot is likely free: mean solve time × queue rounds, at least ``retry_after_s``."""
        rounds = (waiting + 1) / max(1, self.size)
        return int(min(300, max(self.retry_after_s, math.ceil(self._run_s_avg * rounds))))

    def workers(self) -> list[dict[str, Any]]:
        return [{"slot": s.index, "pid": s.pid, "state": s.state, "tasks_done": s.tasks_done} for s in self._slots]

    def ready(self) -> tuple[bool, str]:
        """(ready, why): every slot has a live process and at least one has its solvers imported."""
        states = [s.state for s in self._slots]
        if self._closing:
            return False, "shutting down"
        if self.fatal_error and "idle" not in states and "busy" not in states:
            return False, self.fatal_error
        if "dead" in states:
            return False, f"{states.count('dead')} of {self.size} workers down (restarting)"
        if "idle" not in states and "busy" not in states:
            return False, "workers starting (importing the solvers)"
        return True, f"{self.size} workers up"

    async def close(self, timeout_s: float = 5.0) -> None:
        """Refuse new work, end queued and running tasks with "shutdown", stop the processes."""
        self._closing = True
        for queue in (self._requests, self._jobs):
            while queue:
                self._resolve(queue.popleft(), Outcome("shutdown", message="the server shut down"))
        procs = []
        for slot in self._slots:
            if slot.task is not None:
                self._resolve(slot.task, Outcome("shutdown", message="the server shut down"))
                slot.task = None
            if slot.state == "idle" and slot.conn is not None:
                with contextlib.suppress(OSError):
                    slot.conn.send(None)  # exits at once
            elif slot.process is not None:  # busy, or still importing: nothing to wait for
                with contextlib.suppress(Exception):
                    slot.process.kill()
            if slot.process is not None:
                procs.append(slot.process)
            self._detach(slot)
        deadline = time.monotonic() + timeout_s
        for proc in procs:
            await asyncio.to_thread(proc.join, max(0.0, deadline - time.monotonic()))
            if proc.is_alive():
                proc.kill()
                await asyncio.to_thread(proc.join, 1.0)

    # ---------------------------------------------------------------- processes
    def _spawn(self, slot: _Slot) -> None:
        if self._closing or self._loop is None:
            return
        parent, child = self._ctx.Pipe(duplex=True)
        proc = self._ctx.Process(target=worker_main, args=(child, os.getpid()),
                                 name=f"gaitplan-worker-{slot.index}", daemon=True)
        proc.start()  # from the event loop's thread: PR_SET_PDEATHSIG follows this thread
        child.close()
        slot.process, slot.conn, slot.state, slot.pid = proc, parent, "starting", proc.pid
        self._loop.add_reader(parent.fileno(), self._on_readable, slot, parent)
        log.info("worker starting", extra={"slot": slot.index, "worker_pid": proc.pid})

    def _detach(self, slot: _Slot) -> None:
        if slot.deadline is not None:
            slot.deadline.cancel()
            slot.deadline = None
        if slot.conn is not None:
            if self._loop is not None:
                with contextlib.suppress(Exception):
                    self._loop.remove_reader(slot.conn.fileno())
            with contextlib.suppress(OSError):
                slot.conn.close()
            slot.conn = None
        slot.state = "dead"

    def _reap(self, proc: Any) -> None:
        if self._loop is not None:
            self._loop.run_in_executor(None, proc.join, 10.0)

    def _kill(self, slot: _Slot, why: str) -> None:
        proc = slot.process
        slot.task = None
        self._detach(slot)
        if proc is not None:
            with contextlib.suppress(Exception):
                proc.kill()
            self._reap(proc)
        log.info("worker stopped", extra={"slot": slot.index, "worker_pid": slot.pid, "reason": why})
        self._notify_restart(why)
        self._spawn(slot)
        self._kick()

    def _on_death(self, slot: _Slot) -> None:
        proc = slot.process
        was_starting = slot.state == "starting"
        task = slot.task
        slot.task = None
        self._detach(slot)
        exitcode = None
        if proc is not None:
            proc.join(0)
            exitcode = proc.exitcode
            self._reap(proc)
        if task is not None:
            self._resolve(task, Outcome("crashed", message=f"the solver worker (pid {slot.pid}) died "
                                        f"(exit code {exitcode}) during the solve", worker_pid=slot.pid))
        if self._closing:
            return
        log.warning("worker died", extra={"slot": slot.index, "worker_pid": slot.pid, "exit_code": exitcode})
        self._notify_restart("crash")
        if was_starting:
            slot.failures += 1
            delay = min(30.0, 0.5 * 2 ** slot.failures)
            assert self._loop is not None
            self._loop.call_later(delay, self._respawn_if_dead, slot)
        else:
            self._spawn(slot)

    def _notify_restart(self, reason: str) -> None:
        if self.on_restart is not None:
            try:
                self.on_restart(reason)
            except Exception:
                log.exception("restart observer failed")

    def _respawn_if_dead(self, slot: _Slot) -> None:
        if slot.state == "dead" and slot.conn is None:
            self._spawn(slot)

    def _on_readable(self, slot: _Slot, conn: Connection) -> None:
        if conn is not slot.conn:  # a replaced worker's pipe
            with contextlib.suppress(Exception):
                assert self._loop is not None
                self._loop.remove_reader(conn.fileno())
            return
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            self._on_death(slot)
            return
        kind = msg[0]
        if kind == "ready":
            slot.state, slot.pid, slot.failures = "idle", msg[1], 0
            self.fatal_error = None
            log.info("worker ready", extra={"slot": slot.index, "worker_pid": slot.pid})
            self._kick()
        elif kind == "fatal":
            self.fatal_error = str(msg[1])
            log.error("worker cannot start", extra={"slot": slot.index, "reason": self.fatal_error})
        else:
            _, task_id, data = msg
            task = slot.task
            if slot.deadline is not None:
                slot.deadline.cancel()
                slot.deadline = None
            slot.task = None
            slot.state = "idle"
            slot.tasks_done += 1
            if task is not None and task.id == task_id:
                if kind == "plan":
                    self._resolve(task, Outcome("plan", plan_json=data, worker_pid=slot.pid))
                elif kind == "invalid":
                    self._resolve(task, Outcome("invalid", info=data, message=data.get("detail", ""),
                                                worker_pid=slot.pid))
                else:
                    self._resolve(task, Outcome("error", message=str(data), worker_pid=slot.pid))
            self._kick()

    # ---------------------------------------------------------------- scheduling
    def _kick(self) -> None:
        if self._closing:
            return
        for slot in self._slots:
            if slot.state != "idle":
                continue
            queue = self._requests if self._requests else self._jobs
            if not queue:
                return
            task = queue.popleft()
            try:
                assert slot.conn is not None
                slot.conn.send((task.id, task.payload))
            except (OSError, AssertionError):
                queue.appendleft(task)
                self._on_death(slot)
                continue
            slot.task, slot.state = task, "busy"
            task.started = time.monotonic()
            assert self._loop is not None
            slot.deadline = self._loop.call_later(task.deadline_s, self._expire, slot, task)
            if task.on_start is not None:
                try:
                    task.on_start(task)
                except Exception:
                    log.exception("on_start callback failed", extra={"task_id": task.id})

    def _expire(self, slot: _Slot, task: Task) -> None:
        slot.deadline = None
        if slot.task is not task:
            return
        self._resolve(task, Outcome("deadline", message=f"still running {task.deadline_s:g} s after it started",
                                    worker_pid=slot.pid))
        self._kill(slot, "deadline")

    def _resolve(self, task: Task, outcome: Outcome) -> None:
        if task.resolved:
            return
        task.resolved = True
        now = time.monotonic()
        outcome.wait_s = (task.started or now) - task.submitted
        outcome.run_s = now - task.started if task.started is not None else 0.0
        if task.kind == "request":
            self._requests_in_flight -= 1
        if outcome.kind == "plan":
            self._run_s_avg = 0.8 * self._run_s_avg + 0.2 * outcome.run_s
        plan = _summary(outcome.plan_json)
        stats = plan.get("stats") or {}
        log.info("solve finished", extra={
            "request_id": task.request_id, "task_id": task.id, "task_kind": task.kind, "outcome": outcome.kind,
            "plan_status": plan.get("status"), "wait_s": round(outcome.wait_s, 3),
            "run_s": round(outcome.run_s, 3), "milp_s": stats.get("milp_s"), "conic_s": stats.get("conic_s"),
            "verify_s": stats.get("verify_s"), "total_s": stats.get("total_s"), "worker_pid": outcome.worker_pid,
            "detail": outcome.message or None})
        if self.on_outcome is not None:
            try:
                self.on_outcome(task, outcome, plan.get("status"))
            except Exception:
                log.exception("outcome observer failed", extra={"task_id": task.id})
        if not task.future.done():
            task.future.set_result(outcome)


def _summary(plan_json: str | None) -> dict[str, Any]:
    if not plan_json:
        return {}
    try:
        data = json.loads(plan_json)
    except ValueError:
        return {}
    return data if isinstance(data, dict) else {}
