"""The planner: ``plan(problem) -> Plan``, a short pipeline over the stages.

1. Pre-checks (:mod:`planner.diagnose`): unreachable goals and gaps come back
   ``infeasible`` with a reason in milliseconds.
2. Stage 1 (:mod:`planner.stages.milp`), HiGHS MILP on a coarse grid
   (``milp_swing_knots`` knots per swing): gait matrix (free gait), surface
   assignment and yaw segments are chosen with linear dynamics, the inscribed
   friction pyramid and L1 costs.
3. Stage 2 (:mod:`planner.stages.conic`), Clarabel on the fine grid (``dt``):
   every integer fixed, exact friction cones, quadratic costs, and the bilinear
   angular dynamics by sequential linearization until the exact residual is
   below tolerance.
4. The plan is extracted (:mod:`planner.stages.extract`: swing arcs between
   footholds) and, unless disabled, checked by the independent verifier, with
   a torque repair (:mod:`planner.stages.torque_repair`). A plan that fails a
   hard check is never returned as optimal or feasible.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any, NamedTuple

import numpy as np

from . import deadline, diagnose
from .body_reference import total_turn_rad
from .model.assemble import build_model, count, polytope_step_m, reach_estimates, setup
from .model.context import Fixed, ModelContext
from .model.gait import build_schedule, default_durations, make_timing, slot_count
from .plan import FEASIBLE, LEGS, Plan
from .problem import Problem
from .stages import conic
from .stages.extract import extract_plan, stage1_motion_plan
from .stages.milp import BesideStart, solve_milp_stage
from .stages.torque_repair import exact_torques, verify_with_repair

FOOTSTEP_RETRIES = 2  # estimated footstep counts tried after the first when the MILP has no plan
FOOTSTEP_RETRY_FACTOR = 1.35  # each retry plans this many times more footsteps (rounded up)
PLAN_CHOICE_TOL = 1e-6  # the start's stage-2 plan replaces HiGHS's only when better by more than this (relative)


def _durations(problem: Problem) -> tuple[float, float, float]:
    o = problem.options
    sw, sh = default_durations(problem.robot.com_height_m, problem.gait)
    swing_s = o.swing_duration_s or sw
    shift_s = o.shift_duration_s or sh
    final_s = o.final_duration_s or max(shift_s, 2 * o.dt)
    dt = o.dt

    def snap(t: float) -> float:
        return max(dt, round(t / dt) * dt)

    return snap(swing_s), snap(shift_s), snap(final_s)


def first_slot(problem: Problem, swing_s: float, shift_s: float) -> tuple[tuple[float, float] | None, int]:
    """((support s, swing s) left of the first slot or None for a full one, gait phase) of a plan.

    From a state with a foot in swing the plan starts in that slot's swing; from a standing
    state, with what is left of its support phase (at least one knot).
    """
    state = problem.start_state
    if state is None:
        return None, 0
    dt = problem.options.dt

    def snap(t: float) -> float:
        return max(dt, round(t / dt) * dt)

    if state.swinging:
        return (0.0, snap(state.swing_remaining_s)), state.gait_phase
    left = shift_s if state.shift_remaining_s is None else state.shift_remaining_s
    return (snap(left), swing_s), state.gait_phase


def choose_footsteps(problem: Problem) -> int:
    """Footsteps N_f: the option, the task, or an estimate from distance and reach."""
    if problem.options.footsteps:
        return int(problem.options.footsteps)
    rob = problem.robot
    ext = float(np.min(np.asarray(rob.reach_upper_m)[:, 0] - np.asarray(rob.reach_lower_m)[:, 0]))
    dist = float(np.linalg.norm(np.asarray(problem.goal.xy) - np.asarray(problem.start.xy)))
    turn = total_turn_rad(rob, np.asarray(problem.start.xy), problem.start.yaw, np.asarray(problem.goal.xy),
                          problem.goal.yaw)
    per_leg = max(1, math.ceil(dist / (0.8 * ext) + turn / (math.pi / 8)))
    multiple = 2 if problem.gait == "trot" else 4
    n = 4 * per_leg
    return int(math.ceil(n / multiple) * multiple)


def _empty_plan(problem: Problem, status: str, message: str, footsteps: int,
                stats: dict[str, Any], t_start: float | None = None) -> Plan:
    """A plan without motion (no plan found); ``t_start`` (perf_counter s) sets ``stats.total_s``."""
    if t_start is not None:
        stats = {**stats, "total_s": time.perf_counter() - t_start}
    return Plan(status=status, message=message, robot_name=problem.robot.name,
                robot_mass_kg=float(problem.robot.mass_kg), payload_kg=float(problem.options.payload_kg),
                gait=problem.gait,
                terrain=problem.terrain.name, dt=problem.options.dt, footsteps=(), trajectory=None,
                stats={**stats, "footsteps": footsteps},
                start=problem.start_record(),
                goal={"xy": list(problem.goal.xy), "yaw": problem.goal.yaw})


def plan(problem: Problem) -> Plan:
    """Plan contacts, gait and motion for ``problem``; the result carries its verification.

    When the footstep count is estimated (``Options.footsteps`` None and no count in the
    terrain's task) and the MILP proves that no plan has that many footsteps, or stage 2 finds
    no motion for the MILP's contacts, the plan is tried again with more (shorter steps: a
    staircase or a gap needs more than its distance says), up to :data:`FOOTSTEP_RETRIES`
    times; ``stats.footstep_counts_tried`` lists the counts.

    With ``Options.total_time_limit_s`` the whole call is limited to that many seconds
    (:mod:`planner.deadline`); a plan not found by then is ``timeout``.
    """
    t_start = time.perf_counter()
    with deadline.within(problem.options.total_time_limit_s, t_start):
        return _plan(problem, t_start)


def _plan(problem: Problem, t_start: float) -> Plan:
    footsteps = choose_footsteps(problem)
    from .long_course import needs_windows, plan_long_course

    if needs_windows(problem, footsteps):
        return plan_long_course(problem, plan, t_start)
    wide = _room_for_wide_steps(problem, footsteps)
    if wide is not None and wide.mode == "route":
        problem = wide.problem
    result = _with_deviation_note(_plan_counts(problem, footsteps, t_start), problem, wide, footsteps)
    if (wide is not None and wide.mode == "fallback" and result.status == "infeasible"
            and result.stats.get("milp_status") == "infeasible"):
        # the default deviation bounds took the reach a step needs: once more with the small ones
        retry = _with_deviation_note(_plan_counts(wide.problem, footsteps, t_start), wide.problem, wide, footsteps)
        if retry.status != "infeasible" or retry.stats.get("milp_status") != "infeasible":
            return retry
        result = replace(result, message=retry.message,
                         stats=_timed({**result.stats, "deviation_retry": retry.stats.get("footstep_counts_tried",
                                                                                          [footsteps])}, t_start))
    return result


def _plan_counts(problem: Problem, footsteps: int, t_start: float) -> Plan:
    """:func:`_plan_with` at ``footsteps``, then at more footsteps while the MILP proves there is no plan."""
    def more_after(tried: list[int]) -> bool:  # does the loop below try another count after this one?
        return problem.options.footsteps is None and len(tried) <= FOOTSTEP_RETRIES and tried[-1] < 64

    result = _plan_with(problem, footsteps, t_start, more_counts=more_after([footsteps]))
    if problem.options.footsteps is not None:
        if result.status == "infeasible" and result.stats.get("milp_status") == "infeasible":
            result = replace(result, message=_infeasible_reason(problem, footsteps))
        return result
    tried = [footsteps]
    multiple = 4 if problem.gait in ("walk", "free") else 2
    # more footsteps (shorter steps) when the MILP proves the count infeasible, or when stage 2
    # finds no motion for its contacts (a stage-1 plan for inspection: ``stats.stage`` "milp")
    while ((result.stats.get("milp_status") == "infeasible" or result.stats.get("stage") == "milp")
           and more_after(tried)):
        n = _more_footsteps(tried[-1], multiple)
        tried.append(n)
        result = _plan_with(problem, n, t_start, more_counts=more_after(tried))
    if len(tried) > 1:
        result = replace(result, stats=_timed({**result.stats, "footstep_counts_tried": tried}, t_start))
    if result.status == "infeasible" and result.stats.get("milp_status") == "infeasible":
        result = replace(result, message=_infeasible_reason(problem, tried[-1], tried))
    return result


def _more_footsteps(n: int, multiple: int) -> int:
    """The footstep count tried after ``n``: :data:`FOOTSTEP_RETRY_FACTOR` × more, rounded up to
    the gait's ``multiple``, at most 64."""
    return min(64, int(math.ceil(n * FOOTSTEP_RETRY_FACTOR / multiple) * multiple))


# Deviation bounds for terrain whose steps need the whole reach (a wide gap): the yaw and tilt
# deviations from the reference each shrink the reach polytopes (kinematics.deviation_shrink_m),
# by about 7 cm a face for HyQ at the defaults, 2 cm at these
WIDE_STEP_YAW_DEVIATION_RAD = 0.02
WIDE_STEP_TILT_DEVIATION_RAD = 0.02


class WideSteps(NamedTuple):
    """The problem for a route with wide steps (:func:`_room_for_wide_steps`)."""

    problem: Problem  # with the small deviation bounds and the long-stride polytopes
    mode: str  # "route": plan it at once; "fallback": only if the MILP proves the defaults infeasible
    why: dict[str, Any]  # stats.deviation_bounds


def _room_for_wide_steps(problem: Problem, footsteps: int) -> WideSteps | None:
    """The problem with the small deviation bounds and the long-stride polytopes, and when to use it.

    "route": the widest gap the route must cross (:func:`planner.diagnose.widest_step_m`) is
    wider than a foot's stride relative to the body at the default bounds
    (:func:`planner.diagnose.stride_m`): plan with the small bounds at once. "fallback": no such
    gap, but should the MILP prove there is no plan, try the small bounds once more. None when
    the problem sets its own deviation bounds or the long stride (they are kept; a replan passes
    the bounds of the plan it continues). A plan from a measured state gets the same choice: its
    reference starts at the state's orientation, so the small bounds hold at its first knot.
    """
    from .problem import Options

    o, d = problem.options, Options()
    if (o.max_yaw_deviation_rad, o.max_tilt_deviation_rad) != (d.max_yaw_deviation_rad, d.max_tilt_deviation_rad):
        return None
    if diagnose.start_stance(problem):  # (the plan says why at once)
        return None
    if o.long_stride:
        return None
    tight = replace(problem, options=replace(o, max_yaw_deviation_rad=WIDE_STEP_YAW_DEVIATION_RAD,
                                             max_tilt_deviation_rad=WIDE_STEP_TILT_DEVIATION_RAD, long_stride=True))
    probe = _probe(problem, footsteps)
    widest = diagnose.widest_step_m(probe)
    stride = diagnose.stride_m(probe)
    why: dict[str, Any] = {"yaw_rad": WIDE_STEP_YAW_DEVIATION_RAD, "tilt_rad": WIDE_STEP_TILT_DEVIATION_RAD,
                           "long_stride": True,
                           "stride_default_m": round(stride, 4)}  # "stride_m": route, or once the fallback runs
    if widest is not None and widest[0] > stride:
        why.update(widest_step_m=round(widest[0], 4), between=[widest[1], widest[2]],
                   reason=f"the route crosses a {widest[0]:.2f} m gap between {widest[1]!r} and {widest[2]!r}, "
                          f"more than the {stride:.2f} m a foot moves relative to the body at the default "
                          "deviation bounds")
        why["stride_m"] = round(diagnose.stride_m(_probe(tight, footsteps)), 4)
        return WideSteps(tight, "route", why)
    why["reason"] = "no plan with the default deviation bounds"
    return WideSteps(tight, "fallback", why)


def _with_deviation_note(result: Plan, problem: Problem, wide: WideSteps | None, footsteps: int) -> Plan:
    """``result`` with ``stats.deviation_bounds`` when it was planned with the small deviation bounds
    (and in it the stride they allow, ``stride_m``, worked out only then)."""
    if wide is None or problem is not wide.problem:
        return result
    if "stride_m" not in wide.why:
        wide.why["stride_m"] = round(diagnose.stride_m(_probe(wide.problem, footsteps)), 4)
    return replace(result, stats={**result.stats, "deviation_bounds": wide.why})


def _probe(problem: Problem, footsteps: int) -> ModelContext:
    """A stage-1 model context with its setup (surfaces, stances, reference), no model built."""
    o = problem.options
    swing_s, shift_s, final_s = _durations(problem)
    first, phase = first_slot(problem, swing_s, shift_s)
    sched1 = build_schedule(problem.gait, footsteps,
                            make_timing(swing_s, shift_s, final_s, o.dt, o.milp_swing_knots, first), phase=phase)
    probe = ModelContext(problem=problem, schedule=sched1, stage="milp")
    setup(probe)
    return probe


def _plan_with(problem: Problem, footsteps: int, t_start: float,
               seed_surfaces: dict[int, list[str]] | None = None, more_counts: bool = False,
               rounds: range | None = None) -> Plan:
    """:func:`plan` with a given number of footsteps (``t_start``: perf_counter of the call).

    ``seed_surfaces``: leg -> surface ids of its coming footsteps, the MILP's MIP start (a replan).
    ``more_counts``: the caller tries more footsteps if this count gives no plan; a stage-2 retry
    whose MILP has no MIP start then ends here instead of searching (HiGHS seldom finds a first
    plan of those larger models in its time limit: HyQ's 20 cm stairs down answered ``timeout``
    so at 28 footsteps, where 40 plan).
    ``rounds``: which of the stage-1 rounds below to run (default all; a replan with two
    references runs the first round about each before the retries).
    """
    o = problem.options
    stats: dict[str, Any] = {"footsteps": footsteps}
    msg = diagnose.start_stance(problem) or diagnose.torque_capacity(problem)
    if msg:
        return _empty_plan(problem, "infeasible", msg, footsteps, stats, t_start)
    swing_s, shift_s, final_s = _durations(problem)
    first, phase = first_slot(problem, swing_s, shift_s)
    fine = make_timing(swing_s, shift_s, final_s, o.dt, None, first)
    # pre-checks on a context without building the model
    probe = _probe(problem, footsteps)
    sched1 = probe.schedule
    step, radius = reach_estimates(probe)
    msg = diagnose.reach_checks(probe, footsteps, max(step, polytope_step_m(probe)), radius)
    if msg:
        return _empty_plan(problem, "infeasible", msg, footsteps, stats, t_start)

    # stage 1 on the coarse grid, then stage 2 on the fine grid; when the fine grid cannot follow
    # the coarse plan, stage 1 runs again with one more knot per swing phase, then (on terrain with
    # risers) also with the swing's lift-off and touch-down points
    attempts = [(o.milp_swing_knots, False), (o.milp_swing_knots + 1, False)]
    if _has_risers(probe):
        attempts.append((o.milp_swing_knots + 1, True))
    failed: tuple[Any, ...] | None = None  # (MILP model, stage 2, integers) of the last stage-2 failure
    selected = [i for i in range(len(attempts)) if rounds is None or i in rounds]
    if not selected:
        raise ValueError(f"rounds {rounds} select none of the {len(attempts)} stage-1 rounds")
    for attempt, (knots, lift_points) in enumerate(attempts):
        if attempt not in selected:
            continue
        if deadline.reached():
            where = (f"before the MILP with {footsteps} footsteps" if failed is None else
                     f"before stage 1 with {knots} MILP knot(s) per swing ({footsteps} footsteps)")
            return _empty_plan(problem, "timeout", deadline.message(where) + ": no plan", footsteps,
                               {**stats, "total_time_limit_reached": True}, t_start)
        last_round = attempt == selected[-1]
        if attempt:
            sched1 = build_schedule(problem.gait, footsteps,
                                    make_timing(swing_s, shift_s, final_s, o.dt, knots, first), phase=phase)
        m1 = build_model(problem, "milp", sched1, milp_lift_points=lift_points)
        if lift_points:
            stats["milp_lift_points"] = True
        if "no_candidate" in m1.ctx.extra:
            return _empty_plan(problem, "infeasible", "some footstep has no surface within reach: the terrain "
                               "has a gap or height change the robot cannot step across", footsteps, stats, t_start)
        nb, nc, ncons = count(m1.problem)

        def stage2_for(fixed: Fixed) -> tuple[Any, conic.ConicStage]:
            sched2 = build_schedule(problem.gait, footsteps, fine, swing_matrix=fixed.swing, phase=phase)
            return sched2, conic.solve_conic_stage(problem, sched2, fixed)

        milp = solve_milp_stage(m1, problem, seed_surfaces, search_without_start=not (attempt and more_counts),
                                conic_beside=stage2_for)
        stats["build_s"] = stats.get("build_s", 0.0) + m1.build_s  # summed over the attempts
        stats["milp_s"] = stats.get("milp_s", 0.0) + milp.seconds
        stats.update(milp.profile)
        stats.update(mip_gap=milp.mip_gap, binaries=nb, continuous=nc, constraints=ncons,
                     objective_milp=milp.objective, slots=slot_count(problem.gait, footsteps),
                     milp_swing_knots=knots, milp_status=milp.status)
        if failed is not None and milp.fixed is None and (lift_points or milp.status == "no_start"):
            # a retry found no contacts (the last one, or one without a start while more footstep
            # counts follow): report the stage-2 failure before it
            if milp.status == "no_start":
                stats["stage2_retry_no_start"] = (f"{knots} MILP knot(s) per swing"
                                                  + (" with the lift-off points" if lift_points else "")
                                                  + ": no MIP start; more footsteps next")
            else:
                stats["stage2_retry_lift_points"] = f"MILP {milp.status}"
            return _stage2_failure(problem, failed, [attempts[i] for i in selected if i < attempt], stats, t_start)
        if milp.status == "infeasible":
            return _empty_plan(problem, "infeasible", _infeasible_reason(problem, footsteps), footsteps, stats, t_start)
        if milp.status == "timeout":
            if deadline.reached():
                stats["total_time_limit_reached"] = True
                return _empty_plan(problem, "timeout", deadline.message(f"in the MILP with {footsteps} footsteps")
                                   + ": HiGHS had found no plan", footsteps, stats, t_start)
            return _empty_plan(problem, "timeout", f"HiGHS found no plan within the {o.time_limit_s:g} s time "
                               "limit; raise time_limit_s or plan fewer footsteps", footsteps, stats, t_start)
        if milp.fixed is None:
            return _empty_plan(problem, "infeasible", f"MILP stage failed: {milp.status}", footsteps, stats, t_start)
        fixed = milp.fixed
        # stage 2 for the MIP start ran while HiGHS searched; HiGHS ended on that start
        sched2, stage2 = milp.beside if milp.beside is not None else stage2_for(fixed)
        conic.add_stats(stats, stage2)
        if milp.beside_start is not None:
            # HiGHS bettered its start: the plan is the better of the two stage-2 plans
            fixed, sched2, stage2 = _better_stage2(stats, (fixed, sched2, stage2), milp.beside_start)
        if stage2.ok:
            break
        if stage2.scp.status == "timeout":
            stats["total_time_limit_reached"] = True
            return _empty_plan(problem, "timeout", f"{stage2.scp.message} with {footsteps} footsteps: no plan",
                               footsteps, stats, t_start)
        failed = (m1, stage2, fixed)
        if not last_round:
            stats["stage2_retry"] = f"with {knots} MILP knot(s) per swing: {stage2.scp.message}"
            continue
        return _stage2_failure(problem, failed, [attempts[i] for i in selected], stats, t_start)
    status = "optimal" if milp.status == "optimal" else "feasible"
    message = _milp_message(problem, milp.status, milp.mip_gap)
    if stats.get("milp_plan_from") == "start":
        status = "feasible"
        search = stats["objective_conic_search"]
        message = (f"the MIP start's stage-2 plan (conic objective {stats['objective_conic_start']:.6g}) is better "
                   "than that of the MILP's best plan ("
                   + (f"{search:.6g}" if search is not None else "no stage-2 plan") + "); the plan is the start's"
                   + (f" ({message})" if message else ""))
    t_extract = time.perf_counter()
    result = extract_plan(problem, stage2.model.ctx, status, message, stats, stage2.scp.polished)
    stats["extract_s"] = time.perf_counter() - t_extract
    stats["plan_s"] = time.perf_counter() - t_start
    if o.verify:
        result = _verified(problem, result, stage2, sched2, fixed, stats)
    return replace(result, stats=_timed(stats, t_start))


def _better_stage2(stats: dict[str, Any], searched: tuple[Fixed, Any, conic.ConicStage],
                   beside_start: BesideStart) -> tuple[Fixed, Any, conic.ConicStage]:
    """The better of two stage-2 plans: ``searched`` for HiGHS's incumbent (decisions, fine
    schedule, stage 2) and ``beside_start``'s for the MIP start it bettered (its answer is the
    (schedule, stage 2) that ran beside the search). Lower conic objective wins; a failed stage 2
    loses; within :data:`PLAN_CHOICE_TOL` (relative) of each other, HiGHS's plan is kept (the
    same plan by other integers, as in Go1's 6 cm stairs trot). ``stats.milp_plan_from`` says
    which ("search" or "start"), with both objectives."""
    start_sched, start_stage = beside_start.answer
    stats["objective_conic_search"] = searched[2].objective if searched[2].ok else None
    stats["objective_conic_start"] = start_stage.objective if start_stage.ok else None
    if start_stage.ok and (not searched[2].ok or start_stage.objective < searched[2].objective
                           - PLAN_CHOICE_TOL * max(1.0, abs(searched[2].objective))):
        stats["milp_plan_from"] = "start"
        conic.add_stats(stats, start_stage)  # its seconds too: they ran beside HiGHS, milp_s has them
        stats.pop("conic_beside_discarded_s", None)
        stats.update(conic_beside_milp="used", conic_beside_milp_s=beside_start.overlap_s)
        return beside_start.fixed, start_sched, start_stage
    stats["milp_plan_from"] = "search"
    return searched


def _timed(stats: dict[str, Any], t_start: float) -> dict[str, Any]:
    """``stats`` with ``total_s`` up to now (``t_start``: perf_counter s) and ``plan_s`` to match.

    ``plan_s`` is everything but verification, ``total_s − verify_s``: the stage-2 re-solves of
    torque repairs, which run inside the verification step, count in it.
    """
    stats["total_s"] = time.perf_counter() - t_start
    if "verify_s" in stats:
        stats["plan_s"] = stats["total_s"] - stats["verify_s"]
    return stats


def _stage2_failure(problem: Problem, failed: tuple[Any, ...], attempts: list[tuple[int, bool]],
                    stats: dict[str, Any], t_start: float) -> Plan:
    """``infeasible`` with the stage-1 motion for inspection, after stage 2 found no motion."""
    m1, stage2, fixed = failed
    tried = ", ".join(f"{k} MILP knot(s) per swing" + (" with the lift-off points" if lift else "")
                      for k, lift in attempts)
    why = (f"stage 2 failed after the MILP found contacts: {stage2.scp.message} (tried {tried}); the "
           "trajectory is the stage-1 (MILP) motion for inspection only: linear dynamics, no angular "
           "dynamics, not executable")
    stats["stage"] = "milp"
    result = stage1_motion_plan(problem, m1.ctx, stage2.model.ctx, fixed, why, stats)
    if problem.options.verify:
        from .verify import verify

        result = result.with_verification(verify(result, problem.terrain, problem.robot),
                                          status="infeasible", message=why)
    stats["total_s"] = time.perf_counter() - t_start
    return replace(result, stats=stats)


def _has_risers(probe: ModelContext) -> bool:
    """Do the usable surfaces differ in height (a step may climb a riser)?"""
    from .model.swing import RISER_TOLERANCE_M

    z = [np.asarray(s.vertices)[:, 2] for s in probe.surfaces if s.inset_vertices is not None]
    return bool(z) and float(max(np.max(v) for v in z) - min(np.min(v) for v in z)) > RISER_TOLERANCE_M


def _verified(problem: Problem, result: Plan, stage2: conic.ConicStage, sched2: Any, fixed: Any,
              stats: dict[str, Any]) -> Plan:
    """``result`` with its verification (torque repair included); ``infeasible`` when a hard check fails."""
    checked = verify_with_repair(problem, result, stage2, sched2, fixed, stats)
    if checked.repairs:
        stats["torque_repairs"] = checked.repairs
    if not checked.report.passed:
        bad = ", ".join(c.name for c in checked.report.failed())
        if bad == "joint_torque" and deadline.reached():
            stats["total_time_limit_reached"] = True
            return checked.plan.with_verification(checked.report, status="timeout", message=deadline.message(
                f"during the torque repair ({checked.repairs} round(s)): the plan fails joint_torque, "
                "not executable"))
        return checked.plan.with_verification(checked.report, status="infeasible",
                                              message=f"the optimizer's plan failed verification ({bad}): "
                                                      "not executable, so not marked feasible")
    return checked.plan.with_verification(checked.report)


def _milp_message(problem: Problem, milp_status: str, gap: float) -> str:
    """What the plan says about how stage 1 ended ("" when it proved its gap)."""
    if milp_status == "optimal":
        return ""
    if milp_status == "improve_limit":
        return (f"MILP stopped {problem.options.milp_improve_s:g} s after its first plan (milp_improve_s) with a "
                f"relative gap of {gap:.3g}: feasible, possibly not optimal")
    if milp_status == "stopped_with_beside":
        return ("MILP stopped when stage 2 for its MIP start had ended (milp_stop_with_stage2) with a relative "
                f"gap of {gap:.3g}: feasible, possibly not optimal")
    if milp_status == "stalled":
        return (f"MILP stopped when no better plan had come for {problem.options.milp_stall_s:g} s "
                f"(milp_stall_s) with a relative gap of {gap:.3g}: feasible, possibly not optimal")
    return f"time limit reached: best MILP plan, gap {gap:.3g}"


def _infeasible_reason(problem: Problem, footsteps: int, tried: list[int] | None = None) -> str:
    """Why the MILP has no plan: the limit a wide gap meets when there is one, else the families."""
    counts = f"{', '.join(str(n) for n in tried)} footsteps" if tried and len(tried) > 1 else f"{footsteps} footsteps"
    probe = _probe(problem, footsteps)
    widest = diagnose.widest_step_m(probe)
    stride = diagnose.stride_m(probe)
    o = problem.options
    if widest is not None and widest[0] > stride:
        return (f"no plan with {counts}: the route crosses a {100 * widest[0]:.0f} cm gap between {widest[1]!r} "
                f"and {widest[2]!r} (between the surfaces' {100 * problem.terrain.surfaces[0].inset_m:.0f} cm "
                f"insets), and a {problem.robot.name} foot moves at most {100 * stride:.0f} cm relative to the "
                f"body between lift-off and touch-down (its {'long-stride ' if o.long_stride else ''}reach "
                f"polytope's span less the shrink for "
                f"±{o.max_yaw_deviation_rad:g} rad of yaw and ±{o.max_tilt_deviation_rad:g} rad of tilt "
                f"deviation); the body's travel during the {problem.gait} gait's swings does not make up the rest")
    return (f"no plan with {counts} satisfies the kinematic, friction and torque limits "
            f"on this terrain for {problem.robot.name} ({problem.gait} gait); try more footsteps, "
            "another gait, or check that consecutive surfaces are within one step")


REPLAN_SAME_GOAL_M = 0.1  # a replan whose goal moved less than this keeps the previous plan's orientation
REPLAN_SAME_GOAL_YAW_RAD = 0.05  # ... and whose goal yaw moved less than this
REJOIN_SAME_GOAL_M = 1e-3  # a replan may rejoin the previous plan (planner.rejoin) when its goal moved no more
REJOIN_SAME_GOAL_RAD = 1e-3  # ... and its goal yaw no more than this: the previous plan's end is its end


def replan(previous: Plan, at_time_s: float, goal: Any = None, terrain: Any = None, start_state: Any = None,
           **options: Any) -> Plan:
    """Plan again from the state of ``previous`` at ``at_time_s`` (its nearest knot), or from the
    robot's measured state there.

    Args:
        previous: a plan with motion (walk or trot).
        at_time_s: time in ``previous`` to plan from, s; rounded to its nearest knot, and the new
            plan's time 0 is that knot (``stats.replan_from_s``).
        goal: new goal as (x, y) or (x, y, yaw) (default: the previous goal).
        terrain: a Terrain, file or bundled name (default: the terrain named in the plan).
        start_state: the robot's measured state at ``at_time_s`` (a
            :class:`planner.state.StartState` or its dict form; default: the plan's own state
            there). Its feet, CoM, velocity, orientation, angular momentum and swing targets are
            planned from; its feet in stance and ``gait_phase`` must be the plan's at that knot,
            whose gait clock it keeps (:func:`planner.state.measured_at`).
        **options: :class:`planner.problem.Options` fields (``footsteps`` defaults to the
            footsteps ``previous`` had left, and the MILP path then tries more while it proves
            there are too few or its contacts give no stage-2 motion; ``dt``, ``payload_kg``
            and the deviation bounds of a plan made with the small ones
            (``stats.deviation_bounds``) to its own); ``robot``
            overrides the robot named in the plan.

    The previous plan's remaining contact sequence and surfaces, shifted to the new start,
    are tried first with the integers fixed (only the conic stage runs); the MILP runs when
    that candidate is not a verified plan (or the footstep count or terrain differs), and when
    that finds none either (not for want of time), the state is planned as :func:`plan` plans
    one, with the terrain's reference and a footstep count of its own (unless ``footsteps`` is
    given). ``stats.replan_path`` says which: ``fixed_integers``, ``milp`` or
    ``plan_from_state`` (the last two with ``stats.replan_reason``; the last with
    ``stats.replan_reference`` ``terrain``). With the same goal (within ``REPLAN_SAME_GOAL_M`` and
    ``REPLAN_SAME_GOAL_YAW_RAD``) the body's orientation is planned about the previous plan's
    reference from the cut on, starting at the state's deviation from it (``continued``; also
    tried first for a goal moved farther with its yaw unchanged), and when that gives no plan,
    about a reference moved to the state's orientation (``moved_to_state``, the only one for a
    goal turned or a plan file without ``trajectory.reference_rpy``); ``stats.replan_reference``
    says which.

    With the goal unchanged (within ``REJOIN_SAME_GOAL_M`` and ``REJOIN_SAME_GOAL_RAD``), the
    continued reference and more footsteps left than ``replan_window_footsteps`` (an option, 4 by
    default), the first attempt plans only that many footsteps on the previous contacts and
    rejoins the previous plan after them (:mod:`planner.rejoin`): its conic stage has the
    window's knots, not the whole rest's, and from the join on the plan is the previous one,
    knot for knot (``stats.replan_window``: footsteps, knots, the join's time in both plans).
    The stitched plan is verified as a whole; a window with no verified plan falls back to the
    whole rest (``stats.replan_window_failed`` says why).

    With ``total_time_limit_s`` (an option) the whole replan is limited to that many seconds
    (:mod:`planner.deadline`): no path starts once they are spent, and a replan without a plan
    by then is ``timeout`` (``stats.total_time_limit_reached``), on whichever path it was.
    """
    t_start = time.perf_counter()
    rp = _replan_setup(previous, at_time_s, goal, terrain, start_state, options)
    with deadline.within(rp.base.options.total_time_limit_s, t_start):
        reason = _fixed_integer_replan_blocker(rp.base, previous, rp.remaining)
        if reason is None:
            fixed_path, reason = _replan_fixed_path(rp, previous, t_start)
            if fixed_path is not None:
                return fixed_path
        return _replan_search(rp, reason, t_start)


class _Replan(NamedTuple):
    """What a replan plans: its problem, the references it tries, and the previous plan's rest."""

    base: Problem  # from the state at the cut, with the options the replan keeps
    candidates: list[tuple[str, Problem]]  # (reference name, problem) in the order tried
    info: dict[str, Any]  # stats every replan plan carries
    remaining: list[Any]  # the previous plan's footsteps after the cut, in gait order
    k_cut: int  # the previous plan's knot at the cut
    default_steps: int  # footsteps left, rounded up to the gait's multiple
    multiple: int  # footstep counts are multiples of this (the gait's)
    counts_given: bool  # the caller chose the footstep count
    goal_unchanged: bool  # the goal is the previous plan's (within REJOIN_SAME_GOAL_M and _RAD): it may rejoin it


def _replan_setup(previous: Plan, at_time_s: float, goal: Any, terrain: Any, start_state: Any,
                  options: dict[str, Any]) -> _Replan:
    """The state at the cut, the replan's problem and options, and its references (see :func:`replan`)."""
    from .errors import InvalidInputError
    from .problem import make_problem
    from .state import measured_at, state_at
    from .terrain import load_terrain

    state, t_cut = state_at(previous, at_time_s) if start_state is None else measured_at(previous, at_time_s,
                                                                                          start_state)
    if terrain is None:
        try:
            terrain = load_terrain(previous.terrain)
        except Exception as exc:  # a user terrain is named in the plan, not stored in it
            raise InvalidInputError("<previous plan>", "terrain", f"{previous.terrain!r} cannot be loaded "
                                    f"({exc}); pass the terrain") from None
    robot = options.pop("robot", None) or previous.robot_name
    remaining = sorted((s for s in previous.footsteps if s.touchdown > t_cut + 1e-9),
                       key=lambda s: (s.touchdown, LEGS.index(s.leg)))
    multiple = 2 if previous.gait == "trot" else 1
    default_steps = len(remaining) if remaining else 4
    default_steps = int(math.ceil(default_steps / multiple) * multiple)
    counts_given = options.get("footsteps") is not None
    options.setdefault("footsteps", default_steps)
    options.setdefault("dt", previous.dt)
    options.setdefault("payload_kg", previous.payload_kg)
    bounds = previous.stats.get("deviation_bounds")
    if isinstance(bounds, dict):  # a plan made with the small deviation bounds: its replans keep them
        options.setdefault("max_yaw_deviation_rad", float(bounds["yaw_rad"]))
        options.setdefault("max_tilt_deviation_rad", float(bounds["tilt_rad"]))
        options.setdefault("long_stride", bool(bounds.get("long_stride", False)))
    goal_v = goal if goal is not None else previous.goal
    tr = previous.trajectory
    assert tr is not None
    k_cut = int(np.argmin(np.abs(np.asarray(tr.time) - t_cut)))
    base = make_problem(terrain, robot, goal=goal_v, gait=previous.gait, start_state=state, **options)
    old_goal = np.asarray(previous.goal.get("xy", base.goal.xy), float)
    same_heading = (abs(_wrap(base.goal.yaw - float(previous.goal.get("yaw", base.goal.yaw))))
                    < REPLAN_SAME_GOAL_YAW_RAD)
    same_goal = same_heading and float(np.linalg.norm(np.asarray(base.goal.xy) - old_goal)) < REPLAN_SAME_GOAL_M
    candidates = _replan_references(base, previous, k_cut, t_cut, remaining, same_goal, same_heading)
    info: dict[str, Any] = {"replan_from_s": t_cut, "replan_previous_footsteps_left": len(remaining),
                            "replan_state": "previous_plan" if start_state is None else "measured"}
    if (isinstance(bounds, dict) and base.options.max_yaw_deviation_rad == bounds["yaw_rad"]
            and base.options.max_tilt_deviation_rad == bounds["tilt_rad"]
            and base.options.long_stride == bool(bounds.get("long_stride", False))):
        info["deviation_bounds"] = bounds  # kept by the replans of this replan too
    unchanged = (abs(_wrap(base.goal.yaw - float(previous.goal.get("yaw", base.goal.yaw)))) <= REJOIN_SAME_GOAL_RAD
                 and float(np.linalg.norm(np.asarray(base.goal.xy) - old_goal)) <= REJOIN_SAME_GOAL_M)
    return _Replan(base, candidates, info, remaining, k_cut, default_steps, multiple, counts_given, unchanged)


def _replan_timeout(rp: _Replan, where: str, stats: dict[str, Any], t_start: float) -> Plan:
    """A replan stopped by its total time limit ``where`` (before a path started)."""
    footsteps = int(rp.base.options.footsteps or rp.default_steps)
    return _empty_plan(rp.base, "timeout", deadline.message(where) + ": no plan", footsteps,
                       _timed({**stats, **rp.info, "total_time_limit_reached": True}, t_start), t_start)


def _replan_fixed_path(rp: _Replan, previous: Plan, t_start: float) -> tuple[Plan | None, str]:
    """The previous contacts with the integers fixed, about each reference in turn: (the plan, or
    None when none was verified and the MILP comes next; why not)."""
    window = rp.base.options.replan_window_footsteps
    if window and rp.goal_unchanged and rp.candidates[0][0] == "continued" and not deadline.reached():
        rejoined, why = _replan_window(rp, previous, window, t_start)
        if rejoined is not None:
            return rejoined, ""
        rp.info["replan_window_failed"] = why  # and the rest of the plan is replanned whole
    failures = []
    for name, problem in rp.candidates:
        if deadline.reached():
            return _replan_timeout(rp, f"before the fixed-integer replan about the {name} reference",
                                   {"replan_path": "fixed_integers"}, t_start), ""
        result = _replan_fixed(problem, previous, rp.k_cut, rp.remaining, t_start)
        if result.status in FEASIBLE or result.status == "timeout":
            return replace(result, stats=_timed({**result.stats, **rp.info, "replan_path": "fixed_integers",
                                                 "replan_reference": name}, t_start)), ""
        failures.append(f"{name}: {result.message}")
    return None, f"the previous contacts, shifted, give no verified plan ({'; '.join(failures)})"


def _replan_window(rp: _Replan, previous: Plan, window: int, t_start: float) -> tuple[Plan | None, str]:
    """The next ``window`` footsteps on the previous contacts about the continued reference, ending in
    the previous plan's state at a knot after them, and the previous plan from there on
    (:mod:`planner.rejoin`): (the verified stitched plan, or None; why not)."""
    from .long_course import stitch
    from .rejoin import join_knot, join_state, plan_after

    k_td, why = join_knot(previous, rp.k_cut, rp.remaining, window)
    if k_td is None:
        return None, why
    tr = previous.trajectory
    assert tr is not None
    end = join_state(previous, k_td)
    continued = rp.candidates[0][1]
    problem = replace(continued, end_state=end, options=replace(continued.options, footsteps=window))
    solved = _fixed_stage2(problem, previous, rp.k_cut, rp.remaining[:window], t_start, final_s=problem.options.dt)
    if isinstance(solved, Plan) and solved.status == "timeout":  # the total time limit stopped the window's solve
        return replace(solved, message=f"{solved.message} (planning the window that rejoins the previous plan)",
                       stats=_timed({**solved.stats, **rp.info, "replan_path": "fixed_integers",
                                     "replan_reference": "continued"}, t_start)), ""
    if isinstance(solved, Plan):
        return None, solved.message
    piece, stage2, sched2, fixed, stats = solved.plan, solved.stage, solved.schedule, solved.fixed, solved.stats
    t_old = np.asarray(tr.time, float)[rp.k_cut:k_td + 2] - float(tr.time[rp.k_cut])
    if len(sched2.time) != len(t_old) or not np.allclose(sched2.time, t_old, atol=1e-6):
        return None, "the window's knots are not the previous plan's"
    for leg, name in enumerate(LEGS):  # each leg's last window footstep stands on the previous plan's foothold
        last = piece.footsteps_of(name)[-1]
        if float(np.max(np.abs(np.asarray(last.position) - end.feet[leg]))) > 1e-5:
            return None, f"the window's {name} foot does not end on the previous plan's foothold"
    rest = plan_after(previous, k_td + 1)

    def stitched_to_rest(window_plan: Plan) -> Plan:
        assert window_plan.trajectory is not None
        return stitch(problem, [(window_plan, float(window_plan.trajectory.time[-1])), (rest, math.inf)])

    for key in ("objective", "objective_conic"):  # the window's, not the stitched plan's
        if key in stats:
            stats[f"replan_window_{key}"] = stats.pop(key)
    stats.update(rp.info)
    stats.update(replan_path="fixed_integers", replan_reference="continued",
                 footsteps=len(rp.remaining),  # the window's and the rest's: a foot standing across the join is one
                 replan_window={"footsteps": window, "knots": int(sched2.n_knots),
                                "join_s": float(t_old[-1]), "previous_join_s": float(tr.time[k_td + 1])})
    stats["plan_s"] = time.perf_counter() - t_start
    if not problem.options.verify:
        return replace(stitched_to_rest(piece), stats=_timed(stats, t_start)), ""
    # verified stitched to the rest; a torque-only failure repairs the window (planner.stages.torque_repair)
    checked = verify_with_repair(problem, piece, stage2, sched2, fixed, stats, whole=stitched_to_rest)
    if checked.repairs:
        stats["torque_repairs"] = checked.repairs
    if not checked.report.passed:
        return None, (f"the window rejoined at {float(tr.time[k_td + 1]):.2f} s fails verification "
                      f"({', '.join(c.name for c in checked.report.failed())})")
    return replace(checked.plan, stats=_timed(stats, t_start)).with_verification(checked.report), ""


def _replan_search(rp: _Replan, reason: str, t_start: float) -> Plan:
    """The replan's MILP path about its references, at more footsteps while too few, then the state
    planned as :func:`plan` plans one; ``reason``: why the previous contacts were not the plan."""
    base, info = rp.base, dict(rp.info)
    # the MILP's start from the previous contacts, each leg's surfaces in order
    seed = {leg: [s.surface for s in rp.remaining if s.leg == name] for leg, name in enumerate(LEGS)}
    # the footsteps left first (more for a goal moved farther are not always better: HyQ trotting
    # up 17 cm stairs, the goal 25 cm on, plans with the 24 left and not with 28), then, unless
    # the count was asked for, more while the MILP proves there is no plan or stage 2 fails
    counts = [int(base.options.footsteps or rp.default_steps)]
    milp_failures: list[tuple[str, str]] = []  # (which attempt, why it gave no plan)
    while True:
        # new contacts about the same references in the same order: the continued one first
        # (for a goal moved farther too), then the moved one
        result, too_few = _replan_milp(rp.candidates, counts[-1], t_start, seed, milp_failures)
        more = not rp.counts_given and len(counts) <= FOOTSTEP_RETRIES and counts[-1] < 64 and too_few
        if result.status in FEASIBLE or not more:
            break
        counts.append(_more_footsteps(counts[-1], rp.multiple))
    if len(counts) > 1:
        info["footstep_counts_tried"] = counts
    if milp_failures:
        failed = [f"{attempt}: {why}" for attempt, why in milp_failures]
        info["replan_milp_failed"] = failed  # each MILP attempt that gave no plan, and why
        if result.stats.get("total_time_limit_reached"):  # the limit first, then what ran before it
            result = replace(result, message=f"{result.message}; before it, no MILP plan " + "; ".join(failed))
        elif result.status not in FEASIBLE and len({why for _, why in milp_failures}) > 1:
            result = replace(result, message="no MILP plan " + "; ".join(failed))  # (one reason: the plan's message)
    milp_path = {"replan_path": "milp", "replan_reason": reason}
    if result.status in FEASIBLE or result.status == "timeout":
        return replace(result, stats=_timed({**result.stats, **info, **milp_path}, t_start))
    if deadline.reached():
        return replace(result, status="timeout", message=deadline.message("before planning from the state alone")
                       + f": no plan; before it, {result.message}",
                       stats=_timed({**result.stats, **info, **milp_path, "total_time_limit_reached": True}, t_start))
    # last, the state planned as a plan from rest is: the terrain's reference from the state to the
    # goal and a footstep count of its own (Go1 walking up a 12° ramp, measured 2 cm aside and
    # 0.1 m/s faster at half its plan: no MILP plan about the previous references with 30, 40 or
    # 56 footsteps, a plan with the 32 a plan from that state estimates)
    fresh = plan(replace(base, options=replace(base.options,
                                               footsteps=base.options.footsteps if rp.counts_given else None)))
    if fresh.status in FEASIBLE:
        milp_counts = info.pop("footstep_counts_tried", counts)  # (the plan's own counts are its stats')
        return replace(fresh, stats=_timed({**fresh.stats, **info, "replan_path": "plan_from_state",
                                            "replan_reference": "terrain", "replan_milp_footsteps_tried": milp_counts,
                                            "replan_reason": f"{reason}; and the MILP about the previous references "
                                                             f"found none ({result.message})"}, t_start))
    # a fallback stopped by the total time limit leaves the question open: timeout, not infeasible
    status = "timeout" if fresh.status == "timeout" else result.status
    return replace(result, status=status, message=f"{result.message}; planned from the state alone: {fresh.message}",
                   stats=_timed({**result.stats, **info, **milp_path, "replan_from_state_failed": fresh.message,
                                 **({"total_time_limit_reached": True} if fresh.stats.get("total_time_limit_reached")
                                    else {})}, t_start))


FIRST_ROUND = range(0, 1)  # the stage-1 rounds of _plan_with: the first one
RETRY_ROUNDS = range(1, 8)  # every round after the first (more MILP knots per swing, the lift-off points)


def _replan_milp(candidates: list[tuple[str, Problem]], footsteps: int, t_start: float,
                 seed: dict[int, list[str]], failures: list[tuple[str, str]]) -> tuple[Plan, bool]:
    """The replan's MILP path at ``footsteps``: about each reference of ``candidates`` in order
    (``stats.replan_reference`` names the one planned about), appending to ``failures`` (the
    attempt, why it gave no plan) for each attempt that gave none. Returns the plan (the last
    attempt's when none planned) and whether more footsteps may help: an attempt whose MILP
    proved there is no plan at this count, or whose contacts gave no stage-2 motion.

    With two references, the first stage-1 round about each runs before the retries about either
    (more MILP knots per swing, the lift-off points: several MILPs each); a reference whose MILP
    itself has no plan gets no retries.
    """
    passes = [None] if len(candidates) == 1 else [FIRST_ROUND, RETRY_ROUNDS]
    stage2_failed = {name for name, _ in candidates}
    result: Plan | None = None
    too_few = False
    for rounds in passes:
        for ref_name, problem in candidates:
            if ref_name not in stage2_failed:
                continue
            result = _plan_with(problem, footsteps, t_start, seed, rounds=rounds)
            result = replace(result, stats={**result.stats, "replan_reference": ref_name})
            if result.status in FEASIBLE:
                return result, False
            if result.stats.get("total_time_limit_reached"):  # no attempt after the total time limit
                return result, False
            too_few = too_few or result.stats.get("milp_status") == "infeasible" or result.stats.get("stage") == "milp"
            label = "" if rounds is None else f", {'first stage-1 round' if rounds == FIRST_ROUND else 'its retries'}"
            failures.append((f"about the {ref_name} reference ({footsteps} footsteps{label})", result.message))
            if result.stats.get("stage") != "milp":  # not a stage-2 failure: no retries
                stage2_failed.discard(ref_name)
    assert result is not None
    return result, too_few


def _replan_references(base: Problem, previous: Plan, k_cut: int, t_cut: float, remaining: list[Any],
                       same_goal: bool, same_heading: bool) -> list[tuple[str, Problem]]:
    """The problems a replan tries, each with the reference its orientation is planned about, in order.

    With the goal's yaw unchanged and a plan that recorded its reference: ``continued``, the
    previous plan's own from the cut on (its reach rows were linearized about those frames, so
    the rest of its motion is inside them; held after its end, for a goal moved along). Then
    ``moved_to_state``: with the same goal, the previous plan's heading (a turn under way keeps
    its rate at the cut) with roll and pitch from the terrain, moved to the state's orientation
    over the first slot; for another goal, the reference of ``base`` (from the terrain, the state
    and the new goal).
    """
    from .body_reference import ContinuedReference, reference_from_trajectory, reference_pose

    tr = previous.trajectory
    assert tr is not None
    t = np.asarray(tr.time)[k_cut:] - t_cut
    com = np.asarray(tr.com)[k_cut:]
    out: list[tuple[str, Problem]] = []
    if same_heading and tr.reference_rpy is not None:
        ref_rpy = np.asarray(tr.reference_rpy, float)[k_cut:]
        out.append(("continued", replace(base, reference=ContinuedReference(
            reference_from_trajectory(t, com, ref_rpy[:, 2], ref_rpy[:, 1], ref_rpy[:, 0])))))
    if not same_goal:
        return [*out, ("moved_to_state", base)]
    rpy = tr.orientation_rpy()
    last_touchdown = max((s.touchdown for s in remaining), default=t_cut) - t_cut
    swing_s, shift_s, _ = _durations(base)
    # roll and pitch from the terrain (the previous plan's sway is its own freedom, not a
    # reference), the yaw of the previous plan
    terrain_ref = reference_pose(base.terrain, base.robot, np.asarray(base.start.xy), base.start.yaw,
                                 np.asarray(base.goal.xy), base.goal.yaw, t, max(last_touchdown, swing_s),
                                 swing_s + shift_s)
    out.append(("moved_to_state", replace(base, reference=reference_from_trajectory(
        t, com, rpy[k_cut:, 2], terrain_ref.pitch_rad, terrain_ref.roll_rad))))
    return out


def _previous_torque_maps(problem: Problem, previous: Plan, k_cut: int, times_s: np.ndarray) -> np.ndarray | None:
    """(4, K, 3, 3) torque maps R·J(q) of ``previous`` at its knots from ``k_cut`` on, at the knots
    nearest ``times_s`` (s after the cut), when ``previous`` needed a torque repair; else None.

    A plan whose torques the nominal Jacobians did not bound (``stats.torque_repairs``) would
    have its replan repaired the same way, one stage-2 solve per round: the Jacobians at the
    previous motion's IK configurations, the remaining knots of which the replan follows, are
    the repair's first round done in advance (see :mod:`planner.stages.torque_repair`).
    """
    if not previous.stats.get("torque_repairs") or previous.trajectory is None:
        return None
    t_old = np.asarray(previous.trajectory.time)[k_cut:] - float(previous.trajectory.time[k_cut])
    nearest = np.clip(np.searchsorted(t_old, np.asarray(times_s, float) - 0.5 * previous.dt), 0, len(t_old) - 1)
    _, maps = exact_torques(problem, previous, first_knot=k_cut)
    return maps[:, k_cut:][:, nearest]


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _fixed_integer_replan_blocker(problem: Problem, previous: Plan, remaining: list[Any]) -> str | None:
    """Why the previous plan's contacts cannot be reused as they are (None: they can)."""
    if not remaining:
        return "the previous plan has no footsteps left"
    if int(problem.options.footsteps or 0) != len(remaining):
        return f"{problem.options.footsteps} footsteps asked, the previous plan had {len(remaining)} left"
    ids = {s.id for s in problem.terrain.surfaces}
    missing = sorted({s.surface for s in remaining} - ids)
    if missing:
        return f"surface {missing[0]!r} of the previous plan is not in the terrain"
    return None


def _replan_fixed(problem: Problem, previous: Plan, k_cut: int, remaining: list[Any], t_start: float) -> Plan:
    """Stage 2 alone, with the previous plan's remaining contacts and surfaces as the integers."""
    solved = _fixed_stage2(problem, previous, k_cut, remaining, t_start)
    if isinstance(solved, Plan):
        return solved
    result, stats = solved.plan, solved.stats
    if problem.options.verify:
        result = _verified(problem, result, solved.stage, solved.schedule, solved.fixed, stats)
    return replace(result, stats=_timed(stats, t_start))


class _FixedStage2(NamedTuple):
    """Stage 2 on a previous plan's contacts: the unverified plan and what its verification needs."""

    plan: Plan
    stage: conic.ConicStage
    schedule: Any
    fixed: Fixed
    stats: dict[str, Any]


def _fixed_stage2(problem: Problem, previous: Plan, k_cut: int, remaining: list[Any], t_start: float,
                  final_s: float | None = None) -> Plan | _FixedStage2:
    """Stage 2 on the previous plan's contacts and surfaces ``remaining`` (from knot ``k_cut``), or
    the plan that says why there is none. ``final_s``: the final phase's length, s (default: the gait's)."""
    from .model.gait import fixed_gait_matrix

    o = problem.options
    footsteps = len(remaining)
    stats: dict[str, Any] = {"footsteps": footsteps}
    msg = diagnose.start_stance(problem)
    if msg:
        return _empty_plan(problem, "infeasible", msg, footsteps, stats, t_start)
    swing_s, shift_s, default_final_s = _durations(problem)
    final_s = default_final_s if final_s is None else final_s
    first, phase = first_slot(problem, swing_s, shift_s)
    swing = fixed_gait_matrix(problem.gait, footsteps, phase)
    sched2 = build_schedule(problem.gait, footsteps, make_timing(swing_s, shift_s, final_s, o.dt, None, first),
                            swing_matrix=swing, phase=phase)
    # the stage-2 footholds in schedule order (slot by slot, legs in order within a slot)
    order = [(j, leg) for j in range(sched2.n_slots) for leg in range(4) if swing[j, leg] > 0.5]
    legs_of_steps = [LEGS.index(s.leg) for s in remaining]
    if [leg for _, leg in order] != legs_of_steps:
        return _empty_plan(problem, "infeasible", "the previous plan's remaining steps do not follow the gait's "
                           "order", footsteps, stats, t_start)
    index = {s.id: i for i, s in enumerate(problem.terrain.surfaces)}
    tr = previous.trajectory
    assert tr is not None
    t_old = np.asarray(tr.time)[k_cut:] - float(np.asarray(tr.time)[k_cut])
    fixed = Fixed(swing=swing, surfaces=np.array([index[s.surface] for s in remaining], dtype=int),
                  yaw_segments=None, footholds=np.array([s.position for s in remaining], float),
                  com=np.asarray(tr.com)[k_cut:], time=t_old,
                  forces=np.stack([np.asarray(tr.forces[name])[k_cut:] for name in LEGS]),
                  yaw=np.zeros(sched2.n_slots + 1),
                  torque_jacobians=_previous_torque_maps(problem, previous, k_cut, sched2.time))
    stage2 = conic.solve_conic_stage(problem, sched2, fixed)
    conic.add_stats(stats, stage2)
    stats.update(slots=sched2.n_slots, milp_s=0.0)
    if stage2.scp.status == "timeout":
        stats["total_time_limit_reached"] = True
        return _empty_plan(problem, "timeout", stage2.scp.message + ": no plan", footsteps, stats, t_start)
    if not stage2.ok:
        return _empty_plan(problem, "infeasible", stage2.scp.message, footsteps, stats, t_start)
    result = extract_plan(problem, stage2.model.ctx, "feasible", "", stats, stage2.scp.polished)
    stats["plan_s"] = time.perf_counter() - t_start
    return _FixedStage2(result, stage2, sched2, fixed, stats)
