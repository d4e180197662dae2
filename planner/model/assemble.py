"""The assembler: the MICP of seed 003, in the order of its equations.

    min  g_T + Σ_k g(k)                                   (1)–(3)   costs
    s.t. m r̈ = m g + Σ λ_l                                 (9)       dynamics (linear)
         k̇ = Σ (p_l − r) × λ_l                             (9)–(10)  dynamics (angular, conic stage)
         Σ_j T_ij = 1, per-leg order, gait rules           (B)       gait
         Σ_r H_ir = 1, H_ir ⇒ A_r f_i ≤ b_r                (11)      regions
         A_l(R_refᵀ(f_i − r) − Rz(δψ) c_l) ≤ b'_l, PWL c/s  (12)      yaw, kinematics
         feet reach f_i at the end of their slot, else stay (13)–(14) swing
         d⁻ ≤ r − centroid(stance feet) ≤ d⁺                (15)      kinematics
         λ = 0 in swing; λ − α n_r ∈ FC_r in stance          (16)–(18) friction
         |J*ᵀ λ| ≤ τ_max                                     (G)       torque

Stage "milp" builds the mixed-integer linear model (HiGHS); stage "conic"
builds the continuous model with every integer fixed (Clarabel); stage
"misocp" builds the whole model as one mixed-integer conic program (exact
cones, quadratic costs, McCormick angular dynamics) for the SCIP reference of
:mod:`planner.reference`.
"""

from __future__ import annotations

from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from ..body_reference import (
    BodyReference,
    ContinuedReference,
    deviation_from,
    goal_yaw_unwrapped,
    reference_pose,
    sample_reference,
    start_at_orientation,
)
from ..problem import Problem
from . import costs, dynamics, friction, gait, kinematics, regions, swing, torque, yaw
from .context import Fixed, ModelContext
from .gait import Schedule


@dataclass
class Model:
    ctx: ModelContext
    problem: cp.Problem
    build_s: float


def stage_reference(problem: Problem, schedule: Schedule) -> tuple[BodyReference, BodyReference, np.ndarray]:
    """The reference base pose at the knots and at the slot boundaries (yaw nodes) of a stage,
    and the body's deviation from it at time 0, (roll, pitch, yaw) rad.

    ``problem.reference`` when given (interpolated, held at its ends), else
    :func:`planner.body_reference.reference_pose`. A plan from a state starts at the state's
    orientation: the reference of the plan it continues (a
    :class:`planner.body_reference.ContinuedReference`) at the state's deviation from it, when
    that is within the deviation bounds; any other reference is moved to start at the state's
    orientation (:func:`planner.body_reference.start_at_orientation`), deviation 0.
    """
    t = schedule.timing
    slot_s = t.shift_s + t.swing_s
    nodes_t = np.asarray(schedule.slot_start, float)
    motion_end = float(nodes_t[-1])
    times = np.concatenate([schedule.time, nodes_t])
    if problem.reference is not None and hasattr(problem.reference, "reference"):  # a guide path
        ref = problem.reference.reference(times, motion_end)
    elif problem.reference is not None:
        ref = sample_reference(problem.reference, times)
    else:
        ref = reference_pose(problem.terrain, problem.robot, np.asarray(problem.start.xy), problem.start.yaw,
                             np.asarray(problem.goal.xy), problem.goal.yaw, times, motion_end, slot_s)
    start_dev = np.zeros(3)
    if problem.start_state is not None:
        rpy = np.asarray(problem.start_state.rpy_rad, float)
        o = problem.options
        bounds = np.array([o.max_tilt_deviation_rad, o.max_tilt_deviation_rad, o.max_yaw_deviation_rad])
        dev = None
        if isinstance(problem.reference, ContinuedReference):
            i0 = int(np.argmin(ref.time_s))
            dev = deviation_from(np.array([ref.roll_rad[i0], ref.pitch_rad[i0], ref.yaw_rad[i0]]), rpy)
        if dev is not None and bool(np.all(np.abs(dev) <= bounds + yaw.DEVIATION_ROUNDING_RAD)):
            start_dev = np.clip(dev, -bounds, bounds)
        else:
            omega = problem.start_state.angular_velocity_rad_s
            ref = start_at_orientation(ref, rpy, slot_s, None if omega is None else np.asarray(omega, float))
    k = schedule.n_knots

    def part(sl: slice) -> BodyReference:
        return BodyReference(time_s=ref.time_s[sl], xy_m=ref.xy_m[sl], yaw_rad=ref.yaw_rad[sl],
                             pitch_rad=ref.pitch_rad[sl], roll_rad=ref.roll_rad[sl],
                             com_height_m=ref.com_height_m[sl])

    return part(slice(0, k)), part(slice(k, None)), start_dev


def setup(ctx: ModelContext) -> None:
    """Surfaces, the initial stance, the goal stance and the reference base pose."""
    p = ctx.problem
    rob = p.robot
    ctx.surfaces = list(p.terrain.surfaces)
    index = {s.id: i for i, s in enumerate(ctx.surfaces)}
    nom = np.asarray(rob.nominal_feet_m)[:, :2]
    start = np.asarray(p.start.xy)
    goal_yaw = goal_yaw_unwrapped(p.start.yaw, p.goal.yaw)
    feet = np.zeros((4, 3))
    surf = np.zeros(4, dtype=int)
    state = p.start_state
    if state is not None:  # the measured feet; a foot in swing is where it is, over its target's surface
        feet = state.feet.copy()
        targets = state.feet if state.swing_targets_m is None else np.asarray(state.swing_targets_m, float)
        for leg in range(4):
            ground = feet[leg] if state.in_stance[leg] else targets[leg]
            surf[leg] = index[support_surface(p.terrain, ground).id]
    else:
        feet0 = start[None, :] + nom @ kinematics.rot2(p.start.yaw).T
        for leg in range(4):
            under = p.terrain.surfaces_under(float(feet0[leg, 0]), float(feet0[leg, 1]))
            top = under[0]
            feet[leg] = [feet0[leg, 0], feet0[leg, 1], top.height_at(float(feet0[leg, 0]), float(feet0[leg, 1]))]
            surf[leg] = index[top.id]
    ctx.initial_feet = feet
    ctx.initial_surface = surf
    goal = np.asarray(p.goal.xy)
    gf = goal[None, :] + nom @ kinematics.rot2(goal_yaw).T
    ctx.goal_feet = np.column_stack([gf, np.zeros(4)])
    ctx.ref, ctx.ref_nodes, ctx.start_deviation = stage_reference(p, ctx.schedule)
    ctx.extra["goal_yaw"] = goal_yaw


def support_surface(terrain, point: np.ndarray):  # type: ignore[no-untyped-def]
    """The surface a foot at ``point`` (m) stands on: the one under it whose plane is nearest."""
    under = terrain.surfaces_under(float(point[0]), float(point[1]))
    if not under:
        raise ValueError(f"no surface under ({point[0]:.3f}, {point[1]:.3f})")
    return min(under, key=lambda s: abs(float(s.height_at(float(point[0]), float(point[1]))) - float(point[2])))


def reach_estimates(ctx: ModelContext) -> tuple[float, float]:
    """(step reach m, stance radius m): how far one step can move a foot, box radius."""
    rob = ctx.problem.robot
    lo, hi = np.asarray(rob.reach_lower_m), np.asarray(rob.reach_upper_m)
    ext = hi[:, :2] - lo[:, :2]
    step = float(np.max(np.linalg.norm(ext, axis=1)) + _quarter_cycle_travel_m(ctx))
    radius = float(np.max(np.linalg.norm(np.abs(lo[:, :2]), axis=1)) + np.max(np.linalg.norm(ext, axis=1)))
    return step, radius


def polytope_step_m(ctx: ModelContext) -> float:
    """How far one step can move a foot by the problem's reach polytopes (the standard or, with
    ``Options.long_stride``, the long-stride ones), m: the longest chord along the body's x axis
    through a nominal foot, plus the body's travel in a quarter gait cycle.

    An upper bound for the pre-checks (a gap wider than this is never stepped across); the
    candidate surfaces keep :func:`reach_estimates`' box figure, which prunes harder.
    """
    rob = ctx.problem.robot
    ex = np.array([1.0, 0.0, 0.0])
    chords = [poly.chord(np.asarray(rob.nominal_feet_m[i], float), ex)
              for i, poly in enumerate(kinematics.model_polytopes(ctx))]
    return float(max(hi - lo for lo, hi in chords) + _quarter_cycle_travel_m(ctx))


def _quarter_cycle_travel_m(ctx: ModelContext) -> float:
    """How far the body travels (m) at its speed bound in a quarter gait cycle (one step of a walk)."""
    vmax, _ = dynamics.motion_bounds(ctx.problem.robot.com_height_m)
    t = ctx.schedule.timing
    return float(vmax[0] * 4 * (t.shift_s + t.swing_s) * 0.25)


def build_model(problem: Problem, stage: str, schedule: Schedule, fixed: Fixed | None = None,
                milp_lift_points: bool = False) -> Model:
    """The model of ``stage`` on ``schedule`` (``fixed``: the integers, conic stage).

    ``milp_lift_points``: the MILP also asks for the swing's straight lift-off and touch-down
    points where a step may climb a riser (:func:`planner.model.swing.add_swing`).
    """
    import time

    t0 = time.perf_counter()
    if problem.end_state is not None and (stage != "conic" or fixed is None):
        raise ValueError("a plan that ends in a join state (planner.rejoin) has its integers fixed: conic stage only")
    ctx = ModelContext(problem=problem, schedule=schedule, stage=stage, fixed=fixed)
    ctx.extra["milp_lift_points"] = milp_lift_points
    setup(ctx)
    # (B) gait matrix: data for walk/trot (and in the conic stage), binaries for free
    ctx.swing = schedule.swing_const if schedule.fixed else gait.add_free_gait(ctx)
    ctx.contact = 1 - schedule.swing_of_knot(ctx.swing)
    # (11) safe regions
    cand = None
    if fixed is None:
        step, radius = reach_estimates(ctx)
        cand = regions.candidates(ctx, step, radius)
        usable = [i for i, s in enumerate(ctx.surfaces) if s.inset_vertices is not None]
        cand = [[r for r in c if r in usable] for c in cand]
        if problem.surface_ids is not None:  # the surfaces a guide path says this plan may use
            allowed = {i for i, s in enumerate(ctx.surfaces) if s.id in problem.surface_ids}
            cand = [[r for r in c if r in allowed] for c in cand]
        ctx.extra["candidates"] = cand
        if any(len(c) == 0 for c in cand):
            ctx.extra["no_candidate"] = [i for i, c in enumerate(cand) if not c]
    regions.add_regions(ctx, cand)
    regions.fix_swing_targets(ctx)
    regions.fix_end_footholds(ctx)
    # (12) yaw with piecewise-linear sin/cos
    yaw.add_yaw(ctx)
    # (16) contact forces, zero in swing
    friction.add_forces(ctx)
    # (9) centroidal dynamics, linear part
    dynamics.add_linear_dynamics(ctx)
    # (12), (15) kinematic boxes and CoM box
    kinematics.add_kinematics(ctx)
    # (13)-(14) swing
    swing.add_swing(ctx)
    # (17)-(18) friction cones with margin
    friction.add_friction(ctx)
    # (G) approximate torque limits
    torque.add_torque_limits(ctx)
    # (9)-(10) angular dynamics (conic stage)
    if stage == "conic":
        dynamics.add_angular_dynamics(ctx)
    elif problem.options.milp_angular == "mccormick" or stage == "misocp":
        dynamics.add_angular_mccormick(ctx)
    objective = costs.add_costs(ctx)
    prob = cp.Problem(cp.Minimize(objective), ctx.constraints)
    return Model(ctx=ctx, problem=prob, build_s=time.perf_counter() - t0)


def count(prob: cp.Problem) -> tuple[int, int, int]:
    """(binaries, continuous scalars, scalar constraints) of a cvxpy problem."""
    nb = sum(int(np.prod(v.shape)) for v in prob.variables() if v.attributes.get("boolean"))
    nc = sum(int(np.prod(v.shape)) for v in prob.variables()) - nb
    ncons = sum(int(np.prod(c.shape)) if c.shape else 1 for c in prob.constraints)
    return nb, nc, ncons
