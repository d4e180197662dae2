"""The benchmark harness behind ``gaitplan bench``: fixed suites, a table and a JSON file.

Suites (seeds fixed, so runs on different machines are comparable):

* ``paper``: the four Exp.-like bundled scenes with the paper's rows (Exp. 1–3 walk;
  Exp. 4 walk, trot, free), HyQ, each terrain's task, and the paper's mean time beside
  each row (seed 003, "Computation Time": un-optimized MATLAB, commercial solver).
* ``scaling``: generated stepping-stone fields (:func:`stepping_stone_field`) with
  3, 5, 10, 20 and 40 surfaces and 8, 12, 16 and 24 footsteps.
* ``replan``: what a walking robot pays to change its mind: a few bundled scenes (flat
  walk and trot, Exp. 3 stones, Exp. 1 step up) planned once, then re-planned with
  :func:`planner.solve.replan` from the plan's state at t = 1 s with the goal moved 5 cm,
  ``--repeats`` times; and flat walk and Exp. 3 again from a measured state (the plan's at
  t = 1 s with the CoM 2 cm aside) with the goal kept, as a robot replans while it walks; per
  row the replan time (median, min–max), the path each replan took (``fixed_integers``, with
  ``rejoined`` when it rejoined the previous plan, ``milp`` or ``plan_from_state``) and the
  targets (≤ 0.1 s median, ≤ 0.2 s worst).
* ``robots``: the ``paper`` suite for Go1.

Every plan is timed from ``plan.stats``: the time that counts for the targets is
``plan_s`` (everything but verification), falling back to ``total_s − verify_s``.
The per-stage profile reads the keys of :data:`STAGE_KEYS` when present ("-" when
absent). Verification still runs on every plan and its result is reported.

The library entry point is :func:`run_bench`; :func:`format_report` renders its
result as Markdown; :func:`write_json` writes it with every run's raw stats and
the machine it came from.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
import statistics
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from .plan import FEASIBLE
from .terrain import Terrain, terrain_from_dict

SCHEMA = "gaitplan-bench/1"
SUITES: tuple[str, ...] = ("paper", "scaling", "replan", "robots")

STAGE_KEYS: tuple[tuple[str, str], ...] = (
    ("build_s", "build"),  # MILP model build (cvxpy expressions)
    ("milp_compile_s", "MILP compile"),  # cvxpy canonicalization of stage 1
    ("milp_start_s", "MIP start"),  # rounding heuristic for a HiGHS start, when the planner uses one
    ("milp_solve_s", "HiGHS"),
    ("milp_s", "MILP total"),
    ("conic_build_s", "conic build"),
    ("conic_compile_s", "conic compile"),
    ("conic_solve_s", "Clarabel"),
    ("conic_s", "conic total"),
    ("extract_s", "extract"),
    ("plan_s", "plan"),  # everything but verification
    ("verify_s", "verify"),
    ("total_s", "total"),
)
"""(stats key, column label) of the per-stage profile, in pipeline order."""

SCALING_SURFACES: tuple[int, ...] = (3, 5, 10, 20, 40)
SCALING_FOOTSTEPS: tuple[int, ...] = (8, 12, 16, 24)
SCALING_SEED = 7
SCALING_TARGET_CELL = (20, 16)  # (surfaces, footsteps) whose plan time should be at or below 1 s
SCALING_TARGET_S = 1.0
REPLAN_TARGET_S = 0.1  # median replan time
REPLAN_WORST_TARGET_S = 0.2  # slowest replan
REPLAN_AT_S = 1.0  # the replans start from the first plan's state at this time
REPLAN_GOAL_SHIFT_M = (0.05, 0.0)  # and move its goal by this much
PAPER_SPEEDUP_TARGET = 3.0
PAPER_MEDIAN_TARGET_S = 0.25  # the median paper row, verification included

REPLAN_ROWS: tuple[tuple[str, str, str], ...] = (
    ("flat walk", "flat", "walk"),
    ("flat trot", "flat", "trot"),
    ("Exp. 3 walk", "exp3_stones", "walk"),
    ("Exp. 1 walk", "exp1_step_up", "walk"),
)
"""(row label, bundled terrain, gait) of the ``replan`` suite; ``--quick`` keeps flat trot."""
REPLAN_MEASURED_OFFSET_M = (0.0, 0.02)  # rows "..., measured": the state at REPLAN_AT_S, the CoM moved this much (m)
REPLAN_MEASURED_ROWS: tuple[str, ...] = ("flat walk", "Exp. 3 walk")
"""Scenes of :data:`REPLAN_ROWS` replanned a second way: from a measured state off the plan
(:data:`REPLAN_MEASURED_OFFSET_M`) with the goal kept, as a robot replans while it walks (the
replan may rejoin the previous plan, ``planner.rejoin``)."""


@dataclass(frozen=True)
class Scenario:
    """One benchmark row: a terrain, a robot, a gait and optional overrides.

    Attributes:
        suite: the suite it belongs to.
        name: row label, e.g. "Exp. 4 trot" or "stones 20s/16f".
        terrain: a bundled terrain name or a :class:`Terrain`.
        robot: "hyq" or "go1" (or a robot TOML path).
        gait: "walk", "trot" or "free".
        footsteps: footsteps to plan (None: the task's, else the planner's estimate).
        paper_s: the paper's mean time for this row, seconds, or None.
        target_s: the plan time this row should stay at or below, seconds, or None.
        extra: recorded with the row (the scaling cells' surface count and seed).
    """

    suite: str
    name: str
    terrain: str | Terrain
    robot: str = "hyq"
    gait: str = "walk"
    footsteps: int | None = None
    paper_s: float | None = None
    target_s: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)


# The paper's "Computation Time" table (seed 003): experiment, convex surfaces, gait, mean s.
PAPER_TABLE: tuple[tuple[str, str, int, str, float], ...] = (
    ("Exp. 1", "exp1_step_up", 3, "walk", 0.47),
    ("Exp. 2", "exp2_gap_and_step", 3, "walk", 0.64),
    ("Exp. 3", "exp3_stones", 4, "walk", 0.44),
    ("Exp. 4", "exp4_uneven", 3, "walk", 0.48),
    ("Exp. 4", "exp4_uneven", 3, "trot", 0.51),
    ("Exp. 4", "exp4_uneven", 3, "free", 1.62),
)


# --------------------------------------------------------------------------- terrain generator


def goal_distance_m(footsteps: int, stride_m: float = 0.25) -> float:
    """Goal distance (m) of a generated field: ``stride_m`` per step of each leg.

    With ``footsteps / 4`` steps per leg a walk moves the body ``stride_m`` per step; 0.25 m
    is below HyQ's reach-box length (0.34 m), so the footsteps are needed but enough.
    """
    return round(stride_m * footsteps / 4.0, 4)


def stepping_stone_field(
    n_surfaces: int,
    seed: int = SCALING_SEED,
    footsteps: int = 16,
    *,
    stone_m: float = 0.20,
    gap_m: float = 0.05,
    lane_y_m: float = 0.325,
    stride_m: float = 0.25,
    height_m: float = 0.04,
    jitter_m: float = 0.01,
    friction: float = 0.7,
) -> Terrain:
    """A stepping-stone field for HyQ with ``n_surfaces`` surfaces, built by the terrain validator.

    Layout (x forward, metres): a start pad x ∈ [-0.6, 0.45] (the start stance of every
    bundled terrain), then columns of square stones ``stone_m`` wide at a pitch of
    ``stone_m + gap_m``, then a goal pad that runs to 0.7 m past the goal. The goal is
    :func:`goal_distance_m` ahead (it grows with ``footsteps``), and the stone columns fill
    the corridor up to 15 cm behind the goal stance's front feet (at least one column).
    Stones go first into the two foot lanes (y = ±``lane_y_m``, under HyQ's left and right
    feet), alternating left and right column by column, so consecutive stones of a lane
    are ``gap_m`` (± 2·``jitter_m``) apart, far below one step; with fewer stones than
    two per column the corridor is shortened (the goal pad starts earlier), so no lane has
    a hole. Stones left over when the foot lanes are full go to side lanes (y = 0, then
    ±2·``lane_y_m``, ±3·``lane_y_m``, ...): distractors that add surface binaries. Each
    stone is shifted by up to ``jitter_m`` in x and y and raised 0..``height_m``; the pads
    are at z = 0 and 1.2 m wide. The random draws come from ``numpy.random.default_rng(seed)``:
    the same arguments give the same terrain.

    Args:
        n_surfaces: total surfaces including both pads, at least 3.
        seed: random seed of the jitter and heights.
        footsteps: footstep count the field is laid out for (sets the goal distance).

    Returns:
        A validated :class:`Terrain` with a HyQ walk task (start (0, 0), goal (D, 0),
        ``footsteps`` footsteps).
    """
    if n_surfaces < 3:
        raise ValueError(f"n_surfaces must be at least 3 (two pads and a stone), got {n_surfaces}")
    if footsteps < 4:
        raise ValueError(f"footsteps must be at least 4, got {footsteps}")
    if not 0 <= 2 * jitter_m < gap_m:
        raise ValueError(f"jitter_m {jitter_m} must be below half of gap_m {gap_m}: stones would touch")
    rng = np.random.default_rng(seed)
    n_stones = n_surfaces - 2
    dist = goal_distance_m(footsteps, stride_m)
    pitch = stone_m + gap_m
    start_edge = 0.45
    front_foot_goal = dist + 0.33  # HyQ's nominal front feet are 0.33 m ahead of the CoM
    fit = max(1, int((front_foot_goal - 0.15 - start_edge - gap_m) // pitch))
    columns = min(fit, math.ceil(n_stones / 2))
    goal_edge = start_edge + gap_m + columns * pitch
    lanes = [lane_y_m, -lane_y_m]  # the foot lanes, then side lanes: centre, then outwards
    if 2 * columns < n_stones:
        lanes.append(0.0)
    k = 2
    while len(lanes) * columns < n_stones:
        lanes += [k * lane_y_m, -k * lane_y_m]
        k += 1
    slots = [(c, y) for y in lanes[:2] for c in range(columns)]
    slots.sort(key=lambda s: (s[0], -s[1]))  # left then right, column by column
    slots += [(c, y) for y in lanes[2:] for c in range(columns)]
    surfaces: list[dict[str, Any]] = [_rect("start_pad", -0.6, start_edge, -0.6, 0.6, 0.0, friction)]
    for i, (col, y) in enumerate(slots[:n_stones]):
        dx, dy = rng.uniform(-jitter_m, jitter_m, size=2)
        z = float(rng.uniform(0.0, height_m))
        x0 = start_edge + gap_m + col * pitch + dx
        surfaces.append(_rect(f"stone_{i + 1}", x0, x0 + stone_m, y - stone_m / 2 + dy, y + stone_m / 2 + dy,
                              z, friction))
    surfaces.append(_rect("goal_pad", goal_edge, max(goal_edge + 0.5, dist + 0.7), -0.6, 0.6, 0.0, friction))
    name = f"stones_{n_surfaces}s_{footsteps}f_seed{seed}"
    data = {
        "schema_version": "1",
        "name": name,
        "description": (f"Generated stepping-stone field: {n_stones} stones of {stone_m:.2f} m "
                        f"({columns} columns, lanes at y = {', '.join(f'{v:+.2f}' for v in lanes)}), "
                        f"start pad to x = {start_edge}, goal pad from x = {goal_edge:.2f}; "
                        f"goal {dist:.2f} m ahead, seed {seed}."),
        "surfaces": surfaces,
        "task": {"robot": "hyq", "gait": "walk", "footsteps": footsteps,
                 "start": {"xy": [0.0, 0.0], "yaw": 0.0}, "goal": {"xy": [dist, 0.0], "yaw": 0.0}},
    }
    return terrain_from_dict(data, source=f"<generated {name}>")


def _rect(sid: str, x0: float, x1: float, y0: float, y1: float, z: float, mu: float) -> dict[str, Any]:
    r = [round(v, 4) for v in (x0, x1, y0, y1, z)]
    return {"id": sid, "friction": mu,
            "vertices": [[r[0], r[2], r[4]], [r[1], r[2], r[4]], [r[1], r[3], r[4]], [r[0], r[3], r[4]]]}


# --------------------------------------------------------------------------- suites


def paper_scenarios(robot: str = "hyq", suite: str = "paper") -> list[Scenario]:
    """The paper's rows on the Exp.-like scenes; targets at the paper's mean (HyQ only)."""
    out = []
    for label, terrain, _surfaces, gait, mean_s in PAPER_TABLE:
        out.append(Scenario(suite=suite, name=f"{label} {gait}", terrain=terrain, robot=robot, gait=gait,
                            paper_s=mean_s, target_s=mean_s if robot == "hyq" else None))
    return out


def scaling_scenarios(surfaces: Iterable[int] = SCALING_SURFACES, footsteps: Iterable[int] = SCALING_FOOTSTEPS,
                      seed: int = SCALING_SEED) -> list[Scenario]:
    """One scenario per (surfaces, footsteps) cell of the stepping-stone fields."""
    out = []
    for nf in footsteps:
        for ns in surfaces:
            target = SCALING_TARGET_S if (ns, nf) == SCALING_TARGET_CELL else None
            out.append(Scenario(suite="scaling", name=f"stones {ns}s/{nf}f",
                                terrain=stepping_stone_field(ns, seed=seed, footsteps=nf),
                                footsteps=nf, target_s=target, extra={"n_surfaces": ns, "seed": seed}))
    return out


def replan_scenarios() -> list[Scenario]:
    """The scenes (HyQ) planned once and then re-planned mid-walk (:data:`REPLAN_ROWS`): the goal
    moved, then (:data:`REPLAN_MEASURED_ROWS`) from a measured state with the goal kept."""
    moved = [Scenario(suite="replan", name=label, terrain=terrain, gait=gait, target_s=REPLAN_TARGET_S,
                      extra={"at_s": REPLAN_AT_S, "goal_shift_m": list(REPLAN_GOAL_SHIFT_M),
                             "worst_target_s": REPLAN_WORST_TARGET_S})
             for label, terrain, gait in REPLAN_ROWS]
    measured = [Scenario(suite="replan", name=f"{label}, measured", terrain=terrain, gait=gait,
                         target_s=REPLAN_TARGET_S,
                         extra={"at_s": REPLAN_AT_S, "goal_shift_m": [0.0, 0.0],
                                "measured_offset_m": list(REPLAN_MEASURED_OFFSET_M),
                                "worst_target_s": REPLAN_WORST_TARGET_S})
                for label, terrain, gait in REPLAN_ROWS if label in REPLAN_MEASURED_ROWS]
    return moved + measured


def suite_scenarios(suite: str, quick: bool = False) -> list[Scenario]:
    """The scenarios of a suite; ``quick`` keeps one small one (for tests and smoke runs)."""
    if suite == "paper":
        rows = paper_scenarios()
        return [rows[0]] if quick else rows
    if suite == "robots":
        rows = paper_scenarios("go1", suite="robots")
        return [rows[0]] if quick else rows
    if suite == "scaling":
        return scaling_scenarios([5], [8]) if quick else scaling_scenarios()
    if suite == "replan":
        rows = replan_scenarios()
        return [r for r in rows if r.name == "flat trot"] if quick else rows
    raise ValueError(f"unknown suite {suite!r} (one of {', '.join(SUITES)}, all)")


# --------------------------------------------------------------------------- running


PlanCall = Callable[[Any], Any]
"""How to call :func:`planner.solve.plan` (the CLI wraps it to keep solver output off stdout)."""
ReplanCall = Callable[..., Any]
"""How to call :func:`planner.solve.replan` (same signature; the CLI wraps it too)."""


def plan_time_s(stats: dict[str, Any]) -> float:
    """The time that counts for the targets: ``plan_s``, else ``total_s − verify_s`` (seconds)."""
    v: Any = stats.get("plan_s")
    if _finite(v):
        return float(v)
    total: Any = stats.get("total_s")
    if not _finite(total):
        return math.nan
    ver: Any = stats.get("verify_s")
    return float(total) - (float(ver) if _finite(ver) else 0.0)


def _finite(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _make_problem(sc: Scenario, time_limit_s: float | None, start: Any = None, goal: Any = None,
                  footsteps: int | None = None) -> Any:
    from .problem import make_problem

    opts: dict[str, Any] = {}
    if time_limit_s is not None:
        opts["time_limit_s"] = float(time_limit_s)
    nf = footsteps if footsteps is not None else sc.footsteps
    if nf is not None:
        opts["footsteps"] = nf
    return make_problem(sc.terrain, robot=sc.robot, gait=sc.gait, start=start, goal=goal, **opts)


def _run_record(result: Any, wall_s: float) -> dict[str, Any]:
    ver = result.verification
    has = result.trajectory is not None
    return {
        "status": result.status,
        "message": result.message,
        "plan_s": plan_time_s(result.stats),
        "wall_s": wall_s,
        "verified": None if ver is None else bool(ver.passed),
        "failed_checks": [] if ver is None else [c.name for c in ver.failed()],
        "min_margin_n": float(result.min_margin) if has else None,
        "gait_pattern": result.gait_pattern,
        "stats": dict(result.stats),
    }


def _timed(call: PlanCall, problem: Any) -> dict[str, Any]:
    t0 = time.perf_counter()
    result = call(problem)
    return _run_record(result, time.perf_counter() - t0)


def _summary(values: Sequence[float]) -> dict[str, float] | None:
    vals = [v for v in values if _finite(v)]
    if not vals:
        return None
    return {"median": float(statistics.median(vals)), "min": float(min(vals)), "max": float(max(vals)),
            "n": len(vals)}


def _row(sc: Scenario, runs: list[dict[str, Any]], terrain: Terrain, warm_runs: int) -> dict[str, Any]:
    last: dict[str, Any] = runs[-1] if runs else {"stats": {}, "status": "not run"}
    st: dict[str, Any] = last["stats"]
    statuses = sorted({r["status"] for r in runs})
    feasible = [r for r in runs if r["status"] in FEASIBLE]
    checked = [bool(r["verified"]) for r in runs if r["verified"] is not None]
    verified = all(checked) if checked else None
    stages = {key: _summary([r["stats"].get(key, math.nan) for r in runs]) for key, _ in STAGE_KEYS}
    times = _summary([r["plan_s"] for r in runs])
    margins = [r["min_margin_n"] for r in feasible if r["min_margin_n"] is not None]
    return {
        "suite": sc.suite, "scenario": sc.name,
        "terrain": terrain.name, "robot": sc.robot, "gait": sc.gait,
        "surfaces": len(terrain.surfaces), "footsteps": st.get("footsteps", sc.footsteps),
        "binaries": st.get("binaries"), "continuous": st.get("continuous"), "constraints": st.get("constraints"),
        "status": statuses[0] if len(statuses) == 1 else "/".join(statuses),
        "mip_gap": st.get("mip_gap"),
        "objective": st.get("objective") if last.get("status") in FEASIBLE else None,
        "min_margin_n": min(margins) if margins else None,
        "verified": verified, "verified_runs": [sum(checked), len(checked)],
        "plan_s": times, "stages": stages,
        "paper_s": sc.paper_s, "target_s": sc.target_s,
        "meets_target": _meets(sc.target_s, times, statuses),
        "warmup_runs": warm_runs, "extra": sc.extra,
        "message": last.get("message", ""),
        "runs": runs,
    }



def _meets(target_s: float | None, times: dict[str, float] | None, statuses: Sequence[str]) -> bool | None:
    """A row meets its target when every run found a plan and the median plan time is at or below it."""
    if target_s is None:
        return None
    if times is None or not statuses or any(s not in FEASIBLE for s in statuses):
        return False
    return bool(times["median"] <= target_s)


def speedup(row: dict[str, Any]) -> float | None:
    """paper s / measured median plan s of a paper row; 0 when no plan was found (counts as a miss)."""
    if row.get("paper_s") is None or not row.get("plan_s"):
        return None
    if any(r["status"] not in FEASIBLE for r in row["runs"]):
        return 0.0
    med = row["plan_s"]["median"]
    return float(row["paper_s"] / med) if med > 0 else math.inf


def run_scenario(sc: Scenario, repeats: int = 3, warmup: int = 1, time_limit_s: float | None = None,
                 call: PlanCall | None = None) -> dict[str, Any]:
    """Plan ``sc`` ``warmup`` times (discarded), then ``repeats`` times; one row of the report."""
    call = call or _default_call()
    problem = _make_problem(sc, time_limit_s)
    for _ in range(warmup):
        call(problem)
    runs = [_timed(call, problem) for _ in range(max(1, repeats))]
    return _row(sc, runs, problem.terrain, warmup)


def run_replan(sc: Scenario, replans: int = 5, time_limit_s: float | None = None,
               call: PlanCall | None = None, replan_call: ReplanCall | None = None) -> dict[str, Any]:
    """Plan ``sc`` once (cold), then re-plan it ``replans`` times with :func:`planner.solve.replan`
    from its state at :data:`REPLAN_AT_S` with the goal moved by :data:`REPLAN_GOAL_SHIFT_M`, or
    (``sc.extra["measured_offset_m"]``) from that state with the CoM moved that much, the goal kept.

    The row's ``plan_s`` summarizes the replans (their ``plan_s``: verification excluded);
    ``cold_s`` is the first plan's time; ``replan_paths`` counts the paths the replans took;
    ``meets_target``: every replan found a plan, median ≤ :data:`REPLAN_TARGET_S` and slowest ≤
    :data:`REPLAN_WORST_TARGET_S`. A first plan without a motion leaves the row without replans.
    """
    call = call or _default_call()
    if replan_call is None:
        from .solve import replan as default_replan

        replan_call = default_replan
    base = _make_problem(sc, time_limit_s)
    t0 = time.perf_counter()
    previous = call(base)
    cold = _run_record(previous, time.perf_counter() - t0)
    cold["start_xy"], cold["goal_xy"] = list(map(float, base.start.xy)), list(map(float, base.goal.xy))
    cold["cold"] = True
    runs = [cold]
    offset = sc.extra.get("measured_offset_m")
    shift = REPLAN_GOAL_SHIFT_M if offset is None else (0.0, 0.0)
    goal = (base.goal.xy[0] + shift[0], base.goal.xy[1] + shift[1], base.goal.yaw)
    opts: dict[str, Any] = {} if time_limit_s is None else {"time_limit_s": float(time_limit_s)}
    if previous.trajectory is not None and previous.status in FEASIBLE:
        if offset is not None:  # a measured state off the plan, the goal kept
            from .state import state_at

            planned, _ = state_at(previous, REPLAN_AT_S)
            opts["start_state"] = replace(planned, com_m=tuple(np.add(planned.com_m, (*offset, 0.0))))
        for _ in range(replans):
            t0 = time.perf_counter()
            result = replan_call(previous, REPLAN_AT_S, goal=None if offset is not None else goal,
                                 terrain=base.terrain, **opts)
            rec = _run_record(result, time.perf_counter() - t0)
            rec["cold"] = False
            window = result.stats.get("replan_window")
            rec["replan_window_footsteps"] = window["footsteps"] if isinstance(window, dict) else None
            rec["replan_path"] = (f"{result.stats.get('replan_path')}, rejoined" if isinstance(window, dict)
                                  else result.stats.get("replan_path"))
            rec["replan_reason"] = result.stats.get("replan_reason")
            rec["replan_reference"] = result.stats.get("replan_reference")
            rec["replan_from_s"] = result.stats.get("replan_from_s")
            rec["start_xy"] = list(map(float, result.start["xy"]))
            rec["goal_xy"] = list(map(float, goal[:2]))
            runs.append(rec)
    warm = runs[1:]
    row = _row(sc, warm or runs, base.terrain, 0)
    row["runs"] = runs
    row["cold_s"] = cold["plan_s"]
    row["cold_status"] = cold["status"]
    paths: dict[str, int] = {}
    for r in warm:
        paths[str(r["replan_path"])] = paths.get(str(r["replan_path"]), 0) + 1
    row["replan_paths"] = paths
    checked = [bool(r["verified"]) for r in runs if r["verified"] is not None]
    row["verified"] = all(checked) if checked else None
    row["verified_runs"] = [sum(checked), len(checked)]
    statuses = sorted({r["status"] for r in runs})
    row["status"] = statuses[0] if len(statuses) == 1 else "/".join(statuses)
    times = row["plan_s"] if warm else None
    row["plan_s"] = times
    row["worst_target_s"] = REPLAN_WORST_TARGET_S
    row["meets_target"] = (times is not None and all(r["status"] in FEASIBLE for r in warm)
                           and times["median"] <= REPLAN_TARGET_S and times["max"] <= REPLAN_WORST_TARGET_S)
    if not warm:
        row["message"] = f"no replan: the first plan is {cold['status']} ({cold['message']})"
    return row


def _default_call() -> PlanCall:
    from .solve import plan

    return plan


def run_bench(
    suites: Sequence[str] = ("paper",),
    repeats: int = 3,
    warmup: int = 1,
    quick: bool = False,
    time_limit_s: float | None = None,
    only: Sequence[str] = (),
    call: PlanCall | None = None,
    progress: Callable[[str], None] | None = None,
    replan_call: ReplanCall | None = None,
) -> dict[str, Any]:
    """Run the suites and return the report (see :func:`write_json` for its layout).

    Args:
        suites: names from :data:`SUITES` ("all" expands to every suite).
        repeats: timed plans per row (``replan``: plans after the cold one).
        warmup: untimed plans per row before the timed ones (not in ``replan``).
        quick: one small row per suite, 1 repeat, no warm-up (for tests).
        time_limit_s: MILP time limit per plan (``Options.time_limit_s``); None: the default.
        only: keep rows whose label or terrain contains one of these substrings.
        call: replaces :func:`planner.solve.plan` (e.g. to silence solver output).
        replan_call: replaces :func:`planner.solve.replan` (the ``replan`` suite), likewise.
        progress: called with one line per finished row.
    """
    names = list(SUITES) if "all" in suites else list(dict.fromkeys(suites))
    for n in names:
        if n not in SUITES:
            raise ValueError(f"unknown suite {n!r} (one of {', '.join(SUITES)}, all)")
    if quick:
        repeats, warmup = 1, 0
    call = call or _default_call()
    started = time.time()
    report = new_report(names, repeats=repeats, warmup=warmup, quick=quick, time_limit_s=time_limit_s, only=only)
    for suite in names:
        scenarios = [sc for sc in suite_scenarios(suite, quick=quick) if _selected(sc, only)]
        rows = run_rows(scenarios, repeats=repeats, warmup=warmup, time_limit_s=time_limit_s, call=call,
                        progress=progress, replan_call=replan_call)
        report["suites"][suite] = {"rows": rows}
    report["targets"] = targets(report)
    report["elapsed_s"] = time.time() - started
    report["machine"]["loadavg_end"] = _loadavg()
    return report


def new_report(suites: Sequence[str], repeats: int, warmup: int, quick: bool = False,
               time_limit_s: float | None = None, only: Sequence[str] = ()) -> dict[str, Any]:
    """An empty report: schema, date, machine (with the load average now) and config."""
    machine = machine_info()
    machine["loadavg_start"] = _loadavg()
    return {
        "schema": SCHEMA,
        "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "command": None,  # the CLI fills it in
        "machine": machine,
        "config": {"suites": list(suites), "repeats": repeats, "warmup": warmup, "quick": quick,
                   "time_limit_s": time_limit_s, "only": list(only), "scaling_seed": SCALING_SEED,
                   "replans": repeats},
        "suites": {},
    }


def _selected(sc: Scenario, only: Sequence[str]) -> bool:
    label = sc.terrain if isinstance(sc.terrain, str) else sc.terrain.name
    return not only or any(o in sc.name or o in label for o in only)


def run_rows(scenarios: Iterable[Scenario], repeats: int = 3, warmup: int = 1, time_limit_s: float | None = None,
             call: PlanCall | None = None, progress: Callable[[str], None] | None = None,
             replan_call: ReplanCall | None = None) -> list[dict[str, Any]]:
    """One report row per scenario (``replan`` scenarios: a first plan, then ``repeats`` replans)."""
    call = call or _default_call()
    rows = []
    for sc in scenarios:
        t0 = time.perf_counter()
        if sc.suite == "replan":
            row = run_replan(sc, replans=max(1, repeats), time_limit_s=time_limit_s, call=call,
                             replan_call=replan_call)
        else:
            row = run_scenario(sc, repeats=repeats, warmup=warmup, time_limit_s=time_limit_s, call=call)
        row["wall_s"] = time.perf_counter() - t0
        rows.append(row)
        if progress:
            med = row["plan_s"]["median"] if row["plan_s"] else math.nan
            paths = row.get("replan_paths")
            how = f", paths {', '.join(f'{k} x{v}' for k, v in paths.items())}" if paths else ""
            progress(f"{sc.suite}: {sc.name}: {row['status']}, plan {med:.2f} s{how} "
                     f"(row {row['wall_s']:.1f} s wall)")
    return rows


def terrain_scenarios(names: Iterable[str], robot: str = "hyq", gaits: Iterable[str] = ("walk",)) -> list[Scenario]:
    """Bundled (or file) terrains with their tasks, one row per gait (``benchmarks/timing_table.py``)."""
    return [Scenario(suite="terrains", name=f"{n} {g}", terrain=n, robot=robot, gait=g) for n in names for g in gaits]


# --------------------------------------------------------------------------- targets


def targets(report: dict[str, Any]) -> list[dict[str, Any]]:
    """The issue's targets with the measured figure and whether each is met (None: not measured)."""
    out: list[dict[str, Any]] = []
    suites = report["suites"]
    paper = [r for r in suites.get("paper", {}).get("rows", []) if r["plan_s"]]
    if paper:
        ok = [bool(r["meets_target"]) for r in paper]
        out.append({"target": "every paper row at or below the paper's mean (with a plan)",
                    "measured": f"{sum(ok)}/{len(paper)} rows", "met": all(ok)})
        with_verify = [r["plan_s"]["median"] + _median_stat(r, "verify_s") for r in paper]
        med_s = float(statistics.median(with_verify))
        out.append({"target": f"median paper row at or below {PAPER_MEDIAN_TARGET_S:g} s, verification included",
                    "measured": f"{med_s:.2f} s", "met": med_s <= PAPER_MEDIAN_TARGET_S})
        ratios = [x for r in paper if (x := speedup(r)) is not None]
        if ratios:
            med = float(statistics.median(ratios))
            out.append({"target": f"median paper row at least {PAPER_SPEEDUP_TARGET:g}x faster than the paper",
                        "measured": f"{med:.2f}x (a row without a plan counts 0x)", "met": med >= PAPER_SPEEDUP_TARGET})
    replan_rows = suites.get("replan", {}).get("rows", [])
    replan = [r for r in replan_rows if r["plan_s"]]
    if replan_rows:
        ok = [bool(r["meets_target"]) for r in replan_rows]
        worst_med = max((r["plan_s"]["median"] for r in replan), default=math.nan)
        worst_max = max((r["plan_s"]["max"] for r in replan), default=math.nan)
        paths: dict[str, int] = {}
        for r in replan_rows:
            for k, v in (r.get("replan_paths") or {}).items():
                paths[k] = paths.get(k, 0) + v
        how = ", ".join(f"{k} {v}" for k, v in paths.items()) or "none"
        out.append({"target": f"replan (planner.solve.replan from t = {REPLAN_AT_S:g} s, goal moved "
                              f"{100 * math.hypot(*REPLAN_GOAL_SHIFT_M):g} cm, or from a measured state "
                              f"{100 * math.hypot(*REPLAN_MEASURED_OFFSET_M):g} cm off with the goal kept) "
                              f"at or below {REPLAN_TARGET_S:g} s "
                              f"median and {REPLAN_WORST_TARGET_S:g} s worst",
                    "measured": f"slowest row median {_f(worst_med)} s, slowest replan {_f(worst_max)} s; "
                                f"paths: {how}; {sum(ok)}/{len(replan_rows)} rows meet it",
                    "met": all(ok)})
    for r in suites.get("scaling", {}).get("rows", []):
        ns, nf = r["extra"].get("n_surfaces"), r["footsteps"]
        if (ns, nf) == SCALING_TARGET_CELL and r["plan_s"]:
            med = r["plan_s"]["median"]
            feasible = r["status"] in FEASIBLE
            out.append({"target": f"scaling {ns} surfaces x {nf} footsteps at or below {SCALING_TARGET_S:g} s",
                        "measured": f"{med:.2f} s ({r['status']})", "met": feasible and med <= SCALING_TARGET_S})
    return out


def _median_stat(row: dict[str, Any], key: str) -> float:
    """Median of ``stats[key]`` over a row's timed runs (0 where not reported), seconds."""
    vals = [float(run["stats"].get(key) or 0.0) for run in row.get("runs", []) if run.get("stats")]
    return float(statistics.median(vals)) if vals else 0.0


# --------------------------------------------------------------------------- machine


def machine_info() -> dict[str, Any]:
    """Platform, CPU model, cores, memory, Python and solver versions."""
    cpu = platform.processor() or platform.machine()
    mem_gib = None
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
        with open("/proc/meminfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("MemTotal:"):
                    mem_gib = round(int(line.split()[1]) / 2**20, 1)
                    break
    except OSError:
        pass
    usable: int | None
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    versions: dict[str, str | None] = {}
    for pkg in ("gaitplan", "cvxpy", "highspy", "clarabel", "numpy", "scipy", "pin"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = None
    return {"platform": platform.platform(), "machine": platform.machine(), "cpu": cpu,
            "cores": os.cpu_count(), "cores_usable": usable, "memory_gib": mem_gib,
            "python": platform.python_version(), "versions": versions, "revision": _revision()}


def _revision() -> str | None:
    """``git describe --always --dirty`` of the source checkout, or None (installed from a wheel)."""
    import subprocess

    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=here, capture_output=True,
                             text=True, timeout=5, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def _loadavg() -> list[float] | None:
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except (OSError, AttributeError):
        return None


def machine_line(m: dict[str, Any]) -> str:
    v = m.get("versions", {})
    rev = f", gaitplan {m['revision']}" if m.get("revision") else ""
    return (f"{m['cpu']}, {m['cores_usable']} of {m['cores']} cores, {m.get('memory_gib')} GiB, "
            f"{m['platform']}, Python {m['python']}, cvxpy {v.get('cvxpy')}, HiGHS (highspy) {v.get('highspy')}, "
            f"Clarabel {v.get('clarabel')}{rev}")


# --------------------------------------------------------------------------- output


def _f(v: Any, digits: int = 2) -> str:
    return f"{v:.{digits}f}" if _finite(v) else "-"


def _time_cell(s: dict[str, float] | None) -> str:
    if not s:
        return "-"
    if s["n"] == 1:
        return _f(s["median"])
    return f"{_f(s['median'])} ({_f(s['min'])}–{_f(s['max'])})"


def _timed_runs(row: dict[str, Any]) -> list[dict[str, Any]]:
    """The runs the row's times summarize (``replan``: the warm ones)."""
    warm = [run for run in row["runs"] if not run.get("cold")]
    return warm or row["runs"]


def _stage_median(row: dict[str, Any], key: str) -> str:
    s = _summary([run["stats"].get(key, math.nan) for run in _timed_runs(row)])
    return _f(s["median"]) if s else "-"


def _verified(row: dict[str, Any]) -> str:
    checked = [bool(r["verified"]) for r in row["runs"] if r.get("verified") is not None]
    if not checked:
        return "-"
    ok = sum(checked)
    return "pass" if ok == len(checked) else ("FAIL" if ok == 0 else f"{ok}/{len(checked)} pass")


def _gap(v: Any) -> str:
    return f"{100 * v:.1f}%" if _finite(v) else "-"


def format_report(report: dict[str, Any]) -> str:
    """The report as Markdown: machine, one table per suite, the stage profile, the targets."""
    cfg = report["config"]
    limit = cfg.get("time_limit_s")
    if limit is None:
        from .problem import Options

        limit_txt = f"{Options().time_limit_s:g} s (default)"
    else:
        limit_txt = f"{limit:g} s"
    lines = [f"gaitplan bench, {report['date']}" + (f": `{report['command']}`" if report.get("command") else ""),
             "",
             f"machine: {machine_line(report['machine'])}; load average at start "
             f"{report['machine'].get('loadavg_start')}",
             f"repeats {cfg['repeats']} (replan: replans after the first, cold plan), warm-up {cfg['warmup']}, "
             f"MILP time limit {limit_txt}; times in s, median (min–max); 'total s' is plan_s "
             "(verification excluded, it runs and is reported in 'verified')", ""]
    head = ["scenario", "robot", "gait", "surfaces", "footsteps", "binaries", "constraints",
            "build s", "MILP s", "conic s", "total s", "status", "MIP gap", "objective", "min margin N", "verified"]
    for suite, data in report["suites"].items():
        rows = data["rows"]
        if not rows:
            continue
        lines.append(f"### {suite}")
        lines.append("")
        cols = list(head)
        if suite == "replan":
            cols[cols.index("total s")] = "replan s"
            cols.insert(cols.index("replan s"), "cold total s")
            cols.insert(cols.index("replan s") + 1, "replan path")
        if any(r["paper_s"] is not None for r in rows):
            cols += ["paper s", "speed-up"]
        if any(r["target_s"] is not None for r in rows):
            cols += ["target s", "met"]
        lines.append("| " + " | ".join(cols) + " |")
        lines.append("|" + "---|" * len(cols))
        for r in rows:
            cells = [r["scenario"], r["robot"], r["gait"], str(r["surfaces"]), str(r["footsteps"] or "-"),
                     str(r["binaries"] if r["binaries"] is not None else "-"),
                     str(r["constraints"] if r["constraints"] is not None else "-"),
                     _time_cell(r["stages"]["build_s"]), _time_cell(r["stages"]["milp_s"]),
                     _time_cell(r["stages"]["conic_s"])]
            if suite == "replan":
                cells.append(_f(r.get("cold_s")))
            cells.append(_time_cell(r["plan_s"]))
            if suite == "replan":
                paths = r.get("replan_paths") or {}
                cells.append(", ".join(f"{k} {v}/{sum(paths.values())}" for k, v in paths.items()) or "-")
            cells += [r["status"], _gap(r["mip_gap"]), _f(r.get("objective"), 2),
                      _f(r["min_margin_n"], 0),
                      _verified(r)]
            if "paper s" in cols:
                x = speedup(r)
                cells += [_f(r["paper_s"]), "-" if x is None else ("no plan" if x == 0 else f"{x:.2f}x")]
            if "target s" in cols:
                met = r["meets_target"]
                target = "-" if r["target_s"] is None else f"≤ {r['target_s']:g}"
                if r.get("worst_target_s") is not None:
                    target += f" median, ≤ {r['worst_target_s']:g} worst"
                cells += [target,
                          "-" if met is None else ("yes" if met else "no")]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    grid = scaling_grid(report)
    if grid:
        lines += [grid, ""]
    all_rows = [r for d in report["suites"].values() for r in d["rows"]]
    if all_rows:
        lines.append("### where the time goes (median s per stage; '-' = not reported by this planner)")
        lines.append("")
        cols = ["suite", "scenario", *[label for _, label in STAGE_KEYS], "other"]
        lines.append("| " + " | ".join(cols) + " |")
        lines.append("|" + "---|" * len(cols))
        for r in all_rows:
            lines.append("| " + " | ".join([r["suite"], r["scenario"], *[_stage_median(r, k) for k, _ in STAGE_KEYS],
                                            _f(_other_s(r))]) + " |")
        lines.append("")
        lines.append("'other' = plan − build − MILP total − conic build − conic total − extract "
                     "(+ the seconds stage 2 ran beside HiGHS's search, counted in both): "
                     "pre-checks, schedules, bookkeeping.")
        lines.append("")
    if report.get("targets"):
        lines.append("### targets (plan time = plan_s, verification excluded)")
        lines.append("")
        lines.append("| target | measured | met |")
        lines.append("|---|---|---|")
        for t in report["targets"]:
            lines.append(f"| {t['target']} | {t['measured']} | {'yes' if t['met'] else 'no'} |")
        lines.append("")
    return "\n".join(lines)


def scaling_grid(report: dict[str, Any]) -> str:
    """The scaling suite as a footsteps × surfaces grid of median plan times ('' without one)."""
    rows = report["suites"].get("scaling", {}).get("rows", [])
    if not rows:
        return ""
    cells = {(r["extra"].get("n_surfaces"), r["footsteps"]): r for r in rows}
    surfaces = sorted({k[0] for k in cells if k[0] is not None})
    footsteps = sorted({k[1] for k in cells if k[1] is not None})
    out = ["plan s by footsteps (rows) and surfaces (columns); '*' = no plan (status in brackets)", "",
           "| footsteps \\ surfaces | " + " | ".join(str(n) for n in surfaces) + " |",
           "|" + "---|" * (len(surfaces) + 1)]
    for nf in footsteps:
        line = [f"{nf} (goal {goal_distance_m(nf):.2f} m)"]
        for ns in surfaces:
            r = cells.get((ns, nf))
            if r is None or not r["plan_s"]:
                line.append("-")
                continue
            t = _f(r["plan_s"]["median"])
            if r["status"] not in FEASIBLE:
                why = r["status"]
                failed = sorted({c for run in r["runs"] for c in run["failed_checks"]})
                if failed:
                    why += ": " + ", ".join(failed)
                t += f"* ({why})"
            line.append(t)
        out.append("| " + " | ".join(line) + " |")
    return "\n".join(out)


def _other_s(row: dict[str, Any]) -> float:
    """Median over runs of the plan time not accounted for by the stage totals."""
    vals = []
    for run in _timed_runs(row):
        s = run["stats"]
        parts = [s.get(k) for k in ("build_s", "milp_s", "conic_build_s", "conic_s", "extract_s")]
        # milp_s is the MILP stage total (compile + start + HiGHS); conic_s the Clarabel stage's
        total = run["plan_s"]
        # stage 2 that ran beside HiGHS's search is in both milp_s and conic_s for that while
        overlap = s.get("conic_beside_milp_s", 0.0) if s.get("conic_beside_milp") == "used" else 0.0
        if _finite(total):
            vals.append(total - sum(float(p) for p in parts if _finite(p)) + (overlap if _finite(overlap) else 0.0))
    return float(statistics.median(vals)) if vals else math.nan


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return _jsonable(obj.item())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, bool | int | str) or obj is None:
        return obj
    return str(obj)


def write_json(report: dict[str, Any], path: str | os.PathLike[str]) -> Path:
    """Write the report (non-finite numbers as null); creates the folder. Returns the path.

    Layout: ``schema``, ``date`` (UTC, ISO 8601), ``command``, ``machine`` (platform, cpu,
    cores, memory, python, package versions, load averages), ``config``, ``suites``
    (``{suite: {rows: [...]}}``; each row has the table's columns, ``plan_s`` and per-stage
    ``stages`` summaries ``{median, min, max, n}``, ``paper_s``, ``target_s``,
    ``meets_target`` and ``runs`` with every run's raw ``stats``), ``targets``, ``elapsed_s``.
    """
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(_jsonable(report), indent=1) + "\n", encoding="utf-8")
    return out
