"""Plan extraction: a solved conic stage becomes a :class:`planner.plan.Plan`.

The swing feet between knots are drawn here (arcs that clear the step edges and
stay within IK reach), the footsteps are listed with their surfaces, the exact
friction margin per knot is computed, and the model's angular momentum is
reported beside the exact Σ (p − r) × λ (the verifier compares them).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..body_reference import euler_zyx, rotation_zyx
from ..model import dynamics
from ..model.context import Fixed, ModelContext
from ..model.gait import pattern_string
from ..model.regions import in_flight_legs
from ..model.swing import swing_height, swing_positions
from ..model.yaw import knot_yaw_deviation
from ..plan import LEGS, Footstep, Plan, Trajectory
from ..problem import Problem

SWING_MIN_CLEARANCE_M = 0.03  # a lowered swing apex stays this far above the terrain under the step
SWING_EDGE_CLEARANCE_M = 0.02  # swing knots this far above the terrain under their segments (model: 0.03)
SWING_IK_TOL_M = 1e-3  # swing knots must be reachable by IK within this distance


def values(ctx: ModelContext) -> dict[str, np.ndarray]:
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


def interp(t_new: np.ndarray, t_old: np.ndarray, values: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(t_new, t_old, values[:, i]) for i in range(values.shape[1])])


def extract_plan(problem: Problem, ctx: ModelContext, status: str, message: str, stats: dict[str, Any],
             polished: dict[str, Any] | None = None) -> Plan:
    sch = ctx.schedule
    v = values(ctx)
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
    in_flight = in_flight_legs(ctx)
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
            if ks[0] == 0 and leg in in_flight:  # the rest of a swing under way: level, then down
                lowest = min(float(p0[2]), max(float(p1[2]), path_top) + SWING_MIN_CLEARANCE_M)
                apex = float(p0[2])
            feet[leg, ks] = _reachable_arc(problem, leg, p0, p1, n, apex, lowest, v["com"][ks], rot[ks])
    forces = v["forces"].copy()
    forces[~contact.T] = 0.0  # exact zeros where the model fixed them to zero
    yaw_k = rpy[:, 2]
    # exact margin per knot: min over stance legs of n·λ − ‖λ_t‖/μ (N)
    margin = np.full(k, np.inf)
    for leg in range(4):
        surf_idx = surface_index_per_knot(ctx, leg)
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
    err = np.abs(ang - body)  # per component, N·m·s
    stats["body_rotation_tolerance_nms"] = dynamics.rotation_tolerance(problem.robot)
    state = problem.start_state
    if state is not None and len(err) > 1:  # knot 0 is the state's, with its own bound
        stats["body_rotation_error_max_nms"] = float(np.max(err[1:]))
        if state.angular_velocity_rad_s is not None and not problem.start_seam:  # the state's own k and I ω
            r0 = rot[0]
            own = r0 @ np.asarray(problem.robot.inertia_kgm2, float) @ r0.T @ np.asarray(state.angular_velocity_rad_s)
            stats["body_rotation_start_error_nms"] = float(np.max(np.abs(ang[0] - own)))
        else:
            stats["body_rotation_start_error_nms"] = float(np.max(err[0]))
            stats["body_rotation_start_tolerance_nms"] = float(dynamics.rotation_tolerances(ctx)[0, 0])
    else:
        stats["body_rotation_error_max_nms"] = float(np.max(err))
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
        reference_rpy=np.column_stack([ctx.ref.roll_rad, ctx.ref.pitch_rad, ctx.ref.yaw_rad]),
    )
    swing = np.asarray(ctx.swing)
    return Plan(status=status, message=message, robot_name=problem.robot.name,
                robot_mass_kg=float(problem.robot.mass_kg), payload_kg=float(problem.options.payload_kg),
                gait=problem.gait, terrain=problem.terrain.name,
                dt=problem.options.dt, footsteps=tuple(steps), trajectory=traj, stats=stats,
                gait_pattern=pattern_string(swing),
                start=problem.start_record(),
                goal={"xy": list(problem.goal.xy), "yaw": problem.goal.yaw})


def knot_orientations(ctx: ModelContext, deviation_nodes: np.ndarray,
                      tilt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """((K,3,3) R_k = R_ref,k Rz(δψ_k) Ry(δθ_k) Rx(δφ_k), (K,3) roll, pitch, yaw rad) of a solved stage."""
    dev = knot_yaw_deviation(ctx, np.asarray(deviation_nodes, float))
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
        seg = _segments_ground(problem, xy)
        floor = np.full(n, -math.inf)
        floor[1:] = np.maximum(seg[:-1], seg[1:]) + SWING_EDGE_CLEARANCE_M
        for a in np.linspace(apex, max(lowest, min(apex, lowest)), 6):
            arc = swing_positions(p0, p1, phase, float(a), floor, hold)
            rel = np.einsum("kji,kj->ki", rot, arc - com)  # base axes, knot by knot
            if np.all(robot.leg_ik_batch(LEGS[leg], rel)[1] <= SWING_IK_TOL_M):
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
    return float(_segments_ground(problem, np.vstack([a[:2], b[:2]]))[0])


def _segments_ground(problem: Problem, xy: np.ndarray) -> np.ndarray:
    """(n-1,) :func:`_segment_ground` of each segment xy[i]→xy[i+1] of the (n,2) points: the
    terrain sampled every 5 mm along each (both ends included), in one call, m."""
    xy = np.asarray(xy, float)[:, :2]
    counts = np.maximum(2, np.ceil(np.linalg.norm(np.diff(xy, axis=0), axis=1) / 0.005).astype(int) + 1)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    seg = np.repeat(np.arange(len(counts)), counts)
    s = ((np.arange(int(counts.sum())) - first[seg]) / (counts[seg] - 1))[:, None]
    h = problem.terrain.heights_at((1 - s) * xy[seg] + s * xy[seg + 1])
    return np.maximum.reduceat(np.where(np.isnan(h), -math.inf, h), first)


def _foothold_surfaces(ctx: ModelContext) -> np.ndarray:
    """Surface index of every foothold (initial stance first)."""
    assert ctx.fixed is not None and ctx.initial_surface is not None
    return np.concatenate([ctx.initial_surface, ctx.fixed.surfaces])


def surface_index_per_knot(ctx: ModelContext, leg: int) -> np.ndarray:
    return _foothold_surfaces(ctx)[ctx.schedule.foothold_at[leg]]


def _footsteps(ctx: ModelContext, fh: np.ndarray, yaw_k: np.ndarray) -> list[Footstep]:
    sch = ctx.schedule
    surf_of = _foothold_surfaces(ctx)
    t = sch.time
    steps = []
    in_flight = in_flight_legs(ctx)
    for leg in range(4):
        seq = [int(i) for i in sch.after[:, leg]]
        uniq: list[int] = []
        for i in seq:
            if not uniq or uniq[-1] != i:
                uniq.append(i)
        if leg in in_flight:  # a foot in the air at the start has no foothold there
            uniq = uniq[1:]
        for n, i in enumerate(uniq):
            # touchdown: first knot standing on it; liftoff: first swing knot leaving it
            on = np.nonzero((sch.foothold_at[leg] == i) & (np.asarray(ctx.contact)[:, leg] > 0.5))[0]
            td = 0.0 if n == 0 and leg not in in_flight else float(t[on[0]])
            lifts = np.nonzero((sch.foothold_at[leg] == i) & (np.asarray(ctx.contact)[:, leg] < 0.5))[0]
            lo = float(t[lifts[0]]) if len(lifts) else None
            kk = on[0] if len(on) else 0
            steps.append(Footstep(leg=LEGS[leg], index=n, position=tuple(float(v) for v in fh[i]),  # type: ignore[arg-type]
                                  yaw=float(yaw_k[kk]), surface=ctx.surfaces[surf_of[i]].id, touchdown=td,
                                  liftoff=lo))
    return steps


def stage1_motion_plan(problem: Problem, milp: ModelContext, conic: ModelContext, fixed: Fixed, message: str,
                       stats: dict[str, Any]) -> Plan:
    """The MILP's motion on the plan's time grid, status ``infeasible`` (not verified here).

    Returned when stage 2 fails, so a user can see which contacts the MILP chose and why the
    motion is not executable (the verifier's failed checks, added by the pipeline), never as
    a plan to run.
    """
    sch = conic.schedule
    t_old = milp.schedule.time
    conic.com.value = interp(sch.time, t_old, np.asarray(milp.com.value))
    conic.vel.value = interp(sch.time, t_old, np.asarray(milp.vel.value))
    conic.acc.value = interp(sch.time, t_old, np.asarray(milp.acc.value))
    contact = np.asarray(conic.contact)
    for leg in range(4):
        conic.forces[leg].value = interp(sch.time, t_old, fixed.forces[leg]) * contact[:, leg:leg + 1]
    conic.margin.value = np.zeros(sch.n_knots)
    if conic.foothold_var.shape[0]:
        conic.foothold_var.value = fixed.footholds
    conic.extra["yaw_var"].value = np.asarray(fixed.yaw)[1:]
    if conic.tilt_deviation is not None:
        conic.tilt_deviation.value = np.zeros((sch.n_knots, 2))
    zeros = {"ang": np.zeros((sch.n_knots, 3)), "rate": np.zeros((sch.n_knots, 3)),
             "forces": np.stack([np.asarray(f.value) for f in conic.forces])}
    return extract_plan(problem, conic, "infeasible", message, stats, zeros)
