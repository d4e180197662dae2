"""Costs (eq. 1–3): smooth CoM motion, small forces, large margin, early finish, reach the goal.

MILP stage (HiGHS accepts only linear objectives): L1 surrogates,
  q_a Σ|r̈| + q_f Σ|λ| − q_α Σα + q_t Σ_j j·T_j + q_g |r_T − r_G|₁ + q_ψ |ψ_T − ψ_G|.
Conic stage: the paper's quadratic forms,
  q_a Σ‖r̈‖² + q_f/(m g) Σ‖λ‖² + q_k Σ‖k − Iω‖² − q_α Σα + q_g ‖r_T − r_G‖² + q_ψ (ψ_T − ψ_G)².
Weights are ``Options.weights`` (see :class:`planner.problem.Weights` for units).
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np

from .context import ModelContext

# penalty per unit of angular-rate slack relative to m·g·h (dimensionless): large against the
# other terms, so the slack is zero whenever the linearized dynamics can be met
ANGULAR_SLACK_WEIGHT = 1.0e4


def add_costs(ctx: ModelContext) -> cp.Expression:
    w = ctx.problem.options.weights
    k = ctx.n_knots
    goal = np.asarray(ctx.problem.goal.xy)
    goal_yaw = float(ctx.extra["goal_yaw"])  # the goal yaw taken the shortest way round
    mg = ctx.mass * 9.81
    terms = []
    if ctx.stage == "milp":
        terms.append(w.com_acceleration * cp.sum(cp.abs(ctx.acc)))
        terms.append(w.force * sum(cp.sum(cp.abs(f)) for f in ctx.forces))
        terms.append(-w.margin * cp.sum(ctx.margin))
        terms.append(w.goal * cp.sum(cp.abs(ctx.com[k - 1, :2] - goal)))
        terms.append(w.goal_yaw * cp.abs(ctx.yaw_nodes[-1] - goal_yaw))
        slot_index = np.arange(1, ctx.schedule.n_slots + 1)
        if ctx.is_free():
            terms.append(w.time * cp.sum(slot_index @ ctx.swing))
        else:  # constant for a fixed gait; kept so objectives of all gaits compare
            terms.append(cp.Constant(w.time * float(np.sum(slot_index @ ctx.swing))))
    else:
        terms.append(w.com_acceleration * cp.sum_squares(ctx.acc))
        terms.append(w.force / mg * sum(cp.sum_squares(f) for f in ctx.forces))
        ang = ctx.ang_mom if ctx.ang_mom is not None else ctx.extra.get("milp_angular_momentum")
        if ang is not None:  # the part of k that the body's rotation does not explain
            terms.append(w.angular_momentum * cp.sum_squares(ang - ctx.extra["body_angular_momentum"]))
        terms.append(-w.margin * cp.sum(ctx.margin))
        if w.min_margin:
            terms.append(-w.min_margin * cp.min(ctx.margin))
        terms.append(w.goal * cp.sum_squares(ctx.com[k - 1, :2] - goal))
        terms.append(w.goal_yaw * cp.square(ctx.yaw_nodes[-1] - goal_yaw))
        slack = ctx.extra.get("angular_slack")
        if slack is not None:  # exact penalty of the elastic angular dynamics, per N·m of slack
            h = ctx.problem.robot.com_height_m
            terms.append(ANGULAR_SLACK_WEIGHT / (mg * h) * cp.sum(cp.abs(slack)))
    ctx.costs = terms
    return cp.sum(cp.hstack(terms)) if len(terms) > 1 else terms[0]
