"""The solver worker process: receives payloads, answers plans.

Runs in a child started with the ``spawn`` context (a fresh interpreter: no
forked HiGHS scheduler threads, no inherited event loop). Protocol over a
``multiprocessing`` pipe, one message at a time:

* worker -> server: ``("ready", pid)`` once the solvers are imported, or
  ``("fatal", reason)`` if they cannot be;
* server -> worker: ``(task_id, payload)`` (a payload with ``replan`` runs
  :func:`planner.solve.replan`, else :func:`planner.solve.plan`); ``None`` asks it to exit;
* worker -> server: ``("plan", task_id, plan_json)`` (the plan contract as JSON
  text, from :meth:`planner.plan.Plan.to_json`), ``("invalid", task_id,
  {field, source, reason, detail})`` or ``("error", task_id, "Type: message")``.

The worker exits when its parent dies (Linux ``PR_SET_PDEATHSIG``, plus an
end-of-file on the pipe elsewhere). The server stops a solve by killing the
process; nothing here needs to be interruptible.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
from multiprocessing.connection import Connection
from typing import Any


def _die_with_parent(parent_pid: int) -> None:
    if sys.platform.startswith("linux"):
        with contextlib.suppress(Exception):
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(0)


def _quiet_stdout() -> None:
    """HiGHS prints its banner on file descriptor 1: keep it out of the server's log stream."""
    if os.environ.get("GAITPLAN_DEBUG"):
        return
    with contextlib.suppress(OSError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.close(devnull)


def worker_main(conn: Connection, parent_pid: int) -> None:
    """Entry point of a worker process."""
    _die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the server, which stops its workers
    _quiet_stdout()
    try:
        import clarabel  # noqa: F401
        import cvxpy  # noqa: F401
        import highspy  # noqa: F401

        from planner.errors import InvalidInputError
        from planner.solve import plan, replan

        from .simulation import run_simulation
        from .translate import build_problem, describe_input_error, replan_arguments
    except Exception as exc:  # a broken install: say so, the server reports it on /readyz
        with contextlib.suppress(Exception):
            conn.send(("fatal", f"cannot import the solvers: {type(exc).__name__}: {exc}"))
        return
    try:
        conn.send(("ready", os.getpid()))
    except OSError:  # the server stopped while this worker was starting
        return
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        task_id, payload = msg
        reply: tuple[Any, ...]
        try:
            if "simulate" in payload:  # a rollout of a finished job's plan (api/simulation.py)
                reply = ("plan", task_id, run_simulation(payload))
            elif payload.get("replan"):  # plan again from a previous plan's state
                result = replan(**replan_arguments(payload))
                reply = ("plan", task_id, result.to_json())
            else:
                result = plan(build_problem(payload))
                reply = ("plan", task_id, result.to_json())
        except InvalidInputError as exc:
            reply = ("invalid", task_id, describe_input_error(exc, payload))
        except Exception as exc:  # a planner bug: the server answers 500 / a failed job
            reply = ("error", task_id, f"{type(exc).__name__}: {exc}")
        try:
            conn.send(reply)
        except (EOFError, OSError):
            return
