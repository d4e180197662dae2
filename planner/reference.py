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

from .plan import LEGS, Plan
from .problem import Problem


def conic_objective(plan: Plan, problem: Problem) -> float:
    """The conic stage's cost (seed 003 eq. 1–3, quadratic forms) evaluated on a plan's arrays."""
    tr = plan.trajectory
    if tr is None:
        raise ValueError("the plan has no trajectory")
    w = problem.options.weights
    mass = problem.robot.mass_kg + problem.options.payload_kg
    mg = mass * 9.81
    acc = np.asarray(tr.com_acceleration)
    forces = np.stack([np.asarray(tr.forces[leg]) for leg in LEGS])
    ang = np.asarray(tr.angular_momentum)
    margin = np.asarray(tr.margin)
    goal = np.asarray(problem.goal.xy)
    final = np.asarray(tr.com)[-1, :2]
    yaw_t = float(np.asarray(tr.yaw)[-1]) if tr.yaw is not None else problem.start.yaw
    return float(w.com_acceleration * np.sum(acc**2) + w.force / mg * np.sum(forces**2)
                 + w.angular_momentum * np.sum(ang**2) - w.margin * np.sum(margin) - w.min_margin * np.min(margin)
                 + w.goal * np.sum((final - goal) ** 2) + w.goal_yaw * (yaw_t - problem.goal.yaw) ** 2)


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
