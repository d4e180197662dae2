"""Long courses: plan window by window along a guide path, stitch one plan.

One MILP over a whole 10 m course is out of reach (its time grows fast with
the footsteps), and a straight-line reference is wrong for a route that bends
around a hole. :func:`planner.solve.plan` therefore hands a course whose
goal is far, or whose straight line crosses a hole (:func:`needs_windows`),
to :func:`plan_long_course`:

1. the root guide (:func:`planner.guide.find_guide`) routes the body from
   start to goal; no guide means ``infeasible`` with the guide's reason (the
   region and the legs that reach no surface there);
2. windows along the guide: each plans from the state where the previous one
   was cut (:class:`planner.state.StartState`: feet, CoM position and velocity,
   orientation, angular momentum) to a sub-goal :data:`WINDOW_AHEAD_M` metres of
   guide further on (the course's goal for the last window), with the guide
   between them as its body reference (stretched to the window's motion) and
   its footsteps' candidate surfaces pruned to those the guide's legs reach
   near that stretch (as SL1M prunes);
3. each window but the last is cut after its first :data:`COMMIT_FOOTSTEPS`
   footsteps, one knot into the next four-leg support phase (every foot
   down; :func:`cut_time`): the rest of the window is the overlap that keeps
   a window from ending in a dead end (it is planned, to rest at its
   sub-goal, but not kept);
4. the kept pieces are stitched into one plan in the plan contract (knot times
   ``k·dt`` from 0, footsteps numbered per leg, a foot standing across a cut
   is one footstep) and the verifier checks the stitched plan as a whole; a
   stitched plan that fails it (at a seam, where the verifier's differences mix
   two windows) is planned once more with :data:`SEAM_RETRY_COMMIT_FOOTSTEPS`
   kept per window, so that the seams fall elsewhere.

``stats.windows`` lists each window's span along the guide (m), footsteps,
seconds and status; ``stats.window_count`` how many were planned;
``stats.attempts`` the stitching attempts (footsteps kept per window, status,
failed checks).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any

import numpy as np

from .body_reference import BlendedReference, BodyReference, reference_from_trajectory
from .errors import GuideInfeasibleError
from .guide import Guide, find_guide
from .plan import FEASIBLE, LEGS, Footstep, Plan, Trajectory
from .problem import Problem
from .state import state_at

LONG_COURSE_M = 2.5  # a goal farther than this from the start is planned window by window, m
MAX_SINGLE_FOOTSTEPS = 64  # ... and so is a plan estimated to need more footsteps than one MILP takes
COMMIT_FOOTSTEPS = 8  # footsteps kept from each window but the last (two per leg in a walk)
SEAM_RETRY_COMMIT_FOOTSTEPS = 12  # ... when the stitched plan failed the verifier: cut elsewhere
WINDOW_AHEAD_M = 1.2  # a window's sub-goal lies this far along the guide from where it starts, m
LAST_WINDOW_M = 1.6  # the window that starts this close to the goal (along the guide) plans to it, m
CANDIDATE_MARGIN_M = 0.4  # surfaces a guide leg reaches within this arc length of a window count, m
MAX_WINDOWS = 60
# the windows' body sway turns smoothly: where two windows join, the verifier's central
# difference of the orientation mixes both, and a rate that reverses within a knot would show
WINDOW_TILT_ACCELERATION_RAD_S2 = 2.0
SHORT_AHEAD_FRACTION = 0.6  # a failed window is tried again with its sub-goal this much nearer


def needs_windows(problem: Problem, estimated_footsteps: int) -> bool:
    """Whether :func:`planner.solve.plan` plans ``problem`` window by window along a guide.

    A course is long when no footstep count is asked, it is planned from rest (not a window
    itself, not a replan) and either the goal is more than :data:`LONG_COURSE_M` away, or more
    than :data:`MAX_SINGLE_FOOTSTEPS` footsteps are estimated, or the straight line to the goal
    crosses more than a body length with no surface under it (a hole to walk around).
    """
    if problem.options.footsteps is not None or problem.start_state is not None or problem.reference is not None:
        return False
    start, goal = np.asarray(problem.start.xy, float), np.asarray(problem.goal.xy, float)
    distance = float(np.linalg.norm(goal - start))
    return (distance > LONG_COURSE_M or estimated_footsteps > MAX_SINGLE_FOOTSTEPS
            or _unsupported_stretch_m(problem, start, goal) > body_length_m(problem.robot))


def body_length_m(robot: Any) -> float:
    """Distance between the front and hind nominal feet, m."""
    feet = np.asarray(robot.nominal_feet_m, float)
    return float(feet[:2, 0].mean() - feet[2:, 0].mean())


def _unsupported_stretch_m(problem: Problem, a: np.ndarray, b: np.ndarray, step_m: float = 0.02) -> float:
    """Longest run of the segment a→b where no surface lies under the CoM or under the feet's tracks, m.

    The tracks are the segment moved sideways by the nominal feet's lateral offsets: stepping
    stones off the centre line support the feet, a hole across the whole stance does not.
    """
    length = float(np.linalg.norm(b - a))
    if length < 1e-9:
        return 0.0
    n = max(2, int(math.ceil(length / step_m)) + 1)
    side = np.array([-(b - a)[1], (b - a)[0]]) / length
    offsets = sorted({0.0, *(round(float(y), 4) for y in np.asarray(problem.robot.nominal_feet_m)[:, 1])})
    run = longest = 0.0
    seg = length / (n - 1)
    for u in np.linspace(0.0, 1.0, n):
        p = (1 - u) * a + u * b
        if all(problem.terrain.height_at(float(x), float(y)) is None for x, y in (p + o * side for o in offsets)):
            run += seg
            longest = max(longest, run)
        else:
            run = 0.0
    return longest


def guide_between(guide: Guide, s0_m: float, s1_m: float) -> Guide:
    """The part of ``guide`` between arc lengths ``s0_m`` and ``s1_m`` (ends interpolated), time from 0."""
    arc = guide.arc_length_m
    s0 = float(np.clip(s0_m, 0.0, arc[-1]))
    s1 = float(np.clip(s1_m, s0, arc[-1]))
    inner = np.flatnonzero((arc > s0 + 1e-9) & (arc < s1 - 1e-9))
    s = np.concatenate([[s0], arc[inner], [s1]])

    def at(v: np.ndarray) -> np.ndarray:
        v = np.asarray(v, float)
        if v.ndim == 1:
            return np.interp(s, arc, v)
        return np.column_stack([np.interp(s, arc, v[:, i]) for i in range(v.shape[1])])

    t = at(guide.time_s)
    near = [int(np.argmin(np.abs(arc - v))) for v in s]
    return replace(guide, time_s=t - t[0], com_m=at(guide.com_m), yaw_rad=at(guide.yaw_rad),
                   pitch_rad=at(guide.pitch_rad), roll_rad=at(guide.roll_rad), length_m=float(s1 - s0),
                   surfaces=tuple(guide.surfaces[i] for i in near), footholds_m=guide.footholds_m[near])


def _nearest_arc(guide: Guide, xy: np.ndarray, at_least_m: float) -> float:
    arc = guide.arc_length_m
    d = np.linalg.norm(guide.com_m[:, :2] - np.asarray(xy, float)[None, :], axis=1)
    ahead = arc >= at_least_m - 1e-9
    i = int(np.argmin(np.where(ahead, d, np.inf)))
    return float(arc[i])


def _pose_at(guide: Guide, s_m: float) -> tuple[float, float, float]:
    arc = guide.arc_length_m
    return (float(np.interp(s_m, arc, guide.com_m[:, 0])), float(np.interp(s_m, arc, guide.com_m[:, 1])),
            float(np.interp(s_m, arc, guide.yaw_rad)))


def _surfaces_near(guide: Guide, s0_m: float, s1_m: float) -> frozenset[str]:
    arc = guide.arc_length_m
    sel = np.flatnonzero((arc >= s0_m - CANDIDATE_MARGIN_M) & (arc <= s1_m + CANDIDATE_MARGIN_M))
    return frozenset(sid for i in sel for leg in range(4) for sid in guide.surfaces[i][leg])


def plan_long_course(problem: Problem, plan_window: Any, t_start: float | None = None) -> Plan:
    """Plan ``problem`` window by window along its guide (see the module docstring).

    ``plan_window(problem) -> Plan`` plans one window (:func:`planner.solve.plan`).
    """

    t0 = time.perf_counter() if t_start is None else t_start
    stats: dict[str, Any] = {"long_course": True}
    tg = time.perf_counter()
    try:
        guide = find_guide(problem.terrain, problem.robot, problem.start, problem.goal)
    except GuideInfeasibleError as exc:
        return _no_plan(problem, f"no guide path from start to goal: {exc.reason}",
                        {**stats, "guide_s": time.perf_counter() - tg}, t0)
    stats["guide_s"] = time.perf_counter() - tg
    stats["guide_length_m"] = float(guide.length_m)
    attempts = []
    result = None
    for commit in (COMMIT_FOOTSTEPS, SEAM_RETRY_COMMIT_FOOTSTEPS):
        result = _plan_windows(problem, plan_window, guide, commit, dict(stats), t0)
        failed = [c.name for c in result.verification.failed()] if result.verification else []
        attempts.append({"commit_footsteps": commit, "status": result.status, "failed_checks": failed})
        # a stitched plan that fails the verifier (a seam between two windows) is planned again
        # with the windows cut elsewhere; a window without any plan is not (the same window fails)
        if result.status in FEASIBLE or result.trajectory is None:
            break
    assert result is not None
    return replace(result, stats={**result.stats, "attempts": attempts, "total_s": time.perf_counter() - t0})


def _plan_windows(problem: Problem, plan_window: Any, guide: Guide, commit: int, stats: dict[str, Any],
                  t0: float) -> Plan:
    """The windows of :func:`plan_long_course`, each keeping ``commit`` footsteps, stitched and verified."""
    from .verify import verify

    total = float(guide.arc_length_m[-1])
    pieces: list[tuple[Plan, float]] = []  # (window plan, kept until this time s; inf: all)
    windows: list[dict[str, Any]] = []
    def window_problem(state: Any, s_from: float, ahead_m: float, how: str = "") -> tuple[Problem, float, bool]:
        last = total - s_from <= max(LAST_WINDOW_M, ahead_m)
        s_to = total if last else s_from + ahead_m
        goal = (problem.goal.xy[0], problem.goal.xy[1], problem.goal.yaw) if last else _pose_at(guide, s_to)
        reference: Any = guide_between(guide, s_from, s_to)
        if how == "straight reference":  # the reference a plan from the state to the sub-goal makes itself
            reference = None
        elif state is not None:  # keep the body's heading rate at the cut: the previous window's, then the guide's
            reference = BlendedReference(head=_rest_of(pieces[-1][0], pieces[-1][1]), tail=reference,
                                         blend_s=_slot_s(problem))
        window = replace(problem, goal=type(problem.goal)(xy=(goal[0], goal[1]), yaw=goal[2]),
                         start_state=state, start_seam=state is not None, reference=reference,
                         surface_ids=_surfaces_near(guide, s_from, s_to),
                         options=replace(problem.options, footsteps=None, verify=True,
                                         tilt_acceleration_rad_s2=WINDOW_TILT_ACCELERATION_RAD_S2))
        if state is not None:
            window = replace(window, start=type(problem.start)(xy=(state.com_m[0], state.com_m[1]),
                                                               yaw=state.yaw_rad))
        return window, s_to, last

    state = None
    s_cur = 0.0
    for i in range(MAX_WINDOWS):
        if state is not None:
            s_cur = _nearest_arc(guide, np.asarray(state.com_m[:2]), s_cur)
        # a window without a plan is tried again with a nearer sub-goal, then from an earlier
        # cut of the window before it (the overlap it planned is the way back out of a dead end)
        tries = [("", WINDOW_AHEAD_M), ("straight reference", WINDOW_AHEAD_M),
                 ("nearer sub-goal", SHORT_AHEAD_FRACTION * WINDOW_AHEAD_M)]
        if pieces and math.isfinite(pieces[-1][1]):
            tries += [("earlier cut", WINDOW_AHEAD_M), ("straight reference", WINDOW_AHEAD_M)]
        wp = None
        for how, ahead in tries:
            if how == "earlier cut":
                prev, _ = pieces[-1]
                state, cut = state_at(prev, cut_time(prev, commit // 2))
                pieces[-1] = (prev, cut)
                windows[-1]["kept_s"] = cut
                s_cur = _nearest_arc(guide, np.asarray(state.com_m[:2]), max(0.0, s_cur - WINDOW_AHEAD_M))
            window, s_goal, last = window_problem(state, s_cur, ahead, how)
            tw = time.perf_counter()
            wp = plan_window(window)
            windows.append({"window": i, "from_m": round(s_cur, 3), "to_m": round(s_goal, 3), "status": wp.status,
                            "footsteps": int(wp.stats.get("footsteps", 0)), "seconds": time.perf_counter() - tw,
                            **({"retry": how} if how else {})})
            if wp.status in FEASIBLE or wp.stats.get("total_time_limit_reached"):
                break  # (no retry after the plan's total time limit)
        assert wp is not None
        if wp.status not in FEASIBLE:
            stats.update(windows=windows, window_count=len(windows))
            where = _pose_at(guide, s_cur)
            out_of_time = bool(wp.stats.get("total_time_limit_reached"))
            if out_of_time:
                stats["total_time_limit_reached"] = True
            return _no_plan(problem, f"window {i + 1} (guide {s_cur:.2f}–{s_goal:.2f} m of {total:.2f} m, from "
                            f"({where[0]:.2f}, {where[1]:.2f})) has no plan: {wp.message}", stats, t0,
                            status="timeout" if out_of_time else "infeasible")
        if last:
            pieces.append((wp, math.inf))
            break
        state, cut = state_at(wp, cut_time(wp, commit))
        pieces.append((wp, cut))
        windows[-1]["kept_s"] = cut
    else:
        stats.update(windows=windows, window_count=len(windows))
        return _no_plan(problem, f"the course needs more than {MAX_WINDOWS} windows", stats, t0)
    stitched = stitch(problem, pieces)
    stats.update(windows=windows, window_count=len(windows),
                 footsteps=sum(1 for s in stitched.footsteps if s.touchdown > 1e-9),
                 plan_s=time.perf_counter() - t0)
    tv = time.perf_counter()
    report = verify(stitched, problem.terrain, problem.robot)
    stats["verify_s"] = time.perf_counter() - tv
    stats["total_s"] = time.perf_counter() - t0
    stitched = replace(stitched, stats={**stitched.stats, **stats})
    if not report.passed:
        bad = ", ".join(c.name for c in report.failed())
        return stitched.with_verification(report, status="infeasible",
                                          message=f"the stitched plan failed verification ({bad}): not executable")
    return stitched.with_verification(report)


def cut_time(plan: Plan, commit: int) -> float:
    """Where a window plan is cut after its first ``commit`` footsteps, s.

    The knot after the ``commit``-th touch-down, when every foot is still down there: inside the
    four-leg support phase, not on its first knot. The touch-down knot is a slot boundary, where
    the body's yaw (linear between boundaries) may change its rate from one knot to the next; a
    state cut there carries an angular momentum that matches the average of the two rates, which
    no plan starting from it can match on both sides, so the stitched plan's central difference
    at the seam would not match it either (the ``body_rotation`` check). One knot in, the rate
    is the same on both sides. The touch-down itself when the support phase has a single knot;
    the plan's end when it has no more than ``commit`` footsteps (a short window, kept whole).
    """
    tr = plan.trajectory
    if tr is None:
        return 0.0
    t = np.asarray(tr.time, float)
    landings = sorted(st.touchdown for st in plan.footsteps if st.touchdown > 1e-9)
    if len(landings) <= commit:
        return float(t[-1])
    k = int(np.argmin(np.abs(t - landings[commit - 1])))
    if k + 1 < len(t) - 1 and all(bool(np.asarray(tr.contact[leg])[k + 1]) for leg in LEGS):
        return float(t[k + 1])
    return float(t[k])


def _rest_of(plan: Plan, cut_s: float) -> BodyReference:
    """The orientation of ``plan`` from ``cut_s`` on, as a reference with time from 0."""
    tr = plan.trajectory
    assert tr is not None
    k = int(np.argmin(np.abs(np.asarray(tr.time) - cut_s)))
    rpy = tr.orientation_rpy()[k:]
    return reference_from_trajectory(np.asarray(tr.time)[k:] - float(tr.time[k]), np.asarray(tr.com)[k:],
                                     rpy[:, 2], rpy[:, 1], rpy[:, 0])


def _slot_s(problem: Problem) -> float:
    """One gait slot (support phase and swing) of the plan, s."""
    from .solve import _durations

    swing_s, shift_s, _ = _durations(problem)
    return float(swing_s + shift_s)


def _no_plan(problem: Problem, message: str, stats: dict[str, Any], t0: float, status: str = "infeasible") -> Plan:
    return Plan(status=status, message=message, robot_name=problem.robot.name,
                robot_mass_kg=float(problem.robot.mass_kg), payload_kg=float(problem.options.payload_kg),
                gait=problem.gait, terrain=problem.terrain.name, dt=problem.options.dt, footsteps=(),
                trajectory=None, stats={**stats, "total_s": time.perf_counter() - t0},
                start=problem.start_record(), goal={"xy": list(problem.goal.xy), "yaw": problem.goal.yaw})


def stitch(problem: Problem, pieces: list[tuple[Plan, float]]) -> Plan:
    """One plan from window plans, each kept until its cut time (the last one whole).

    Each window starts at the state of the previous window at its cut, so the knot at a cut is
    the next window's knot 0 and appears once; times are offset to a common clock.
    """
    arrays: dict[str, list[np.ndarray]] = {}
    feet: dict[str, list[np.ndarray]] = {leg: [] for leg in LEGS}
    contact: dict[str, list[np.ndarray]] = {leg: [] for leg in LEGS}
    forces: dict[str, list[np.ndarray]] = {leg: [] for leg in LEGS}
    steps: dict[str, list[Footstep]] = {leg: [] for leg in LEGS}
    offset = 0.0
    dt = problem.options.dt
    patterns = []
    for n, (wp, cut) in enumerate(pieces):
        tr = wp.trajectory
        assert tr is not None
        t = np.asarray(tr.time, float)
        keep = t < cut - 1e-9 if math.isfinite(cut) else np.ones(len(t), dtype=bool)
        rpy = tr.orientation_rpy()
        cols = {"com": tr.com, "com_velocity": tr.com_velocity, "com_acceleration": tr.com_acceleration,
                "yaw": rpy[:, 2], "roll": rpy[:, 0], "pitch": rpy[:, 1],
                "base_position": tr.base_position if tr.base_position is not None else tr.com,
                "angular_momentum": tr.angular_momentum, "angular_momentum_rate": tr.angular_momentum_rate,
                "margin": tr.margin}
        if tr.reference_rpy is not None:
            cols["reference_rpy"] = tr.reference_rpy
        for key, v in cols.items():
            arrays.setdefault(key, []).append(np.asarray(v)[keep])
        for leg in LEGS:
            feet[leg].append(np.asarray(tr.feet[leg])[keep])
            contact[leg].append(np.asarray(tr.contact[leg])[keep])
            forces[leg].append(np.asarray(tr.forces[leg])[keep])
            for s in wp.footsteps_of(leg):
                if s.touchdown >= cut - 1e-9:
                    continue  # planned after the cut: the next window plans it again
                lift = None if s.liftoff is None else s.liftoff + offset
                if lift is not None and s.liftoff is not None and s.liftoff >= cut - 1e-9:
                    lift = None  # standing at the cut: the next window's own footstep says when it lifts
                mine = steps[leg]
                if (n > 0 and s.touchdown <= 1e-9 and mine and mine[-1].liftoff is None
                        and np.allclose(mine[-1].position, s.position, atol=1e-6)):
                    mine[-1] = replace(mine[-1], liftoff=lift)  # standing across the cut: one footstep
                    continue
                mine.append(Footstep(leg=leg, index=len(mine), position=s.position, yaw=s.yaw, surface=s.surface,
                                     touchdown=s.touchdown + offset, liftoff=lift))
        if wp.gait_pattern:
            patterns.append(wp.gait_pattern)
        offset += float(t[keep][-1]) + dt if math.isfinite(cut) else 0.0
    k = sum(len(a) for a in arrays["com"])
    time_s = np.round(np.arange(k) * dt, 9)
    traj = Trajectory(
        time=time_s, com=np.vstack(arrays["com"]), com_velocity=np.vstack(arrays["com_velocity"]),
        com_acceleration=np.vstack(arrays["com_acceleration"]), yaw=np.concatenate(arrays["yaw"]),
        roll=np.concatenate(arrays["roll"]), pitch=np.concatenate(arrays["pitch"]),
        base_position=np.vstack(arrays["base_position"]),
        angular_momentum=np.vstack(arrays["angular_momentum"]),
        angular_momentum_rate=np.vstack(arrays["angular_momentum_rate"]),
        feet={leg: np.vstack(feet[leg]) for leg in LEGS}, contact={leg: np.concatenate(contact[leg]) for leg in LEGS},
        forces={leg: np.vstack(forces[leg]) for leg in LEGS}, margin=np.concatenate(arrays["margin"]),
        reference_rpy=(np.vstack(arrays["reference_rpy"]) if len(arrays.get("reference_rpy", [])) == len(pieces)
                       else None))
    all_steps = tuple(s for leg in LEGS for s in steps[leg])
    return Plan(status="feasible", message="", robot_name=problem.robot.name,
                robot_mass_kg=float(problem.robot.mass_kg), payload_kg=float(problem.options.payload_kg),
                gait=problem.gait, terrain=problem.terrain.name, dt=dt, footsteps=all_steps, trajectory=traj,
                stats={}, gait_pattern=" | ".join(patterns), start=problem.start_record(),
                goal={"xy": list(problem.goal.xy), "yaw": problem.goal.yaw})
