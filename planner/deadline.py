"""The wall-clock limit of a whole plan or replan (``Options.total_time_limit_s``).

:func:`planner.solve.plan` and :func:`planner.solve.replan` open a scope with
:func:`within`; inside it every solver call gets at most the seconds left (HiGHS's
``time_limit``, Clarabel's ``time_limit``), and no new attempt (another footstep count,
stage-1 round, reference or the replan's fallback) starts once they are spent. The
scope is a context variable of the calling thread: a plan nested in another (a long
course's windows, a replan's fallback) keeps the earlier of the two ends.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar

_END: ContextVar[float] = ContextVar("gaitplan_deadline_end", default=math.inf)  # perf_counter s
_LIMIT: ContextVar[float | None] = ContextVar("gaitplan_total_time_limit_s", default=None)

MIN_SOLVER_LIMIT_S = 0.01  # a solver given less than this gets this (HiGHS and Clarabel need a positive limit)


@contextmanager
def within(total_time_limit_s: float | None, t_start: float) -> Iterator[None]:
    """Limit the code inside to ``total_time_limit_s`` seconds from ``t_start`` (perf_counter s);
    None: no limit of its own (an enclosing scope's still holds)."""
    end = math.inf if total_time_limit_s is None else t_start + float(total_time_limit_s)
    outer = _END.get()
    token = _END.set(min(outer, end))
    limit_token = _LIMIT.set(total_time_limit_s if end < outer else _LIMIT.get())
    try:
        yield
    finally:
        _LIMIT.reset(limit_token)
        _END.reset(token)


def seconds_left() -> float:
    """Seconds left before the deadline (inf without one; negative once it has passed)."""
    return _END.get() - time.perf_counter()


def reached() -> bool:
    """Has the deadline passed?"""
    return seconds_left() <= 0.0


def limited(seconds: float) -> float:
    """``seconds`` or the seconds left, whichever is less (at least :data:`MIN_SOLVER_LIMIT_S`)."""
    return max(MIN_SOLVER_LIMIT_S, min(float(seconds), seconds_left()))


def clarabel_options() -> dict[str, float]:
    """Clarabel's ``time_limit`` for a solve now ({} without a deadline)."""
    left = seconds_left()
    return {} if math.isinf(left) else {"time_limit": max(MIN_SOLVER_LIMIT_S, left)}


def message(where: str) -> str:
    """Why a plan stopped at the deadline: ``where`` it was reached."""
    limit = _LIMIT.get()
    what = f"the total time limit of {limit:g} s (total_time_limit_s)" if limit is not None else "the total time limit"
    return f"{what} was reached {where}"


@contextmanager
def solver_warnings() -> Iterator[None]:
    """Around a solve: the warnings it raises, except when the deadline stopped it (cvxpy's
    "Solution may be inaccurate" of a solver at its time limit says what the plan's status says)."""
    if math.isinf(seconds_left()):
        yield
        return
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield
    if not reached():
        for w in caught:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
