"""Centroidal dynamics (eq. 9): m r̈ = m g + Σ λ_l,  k̇ = Σ (p_l − r) × λ_l.

Linear part, both stages: CoM position, velocity and acceleration at every
knot, integrated with constant acceleration between knots
(r⁺ = r + Δt ṙ + Δt²/2 r̈, ṙ⁺ = ṙ + Δt r̈), velocity and acceleration bounds in
each knot's heading frame, start at rest in the nominal stance, end at rest
within ``goal_tolerance_m`` of the goal.

Angular part (conic stage): angular momentum k about the CoM with
k⁺ = k + Δt k̇, k(0) = 0 (the state's), k(T) = 0 (the join's, for a plan that rejoins
another: planner.rejoin), |k| bounded, and k consistent with the body's rotation:
|k − I ω| ≤ :func:`rotation_tolerance` at every knot (at knot 0 of a plan from a state, none
when the state gives its angular velocity, else :data:`START_ROTATION_CONSISTENCY_RAD_S`; none
at the last knot of a plan that rejoins another), with
I ω the composite rigid body's angular momentum for the plan's orientation
trajectory (linear in the yaw, roll and pitch deviations from the reference,
:func:`body_angular_momentum`): the body sways about its reference as its
angular momentum requires. The tolerance covers the first-order rate model
and the legs' own swing momentum, which is not modelled separately. The bilinear cross products
are handled by sequential linearization around the previous iterate (the
MILP solution first): (p − r) × λ ≈ d⁰ × λ + (p − r) × λ⁰ − d⁰ × λ⁰, inside a
trust region, with an L1-penalized slack on the linearized equation (elastic
mode, so a far-off starting point never makes an iterate infeasible); the
solver driver iterates until the exact residual k̇ − Σ (p − r) × λ, slack
included, is below tolerance. The error of one linearization is
(δp − δr) × δλ, second order in the step, so a few iterations suffice.
Cvxpy Parameters hold d⁰, λ⁰ and the trust-region centre: the problem is
compiled once and re-solved.

Bounds follow the authors' HyQ code (|ṙ| ≤ (0.5, 0.4, 0.5) m/s,
|r̈| ≤ (2, 1, 0.6) m/s²), scaled for other robots by the Froude number
sqrt(g·h) of the nominal CoM height h.
"""

from __future__ import annotations

import math
from typing import Any

import cvxpy as cp
import numpy as np

from .. import deadline
from ..body_reference import angular_velocity, difference_matrix
from . import costs, torque
from . import friction as friction_module
from .context import GRAVITY, ModelContext, abs_le, block_map, flat, in_frames
from .yaw import knot_yaw_deviation

HYQ_COM_HEIGHT_M = 0.527  # the authors' CoM height, the reference for scaling
VEL_BOUND_HYQ = np.array([0.5, 0.4, 0.5])  # m/s
ACC_BOUND_HYQ = np.array([2.0, 1.0, 0.6])  # m/s²


def motion_bounds(com_height_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(velocity m/s, acceleration m/s²) bounds scaled by sqrt(h / h_HyQ)."""
    scale = math.sqrt(com_height_m / HYQ_COM_HEIGHT_M)
    return VEL_BOUND_HYQ * scale, ACC_BOUND_HYQ


def cross(a, b):  # type: ignore[no-untyped-def]
    """Row-wise cross product of two (K,3) arrays/expressions (one may be constant)."""
    def col(x, i):  # type: ignore[no-untyped-def]
        return x[:, i]

    def mul(x, y):  # type: ignore[no-untyped-def]
        if isinstance(x, np.ndarray) and isinstance(y, np.ndarray):
            return x * y
        return cp.multiply(x, y)

    cx = mul(col(a, 1), col(b, 2)) - mul(col(a, 2), col(b, 1))
    cy = mul(col(a, 2), col(b, 0)) - mul(col(a, 0), col(b, 2))
    cz = mul(col(a, 0), col(b, 1)) - mul(col(a, 1), col(b, 0))
    if isinstance(cx, np.ndarray):
        return np.stack([cx, cy, cz], axis=1)
    return cp.vstack([cx, cy, cz]).T


def add_linear_dynamics(ctx: ModelContext) -> None:
    sch = ctx.schedule
    k = sch.n_knots
    m = ctx.mass
    com = cp.Variable((k, 3), name="com")
    vel = cp.Variable((k, 3), name="com_velocity")
    acc = cp.Variable((k, 3), name="com_acceleration")
    ctx.com, ctx.vel, ctx.acc = com, vel, acc
    cons = ctx.constraints
    dt = sch.dt[:, None]
    cons.append(com[1:] == com[:-1] + cp.multiply(dt, vel[:-1]) + cp.multiply(0.5 * dt**2, acc[:-1]))
    cons.append(vel[1:] == vel[:-1] + cp.multiply(dt, acc[:-1]))
    total = ctx.forces[0] + ctx.forces[1] + ctx.forces[2] + ctx.forces[3]
    cons.append(m * acc == np.tile(m * GRAVITY, (k, 1)) + total)
    vmax, amax = motion_bounds(ctx.problem.robot.com_height_m)
    heading = ctx.heading_rotations()
    assert ctx.initial_feet is not None
    com0, vel0 = initial_com(ctx)
    cons += abs_le(in_frames(vel, heading), velocity_bounds(vmax, amax, heading[0].T @ vel0, sch.time))
    cons += abs_le(in_frames(acc, heading), np.tile(amax, (k, 1)))
    ctx.extra["com0"] = com0
    cons += [com[0] == com0, vel[0] == vel0]
    end = ctx.problem.end_state
    if end is not None:  # a replan that rejoins the previous plan: its state at the join
        cons += [com[k - 1] == np.asarray(end.com_m, float), vel[k - 1] == np.asarray(end.com_velocity_m_s, float)]
        return
    cons += [vel[k - 1] == 0, acc[k - 1] == 0]
    goal = np.asarray(ctx.problem.goal.xy)
    tol = ctx.problem.options.goal_tolerance_m / math.sqrt(2)
    cons += abs_le(com[k - 1, :2] - goal, tol)


START_SLOWDOWN = 0.5  # a start faster than the velocity bound comes down to it at this × the acceleration bound


def velocity_bounds(vmax: np.ndarray, amax: np.ndarray, start_velocity: np.ndarray, time_s: np.ndarray) -> np.ndarray:
    """(K,3) bounds on the CoM velocity's heading-frame components (m/s) at knots ``time_s`` (s).

    The motion bounds ``vmax``, or for a start (a measured state, its heading-frame velocity
    ``start_velocity``) faster than them along an axis, the start's speed coming down to the
    bound at :data:`START_SLOWDOWN` × ``amax``: a robot pushed faster than the planner's bound
    (Go1 trotting on 7 cm stairs at 0.36 m/s, where the bound is 0.33) is planned back within it
    rather than refused.
    """
    t = np.asarray(time_s, float)[:, None]
    decay = np.abs(np.asarray(start_velocity, float))[None, :] - START_SLOWDOWN * np.asarray(amax)[None, :] * t
    return np.maximum(np.tile(vmax, (t.shape[0], 1)), decay + 1e-9)


def initial_com(ctx: ModelContext) -> tuple[np.ndarray, np.ndarray]:
    """(position m, velocity m/s) of the CoM at the first knot: the start state's, or at rest
    the nominal height above the start stance."""
    state = ctx.problem.start_state
    if state is not None:
        return np.asarray(state.com_m, float), np.asarray(state.com_velocity_m_s, float)
    assert ctx.initial_feet is not None
    com0 = np.array([*ctx.problem.start.xy, ctx.initial_feet[:, 2].mean() + ctx.problem.robot.com_height_m])
    return com0, np.zeros(3)


def initial_angular_momentum(ctx: ModelContext) -> np.ndarray:
    """(3,) centroidal angular momentum at the first knot, N·m·s (0 at rest)."""
    state = ctx.problem.start_state
    return np.zeros(3) if state is None else np.asarray(state.angular_momentum_nms, float)


def final_angular_momentum(ctx: ModelContext) -> np.ndarray:
    """(3,) centroidal angular momentum at the last knot, N·m·s (0 at rest; the join's when the
    plan rejoins another, :mod:`planner.rejoin`)."""
    end = ctx.problem.end_state
    return np.zeros(3) if end is None else np.asarray(end.angular_momentum_nms, float)


ROTATION_CONSISTENCY_RAD_S = 0.03  # |k − I ω| ≤ this × the largest principal inertia (N·m·s)
# ... at knot 0 of a plan from a state. There the orientation and the angular momentum are the
# state's, and the state's angular velocity is the rate it has at that instant: a state taken from
# a plan has its central difference, the average of the rates before and after it, while knot 0's
# I ω takes the forward difference to knot 1. Continuing that plan differs from the state's rate
# by half the rate's change at the cut (the yaw deviation is linear per slot, so its rate steps at
# a slot boundary; the sway's changes by up to its acceleration bound × the knot spacing), which
# 0.03 refuses near the deviation bounds. Still within the verifier's 0.075 (its body_rotation
# check): knot 0's deviation is data, so the first-order rate model the gap covers elsewhere errs
# there only through the step to knot 1.
START_ROTATION_CONSISTENCY_RAD_S = 0.06
# A state that gives its angular velocity (every state taken from a plan does) has all of knot 0's
# I ω: its orientation, and that rate, as the verifier reads it there. The tie at knot 0 is then
# between numbers of the state alone, and knot 1's (its central difference from the state's
# orientation) ties the first step: knot 0 has no row (planner.verify checks the state's own).
# Not for a window of a long course (Problem.start_seam): in the stitched plan its knot 0 is an
# inner knot, whose central difference reaches into the window before.


def _skew(v: np.ndarray) -> np.ndarray:
    """(K,3,3) cross-product matrices of (K,3) vectors."""
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    out[..., 1, 0], out[..., 2, 0], out[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return out


def body_momentum_terms(ctx: ModelContext) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(c (K,3), a (K,3,3), g (K,3,3)): the body's angular momentum I_k ω_k ≈ c + a ḋ_k + g d_k, N·m·s.

    To first order in the deviation d = (δφ, δθ, δψ) of R_k = R_ref,k R_dev(d_k) from the
    reference: ω_k = ω_ref,k + R_ref,k ḋ_k (ω_ref by central differences of the reference
    rotations) and I_k = I_ref,k + [α]× I_ref,k − I_ref,k [α]× with α = R_ref,k d_k and
    I_ref,k = R_ref,k I R_ref,kᵀ (I the composite inertia of the URDF at the nominal
    configuration), so c = I_ref ω_ref, a = I_ref R_ref and g = (I_ref [ω_ref]× − [c]×) R_ref.
    """
    cached = ctx.extra.get("body_momentum_terms")
    if cached is not None:
        return cached  # type: ignore[no-any-return]
    rot = ctx.ref_rotations()
    inertia = rot @ np.asarray(ctx.problem.robot.inertia_kgm2, float) @ np.transpose(rot, (0, 2, 1))
    omega = angular_velocity(rot, ctx.schedule.time)
    const = np.einsum("kij,kj->ki", inertia, omega)
    coef = inertia @ rot  # column j: I_k R_ref,k e_j
    tilt_coef = (inertia @ _skew(omega) - _skew(const)) @ rot
    ctx.extra["body_momentum_terms"] = (const, coef, tilt_coef)
    return const, coef, tilt_coef


def body_angular_momentum(ctx: ModelContext, deviation_nodes=None, tilt=None):  # type: ignore[no-untyped-def]
    """(K,3) the body's angular momentum I ω (expression; numbers when the deviations are given).

    ``deviation_nodes``: (N_t+1,) yaw deviation at the slot boundaries; ``tilt``: (K,2) roll and
    pitch deviation, numbers or an expression (None: the model's variables, or 0 in a stage
    without them).
    """
    const, coef, gcoef = body_momentum_terms(ctx)
    k = ctx.n_knots
    diff = difference_matrix(ctx.schedule.time)
    numeric_tilt = tilt is None or isinstance(tilt, np.ndarray)
    if deviation_nodes is not None and numeric_tilt:
        dev = np.zeros((k, 3))
        dev[:, 2] = knot_yaw_deviation(ctx, np.asarray(deviation_nodes, float))
        if tilt is not None:
            dev[:, :2] = np.asarray(tilt, float)
        return const + np.einsum("kij,kj->ki", coef, diff @ dev) + np.einsum("kij,kj->ki", gcoef, dev)
    if deviation_nodes is not None:  # numbers for the yaw, an expression for the sway
        yaw_dev = knot_yaw_deviation(ctx, np.asarray(deviation_nodes, float))
        out = const + coef[:, :, 2] * (diff @ yaw_dev)[:, None] + gcoef[:, :, 2] * yaw_dev[:, None]
    else:
        yaw_dev = knot_yaw_deviation(ctx, ctx.yaw_deviation_nodes)
        out = (const + cp.multiply(coef[:, :, 2], _columns(diff @ yaw_dev, k))
               + cp.multiply(gcoef[:, :, 2], _columns(yaw_dev, k)))
        tilt = ctx.tilt_deviation
    if tilt is not None:
        for j in range(2):
            out = (out + cp.multiply(coef[:, :, j], _columns(diff @ tilt[:, j], k))
                   + cp.multiply(gcoef[:, :, j], _columns(tilt[:, j], k)))
    return out


def _columns(x, k: int):  # type: ignore[no-untyped-def]
    """(K,) expression repeated into (K,3) columns."""
    return cp.reshape(x, (k, 1), order="C") @ np.ones((1, 3))


def _largest_inertia_kgm2(robot) -> float:  # type: ignore[no-untyped-def]
    return float(np.max(np.linalg.eigvalsh(np.asarray(robot.inertia_kgm2, float))))


def rotation_tolerance(robot) -> float:  # type: ignore[no-untyped-def]
    """|k − I ω| allowed by the model, N·m·s (see :data:`ROTATION_CONSISTENCY_RAD_S`)."""
    return ROTATION_CONSISTENCY_RAD_S * _largest_inertia_kgm2(robot)


UNTIED_NMS_FACTOR = 10.0  # a knot without the tie: |k − I ω| within this × the |k| bound, far above any the plan has


def rotation_tolerances(ctx: ModelContext) -> np.ndarray:
    """(K,3) |k − I ω| allowed at each knot and component, N·m·s: :func:`rotation_tolerance`; at knot 0 of a
    plan from a state none when it gives its angular velocity, else :data:`START_ROTATION_CONSISTENCY_RAD_S` ×
    the largest principal inertia; none at the last knot of a plan that rejoins another."""
    robot = ctx.problem.robot
    tol = np.full((ctx.n_knots, 3), rotation_tolerance(robot))
    state = ctx.problem.start_state
    if state is not None and state.angular_velocity_rad_s is not None and not ctx.problem.start_seam:
        tol[0] = UNTIED_NMS_FACTOR * angular_momentum_bound(ctx)  # the state's own (see above)
    elif state is not None:
        tol[0] = START_ROTATION_CONSISTENCY_RAD_S * _largest_inertia_kgm2(robot)
    if ctx.problem.end_state is not None:
        # the last knot of a plan that rejoins another is that plan's knot, with its k and its
        # orientation (planner.rejoin); its I ω there takes the central difference to the knot after
        # it, which this plan does not have (its one-sided difference sees a yaw held constant
        # over the final phase): no tie there, the stitched plan is verified as a whole
        tol[-1] = UNTIED_NMS_FACTOR * angular_momentum_bound(ctx)
    return tol


def angular_momentum_bound(ctx: ModelContext) -> float:
    """|k| bound in N·m·s: the body's inertia times 0.5 rad/s, plus the reference rotation's I ω."""
    inertia = np.asarray(ctx.problem.robot.inertia_kgm2)
    const = body_momentum_terms(ctx)[0]
    start = float(np.max(np.abs(initial_angular_momentum(ctx))))
    return float(0.5 * np.max(np.diag(inertia)) + max(np.max(np.abs(const)), start))


def add_angular_dynamics(ctx: ModelContext, trust_region_m: float = 0.05) -> None:
    """Linearized k̇ = Σ (p − r) × λ with Parameters for the linearization point."""
    sch = ctx.schedule
    k = sch.n_knots
    cons = ctx.constraints
    ang = cp.Variable((k, 3), name="angular_momentum")
    rate = cp.Variable((k, 3), name="angular_momentum_rate")
    ctx.ang_mom, ctx.ang_rate = ang, rate
    dt = sch.dt[:, None]
    cons.append(ang[1:] == ang[:-1] + cp.multiply(dt, rate[:-1]))
    bound = angular_momentum_bound(ctx)
    cons += [ang[0] == initial_angular_momentum(ctx), ang[k - 1] == final_angular_momentum(ctx)] + abs_le(ang, bound)
    body = body_angular_momentum(ctx)
    ctx.extra["body_angular_momentum"] = body
    cons += abs_le(ang - body, rotation_tolerances(ctx))
    lin = 0
    d0s, l0s = [], []
    for leg in range(4):
        d0 = cp.Parameter((k, 3), name=f"lever0_{leg}")
        l0 = cp.Parameter((k, 3), name=f"force0_{leg}")
        c0 = cp.Parameter((k, 3), name=f"cross0_{leg}")
        d0s.append(d0)
        l0s.append((l0, c0))
        lever = ctx.feet(leg) - ctx.com
        lin = lin + cross(d0, ctx.forces[leg]) + cross(lever, l0) - c0
    # elastic linearization: a slack on the linearized rate keeps every SCP iterate feasible
    # (the MILP's point can be far from rotational consistency); its exact L1 penalty drives it
    # to zero, and the driver accepts a plan only when the exact residual, which includes the
    # slack, is below tolerance
    slack = cp.Variable((k, 3), name="angular_rate_slack")
    cons.append(rate == lin + slack)
    ctx.extra["angular_slack"] = slack
    tr_f = cp.Parameter(ctx.foothold_var.shape, name="foothold0") if ctx.foothold_var.shape[0] else None
    tr_c = cp.Parameter((k, 3), name="com0_lin")
    rho = cp.Parameter(nonneg=True, name="trust_radius", value=trust_region_m)
    if tr_f is not None:
        cons += abs_le(ctx.foothold_var - tr_f, rho)
    cons += abs_le(ctx.com - tr_c, rho)
    ctx.params.update(lever0=d0s, force0=l0s, foothold0=tr_f, com0=tr_c, trust_radius=rho)


def set_linearization(ctx: ModelContext, feet: list[np.ndarray], com: np.ndarray,
                      forces: list[np.ndarray], footholds: np.ndarray) -> None:
    """Set the linearization point (feet per leg (K,3), com (K,3), forces per leg (K,3))."""
    for leg in range(4):
        d0 = feet[leg] - com
        ctx.params["lever0"][leg].value = d0
        l0, c0 = ctx.params["force0"][leg]
        l0.value = forces[leg]
        c0.value = cross(d0, forces[leg])
    if ctx.params["foothold0"] is not None:
        ctx.params["foothold0"].value = footholds
    ctx.params["com0"].value = com


def exact_rate(feet: list[np.ndarray], com: np.ndarray, forces: list[np.ndarray]) -> np.ndarray:
    """Σ (p_l − r) × λ_l at every knot, N·m."""
    return np.sum([cross(feet[leg] - com, forces[leg]) for leg in range(4)], axis=0)


# Clarabel settings of the force polish (the conic stage's linearization solves use these with a
# looser duality gap, planner.stages.conic.SCP_CLARABEL_SETTINGS): no iterative refinement of
# the KKT solves (about half of each interior-point iteration's time; the regularized steps
# converge in as many iterations) and gap / feasibility tolerances of 1e-6 / 1e-7 instead of
# 1e-8 (two to three iterations fewer), far below the planner's own (the angular residual's
# 1e-3 m·g·h; every plan is verified independently).
# The polish keeps the 1e-6 gap: with 1e-4 it saved one to four of its ~18 iterations, but left
# forces of ~3e-8 N on swing feet and a body-rotation error 2e-4 above its bound (Go1 trot on a
# 12° ramp), where the tests hold these to 1e-8 N and 1e-5.
CLARABEL_SETTINGS: dict[str, object] = {"iterative_refinement_enable": False, "tol_gap_abs": 1e-6,
                                      "tol_gap_rel": 1e-6, "tol_feas": 1e-7}


def polish_forces(ctx: ModelContext, feet: list[np.ndarray], com: np.ndarray, acc: np.ndarray,
                  normals: np.ndarray, friction: np.ndarray,
                  orientation: dict[str, np.ndarray], sway: bool = True,
                  swing_reach: bool = True) -> dict[str, Any] | None:
    """Forces and angular momentum for a fixed motion, with exact angular dynamics.

    With the feet p_l and the CoM r fixed (the last SCP iterate), k̇ = Σ (p_l − r) × λ_l is
    linear in the forces, so one conic solve gives forces whose angular dynamics hold to the
    solver's precision: Σ λ = m (r̈ − g), λ in the exact friction cones with the margin α,
    the approximate torque limits, k(0) = k(T) = 0 and |k| bounded. Costs as in the conic
    stage restricted to these variables (force magnitude, angular momentum, −α; the same
    :func:`planner.model.costs.conic_cost_terms` as the model).

    Args:
        feet: per leg (K,3) foot positions (m); com, acc: (K,3) CoM position (m) and acceleration (m/s²).
        normals: (4,K,3) unit normal of the surface under each stance foot; friction: (4,K) μ.
        orientation: the last iterate's ``yaw_deviation_nodes`` (N_t+1,), ``cos_nodes``,
            ``sin_nodes`` (N_t+1,) and ``tilt`` (K,2). The yaw stays fixed; the body sway
            (roll and pitch deviation) is re-solved with the forces, within its bounds and the
            stance feet's reach polytopes (linear in it once the motion is fixed), so that k
            stays within :func:`rotation_tolerance` of the body's I ω as in the conic stage:
            with two feet down, the motion alone fixes k̇ about the line through them.
        sway: re-solve the body sway (False: keep the iterate's; cheaper, enough with three
            or more feet down).
        swing_reach: keep the re-solved sway within reach of the swing points as the model does
            (:func:`planner.model.swing.swing_reach_points`), not only of the stance feet.

    Returns forces (4,K,3), margin (K,), ang and rate (K,3), tilt (K,2) when re-solved, and
    ``cost``: the polish's cost terms (:meth:`planner.model.costs.ConicCost.values`); None
    when the fixed motion admits no such forces (the SCP iterate is kept then).
    """
    sch = ctx.schedule
    k = sch.n_knots
    m = ctx.mass
    w = ctx.problem.options.weights
    contact = np.asarray(ctx.contact) > 0.5
    forces = [cp.Variable((k, 3), name=f"polish_force_{leg}") for leg in range(4)]
    margin = cp.Variable(k, name="polish_margin")
    ang = cp.Variable((k, 3), name="polish_angular_momentum")
    cons: list = [margin >= friction_module.min_margin_n(m), margin <= m * 9.81]  # type: ignore[type-arg]
    cons.append(sum(forces) == m * (acc - GRAVITY[None, :]))  # type: ignore[arg-type]
    # Σ (p_l − r) × λ_l as one sparse map per leg: row k applies [d_k]× = (−[d_k]×)ᵀ to λ_k
    rate = sum(cp.reshape(block_map(-_skew(feet[leg] - com)) @ flat(forces[leg]), (k, 3), order="C")
               for leg in range(4))
    dt = sch.dt[:, None]
    bound = angular_momentum_bound(ctx)
    cons += [ang[1:] == ang[:-1] + cp.multiply(dt, rate[:-1]), ang[0] == initial_angular_momentum(ctx),  # type: ignore[index]
             ang[k - 1] == final_angular_momentum(ctx)]
    tilt = None
    if ctx.tilt_deviation is not None and sway:
        from . import kinematics, yaw
        from .swing import swing_reach_points

        tilt = cp.Variable((k, 2), name="polish_tilt")
        cons += [tilt[0] == ctx.start_deviation[:2]] + abs_le(tilt, float(ctx.problem.options.max_tilt_deviation_rad))
        cons += yaw.end_tilt(ctx, tilt)
        cons += yaw.tilt_acceleration_bound(tilt, sch.time, ctx.problem.options.tilt_acceleration_rad_s2)
        # forward differences: a central-difference bound leaves knot-to-knot zig-zag free
        cons += abs_le(cp.multiply(1.0 / sch.dt[:, None], cp.diff(tilt, axis=0)), yaw.TILT_RATE_BOUND_RAD_S)
        dt_max = float(ctx.problem.options.max_tilt_deviation_rad)
        footholds = np.asarray(ctx.footholds.value, float)
        for leg in range(4):
            rows = kinematics.reach_knots(ctx, leg)
            points = feet[leg][rows]
            # and the swing points the model keeps within reach (planner.model.swing), so that the
            # re-solved sway is a motion of the model: a plan replanned about its own reference
            # (planner.solve.replan) then finds its own motion feasible
            swing_points = swing_reach_points(ctx, leg, footholds) if swing_reach else None
            if swing_points is not None:
                points = np.vstack([points, swing_points[0]])
                rows = np.concatenate([rows, swing_points[1]])
            if len(rows):
                lhs, rhs = kinematics.sway_rows(ctx, leg, points, rows, com, orientation["cos_nodes"],
                                                orientation["sin_nodes"], tilt, dt_max)
                if lhs is not None:
                    cons.append(lhs <= rhs)
    body_momentum = body_angular_momentum(ctx, orientation["yaw_deviation_nodes"],
                                          tilt if tilt is not None else orientation["tilt"])
    cons += abs_le(ang, bound) + abs_le(ang - body_momentum, rotation_tolerances(ctx))
    for leg in range(4):
        f = forces[leg]
        swing = np.nonzero(~contact[:, leg])[0]
        if len(swing):
            cons.append(f[swing] == 0)
        rows = np.nonzero(contact[:, leg])[0]
        # the same torque limits as the model (nominal Jacobian, or the repair's per-knot ones), at
        # the stance knots: a swing foot's force is zero, so are its torques
        if len(rows):
            tau_max = np.tile(torque.torque_bounds(ctx, leg), (len(rows), 1))
            cons += abs_le(torque.torque_rows(ctx, leg, f)[rows], tau_max)
        keys = {tuple(np.round(normals[leg, kk], 9)) + (round(float(friction[leg, kk]), 9),) for kk in rows}
        for key in keys:
            n, mu = np.asarray(key[:3]), key[3]
            use = rows[np.all(np.isclose(normals[leg, rows], n, atol=1e-8), axis=1)
                       & np.isclose(friction[leg, rows], mu)]
            fr = f[use]
            cons.append(friction_module.tangential_norm(fr, n) <= mu * (fr @ n - margin[use]))
    # the conic stage's cost (planner.model.costs.conic_cost_terms) restricted to the polish's
    # variables: the acceleration and goal terms depend on the fixed motion only (constants here,
    # left out) and the exact angular dynamics need no slack
    cost = costs.conic_cost_terms(w, m, forces=forces, angular_error=ang - body_momentum, margin=margin)
    prob = cp.Problem(cp.Minimize(cost.total()), cons)
    try:
        # no parameters: skip the DPP analysis; at most the seconds left of a plan's total time limit
        with deadline.solver_warnings():
            prob.solve(solver="CLARABEL", ignore_dpp=True, **CLARABEL_SETTINGS, **deadline.clarabel_options())
    except cp.error.SolverError:
        return None
    if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        return None
    rate_v = exact_rate(feet, com, [np.asarray(f.value) for f in forces])
    out: dict[str, Any] = {"forces": np.stack([np.asarray(f.value) for f in forces]),
                           "margin": np.asarray(margin.value), "ang": np.asarray(ang.value), "rate": rate_v,
                           "cost": cost.values()}
    if tilt is not None:
        out["tilt"] = np.asarray(tilt.value)
    return out


def _mccormick(cons: list, a, b, lo_a: np.ndarray, hi_a: np.ndarray,  # type: ignore[no-untyped-def, type-arg]
               lo_b_in: np.ndarray | float, hi_b_in: float, name: str) -> cp.Variable:
    """w ≈ a·b by its McCormick envelope (a ∈ [lo_a, hi_a], b ∈ [lo_b, hi_b], per row)."""
    w = cp.Variable(a.shape[0], name=name)
    lo_b = np.broadcast_to(np.asarray(lo_b_in, float), lo_a.shape)
    hi_b = np.broadcast_to(np.asarray(hi_b_in, float), lo_a.shape)
    cons += [
        w >= cp.multiply(lo_a, b) + cp.multiply(lo_b, a) - lo_a * lo_b,
        w >= cp.multiply(hi_a, b) + cp.multiply(hi_b, a) - hi_a * hi_b,
        w <= cp.multiply(hi_a, b) + cp.multiply(lo_b, a) - hi_a * lo_b,
        w <= cp.multiply(lo_a, b) + cp.multiply(hi_b, a) - lo_a * hi_b,
    ]
    return w


def add_angular_mccormick(ctx: ModelContext) -> None:
    """MILP-stage relaxation of k̇ = Σ (p − r) × λ with McCormick envelopes.

    In each knot's reference frame (cross products commute with rotations), the lever
    p − r of a stance foot lies in the bounding box of its reach polytope (widened by
    the yaw deviation) and each force component in [−f_max, f_max] (along the base z
    axis [−f_max·sin(tilt), f_max]);
    each of the six lever × force products per stance foot and knot gets the four
    McCormick inequalities. k integrates k̇, starts and ends at zero and is bounded as
    in the conic stage. Fixed gaits only.
    """
    from .kinematics import lever_bounds

    sch = ctx.schedule
    k = sch.n_knots
    cons = ctx.constraints
    lo_d, hi_d = lever_bounds(ctx)
    rot = ctx.ref_rotations()
    fmax = friction_module.force_bound(ctx)
    contact = np.asarray(ctx.contact) > 0.5
    rate_terms: list = [0, 0, 0]  # type: ignore[type-arg]
    for leg in range(4):
        rows = np.nonzero(contact[:, leg])[0]
        if len(rows) == 0:
            continue
        lever = in_frames(ctx.feet(leg) - ctx.com, rot)[rows]  # reference-frame components
        force = in_frames(ctx.forces[leg], rot)[rows]
        # the ground pushes up: the force's component along the base z axis is at least
        # −f_max·sin(tilt) when the base is tilted from the vertical
        tilt = np.arccos(np.clip(rot[rows, 2, 2], -1.0, 1.0))
        f_lo_z = -fmax * np.sin(tilt)
        n = len(rows)

        prod = {}
        for i, j in ((1, 2), (2, 1), (2, 0), (0, 2), (0, 1), (1, 0)):
            flo, fhi = (f_lo_z, fmax) if j == 2 else (np.full(n, -fmax), fmax)
            prod[i, j] = _mccormick(cons, lever[:, i], force[:, j], np.full(n, lo_d[leg, i]),
                                    np.full(n, hi_d[leg, i]), flo, fhi, f"lever{i}_force{j}_{leg}")
        sel = np.zeros((k, n))
        sel[rows, np.arange(n)] = 1.0
        rate_terms[0] = rate_terms[0] + sel @ (prod[1, 2] - prod[2, 1])
        rate_terms[1] = rate_terms[1] + sel @ (prod[2, 0] - prod[0, 2])
        rate_terms[2] = rate_terms[2] + sel @ (prod[0, 1] - prod[1, 0])
    rate_ref = cp.vstack(rate_terms).T  # reference frame
    # back to world axes (R_ref is data): rate_world,k = R_ref,k rate_ref,k
    rate = in_frames(rate_ref, np.transpose(rot, (0, 2, 1)))
    ang = cp.Variable((k, 3), name="angular_momentum_milp")
    dt = sch.dt[:, None]
    cons.append(ang[1:] == ang[:-1] + cp.multiply(dt, rate[:-1]))
    cons += [ang[0] == initial_angular_momentum(ctx), ang[k - 1] == final_angular_momentum(ctx)]
    cons += abs_le(ang, angular_momentum_bound(ctx))
    body = body_angular_momentum(ctx)
    ctx.extra["body_angular_momentum"] = body
    cons += abs_le(ang - body, rotation_tolerances(ctx))
    ctx.extra["milp_angular_momentum"] = ang
