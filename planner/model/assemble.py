"""The assembler: the MICP of seed 003, in the order of its equations.

    min  g_T + Σ_k g(k)                                   (1)–(3)   costs
    s.t. m r̈ = m g + Σ λ_l                                 (9)       dynamics (linear)
         k̇ = Σ (p_l − r) × λ_l                             (9)–(10)  dynamics (angular, conic stage)
         Σ_j T_ij = 1, per-leg order, gait rules           (B)       gait
         Σ_r H_ir = 1, H_ir ⇒ A_r f_i ≤ b_r                (11)      regions
         |f_i − (r + R(ψ) c_l)| ≤ d_l, c/s piecewise-linear (12)     yaw, kinematics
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

import math
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from ..problem import Problem
from . import costs, dynamics, friction, gait, kinematics, regions, swing, torque, yaw
from .context import Fixed, ModelContext
from .gait import Schedule


@dataclass
class Model:
    ctx: ModelContext
    problem: cp.Problem
    build_s: float


def wrap_angle(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def setup(ctx: ModelContext) -> None:
    """Surfaces, the initial stance, the goal stance and the yaw range."""
    p = ctx.problem
    rob = p.robot
    ctx.surfaces = list(p.terrain.surfaces)
    index = {s.id: i for i, s in enumerate(ctx.surfaces)}
    nom = np.asarray(rob.nominal_feet_m)[:, :2]
    start = np.asarray(p.start.xy)
    goal_yaw = p.start.yaw + wrap_angle(p.goal.yaw - p.start.yaw)
    feet0 = start[None, :] + nom @ kinematics.rot2(p.start.yaw).T
    feet = np.zeros((4, 3))
    surf = np.zeros(4, dtype=int)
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
    ctx.yaw_range = yaw.yaw_range(p.start.yaw, goal_yaw)
    ctx.yaw_ref = 0.5 * (ctx.yaw_range[0] + ctx.yaw_range[1])
    ctx.extra["goal_yaw"] = goal_yaw


def reach_estimates(ctx: ModelContext) -> tuple[float, float]:
    """(step reach m, stance radius m): how far one step can move a foot, box radius."""
    rob = ctx.problem.robot
    lo, hi = np.asarray(rob.reach_lower_m), np.asarray(rob.reach_upper_m)
    ext = hi[:, :2] - lo[:, :2]
    vmax, _ = dynamics.motion_bounds(rob.com_height_m)
    t = ctx.schedule.timing
    cycle = 4 * (t.shift_s + t.swing_s)
    step = float(np.max(np.linalg.norm(ext, axis=1)) + vmax[0] * cycle * 0.25)
    radius = float(np.max(np.linalg.norm(np.abs(lo[:, :2]), axis=1)) + np.max(np.linalg.norm(ext, axis=1)))
    return step, radius


def build_model(problem: Problem, stage: str, schedule: Schedule, fixed: Fixed | None = None) -> Model:
    import time

    t0 = time.perf_counter()
    ctx = ModelContext(problem=problem, schedule=schedule, stage=stage, fixed=fixed)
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
        ctx.extra["candidates"] = cand
        if any(len(c) == 0 for c in cand):
            ctx.extra["no_candidate"] = [i for i, c in enumerate(cand) if not c]
    regions.add_regions(ctx, cand)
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
