"""The planner: ``plan(problem) -> Plan``, in two stages, then verification.

1. Pre-checks (:mod:`planner.diagnose`): unreachable goals and gaps come back
   ``infeasible`` with a reason in milliseconds.
2. Stage 1, HiGHS MILP on a coarse grid (``milp_swing_knots`` knots per
   swing): gait matrix (free gait), surface assignment and yaw segments are
   chosen with linear dynamics, the inscribed friction pyramid and L1 costs.
3. Stage 2, Clarabel on the fine grid (``dt``): every integer fixed, exact
   friction cones, quadratic costs, and the bilinear angular dynamics by
   sequential linearization until the exact residual is below tolerance.
4. The plan is extracted (swing arcs drawn between footholds) and, unless
   disabled, checked by the independent verifier. A plan that fails a hard
   check is never returned as optimal or feasible.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any

import cvxpy as cp
import numpy as np

from . import diagnose
from .body_reference import euler_zyx, rotation_zyx, total_turn_rad
from .highs_milp import solve_milp
from .model import dynamics
from .model.assemble import Model, build_model, count, reach_estimates, setup
from .model.context import Fixed, ModelContext
from .model.gait import Schedule, build_schedule, default_durations, make_timing, pattern_string, slot_count
from .model.rounding import mip_start
from .model.swing import swing_height, swing_positions
from .plan import LEGS, Footstep, Plan, Trajectory
from .problem import Problem

RESIDUAL_TOL_FRACTION = 1e-3  # SCP stops when |k̇ − Σ(p−r)×λ| < this × m·g·h (N·m)
FIRST_TRUST_RADIUS_M = 0.3  # trust region of footholds and CoM about the MILP motion, first SCP step
TRUST_RADIUS_M = 0.05  # trust region of the following SCP steps (halved when progress stalls)
SWING_MIN_CLEARANCE_M = 0.03  # a lowered swing apex stays this far above the terrain under the step
SWING_EDGE_CLEARANCE_M = 0.02  # swing knots this far above the terrain under their segments (model: 0.03)
SWING_IK_TOL_M = 1e-3  # swing knots must be reachable by IK within this distance
TORQUE_REPAIR_ROUNDS = 4  # stage-2 re-solves with tightened joint torque limits after a torque failure
TORQUE_REPAIR_TARGET = 0.97  # a repaired joint aims at this fraction of its URDF torque limit
POLISH_BELOW = math.inf  # try the force polish once the SCP residual is below this many tolerances
# Clarabel settings of the conic stage, shared with the force polish (see the constant's comment)
CLARABEL_SETTINGS = dynamics.CLARABEL_SETTINGS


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
                start={"xy": list(problem.start.xy), "yaw": problem.start.yaw},
                goal={"xy": list(problem.goal.xy), "yaw": problem.goal.yaw})


def _solve_milp(model: Model, problem: Problem) -> tuple[str, float, float, float, dict[str, Any]]:
    """(status, objective, mip_gap, stage seconds, profile) of the MILP stage."""
    o = problem.options
    res = solve_milp(model.problem, time_limit_s=float(o.time_limit_s), mip_rel_gap=float(o.mip_gap),
                     mip_abs_gap=float(o.mip_abs_gap), rounding=mip_start(model.ctx),
                     improve_limit_s=o.milp_improve_s)
    profile = {"milp_compile_s": res.compile_s, "milp_start_s": res.start_s, "milp_solve_s": res.solve_s,
               "milp_nodes": res.nodes, "objective_mip_start": res.start_objective}
    return res.status, res.objective, res.mip_gap, res.compile_s + res.start_s + res.solve_s, profile


def _values(ctx: ModelContext) -> dict[str, np.ndarray]:
    feet = [np.asarray(ctx.feet(leg).value) for leg in range(4)]
    return {
        "com": np.asarray(ctx.com.value), "vel": np.asarray(ctx.vel.value), "acc": np.asarray(ctx.acc.value),
        "forces": np.stack([np.asarray(f.value) for f in ctx.forces]),
        "feet": np.stack(feet), "margin": np.asarray(ctx.margin.value),
        "footholds": np.asarray(ctx.footholds.value),
        "yaw_nodes": np.asarray(ctx.yaw_nodes.value),
        "yaw_deviation_nodes": np.asarray(ctx.yaw_deviation_nodes.value),
        "tilt": (np.zeros((ctx.n_knots, 2)) if ctx.tilt_deviation is None or ctx.tilt_deviation.value is None
                 else np.asarray(ctx.tilt_deviation.value)),
    }


def _fixed_from_milp(ctx: ModelContext) -> Fixed:
    sch = ctx.schedule
    swing = (np.round(np.asarray(ctx.swing.value)).astype(float) if ctx.is_free()
             else np.asarray(sch.swing_const, float))
    cand = ctx.extra["candidates"]
    if ctx.region_choice is not None:
        h = np.asarray(ctx.region_choice.value)
        var_surf = np.array([c[int(np.argmax(h[i, c]))] for i, c in enumerate(cand)], dtype=int)
    else:
        var_surf = np.array([c[0] for c in cand], dtype=int)
    fh = np.asarray(ctx.footholds.value)
    # map MILP footholds (per step, or per leg and slot in the free gait) to the stage-2 steps
    surf2, fh2 = [], []
    for j in range(sch.n_slots):
        for leg in range(4):
            if swing[j, leg] > 0.5:
                idx = int(sch.after[j + 1, leg])
                surf2.append(var_surf[idx - 4])
                fh2.append(fh[idx])
    segs = None
    if ctx.yaw_segment_choice is not None:
        segs = np.argmax(np.asarray(ctx.yaw_segment_choice.value), axis=1)
    return Fixed(swing=swing, surfaces=np.array(surf2, dtype=int), yaw_segments=segs,
                 footholds=np.array(fh2).reshape(-1, 3), com=np.asarray(ctx.com.value),
                 time=sch.time.copy(), forces=np.stack([np.asarray(f.value) for f in ctx.forces]),
                 yaw=np.asarray(ctx.yaw_deviation_nodes.value))


def _interp(t_new: np.ndarray, t_old: np.ndarray, values: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(t_new, t_old, values[:, i]) for i in range(values.shape[1])])


def _normals_friction(ctx: ModelContext) -> tuple[np.ndarray, np.ndarray]:
    """(4,K,3) normals and (4,K) friction coefficients of the surface under each foot."""
    k = ctx.n_knots
    normals = np.zeros((4, k, 3))
    mu = np.zeros((4, k))
    for leg in range(4):
        idx = _surface_index_per_knot(ctx, leg)
        normals[leg] = np.array([ctx.surfaces[i].normal for i in idx])
        mu[leg] = np.array([ctx.surfaces[i].friction for i in idx])
    return normals, mu


def _scp(model: Model, fixed: Fixed, problem: Problem) -> tuple[str, int, float, float, str, dict[str, Any] | None]:
    """Sequential linearization of the angular dynamics on Clarabel, then a force polish.

    Returns (status, iterations, worst model residual N·m, solve seconds, message, polished
    values or None). Once the residual is within ``POLISH_BELOW`` tolerances, the motion is
    fixed and the forces are re-solved with the then linear, exact angular dynamics
    (:func:`planner.model.dynamics.polish_forces`); when that succeeds the residual is the
    solver's precision.
    """
    ctx = model.ctx
    sch = ctx.schedule
    o = problem.options
    m = ctx.mass
    tol = RESIDUAL_TOL_FRACTION * m * 9.81 * problem.robot.com_height_m
    com0 = _interp(sch.time, fixed.time, fixed.com)
    contact = np.asarray(ctx.contact)
    forces0 = [(_interp(sch.time, fixed.time, fixed.forces[leg]) * contact[:, leg:leg + 1]) for leg in range(4)]
    assert ctx.initial_feet is not None
    fh_all = np.vstack([ctx.initial_feet, fixed.footholds])
    feet0 = [fh_all[sch.foothold_at[leg]] for leg in range(4)]
    dynamics.set_linearization(ctx, feet0, com0, forces0, fixed.footholds)
    rho = ctx.params["trust_radius"]
    # the first linearization is about the coarse MILP motion, which the fine grid's kinematics
    # may not admit within the working radius: a wide first step, then the working radius
    rho.value = FIRST_TRUST_RADIUS_M
    normals, mu = _normals_friction(ctx)
    line_support = bool(np.any(np.sum(contact > 0.5, axis=1) <= 2))
    solve_s = 0.0
    worst = math.inf
    best_worst = math.inf
    it = 0
    for it in range(1, o.scp_iterations + 1):
        t0 = time.perf_counter()
        try:
            model.problem.solve(solver="CLARABEL", ignore_dpp=True, **CLARABEL_SETTINGS)
        except cp.error.SolverError as exc:
            solve_s += time.perf_counter() - t0
            return "error", it, worst, solve_s, f"Clarabel failed: {exc}", None
        solve_s += time.perf_counter() - t0
        prof = ctx.extra.setdefault("conic_profile", {"compile_s": 0.0, "solver_s": 0.0, "polish_s": 0.0})
        prof["compile_s"] += float(getattr(model.problem, "compilation_time", None) or 0.0)
        if model.problem.solver_stats is not None and model.problem.solver_stats.solve_time is not None:
            prof["solver_s"] += float(model.problem.solver_stats.solve_time)
        if model.problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            return model.problem.status, it, worst, solve_s, (
                f"conic stage (Clarabel) status {model.problem.status} at linearization {it}"), None
        vals = _values(ctx)
        feet = [vals["feet"][leg] for leg in range(4)]
        forces = [vals["forces"][leg] for leg in range(4)]
        exact = dynamics.exact_rate(feet, vals["com"], forces)
        worst = float(np.max(np.abs(np.asarray(ctx.ang_rate.value) - exact)))
        # with two stance feet or fewer no force can make a moment about the line through them, so
        # a residual there, however small, leaves the motion without any equilibrium force: polish
        if worst < tol and not line_support:
            return "optimal", it, worst, solve_s, "", None
        if worst < POLISH_BELOW * tol or it == o.scp_iterations:
            t0 = time.perf_counter()
            orientation = {"yaw_deviation_nodes": vals["yaw_deviation_nodes"], "tilt": vals["tilt"],
                           "cos_nodes": np.asarray(ctx.cos_nodes.value), "sin_nodes": np.asarray(ctx.sin_nodes.value)}
            pol = dynamics.polish_forces(ctx, feet, vals["com"], vals["acc"], normals, mu, orientation,
                                         sway=line_support)
            solve_s += time.perf_counter() - t0
            ctx.extra["conic_profile"]["polish_s"] += time.perf_counter() - t0
            if pol is not None:
                res = float(np.max(np.abs(pol["rate"] - dynamics.exact_rate(feet, vals["com"], list(pol["forces"])))))
                return "optimal", it, res, solve_s, "", pol
        if it == 1:
            rho.value = TRUST_RADIUS_M
        elif worst > 0.7 * best_worst:
            rho.value = max(0.005, float(rho.value) * 0.5)
        best_worst = min(best_worst, worst)
        dynamics.set_linearization(ctx, feet, vals["com"], forces, vals["footholds"][4:])
    return "not_converged", it, worst, solve_s, (
        f"angular dynamics did not converge in {it} linearizations (residual {worst:.3g} N·m, "
        f"tolerance {tol:.3g} N·m), and no force distribution with exact angular dynamics exists "
        "for the last motion"), None


def _extract(problem: Problem, ctx: ModelContext, status: str, message: str, stats: dict[str, Any],
             polished: dict[str, Any] | None = None) -> Plan:
    sch = ctx.schedule
    v = _values(ctx)
    if polished is not None:
        v["forces"] = polished["forces"]
        if "tilt" in polished:
            v["tilt"] = polished["tilt"]
    ang_model = np.asarray(polished["ang"] if polished is not None else ctx.ang_mom.value)
    rate_model = np.asarray(polished["rate"] if polished is not None else ctx.ang_rate.value)
    k = sch.n_knots
    t = sch.time
    h_sw = swing_height(ctx)
    feet = v["feet"].copy()
    contact = np.asarray(ctx.contact) > 0.5
    rot, rpy = knot_orientations(ctx, v["yaw_deviation_nodes"], v["tilt"])
    fh = v["footholds"]
    for leg in range(4):
        rows = np.nonzero(sch.target_foothold[leg] >= 0)[0]
        groups: dict[int, list[int]] = {}
        for kk in rows:
            groups.setdefault(int(sch.target_foothold[leg, kk]), []).append(int(kk))
        for tgt, ks in groups.items():
            p0 = fh[sch.foothold_at[leg, ks[0]]]
            p1 = fh[tgt]
            n = len(ks)
            path_top = _path_height(problem, p0, p1)
            apex = max(max(p0[2], p1[2]) + h_sw, path_top + 0.5 * h_sw)
            lowest = max(p0[2], p1[2], path_top) + SWING_MIN_CLEARANCE_M
            feet[leg, ks] = _reachable_arc(problem, leg, p0, p1, n, apex, lowest, v["com"][ks], rot[ks])
    forces = v["forces"].copy()
    forces[~contact.T] = 0.0  # exact zeros where the model fixed them to zero
    yaw_k = rpy[:, 2]
    # exact margin per knot: min over stance legs of n·λ − ‖λ_t‖/μ (N)
    margin = np.full(k, np.inf)
    for leg in range(4):
        surf_idx = _surface_index_per_knot(ctx, leg)
        for kk in np.nonzero(contact[:, leg])[0]:
            s = ctx.surfaces[surf_idx[kk]]
            f = forces[leg, kk]
            fn = float(f @ s.normal)
            ft = float(np.linalg.norm(f - fn * s.normal))
            margin[kk] = min(margin[kk], fn - ft / s.friction)
    margin[~np.isfinite(margin)] = 0.0
    steps = _footsteps(ctx, fh, yaw_k)
    # The plan reports the model's angular momentum and its rate; the verifier compares the
    # rate with the exact Σ (p − r) × λ, so a loose relaxation shows as a residual.
    exact = dynamics.exact_rate([feet[leg] for leg in range(4)], v["com"], [forces[leg] for leg in range(4)])
    rate = rate_model
    ang = ang_model
    stats["angular_residual_max_nm"] = float(np.max(np.linalg.norm(rate - exact, axis=1)))
    stats["angular_momentum_max_nms"] = float(np.max(np.abs(ang)))
    stats["angular_momentum_bound_nms"] = dynamics.angular_momentum_bound(ctx)
    body = dynamics.body_angular_momentum(ctx, v["yaw_deviation_nodes"], v["tilt"])
    stats["body_rotation_error_max_nms"] = float(np.max(np.abs(ang - body)))  # per component, N·m·s
    stats["body_rotation_tolerance_nms"] = dynamics.rotation_tolerance(problem.robot)
    traj = Trajectory(
        time=t.copy(), com=v["com"], com_velocity=v["vel"], com_acceleration=v["acc"], yaw=yaw_k,
        roll=rpy[:, 0], pitch=rpy[:, 1],
        base_position=v["com"] - rot @ np.asarray(problem.robot.com_offset_m, float),
        angular_momentum=ang,
        angular_momentum_rate=rate,
        feet={LEGS[leg]: feet[leg] for leg in range(4)},
        contact={LEGS[leg]: contact[:, leg].copy() for leg in range(4)},
        forces={LEGS[leg]: forces[leg] for leg in range(4)},
        margin=margin,
    )
    swing = np.asarray(ctx.swing)
    return Plan(status=status, message=message, robot_name=problem.robot.name,
                robot_mass_kg=float(problem.robot.mass_kg), payload_kg=float(problem.options.payload_kg),
                gait=problem.gait, terrain=problem.terrain.name,
                dt=problem.options.dt, footsteps=tuple(steps), trajectory=traj, stats=stats,
                gait_pattern=pattern_string(swing),
                start={"xy": list(problem.start.xy), "yaw": problem.start.yaw},
                goal={"xy": list(problem.goal.xy), "yaw": problem.goal.yaw})


def knot_orientations(ctx: ModelContext, deviation_nodes: np.ndarray,
                      tilt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """((K,3,3) R_k = R_ref,k Rz(δψ_k) Ry(δθ_k) Rx(δφ_k), (K,3) roll, pitch, yaw rad) of a solved stage."""
    dev = ctx.extra["yaw_interp"] @ np.asarray(deviation_nodes, float)
    tilt = np.asarray(tilt, float)
    rot = ctx.ref_rotations() @ rotation_zyx(dev, tilt[:, 1], tilt[:, 0])
    yaw, pitch, roll = euler_zyx(rot)
    # keep the yaw continuous with the reference (no 2π jumps in a turn)
    ref_yaw = np.asarray(ctx.ref.yaw_rad) + dev
    yaw = yaw + np.round((ref_yaw - yaw) / (2 * math.pi)) * 2 * math.pi
    return rot, np.column_stack([roll, pitch, yaw])


def _reachable_arc(problem: Problem, leg: int, p0: np.ndarray, p1: np.ndarray, n: int, apex: float,
                   lowest: float, com: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """Swing positions (n,3) from p0 to p1; the apex is lowered (not below ``lowest``) until IK reaches every knot.

    Every knot after lift-off is kept ``SWING_MIN_CLEARANCE_M`` above the terrain under the
    straight segments to its neighbours (the flight to touch-down included), so the drawn path
    clears a step's edge, not only the terrain below the knots. The model bounds the apex over
    the step's midpoint only; near the edge of the reach polytope a high arc can leave the leg's
    workspace at other knots, which the verifier's IK would reject.
    """
    phase = np.arange(n) / n
    robot = problem.robot
    best = None
    for hold in (1.0, 0.5, 0.0):
        xy = np.vstack([swing_positions(p0, p1, phase, apex, hold=hold)[:, :2], p1[None, :2]])  # apex: z only
        seg = np.array([_segment_ground(problem, xy[i], xy[i + 1]) for i in range(n)])
        floor = np.full(n, -math.inf)
        floor[1:] = np.maximum(seg[:-1], seg[1:]) + SWING_EDGE_CLEARANCE_M
        for a in np.linspace(apex, max(lowest, min(apex, lowest)), 6):
            arc = swing_positions(p0, p1, phase, float(a), floor, hold)
            ok = True
            for i in range(n):
                rel = rot[i].T @ (arc[i] - com[i])  # base axes
                if robot.leg_ik(LEGS[leg], rel)[1] > SWING_IK_TOL_M:
                    ok = False
                    break
            if ok:
                return arc
            if best is None:
                best = arc
    assert best is not None
    return best


def _path_height(problem: Problem, p0: np.ndarray, p1: np.ndarray) -> float:
    top = _segment_ground(problem, p0, p1)
    return top if math.isfinite(top) else max(p0[2], p1[2])


def _segment_ground(problem: Problem, a: np.ndarray, b: np.ndarray) -> float:
    """Highest terrain top under the horizontal span of the segment a→b (−inf over no surface), m."""
    n = max(2, int(math.ceil(float(np.linalg.norm(b[:2] - a[:2])) / 0.005)) + 1)
    top = -math.inf
    for s in np.linspace(0.0, 1.0, n):
        x, y = (1 - s) * a[:2] + s * b[:2]
        h = problem.terrain.height_at(float(x), float(y))
        if h is not None:
            top = max(top, h)
    return top


def _foothold_surfaces(ctx: ModelContext) -> np.ndarray:
    """Surface index of every foothold (initial stance first)."""
    assert ctx.fixed is not None and ctx.initial_surface is not None
    return np.concatenate([ctx.initial_surface, ctx.fixed.surfaces])


def _surface_index_per_knot(ctx: ModelContext, leg: int) -> np.ndarray:
    return _foothold_surfaces(ctx)[ctx.schedule.foothold_at[leg]]


def _footsteps(ctx: ModelContext, fh: np.ndarray, yaw_k: np.ndarray) -> list[Footstep]:
    sch = ctx.schedule
    surf_of = _foothold_surfaces(ctx)
    t = sch.time
    steps = []
    for leg in range(4):
        seq = [int(i) for i in sch.after[:, leg]]
        uniq: list[int] = []
        for i in seq:
            if not uniq or uniq[-1] != i:
                uniq.append(i)
        for n, i in enumerate(uniq):
            # touchdown: first knot standing on it; liftoff: first swing knot leaving it
            on = np.nonzero((sch.foothold_at[leg] == i) & (np.asarray(ctx.contact)[:, leg] > 0.5))[0]
            td = 0.0 if n == 0 else float(t[on[0]])
            lifts = np.nonzero((sch.foothold_at[leg] == i) & (np.asarray(ctx.contact)[:, leg] < 0.5))[0]
            lo = float(t[lifts[0]]) if len(lifts) else None
            kk = on[0] if len(on) else 0
            steps.append(Footstep(leg=LEGS[leg], index=n, position=tuple(float(v) for v in fh[i]),  # type: ignore[arg-type]
                                  yaw=float(yaw_k[kk]), surface=ctx.surfaces[surf_of[i]].id, touchdown=td,
                                  liftoff=lo))
    return steps


FOOTSTEP_RETRIES = 2  # estimated footstep counts tried after the first when the MILP has no plan
FOOTSTEP_RETRY_FACTOR = 1.35  # each retry plans this many times more footsteps (rounded up)


def plan(problem: Problem) -> Plan:
    """Plan contacts, gait and motion for ``problem``; the result carries its verification.

    When the footstep count is estimated (``Options.footsteps`` None and no count in the
    terrain's task) and the MILP proves that no plan has that many footsteps, the plan is tried
    again with more (shorter steps: a staircase or a gap needs more than its distance says),
    up to :data:`FOOTSTEP_RETRIES` times; ``stats.footstep_counts_tried`` lists the counts.
    """
    t_start = time.perf_counter()
    footsteps = choose_footsteps(problem)
    result = _plan_with(problem, footsteps, t_start)
    if problem.options.footsteps is not None:
        return result
    tried = [footsteps]
    multiple = 4 if problem.gait in ("walk", "free") else 2
    while (result.stats.get("milp_status") == "infeasible" and len(tried) <= FOOTSTEP_RETRIES
           and tried[-1] < 64):
        n = min(64, int(math.ceil(tried[-1] * FOOTSTEP_RETRY_FACTOR / multiple) * multiple))
        tried.append(n)
        result = _plan_with(problem, n, t_start)
    if len(tried) > 1:
        result = replace(result, stats={**result.stats, "footstep_counts_tried": tried,
                                        "total_s": time.perf_counter() - t_start})
        if result.status == "infeasible" and result.stats.get("milp_status") == "infeasible":
            result = replace(result, message=_infeasible_reason(problem, tried[-1], tried))
    return result


def _plan_with(problem: Problem, footsteps: int, t_start: float) -> Plan:
    """:func:`plan` with a given number of footsteps (``t_start``: perf_counter of the call)."""
    o = problem.options
    stats: dict[str, Any] = {"footsteps": footsteps}
    msg = diagnose.start_stance(problem) or diagnose.torque_capacity(problem)
    if msg:
        return _empty_plan(problem, "infeasible", msg, footsteps, stats, t_start)
    swing_s, shift_s, final_s = _durations(problem)
    coarse = make_timing(swing_s, shift_s, final_s, o.dt, o.milp_swing_knots)
    fine = make_timing(swing_s, shift_s, final_s, o.dt, None)
    sched1 = build_schedule(problem.gait, footsteps, coarse)
    # pre-checks on a context without building the model
    probe = ModelContext(problem=problem, schedule=sched1, stage="milp")
    setup(probe)
    step, radius = reach_estimates(probe)
    msg = diagnose.reach_checks(probe, footsteps, step, radius)
    if msg:
        return _empty_plan(problem, "infeasible", msg, footsteps, stats, t_start)

    # stage 1 on the coarse grid, then stage 2 on the fine grid; when the fine grid cannot
    # follow the coarse plan, stage 1 runs once more with one more knot per swing phase
    attempts = (o.milp_swing_knots, o.milp_swing_knots + 1)
    for attempt, knots in enumerate(attempts):
        if attempt:
            sched1 = build_schedule(problem.gait, footsteps, make_timing(swing_s, shift_s, final_s, o.dt, knots))
        m1 = build_model(problem, "milp", sched1)
        if "no_candidate" in m1.ctx.extra:
            return _empty_plan(problem, "infeasible", "some footstep has no surface within reach: the terrain "
                               "has a gap or height change the robot cannot step across", footsteps, stats, t_start)
        nb, nc, ncons = count(m1.problem)
        st1, obj1, gap, milp_s, profile = _solve_milp(m1, problem)
        stats["build_s"] = stats.get("build_s", 0.0) + m1.build_s  # summed over the attempts
        stats["milp_s"] = stats.get("milp_s", 0.0) + milp_s
        stats.update(profile)
        stats.update(mip_gap=gap, binaries=nb, continuous=nc,
                     constraints=ncons, objective_milp=obj1, slots=slot_count(problem.gait, footsteps),
                     milp_swing_knots=knots)
        if st1 == "infeasible":
            stats["milp_status"] = "infeasible"
            return _empty_plan(problem, "infeasible", _infeasible_reason(problem, footsteps), footsteps, stats, t_start)
        if st1 == "timeout":
            return _empty_plan(problem, "timeout", f"HiGHS found no plan within the {o.time_limit_s:g} s time "
                               "limit; raise time_limit_s or plan fewer footsteps", footsteps, stats, t_start)
        if st1.startswith("error"):
            return _empty_plan(problem, "infeasible", f"MILP stage failed: {st1}", footsteps, stats, t_start)
        fixed = _fixed_from_milp(m1.ctx)
        sched2 = build_schedule(problem.gait, footsteps, fine, swing_matrix=fixed.swing)
        m2, st2, msg2, polished = _stage2(problem, sched2, fixed, stats)
        if st2 == "optimal":
            break
        if attempt + 1 < len(attempts):
            stats["stage2_retry"] = f"with {knots} MILP knot(s) per swing: {msg2}"
            continue
        why = (f"stage 2 failed after the MILP found contacts: {msg2} (tried "
               f"{', '.join(str(k) for k in attempts)} MILP knots per swing); the trajectory is the stage-1 "
               "(MILP) motion for inspection only: linear dynamics, no angular dynamics, not executable")
        return _stage1_plan(problem, m1.ctx, m2.ctx, fixed, why, {**stats, "stage": "milp"}, t_start)
    status = "optimal" if st1 == "optimal" else "feasible"
    if st1 == "optimal":
        message = ""
    elif st1 == "improve_limit":
        message = (f"MILP stopped {o.milp_improve_s:g} s after its first plan (milp_improve_s) with a relative "
                   f"gap of {gap:.3g}: feasible, possibly not optimal")
    else:
        message = f"time limit reached: best MILP plan, gap {gap:.3g}"
    t_extract = time.perf_counter()
    result = _extract(problem, m2.ctx, status, message, stats, polished)
    stats["extract_s"] = time.perf_counter() - t_extract
    stats["plan_s"] = time.perf_counter() - t_start
    if o.verify:
        from .verify import verify

        t0 = time.perf_counter()
        report = verify(result, problem.terrain, problem.robot)
        stats["verify_s"] = time.perf_counter() - t0
        # torque repair: the model's torque limits use the nominal Jacobian; when the exact
        # torques at the plan's IK configurations exceed a limit, stage 2 runs again (same
        # integers) with each stance knot's Jacobian at the last plan's IK configuration, and
        # the joints still over their limit get a smaller share of it
        repairs = 0
        scale = np.ones((4, 3))
        while (not report.passed and {c.name for c in report.failed()} == {"joint_torque"}
               and repairs < TORQUE_REPAIR_ROUNDS):
            repairs += 1
            ratios, jacobians = _exact_torques(problem, result)
            if repairs > 2:  # the Jacobians alone did not do it: shrink the joints still over
                scale = scale * np.minimum(1.0, TORQUE_REPAIR_TARGET / np.maximum(ratios, 1e-9))
            fixed = replace(fixed, torque_scale=scale, torque_jacobians=jacobians)
            m2, st2, msg2, polished = _stage2(problem, sched2, fixed, stats)
            if st2 != "optimal":
                break
            result = _extract(problem, m2.ctx, status, message, stats, polished)
            t0 = time.perf_counter()
            report = verify(result, problem.terrain, problem.robot)
            stats["verify_s"] += time.perf_counter() - t0
        if repairs:
            stats["torque_repairs"] = repairs
        if not report.passed:
            bad = ", ".join(c.name for c in report.failed())
            result = result.with_verification(report, status="infeasible",
                                              message=f"the optimizer's plan failed verification ({bad}): "
                                                      "not executable, so not marked feasible")
        else:
            result = result.with_verification(report)
    stats["total_s"] = time.perf_counter() - t_start
    return replace(result, stats=stats)


def _stage2(problem: Problem, sched2: Schedule, fixed: Fixed,
            stats: dict[str, Any]) -> tuple[Model, str, str, dict[str, Any] | None]:
    """Build and solve stage 2 for ``fixed``; adds its seconds and results to ``stats``.

    Returns (model, status, message, polished values or None).
    """
    m2 = build_model(problem, "conic", sched2, fixed)
    st2, iters, residual, conic_s, msg2, polished = _scp(m2, fixed, problem)
    prof = m2.ctx.extra.get("conic_profile", {})
    for key, value in (("conic_build_s", m2.build_s), ("conic_s", conic_s),
                       ("conic_compile_s", prof.get("compile_s", 0.0)), ("conic_solve_s", prof.get("solver_s", 0.0)),
                       ("conic_polish_s", prof.get("polish_s", 0.0))):
        stats[key] = stats.get(key, 0.0) + value
    stats.update(scp_iterations=iters, angular_residual_max_nm=residual, force_polish=polished is not None)
    if st2 == "optimal":
        stats.update(objective_conic=float(m2.problem.value), objective=float(m2.problem.value))
    return m2, st2, msg2, polished


def _stage1_plan(problem: Problem, milp: ModelContext, conic: ModelContext, fixed: Fixed, message: str,
                 stats: dict[str, Any], t_start: float) -> Plan:
    """The MILP's motion on the plan's time grid, status ``infeasible``, with its verification report.

    Returned when stage 2 fails, so a user can see which contacts the MILP chose and why the
    motion is not executable (the verifier's failed checks), never as a plan to run.
    """
    sch = conic.schedule
    t_old = milp.schedule.time
    conic.com.value = _interp(sch.time, t_old, np.asarray(milp.com.value))
    conic.vel.value = _interp(sch.time, t_old, np.asarray(milp.vel.value))
    conic.acc.value = _interp(sch.time, t_old, np.asarray(milp.acc.value))
    contact = np.asarray(conic.contact)
    for leg in range(4):
        conic.forces[leg].value = _interp(sch.time, t_old, fixed.forces[leg]) * contact[:, leg:leg + 1]
    conic.margin.value = np.zeros(sch.n_knots)
    if conic.foothold_var.shape[0]:
        conic.foothold_var.value = fixed.footholds
    conic.extra["yaw_var"].value = np.asarray(fixed.yaw)[1:]
    if conic.tilt_deviation is not None:
        conic.tilt_deviation.value = np.zeros((sch.n_knots, 2))
    zeros = {"ang": np.zeros((sch.n_knots, 3)), "rate": np.zeros((sch.n_knots, 3)),
             "forces": np.stack([np.asarray(f.value) for f in conic.forces])}
    result = _extract(problem, conic, "infeasible", message, stats, zeros)
    if problem.options.verify:
        from .verify import verify

        result = result.with_verification(verify(result, problem.terrain, problem.robot),
                                          status="infeasible", message=message)
    stats["total_s"] = time.perf_counter() - t_start
    return replace(result, stats=stats)


def _exact_torques(problem: Problem, plan_: Plan) -> tuple[np.ndarray, np.ndarray]:
    """Exact joint torques of a plan: ratios and per-knot torque maps.

    Returns ((4, 3) largest |J(q)ᵀ f| / τ_max per leg and joint over the stance knots,
    (4, K, 3, 3) world-frame maps M_k = R_k J(q_k) with τ_k = M_kᵀ f_k), q_k from URDF IK
    of the plan's foot position relative to the CoM in the body's frame R_k (roll, pitch, yaw).
    """
    rob = problem.robot
    tr = plan_.trajectory
    assert tr is not None
    k_total = len(tr.time)
    ratios = np.zeros((4, 3))
    maps = np.zeros((4, k_total, 3, 3))
    rpy = tr.orientation_rpy()
    rots = rotation_zyx(rpy[:, 2], rpy[:, 1], rpy[:, 0])
    com = np.asarray(tr.com)
    for leg, name in enumerate(LEGS):
        tau_max = np.asarray(rob.torque_limits_nm[leg], float)
        contact = np.asarray(tr.contact[name], bool)
        feet = np.asarray(tr.feet[name])
        forces = np.asarray(tr.forces[name])
        for k in range(k_total):
            rz = rots[k]
            if not contact[k]:
                maps[leg, k] = rz @ np.asarray(rob.foot_jacobians[leg])
                continue
            q, _ = rob.leg_ik(name, rz.T @ (feet[k] - com[k]))
            jac = rob.leg_jacobian(name, q)
            maps[leg, k] = rz @ jac
            tau = jac.T @ (rz.T @ forces[k])
            ratios[leg] = np.maximum(ratios[leg], np.abs(tau) / tau_max)
    return ratios, maps


def _infeasible_reason(problem: Problem, footsteps: int, tried: list[int] | None = None) -> str:
    counts = f"{', '.join(str(n) for n in tried)} footsteps" if tried and len(tried) > 1 else f"{footsteps} footsteps"
    return (f"no plan with {counts} satisfies the kinematic, friction and torque limits "
            f"on this terrain for {problem.robot.name} ({problem.gait} gait); try more footsteps, "
            "another gait, or check that consecutive surfaces are within one step")
