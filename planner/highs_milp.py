"""The MILP stage's HiGHS driver: cvxpy canonicalizes, highspy solves, with a MIP start.

cvxpy's own HiGHS call cannot take a MIP start from anything but a previous solve
of the same problem. This driver takes cvxpy's problem data, hands it to highspy,
and before the branch and bound builds an incumbent by relax-and-round:

1. the LP relaxation is solved;
2. ``rounding`` (a callback of the model) maps the relaxed values to a 0/1 value
   for every binary (the planner rounds each foothold to the nearest candidate
   surface and each yaw node to its segment);
3. the LP with those binaries fixed gives a complete feasible point, passed to
   HiGHS with ``setSolution``.

Every LP is solved cold (a warm start picks other vertices of these degenerate LPs,
and the conic stage starts from the MILP's point). Objectives reported here
(``objective``, ``start_objective``, ``bound``) are all on the scale of
``prob.value``: cvxpy's constant part of the objective, which HiGHS never sees, is
added back.

A good incumbent lets HiGHS stop at the requested gap without waiting for its own
heuristics. The solution goes back into the cvxpy variables through cvxpy's own
``unpack_results``, so the rest of the planner reads ``variable.value`` as usual.

HiGHS keeps one scheduler per process: no ``threads`` option is ever set here.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from concurrent.futures import TimeoutError as FuturesTimeout
from concurrent.futures import wait as futures_wait
from dataclasses import dataclass, field
from typing import Any

import cvxpy as cp
import highspy
import numpy as np
from cvxpy.settings import OFFSET, PARAM_PROB

DIVE_ROUNDS = 4  # relax-and-round rounds of the MIP start (each: two LPs)
FIXED_LP_FACTOR = 3.0  # an LP with the binaries fixed gets at most this many times its relaxation's time
FIXED_LP_MIN_S = 0.2  # ... and at least this long, s
TINY_COEFFICIENT = 1e-11  # matrix entries below this magnitude are dropped before HiGHS sees them
# HiGHS options of every LP of the MIP start (the relaxations and the LPs with the binaries
# fixed): the simplex scales each row and column by its largest entry instead of HiGHS's default
# equilibration. Measured on the first relaxation of the six paper rows and four bundled terrains
# (newtons beside metres in one row, m·g beside 1e-3 in one column): 1-43 % fewer simplex
# iterations on nine (gap_30cm 4 % more), 1.7-3.1x faster on six (Exp. 2 0.32 s -> 0.14 s,
# ramp_20deg walk 1.03 s -> 0.33 s), 1.3x on stairs_20cm, within 10 % on the other three (Exp. 3
# 8 % slower); the same optimal values. It lands on other optimal vertices of these degenerate
# LPs, so the roundings, starts and plans are not the default scaling's (the terrain matrix of
# tests/test_planner_terrains.py and benchmarks/capability_sweep.py check them).
START_LP_OPTIONS: dict[str, Any] = {"simplex_scale_strategy": 4}

Rounding = Callable[[Callable[[cp.Variable], np.ndarray]], dict[cp.Variable, np.ndarray] | None]


@dataclass
class MilpResult:
    """Outcome of one MILP solve; times in seconds."""

    # optimal | improve_limit | stalled | stopped_with_beside | timeout_with_plan | timeout | no_start |
    # infeasible | error: ...
    status: str
    objective: float
    mip_gap: float
    compile_s: float
    start_s: float  # relax-and-round MIP start (all its LPs)
    solve_s: float  # HiGHS branch and bound
    start_objective: float = float("nan")  # objective of the MIP start (nan: none), on ``objective``'s scale
    nodes: int = 0
    bound: float = float("nan")  # HiGHS's dual bound on ``objective``'s scale (nan: none)
    info: dict[str, Any] = field(default_factory=dict)


def _lp_from_data(data: dict[str, Any]) -> tuple[highspy.HighsLp, np.ndarray]:
    """HighsLp of cvxpy's HIGHS data (min cᵀx, equality rows first, then ≤ rows)."""
    inf = highspy.kHighsInf
    a = data["A"].tocsc(copy=True)
    # entries like 4.5e-13 are rounding noise of the model's trigonometry (cos 90° and the
    # like); HiGHS would treat them as structure and scale badly
    a.data[np.abs(a.data) < TINY_COEFFICIENT] = 0.0
    a.eliminate_zeros()
    b = np.asarray(data["b"], float)
    c = np.asarray(data["c"], float)
    n_eq = int(data["dims"].zero)
    n = a.shape[1]
    lp = highspy.HighsLp()
    lp.num_col_ = n
    lp.num_row_ = a.shape[0]
    lp.offset_ = 0.0
    lp.col_cost_ = c
    lp.row_lower_ = np.concatenate([b[:n_eq], np.full(len(b) - n_eq, -inf)])
    lp.row_upper_ = b
    lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    lp.a_matrix_.start_ = a.indptr
    lp.a_matrix_.index_ = a.indices
    lp.a_matrix_.value_ = a.data
    lb = data.get("lower_bounds")
    ub = data.get("upper_bounds")
    col_lower = np.full(n, -inf) if lb is None else np.asarray(lb, float).copy()
    col_upper = np.full(n, inf) if ub is None else np.asarray(ub, float).copy()
    ints = np.array(list(data["bool_vars_idx"]) + list(data["int_vars_idx"]), dtype=int)
    bools = np.array(data["bool_vars_idx"], dtype=int)
    if len(bools):
        col_lower[bools] = np.maximum(col_lower[bools], 0.0)
        col_upper[bools] = np.minimum(col_upper[bools], 1.0)
    lp.col_lower_ = col_lower
    lp.col_upper_ = col_upper
    return lp, ints


def _highs(options: dict[str, Any]) -> highspy.Highs:
    h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    for name, value in options.items():
        h.setOptionValue(name, value)
    return h


@dataclass
class StartInfo:
    """What relax-and-round knows besides its start.

    Attributes:
        bound: the objective of the first LP relaxation (without cvxpy's constant) when nothing
            was fixed before it, a lower bound on the MILP's optimum; nan otherwise.
        solver: the HiGHS instance of the start's LP (None without a start); its solution and
            info are the start's.
    """

    bound: float = float("nan")
    solver: highspy.Highs | None = None


def _columns(offsets: dict[int, int], var: cp.Variable) -> np.ndarray:
    """The HiGHS columns of cvxpy variable ``var``, in cvxpy's (column-major) order."""
    return offsets[var.id] + np.arange(int(np.prod(var.shape)))


def _fix(lower: np.ndarray, upper: np.ndarray, offsets: dict[int, int],
         values: dict[cp.Variable, np.ndarray]) -> np.ndarray:
    """Fix each variable of ``values`` at its value in the column bounds (in place); its columns."""
    fixed = [np.zeros(0, dtype=int)]
    for var, vals in values.items():
        cols = _columns(offsets, var)
        lower[cols] = upper[cols] = np.asarray(vals, float).reshape(-1, order="F")
        fixed.append(cols)
    return np.concatenate(fixed)


def _usable_cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


_SIDE_POOL: ThreadPoolExecutor | None = None


def _forget_side_pool() -> None:
    """In a forked child: the parent's threads do not exist there, so its pool would never run a job."""
    global _SIDE_POOL
    _SIDE_POOL = None


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_side_pool)


def _side_pool() -> ThreadPoolExecutor:
    """Threads for HiGHS runs beside this one: the MIP start's LPs, and the branch and bound while
    the caller works (made on first use, kept: each thread keeps its own HiGHS scheduler, which
    a new thread would build again; four, so plans in several threads of one process do not
    queue behind each other's LPs)."""
    global _SIDE_POOL
    if _SIDE_POOL is None:
        _SIDE_POOL = ThreadPoolExecutor(max_workers=4, thread_name_prefix="gaitplan-highs")
    return _SIDE_POOL


def _solve_fixed(lp: highspy.HighsLp, all_cols: np.ndarray, bounds: tuple[np.ndarray, np.ndarray],
                 time_limit_s: float) -> highspy.Highs:
    """A fresh HiGHS instance with ``lp`` under the column ``bounds`` (lower, upper), run."""
    h = _highs({"time_limit": time_limit_s, **START_LP_OPTIONS})
    h.passModel(lp)
    h.changeColsBounds(lp.num_col_, all_cols, bounds[0], bounds[1])
    h.run()
    return h


def _fixed_bounds(lower: np.ndarray, upper: np.ndarray, offsets: dict[int, int], ints: np.ndarray,
                  fixing: dict[cp.Variable, np.ndarray]) -> tuple[np.ndarray, np.ndarray] | None:
    """Column bounds (lower, upper) with ``fixing`` applied on top of ``lower``/``upper``, or
    None when some integer column is left free (the fixing has no rule for it)."""
    lower, upper = lower.copy(), upper.copy()
    covered = lower == upper
    covered[_fix(lower, upper, offsets, fixing)] = True
    return (lower, upper) if not len(ints) or np.all(covered[ints]) else None


def _unpack_start(prob: cp.Problem, start_info: StartInfo, chain: Any, inverse: Any) -> None:
    """The start's values (its LP's solution) into ``prob``'s cvxpy variables."""
    hs = start_info.solver
    assert hs is not None
    prob.unpack_results({"solution": hs.getSolution(), "basis": hs.getBasis(), "info": hs.getInfo(),
                         "model_status": "kOptimal", "run_time": hs.getRunTime()}, chain, inverse)


def _closed(objective: float, bound: float, mip_rel_gap: float, mip_abs_gap: float) -> bool:
    """Is ``objective`` within the gaps of the lower ``bound`` (both without cvxpy's constant)?"""
    if not (np.isfinite(objective) and np.isfinite(bound)):
        return False
    gap = objective - bound
    return gap <= mip_abs_gap or gap <= mip_rel_gap * abs(objective)


def _relax_and_round(lp: highspy.HighsLp, ints: np.ndarray, offsets: dict[int, int],
                     rounding: Rounding, time_limit_s: float, mip_rel_gap: float = 0.0,
                     mip_abs_gap: float = 0.0) -> tuple[np.ndarray | None, float, StartInfo]:
    """(feasible point or None, its objective without cvxpy's constant, :class:`StartInfo`) by relax-and-round.

    Each round solves the LP relaxation (with the binaries fixed so far), rounds every
    binary with ``rounding`` and solves the LP with all of them fixed; if that LP is
    infeasible, the binaries the relaxation already sets to (nearly) one are fixed to one
    and the next round starts from the new relaxation. In the first round, the callables in
    the callback's ``alternatives`` attribute (each called with the relaxed values, like the
    callback, and the callback's answer) give further roundings; the feasible one with the
    lowest objective is the start. The binaries in the callback's
    ``fixed_before`` attribute (a dict like its answer; the rounding sets them whatever the
    relaxation says) are fixed from the first relaxation on, which makes it smaller. The
    callables in its ``before_relaxation`` attribute (no arguments) give starts that need no
    relaxation: they are tried first, after the first relaxation (whose bound says whether one
    is good enough), and on two cores their LPs are solved on a second thread while the
    relaxation is, each waited for as long as a fixed LP gets (``FIXED_LP_FACTOR`` times the
    relaxation's time) counted from its start; one still running then is not read, and ends
    on its own at the start's time limit.

    Every LP is solved from scratch (with presolve): warm-started from the previous basis
    they took 10-30% less time, but these LPs are degenerate, a warm start lands on another
    optimal vertex, and the conic stage, which starts from the MILP's point, then ended
    elsewhere (stairs_20cm HyQ walk failed verification). The alternatives are not tried when
    the first start is already within the gaps (``mip_rel_gap``, ``mip_abs_gap``) of the first
    relaxation's objective, a bound when nothing was fixed before it. On two cores or more the
    alternatives' LPs are solved on a second thread while this one solves the first start's
    (HiGHS releases the GIL while it runs): the answer is the one the LPs in turn would give, and
    an alternative the first start makes unnecessary is not waited for.
    """
    t_end = time.perf_counter() + time_limit_s
    dive_lower = np.asarray(lp.col_lower_).copy()
    dive_upper = np.asarray(lp.col_upper_).copy()
    fixed_before = getattr(rounding, "fixed_before", None) or {}
    _fix(dive_lower, dive_upper, offsets, fixed_before)
    all_cols = np.arange(lp.num_col_, dtype=np.int32)
    h = _highs({})
    info = StartInfo()
    relax_s = 0.0  # seconds of the last relaxation

    def solve(lower: np.ndarray, upper: np.ndarray) -> bool:
        nonlocal h, relax_s
        remaining = t_end - time.perf_counter()
        if remaining <= 0:
            return False
        t0 = time.perf_counter()
        h = _highs({"time_limit": max(0.05, remaining), **START_LP_OPTIONS})  # cold, see the docstring
        h.passModel(lp)
        h.changeColsBounds(lp.num_col_, all_cols, lower, upper)
        h.run()
        relax_s = time.perf_counter() - t0
        return h.getModelStatus() == highspy.HighsModelStatus.kOptimal

    # starts that need no relaxation: on two cores their LPs run while the relaxation does
    side_by_side = _usable_cores() >= 2
    early: list[tuple[np.ndarray, np.ndarray]] = []
    for make in getattr(rounding, "before_relaxation", ()):
        bnd = _fixed_bounds(dive_lower, dive_upper, offsets, ints, make())
        if bnd is not None:
            early.append(bnd)
    t_early = time.perf_counter()
    early_jobs = ([_side_pool().submit(_solve_fixed, lp, all_cols, bnd, time_limit_s) for bnd in early]
                  if side_by_side else [])
    best: tuple[np.ndarray, float, highspy.Highs] | None = None

    def consider(h_fixed: highspy.Highs | None) -> None:
        nonlocal best
        if h_fixed is not None and h_fixed.getModelStatus() == highspy.HighsModelStatus.kOptimal:
            objective = float(h_fixed.getInfo().objective_function_value)
            if best is None or objective < best[1]:
                best = (np.asarray(h_fixed.getSolution().col_value), objective, h_fixed)

    def closed() -> bool:
        return best is not None and _closed(best[1], info.bound, mip_rel_gap, mip_abs_gap)

    for round_ in range(DIVE_ROUNDS):
        if not solve(dive_lower, dive_upper):
            return None, float("nan"), info
        x = np.asarray(h.getSolution().col_value)
        if round_ == 0 and not fixed_before:  # nothing fixed yet: the relaxation bounds the MILP
            info.bound = float(h.getInfo().objective_function_value)
        # an LP with every binary fixed is smaller than the relaxation; one that takes much
        # longer is (nearly always) infeasible and HiGHS is slow to prove it: given up
        cap = max(FIXED_LP_MIN_S, FIXED_LP_FACTOR * relax_s)

        def limit_s(cap: float = cap) -> float:
            return max(0.05, min(cap, t_end - time.perf_counter()))

        def value(var: cp.Variable, x: np.ndarray = x) -> np.ndarray:
            return x[_columns(offsets, var)].reshape(var.shape, order="F")

        def choices(value: Callable[[cp.Variable], np.ndarray] = value,
                    alternatives: bool = round_ == 0) -> Iterator[dict[cp.Variable, np.ndarray]]:
            """The rounding, then in the first round its alternatives (other rules for the same binaries)."""
            fixed = rounding(value)
            if fixed is None:
                return
            yield fixed
            for alt in (getattr(rounding, "alternatives", ()) if alternatives else ()):
                yield alt(value, fixed)

        bounds: list[tuple[np.ndarray, np.ndarray]] = []
        for choice in choices():
            bnd = _fixed_bounds(dive_lower, dive_upper, offsets, ints, choice)
            if bnd is None:
                bounds = []  # some binary has no rounding rule: no start from this rounding
                break
            bounds.append(bnd)
        def read_early(cap: float = cap, limit_s: Callable[[], float] = limit_s) -> None:
            """The starts without the relaxation, in turn: one within the gaps is the answer. A
            job running since before the relaxation is waited for as a fixed LP is, from its start."""
            for i, bnd in enumerate(early):
                if closed():
                    break
                if early_jobs:
                    try:
                        consider(early_jobs[i].result(timeout=max(0.0, cap - (time.perf_counter() - t_early))))
                    except FuturesTimeout:
                        pass  # left to end at its own time limit, unread
                else:
                    consider(_solve_fixed(lp, all_cols, bnd, limit_s()))

        # the starts made before the relaxation are read before any LP is started for the rounding
        # (which one within the gaps makes unnecessary), unless their LPs are still running: then
        # the rounding's LPs run beside the wait for them
        waits_early = round_ == 0 and not all(job.done() for job in early_jobs)
        if round_ == 0 and not waits_early:
            read_early()
        # on two cores the LPs run on other threads (HiGHS releases the GIL): all of them while
        # this one waits for the starts made before the relaxation, else all but the first; one
        # that an earlier start makes unnecessary ends on its own, unread
        jobs = ({i: _side_pool().submit(_solve_fixed, lp, all_cols, bnd, limit_s())
                 for i, bnd in enumerate(bounds) if (i or waits_early) and not closed()}
                if side_by_side else {})
        if waits_early:
            read_early()
        if not bounds:
            break  # no rounding (or one that leaves a binary free): no further rounds either
        for i, bnd in enumerate(bounds):
            if closed():
                break  # the start is as good as the relaxation's bound allows
            consider(jobs[i].result() if i in jobs else _solve_fixed(lp, all_cols, bnd, limit_s()))
        if best is not None or time.perf_counter() >= t_end:
            break
        confident = ints[(x[ints] > 0.9) & (dive_lower[ints] < 0.5)]
        if len(confident) == 0:
            break
        dive_lower[confident] = 1.0
    if best is None:
        return None, float("nan"), info
    info.solver = best[2]
    return best[0], best[1], info


def user_objective(prob: cp.Problem, inverse: list[Any], solver_objective: float) -> float:
    """``prob``'s objective value for HiGHS's objective value ``solver_objective``.

    cvxpy hands HiGHS the objective without its constant part (``inverse[-1]["offset"]``,
    added back when cvxpy unpacks a solution; for a fixed gait the stage-1 time term is
    such a constant) and negated for a ``Maximize``; the same is done here so a MIP start's
    objective compares with ``prob.value``.
    """
    value = float(solver_objective) + float(inverse[-1][OFFSET])
    return -value if isinstance(prob.objective, cp.Maximize) else value


def solve_milp(prob: cp.Problem, *, time_limit_s: float, mip_rel_gap: float, mip_abs_gap: float,
               rounding: Rounding | None = None, improve_limit_s: float | None = None,
               stall_s: float | None = None, search_without_start: bool = True,
               beside_search: Callable[[], Any] | None = None, stop_with_beside: bool = False) -> MilpResult:
    """Solve the cvxpy MILP ``prob`` with HiGHS; variable values are set on success.

    With a MIP start, HiGHS gets at most ``improve_limit_s`` seconds to improve it or prove
    the gap (within ``time_limit_s`` overall, from the call: the compile and the start count in
    it); the status is then ``improve_limit`` with the incumbent. Without a start the whole
    ``time_limit_s`` goes to the search.
    ``stall_s``: once there is an incumbent (the start, or HiGHS's first solution), the search
    stops when no better one has come for this many seconds (HiGHS's interrupt callback,
    checked as the search runs); the status is then ``stalled`` with the incumbent.

    When the start is already within the gaps of the first LP relaxation's objective (a lower
    bound), it is the answer: status ``optimal``, no branch and bound (``info["closed_at_start"]``,
    ``solve_s`` 0, ``bound`` the relaxation's).

    ``search_without_start`` False: when relax-and-round gives no start, HiGHS does not search
    either (status ``no_start``); for a caller with a cheaper way on, since HiGHS alone seldom
    finds a first plan in these models before its time limit.

    ``beside_search``: work to do while HiGHS searches. When the branch and bound runs from a
    start (without ``stall_s``, whose callback needs this thread's GIL, and with two cores), the
    start is first put into the cvxpy variables, HiGHS searches on a second thread (it releases
    the GIL) and ``beside_search()`` runs on this one; its answer is in
    ``info["beside_search"]`` and ``info["beside_search_s"]`` its seconds. The variables then
    hold HiGHS's answer as usual: the caller compares what it used with them. ``solve_s`` is
    HiGHS's own wall time. ``stop_with_beside``: the search also stops once ``beside_search()``
    has returned (HiGHS's interrupt callback, which then finds a flag set); the status is then
    ``stopped_with_beside`` with the incumbent (the start, or a better plan found by then).

    ``objective`` (= ``prob.value``), ``start_objective`` and ``bound`` (HiGHS's dual bound)
    are on one scale: cvxpy's constant part of the objective included.
    """
    t0 = time.perf_counter()
    data, chain, inverse = prob.get_problem_data("HIGHS")
    lp, ints = _lp_from_data(data)
    compile_s = time.perf_counter() - t0
    offsets = dict(data[PARAM_PROB].var_id_to_col)
    start = None
    start_obj = float("nan")
    t1 = time.perf_counter()
    if rounding is not None and len(ints):
        # a quarter of the limit, at least 1 s, at most what the compile left of it
        start_limit_s = max(0.01, min(time_limit_s - compile_s, max(1.0, 0.25 * time_limit_s)))
        start, start_lp_obj, start_info = _relax_and_round(lp, ints, offsets, rounding, start_limit_s,
                                                           mip_rel_gap, mip_abs_gap)
        if start is not None:
            start_obj = user_objective(prob, inverse, start_lp_obj)
            if _closed(start_lp_obj, start_info.bound, mip_rel_gap, mip_abs_gap):
                # the start is within the gaps of the relaxation's bound: optimal as HiGHS would
                # say after its root, without the branch and bound's presolve and root
                _unpack_start(prob, start_info, chain, inverse)
                gap = (start_lp_obj - start_info.bound) / max(abs(start_lp_obj), 1e-9)
                return MilpResult("optimal", float(prob.value), gap, compile_s, time.perf_counter() - t1, 0.0,
                                  start_obj, 0, user_objective(prob, inverse, start_info.bound),
                                  {"closed_at_start": True})
    start_s = time.perf_counter() - t1
    if start is None and rounding is not None and len(ints) and not search_without_start:
        return MilpResult("no_start", float("nan"), float("nan"), compile_s, start_s, 0.0)
    if len(ints):
        integrality = [highspy.HighsVarType.kContinuous] * lp.num_col_
        for i in ints:
            integrality[int(i)] = highspy.HighsVarType.kInteger
        lp.integrality_ = integrality
    remaining = max(0.01, time_limit_s - compile_s - start_s)
    capped = start is not None and improve_limit_s is not None and improve_limit_s < remaining
    if capped:
        remaining = float(improve_limit_s)  # type: ignore[arg-type]
    h = _highs({"time_limit": remaining, "mip_rel_gap": mip_rel_gap, "mip_abs_gap": mip_abs_gap,
                "presolve": "on"})
    h.passModel(lp)
    if start is not None:
        sol = highspy.HighsSolution()
        sol.col_value = list(start)
        sol.value_valid = True
        h.setSolution(sol)
    stalled = [False]
    if stall_s is not None and len(ints):
        last: list[float | None] = [time.perf_counter() if start is not None else None]

        def improved(_event: Any) -> None:
            last[0] = time.perf_counter()

        def maybe_stop(event: Any) -> None:
            if last[0] is not None and time.perf_counter() - last[0] > stall_s:
                stalled[0] = True
                event.interrupt()

        h.cbMipImprovingSolution.subscribe(improved)
        h.cbMipInterrupt.subscribe(maybe_stop)
    beside: dict[str, Any] = {}
    if (beside_search is not None and start is not None and len(ints) and stall_s is None
            and _usable_cores() >= 2):
        _unpack_start(prob, start_info, chain, inverse)  # the variables hold the start meanwhile
    else:
        beside_search = None
    beside_done = threading.Event()

    def stop_when_beside_done(event: Any) -> None:
        if beside_done.is_set():
            event.interrupt()

    if beside_search is not None and stop_with_beside:
        # from the start: subscribed once the stage 2 beside has ended, HiGHS did not see it
        # inside its root (Exp. 4 trot searched on to milp_improve_s)
        h.cbMipInterrupt.subscribe(stop_when_beside_done)
    t2 = time.perf_counter()
    t_done = [t2]

    def search() -> None:
        try:
            h.run()
        finally:
            t_done[0] = time.perf_counter()

    job = None
    if beside_search is not None:
        job = _side_pool().submit(search)
        try:  # an exception here is the caller's: raised once HiGHS has ended
            beside["beside_search"] = beside_search()
            beside["beside_search_s"] = time.perf_counter() - t2
        finally:
            beside_done.set()
            futures_wait([job])
    try:
        if job is not None:
            job.result()
        else:
            search()
    except Exception as exc:  # highspy raises on internal errors
        return MilpResult(f"error: {exc}", float("nan"), float("nan"), compile_s, start_s,
                          t_done[0] - t2, start_obj, info=beside)
    solve_s = t_done[0] - t2
    status = h.getModelStatus()
    info = h.getInfo()
    solution = h.getSolution()
    results = {"solution": solution, "basis": h.getBasis(), "info": info,
               "model_status": status.name, "run_time": h.getRunTime()}
    if status == highspy.HighsModelStatus.kInfeasible:
        results["dual_ray"] = (False, None, np.zeros(lp.num_row_))
    has_solution = int(info.primal_solution_status) == 2
    nodes = int(getattr(info, "mip_node_count", 0))
    bound = float(getattr(info, "mip_dual_bound", float("nan"))) if len(ints) else float(info.objective_function_value)
    bound = user_objective(prob, inverse, bound) if np.isfinite(bound) else float("nan")
    if status == highspy.HighsModelStatus.kOptimal:
        prob.unpack_results(results, chain, inverse)
        gap = float(info.mip_gap) if np.isfinite(info.mip_gap) else 0.0
        return MilpResult("optimal", float(prob.value), gap, compile_s, start_s, solve_s, start_obj, nodes, bound,
                          beside)
    if status in (highspy.HighsModelStatus.kTimeLimit, highspy.HighsModelStatus.kInterrupt,
                  highspy.HighsModelStatus.kIterationLimit, highspy.HighsModelStatus.kSolutionLimit):
        if has_solution:
            results["model_status"] = "kOptimal"  # unpack the incumbent
            prob.unpack_results(results, chain, inverse)
            interrupted = status == highspy.HighsModelStatus.kInterrupt
            status_name = ("stalled" if stalled[0] and interrupted
                           else "stopped_with_beside" if interrupted and beside_done.is_set()
                           else "improve_limit" if capped else "timeout_with_plan")
            return MilpResult(status_name, float(prob.value), float(info.mip_gap), compile_s, start_s,
                              solve_s, start_obj, nodes, bound, beside)
        return MilpResult("timeout", float("nan"), float("nan"), compile_s, start_s, solve_s, start_obj, nodes,
                          info=beside)
    if status in (highspy.HighsModelStatus.kInfeasible, highspy.HighsModelStatus.kUnboundedOrInfeasible):
        return MilpResult("infeasible", float("nan"), float("nan"), compile_s, start_s, solve_s, start_obj, nodes,
                          info=beside)
    return MilpResult(f"error: HiGHS status {status.name}", float("nan"), float("nan"), compile_s, start_s,
                      solve_s, start_obj, nodes, info=beside)
