"""Centroidal dynamics (eq. 9): m r̈ = m g + Σ λ_l,  k̇ = Σ (p_l − r) × λ_l.

Linear part, both stages: CoM position, velocity and acceleration at every
knot, integrated with constant acceleration between knots
(r⁺ = r + Δt ṙ + Δt²/2 r̈, ṙ⁺ = ṙ + Δt r̈), velocity and acceleration bounds in
the reference-yaw frame, start at rest in the nominal stance, end at rest
within ``goal_tolerance_m`` of the goal.

Angular part (conic stage): angular momentum k about the CoM with
k⁺ = k + Δt k̇, k(0) = 0, k(T) = 0, |k| bounded. The bilinear cross products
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

import cvxpy as cp
import numpy as np

from . import friction as friction_module
from . import torque
from .context import GRAVITY, ModelContext, abs_le
from .kinematics import ref_rotation3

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
    r3 = ref_rotation3(ctx.yaw_ref)
    cons += abs_le(vel @ r3, np.tile(vmax, (k, 1))) + abs_le(acc @ r3, np.tile(amax, (k, 1)))
    assert ctx.initial_feet is not None
    com0 = np.array([*ctx.problem.start.xy, ctx.initial_feet[:, 2].mean() + ctx.problem.robot.com_height_m])
    ctx.extra["com0"] = com0
    cons += [com[0] == com0, vel[0] == 0, vel[k - 1] == 0, acc[k - 1] == 0]
    goal = np.asarray(ctx.problem.goal.xy)
    tol = ctx.problem.options.goal_tolerance_m / math.sqrt(2)
    cons += abs_le(com[k - 1, :2] - goal, tol)


def angular_momentum_bound(ctx: ModelContext) -> float:
    """|k| bound in N·m·s: the body's inertia times 0.5 rad/s."""
    inertia = np.asarray(ctx.problem.robot.inertia_kgm2)
    return float(0.5 * np.max(np.diag(inertia)))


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
    cons += [ang[0] == 0, ang[k - 1] == 0] + abs_le(ang, bound)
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
    return sum(cross(feet[leg] - com, forces[leg]) for leg in range(4))  # type: ignore[no-any-return]


def polish_forces(ctx: ModelContext, feet: list[np.ndarray], com: np.ndarray, acc: np.ndarray,
                  normals: np.ndarray, friction: np.ndarray) -> dict[str, np.ndarray] | None:
    """Forces and angular momentum for a fixed motion, with exact angular dynamics.

    With the feet p_l and the CoM r fixed (the last SCP iterate), k̇ = Σ (p_l − r) × λ_l is
    linear in the forces, so one conic solve gives forces whose angular dynamics hold to the
    solver's precision: Σ λ = m (r̈ − g), λ in the exact friction cones with the margin α,
    the approximate torque limits, k(0) = k(T) = 0 and |k| bounded. Costs as in the conic
    stage restricted to these variables (force magnitude, angular momentum, −α).

    Args:
        feet: per leg (K,3) foot positions (m); com, acc: (K,3) CoM position (m) and acceleration (m/s²).
        normals: (4,K,3) unit normal of the surface under each stance foot; friction: (4,K) μ.

    Returns None when the fixed motion admits no such forces (the SCP iterate is kept then).
    """
    sch = ctx.schedule
    k = sch.n_knots
    m = ctx.mass
    w = ctx.problem.options.weights
    contact = np.asarray(ctx.contact) > 0.5
    forces = [cp.Variable((k, 3), name=f"polish_force_{leg}") for leg in range(4)]
    margin = cp.Variable(k, name="polish_margin")
    ang = cp.Variable((k, 3), name="polish_angular_momentum")
    cons: list = [margin >= 0, margin <= m * 9.81]  # type: ignore[type-arg]
    cons.append(sum(forces) == m * (acc - GRAVITY[None, :]))  # type: ignore[arg-type]
    rate = sum(cross(feet[leg] - com, forces[leg]) for leg in range(4))
    dt = sch.dt[:, None]
    bound = angular_momentum_bound(ctx)
    cons += [ang[1:] == ang[:-1] + cp.multiply(dt, rate[:-1]), ang[0] == 0, ang[k - 1] == 0]  # type: ignore[index]
    cons += abs_le(ang, bound)
    for leg in range(4):
        f = forces[leg]
        swing = np.nonzero(~contact[:, leg])[0]
        if len(swing):
            cons.append(f[swing] == 0)
        # the same torque limits as the model (nominal Jacobian, or the repair's per-knot ones)
        cons += abs_le(torque.torque_rows(ctx, leg, f), np.tile(torque.torque_bounds(ctx, leg), (k, 1)))
        rows = np.nonzero(contact[:, leg])[0]
        keys = {tuple(np.round(normals[leg, kk], 9)) + (round(float(friction[leg, kk]), 9),) for kk in rows}
        for key in keys:
            n, mu = np.asarray(key[:3]), key[3]
            use = rows[np.all(np.isclose(normals[leg, rows], n, atol=1e-8), axis=1)
                       & np.isclose(friction[leg, rows], mu)]
            fr = f[use]
            cons.append(friction_module.tangential_norm(fr, n) <= mu * (fr @ n - margin[use]))
    mg = m * 9.81
    objective = (w.force / mg * sum(cp.sum_squares(f) for f in forces) + w.angular_momentum * cp.sum_squares(ang)
                 - w.margin * cp.sum(margin) - w.min_margin * cp.min(margin))
    prob = cp.Problem(cp.Minimize(objective), cons)
    try:
        prob.solve(solver="CLARABEL")
    except cp.error.SolverError:
        return None
    if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        return None
    rate_v = exact_rate(feet, com, [np.asarray(f.value) for f in forces])
    return {"forces": np.stack([np.asarray(f.value) for f in forces]), "margin": np.asarray(margin.value),
            "ang": np.asarray(ang.value), "rate": rate_v}


def _mccormick(cons: list, a, b, lo_a: np.ndarray, hi_a: np.ndarray,  # type: ignore[no-untyped-def, type-arg]
               lo_b: float, hi_b: float, name: str) -> cp.Variable:
    """w ≈ a·b by its McCormick envelope (a ∈ [lo_a, hi_a] per row, b ∈ [lo_b, hi_b])."""
    w = cp.Variable(a.shape[0], name=name)
    cons += [
        w >= cp.multiply(lo_a, b) + a * lo_b - lo_a * lo_b,
        w >= cp.multiply(hi_a, b) + a * hi_b - hi_a * hi_b,
        w <= cp.multiply(hi_a, b) + a * lo_b - hi_a * lo_b,
        w <= cp.multiply(lo_a, b) + a * hi_b - lo_a * hi_b,
    ]
    return w


def add_angular_mccormick(ctx: ModelContext) -> None:
    """MILP-stage relaxation of k̇ = Σ (p − r) × λ with McCormick envelopes.

    In the reference-yaw frame (cross products commute with rotations), the lever
    p − r of a stance foot lies in its kinematic box (centre ± half-width, widened by
    the yaw range) and each force component in [−f_max, f_max] (vertical [0, f_max]);
    each of the six lever × force products per stance foot and knot gets the four
    McCormick inequalities. k integrates k̇, starts and ends at zero and is bounded as
    in the conic stage. Fixed gaits only.
    """
    from .kinematics import constraint_boxes

    sch = ctx.schedule
    k = sch.n_knots
    cons = ctx.constraints
    centre, half = constraint_boxes(ctx)
    ylo, yhi = ctx.yaw_range
    delta = max(abs(ylo - ctx.yaw_ref), abs(yhi - ctx.yaw_ref))
    r3 = ref_rotation3(ctx.yaw_ref)
    fmax = friction_module.force_bound(ctx)
    contact = np.asarray(ctx.contact) > 0.5
    rate_terms: list = [0, 0, 0]  # type: ignore[type-arg]
    for leg in range(4):
        rows = np.nonzero(contact[:, leg])[0]
        if len(rows) == 0:
            continue
        lever = ((ctx.feet(leg) - ctx.com) @ r3)[rows]  # ref-frame components
        force = (ctx.forces[leg] @ r3)[rows]
        widen = np.linalg.norm(centre[leg, :2]) * math.sin(delta) + 1e-3
        lo_d = centre[leg] - half[leg] - np.array([widen, widen, 0.0])
        hi_d = centre[leg] + half[leg] + np.array([widen, widen, 0.0])
        f_lo = [-fmax, -fmax, 0.0]
        n = len(rows)

        prod = {(i, j): _mccormick(cons, lever[:, i], force[:, j], np.full(n, lo_d[i]), np.full(n, hi_d[i]),
                                   f_lo[j], fmax, f"lever{i}_force{j}_{leg}")
                for i, j in ((1, 2), (2, 1), (2, 0), (0, 2), (0, 1), (1, 0))}
        sel = np.zeros((k, n))
        sel[rows, np.arange(n)] = 1.0
        rate_terms[0] = rate_terms[0] + sel @ (prod[1, 2] - prod[2, 1])
        rate_terms[1] = rate_terms[1] + sel @ (prod[2, 0] - prod[0, 2])
        rate_terms[2] = rate_terms[2] + sel @ (prod[0, 1] - prod[1, 0])
    ang = cp.Variable((k, 3), name="angular_momentum_milp")
    rate = cp.vstack(rate_terms).T  # ref frame
    dt = sch.dt[:, None]
    cons.append(ang[1:] == ang[:-1] + cp.multiply(dt, rate[:-1]))
    cons += [ang[0] == 0, ang[k - 1] == 0] + abs_le(ang, angular_momentum_bound(ctx))
    ctx.extra["milp_angular_momentum"] = ang
