"""A reference for the two-stage answer: the whole model as one MISOCP, solved by SCIP.

The planner splits the MICP of seed 003 into a HiGHS MILP (integers) and a
Clarabel conic stage (integers fixed). How much does the split cost? This module
builds the same model families as one mixed-integer second-order-cone program
(stage "misocp" of :func:`planner.model.assemble.build_model`: region, yaw and
gait binaries; exact friction cones; the conic stage's quadratic costs; the
angular dynamics by McCormick envelopes, a convex relaxation) on the plan's own
time grid, and solves it with SCIP (``pip install 'gaitplan[bench]'``).

Because the MISOCP relaxes the bilinear angular dynamics, its optimum is a lower
bound of the true model's optimum; the two-stage plan is feasible for the true
model. So ``(two-stage − SCIP) / |SCIP|`` bounds from above how far the
two-stage plan is from optimal. Small instances only: SCIP's branch and bound on
hundreds of knots takes minutes.
"""

from __future__ import annotations

import math
import time
from typing import Any

import cvxpy as cp
import numpy as np

from .model.costs import ConicCost, conic_cost_terms
from .plan import LEGS, Plan
from .problem import Problem


def body_angular_momentum_of(plan: Plan, problem: Problem) -> np.ndarray:
    """(K,3) the body's angular momentum I ω of a plan's orientation trajectory, N·m·s.

    Exact rigid-body form I_k ω_k with I_k = R_k I R_kᵀ (I the robot's composite inertia) and
    ω_k the central difference of the plan's rotations R_k = Rz(ψ) Ry(θ) Rx(φ); the model uses
    its first-order expansion about the reference rotation
    (:func:`planner.model.dynamics.body_angular_momentum`), which differs from this to second
    order in the small yaw and tilt deviations.
    """
    from .body_reference import angular_velocity, rotation_zyx

    tr = plan.trajectory
    assert tr is not None
    rpy = tr.orientation_rpy()
    rot = rotation_zyx(rpy[:, 2], rpy[:, 1], rpy[:, 0])
    inertia = rot @ np.asarray(problem.robot.inertia_kgm2, float) @ np.transpose(rot, (0, 2, 1))
    return np.einsum("kij,kj->ki", inertia, angular_velocity(rot, np.asarray(tr.time, float)))


def conic_cost(plan: Plan, problem: Problem, body_momentum: np.ndarray | None = None) -> ConicCost:
    """The conic stage's cost terms (:func:`planner.model.costs.conic_cost_terms`) of a plan's arrays.

    The pieces are the plan's: CoM acceleration, forces, angular momentum k minus the body's
    I ω, the exact friction margin per knot, the final CoM and yaw against the goal (its yaw
    unwrapped to the start's side, as the model does). A plan has no angular-rate slack (its
    residual is reported by the verifier), so that term is absent.

    Args:
        body_momentum: (K,3) the body's I ω in N·m·s; None: :func:`body_angular_momentum_of`
            the plan (the exact form; the model's linearization is available only with its context).
    """
    from .body_reference import goal_yaw_unwrapped

    tr = plan.trajectory
    if tr is None:
        raise ValueError("the plan has no trajectory")
    yaw_t = float(np.asarray(tr.yaw)[-1]) if tr.yaw is not None else problem.start.yaw
    body = body_angular_momentum_of(plan, problem) if body_momentum is None else np.asarray(body_momentum, float)
    return conic_cost_terms(
        problem.options.weights, problem.robot.mass_kg + problem.options.payload_kg,
        acc=np.asarray(tr.com_acceleration), forces=np.stack([np.asarray(tr.forces[leg]) for leg in LEGS]),
        angular_error=np.asarray(tr.angular_momentum) - body,
        margin=np.asarray(tr.margin), com_final_xy=np.asarray(tr.com)[-1, :2], goal_xy=problem.goal.xy,
        yaw_final=yaw_t, goal_yaw=goal_yaw_unwrapped(problem.start.yaw, problem.goal.yaw))


def conic_objective(plan: Plan, problem: Problem) -> float:
    """The conic stage's cost (seed 003 eq. 1–3, quadratic forms) evaluated on a plan's arrays.

    The sum of :func:`conic_cost`. The plan's ``stats["objective_conic"]`` is the conic
    model's value at the last SCP iterate (its slack penalty included); after a force polish
    the plan's forces, margins and angular momentum are the polish's, so the two differ by the
    polish's change of those terms.
    """
    return float(conic_cost(plan, problem).total())


def misocp_reference(problem: Problem, time_limit_s: float = 120.0, footsteps: int | None = None) -> dict[str, Any]:
    """Solve the one-model MISOCP with SCIP; returns status, objective, seconds and sizes."""
    from .model.assemble import build_model, count
    from .model.gait import build_schedule, make_timing
    from .solve import _durations, choose_footsteps

    if "SCIP" not in cp.installed_solvers():
        raise RuntimeError("SCIP is not installed: pip install 'gaitplan[bench]' (pyscipopt)")
    n = footsteps or choose_footsteps(problem)
    swing_s, shift_s, final_s = _durations(problem)
    sched = build_schedule(problem.gait, n, make_timing(swing_s, shift_s, final_s, problem.options.dt, None))
    t0 = time.perf_counter()
    model = build_model(problem, "misocp", sched)
    build_s = time.perf_counter() - t0
    binaries, continuous, constraints = count(model.problem)
    t1 = time.perf_counter()
    try:
        model.problem.solve(solver="SCIP", scip_params={"limits/time": float(time_limit_s),
                                                        "limits/gap": float(problem.options.mip_gap)})
        status = str(model.problem.status)
    except cp.error.SolverError as exc:
        status = f"error: {exc}"
    solve_s = time.perf_counter() - t1
    value = model.problem.value
    objective = float(value) if value is not None and math.isfinite(float(value)) else math.nan
    return {"status": status, "objective": objective, "build_s": build_s, "solve_s": solve_s,
            "binaries": binaries, "continuous": continuous, "constraints": constraints, "footsteps": n}
