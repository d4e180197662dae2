"""Costs (eq. 1–3): smooth CoM motion, small forces, large margin, early finish, reach the goal.

MILP stage (HiGHS accepts only linear objectives): L1 surrogates,
  q_a Σ|r̈| + q_f Σ|λ| − q_α Σα + q_t Σ_j j·T_j + q_g |r_T − r_G|₁ + q_ψ |ψ_T − ψ_G|.
Conic stage: the paper's quadratic forms,
  q_a Σ‖r̈‖² + q_f/(m g) Σ‖λ‖² + q_k Σ‖k − Iω‖² − q_α Σα − q_min min α + q_g ‖r_T − r_G‖²
  + q_ψ (ψ_T − ψ_G)² (+ the exact penalty of the angular-rate slack),
written once, in :func:`conic_cost_terms`: the conic and MISOCP models, the force polish
(:func:`planner.model.dynamics.polish_forces`) and the plan's evaluation
(:func:`planner.reference.conic_objective`) all take it from there.
Weights are ``Options.weights`` (see :class:`planner.problem.Weights` for units).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

import cvxpy as cp
import numpy as np

from .context import ModelContext

if TYPE_CHECKING:
    from ..problem import Weights

# penalty per unit of angular-rate slack relative to m·g·h (dimensionless): large against the
# other terms, so the slack is zero whenever the linearized dynamics can be met
ANGULAR_SLACK_WEIGHT = 1.0e4
GRAVITY_M_S2 = 9.81  # the m·g of the force term's normalization


def _is_expr(x: Any) -> bool:
    return isinstance(x, cp.Expression)


def _sum_squares(x: Any) -> Any:
    return cp.sum_squares(x) if _is_expr(x) else float(np.sum(np.square(np.asarray(x, float))))


def _sum(x: Any) -> Any:
    return cp.sum(x) if _is_expr(x) else float(np.sum(np.asarray(x, float)))


def _min(x: Any) -> Any:
    return cp.min(x) if _is_expr(x) else float(np.min(np.asarray(x, float)))


def _sum_abs(x: Any) -> Any:
    return cp.sum(cp.abs(x)) if _is_expr(x) else float(np.sum(np.abs(np.asarray(x, float))))


def _square(x: Any) -> Any:
    return cp.square(x) if _is_expr(x) else float(np.square(float(x)))


@dataclass(frozen=True)
class ConicCost:
    """The conic stage's objective term by term, each a cvxpy expression or a float.

    A term is None when it is not part of the sum (its pieces were not given, or its weight
    is zero for ``min_margin``). Units: every term is in the objective's units (weights × the
    squared or plain quantity, see :class:`planner.problem.Weights`).

    Attributes:
        acceleration: q_a Σ_k ‖r̈_k‖², r̈ in m/s².
        force: q_f/(m g) Σ_{l,k} ‖λ_lk‖², λ in N.
        angular_momentum: q_k Σ_k ‖k_k − I_k ω_k‖², in (N·m·s)².
        margin: −q_α Σ_k α_k, α in N.
        min_margin: −q_min min_k α_k, N.
        goal: q_g ‖r_T,xy − r_G‖², m².
        goal_yaw: q_ψ (ψ_T − ψ_G)², rad².
        angular_slack: ANGULAR_SLACK_WEIGHT/(m g h) Σ |s|, s the angular-rate slack in N·m.
    """

    acceleration: Any = None
    force: Any = None
    angular_momentum: Any = None
    margin: Any = None
    min_margin: Any = None
    goal: Any = None
    goal_yaw: Any = None
    angular_slack: Any = None

    def terms(self) -> list[Any]:
        """The present terms in a fixed order (the order of the attributes)."""
        return [t for t in (getattr(self, f.name) for f in fields(self)) if t is not None]

    def total(self) -> Any:
        """The sum of the present terms: a cvxpy expression if any term is one, else a float."""
        terms = self.terms()
        if not any(_is_expr(t) for t in terms):
            return float(sum(terms))
        return cp.sum(cp.hstack(terms)) if len(terms) > 1 else terms[0]

    def values(self) -> dict[str, float]:
        """Each present term's number (an expression's value after a solve)."""
        out = {}
        for f in fields(self):
            t = getattr(self, f.name)
            if t is not None:
                out[f.name] = float(t.value) if _is_expr(t) else float(t)
        return out


def conic_cost_terms(weights: Weights, mass_kg: float, *, acc: Any = None, forces: Any = None,
                     angular_error: Any = None, margin: Any = None, com_final_xy: Any = None,
                     goal_xy: Any = None, yaw_final: Any = None, goal_yaw: float | None = None,
                     angular_slack: Any = None, com_height_m: float | None = None) -> ConicCost:
    """The conic stage's cost of the given pieces (cvxpy expressions or numbers, mixed freely).

    Args:
        weights: the cost weights.
        mass_kg: robot mass plus payload, kg (normalizes the force term by m g).
        acc: (K,3) CoM acceleration r̈, m/s².
        forces: per leg (K,3) ground reaction forces λ (a list, or a (4,K,3) array), N.
        angular_error: (K,3) k − I ω, the angular momentum the body's rotation does not explain, N·m·s.
        margin: (K,) friction-cone margin α, N.
        com_final_xy, goal_xy: (2,) final CoM and goal position, m (both or neither).
        yaw_final, goal_yaw: final body yaw and goal yaw (unwrapped to the start's side), rad.
        angular_slack: (K,3) slack of the linearized angular dynamics, N·m; needs ``com_height_m``.

    A piece left None leaves its term out (None in the result): the force polish, with the
    motion fixed, passes only the forces, the angular error and the margin.
    """
    w = weights
    mg = mass_kg * GRAVITY_M_S2
    out: dict[str, Any] = {}
    if acc is not None:
        out["acceleration"] = w.com_acceleration * _sum_squares(acc)
    if forces is not None:
        out["force"] = w.force / mg * sum(_sum_squares(f) for f in forces)
    if angular_error is not None:
        out["angular_momentum"] = w.angular_momentum * _sum_squares(angular_error)
    if margin is not None:
        out["margin"] = -w.margin * _sum(margin)
        if w.min_margin:
            out["min_margin"] = -w.min_margin * _min(margin)
    if com_final_xy is not None:
        final = com_final_xy if _is_expr(com_final_xy) else np.asarray(com_final_xy, float)
        out["goal"] = w.goal * _sum_squares(final - np.asarray(goal_xy, float))
    if yaw_final is not None:
        assert goal_yaw is not None
        out["goal_yaw"] = w.goal_yaw * _square(yaw_final - goal_yaw)
    if angular_slack is not None:
        assert com_height_m is not None
        out["angular_slack"] = ANGULAR_SLACK_WEIGHT / (mg * com_height_m) * _sum_abs(angular_slack)
    return ConicCost(**out)


def add_costs(ctx: ModelContext) -> cp.Expression:
    w = ctx.problem.options.weights
    k = ctx.n_knots
    goal = np.asarray(ctx.problem.goal.xy)
    goal_yaw = float(ctx.extra["goal_yaw"])  # the goal yaw taken the shortest way round
    if ctx.stage == "milp":
        terms = [w.com_acceleration * cp.sum(cp.abs(ctx.acc)),
                 w.force * sum(cp.sum(cp.abs(f)) for f in ctx.forces),
                 -w.margin * cp.sum(ctx.margin),
                 w.goal * cp.sum(cp.abs(ctx.com[k - 1, :2] - goal)),
                 w.goal_yaw * cp.abs(ctx.yaw_nodes[-1] - goal_yaw)]
        slot_index = np.arange(1, ctx.schedule.n_slots + 1)
        if ctx.is_free():
            terms.append(w.time * cp.sum(slot_index @ ctx.swing))
        else:  # constant for a fixed gait; kept so objectives of all gaits compare
            terms.append(cp.Constant(w.time * float(np.sum(slot_index @ ctx.swing))))
        ctx.costs = terms
        return cp.sum(cp.hstack(terms))
    # conic and MISOCP stages
    ang = ctx.ang_mom if ctx.ang_mom is not None else ctx.extra.get("milp_angular_momentum")
    cost = conic_cost_terms(
        w, ctx.mass, acc=ctx.acc, forces=ctx.forces,
        # the part of k that the body's rotation does not explain
        angular_error=None if ang is None else ang - ctx.extra["body_angular_momentum"],
        margin=ctx.margin, com_final_xy=ctx.com[k - 1, :2], goal_xy=goal,
        yaw_final=ctx.yaw_nodes[-1], goal_yaw=goal_yaw,
        # exact penalty of the elastic angular dynamics, per N·m of slack
        angular_slack=ctx.extra.get("angular_slack"), com_height_m=ctx.problem.robot.com_height_m)
    ctx.extra["conic_cost"] = cost
    ctx.costs = cost.terms()
    return cost.total()  # type: ignore[no-any-return]
