"""Stage 2: Clarabel with every integer fixed.

Exact friction cones, quadratic costs, and the bilinear angular dynamics
k̇ = Σ (p − r) × λ by sequential linearization (SCP) until the exact residual is
below ``RESIDUAL_TOL_FRACTION``·m·g·h; then, when needed, a force polish that
re-solves the forces (and the body sway) for the fixed motion with the then
linear, exact angular dynamics (:func:`planner.model.dynamics.polish_forces`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import cvxpy as cp
import numpy as np

from .. import deadline
from ..model import dynamics
from ..model.assemble import Model, build_model
from ..model.context import Fixed, ModelContext
from ..model.gait import Schedule
from ..problem import Problem
from .extract import interp, surface_index_per_knot, values
from .recompile import PartialRecompile

RESIDUAL_TOL_FRACTION = 1e-3  # SCP stops when |k̇ − Σ(p−r)×λ| < this × m·g·h (N·m)
FIRST_TRUST_RADIUS_M = 0.3  # trust region of footholds and CoM about the MILP motion, first SCP step
TRUST_RADIUS_M = 0.05  # trust region of the following SCP steps (halved when progress stalls)
POLISH_BELOW = math.inf  # try the force polish once the SCP residual is below this many tolerances
# ... and, when some knot has two stance feet or fewer (a trot), below this many: there the forces
# must also make no moment about the line through the feet, which a motion this far from its
# exact angular dynamics never admitted. Measured on 14 trot plans (HyQ and Go1 on flat ground,
# 45 cm and 25 cm gaps, 15° ramps, a 90° turn, 8 cm stairs, Exp. 4): every polish tried at
# 56-159 tolerances found no forces (the first linearization's, 0.08-0.48 s each), the polishes
# that succeeded were at 1.7-15. A polish not tried changes nothing when it would have failed:
# the next linearization starts from the same iterate.
LINE_SUPPORT_POLISH_BELOW = 40.0
# Clarabel settings of the sequential linearization's solves: the force polish's
# (planner.model.dynamics.CLARABEL_SETTINGS), with a duality gap of 1e-4
# (absolute, or relative to the objective) instead of 1e-6. Feasibility keeps its 1e-7, so the
# constraints hold to the same tolerance; only the optimality is looser, by at most 0.0005 in the
# paper rows' objectives (-70 to -124), far below what tells two plans apart. It saves two or three
# of Clarabel's ~30 iterations there (each a factorization of the ~80,000-row KKT system, ~27 ms).
# The polish, which makes the angular dynamics exact, keeps 1e-6.
SCP_CLARABEL_SETTINGS: dict[str, object] = {**dynamics.CLARABEL_SETTINGS, "tol_gap_abs": 1e-4,
                                           "tol_gap_rel": 1e-4}


@dataclass(frozen=True)
class ScpResult:
    """Outcome of the sequential linearization.

    Attributes:
        status: "optimal", a Clarabel status, "error", "not_converged" or "timeout" (the plan's
            total time limit was reached, :mod:`planner.deadline`).
        iterations: linearizations solved.
        residual_nm: worst |k̇ − Σ (p − r) × λ| of the accepted motion, N·m (the polished
            forces' when the polish ran).
        seconds: Clarabel and polish time, s.
        message: why it failed ("" when optimal).
        polished: forces, margin, angular momentum, its rate (and sway) of the force polish,
            or None when the SCP iterate itself is the plan.
        partial_compiles: linearizations after the first whose solve compiled only the rows that
            hold the linearization (:class:`planner.stages.recompile.PartialRecompile`).
        full_compile_reason: why they compiled the whole problem instead ("" when they did not).
        polish_attempts: force polishes tried (each after a linearization).
    """

    status: str
    iterations: int
    residual_nm: float
    seconds: float
    message: str = ""
    polished: dict[str, Any] | None = None
    partial_compiles: int = 0
    full_compile_reason: str = ""
    polish_attempts: int = 0


@dataclass(frozen=True)
class ConicStage:
    """Stage 2 for one set of integer decisions: the solved model and its SCP outcome."""

    model: Model
    scp: ScpResult

    @property
    def ok(self) -> bool:
        return self.scp.status == "optimal"

    @property
    def objective(self) -> float:
        return float(self.model.problem.value) if self.ok else math.nan

    def stats(self) -> dict[str, float]:
        """Seconds of this solve (summed by the pipeline over repeated stage-2 solves)."""
        prof = self.model.ctx.extra.get("conic_profile", {})
        return {"conic_build_s": self.model.build_s, "conic_s": self.scp.seconds,
                "conic_compile_s": prof.get("compile_s", 0.0), "conic_solve_s": prof.get("solver_s", 0.0),
                "conic_polish_s": prof.get("polish_s", 0.0)}


def solve_conic_stage(problem: Problem, schedule: Schedule, fixed: Fixed) -> ConicStage:
    """Build stage 2 on the fine ``schedule`` for the integer decisions ``fixed`` and solve it."""
    model = build_model(problem, "conic", schedule, fixed)
    return ConicStage(model=model, scp=run_scp(model, fixed, problem))


def add_stats(stats: dict[str, Any], stage: ConicStage) -> None:
    """Add a stage-2 solve's seconds and results to ``stats`` (seconds are summed)."""
    for key, value in stage.stats().items():
        stats[key] = stats.get(key, 0.0) + value
    stats.update(scp_iterations=stage.scp.iterations, angular_residual_max_nm=stage.scp.residual_nm,
                 force_polish=stage.scp.polished is not None,
                 scp_partial_compiles=stage.scp.partial_compiles, force_polish_attempts=stage.scp.polish_attempts)
    if stage.scp.full_compile_reason:
        stats["scp_full_compile_reason"] = stage.scp.full_compile_reason
    if stage.ok:
        stats.update(objective_conic=stage.objective, objective=stage.objective)


def normals_friction(ctx: ModelContext) -> tuple[np.ndarray, np.ndarray]:
    """(4,K,3) normals and (4,K) friction coefficients of the surface under each foot."""
    k = ctx.n_knots
    normals = np.zeros((4, k, 3))
    mu = np.zeros((4, k))
    for leg in range(4):
        idx = surface_index_per_knot(ctx, leg)
        normals[leg] = np.array([ctx.surfaces[i].normal for i in idx])
        mu[leg] = np.array([ctx.surfaces[i].friction for i in idx])
    return normals, mu


def run_scp(model: Model, fixed: Fixed, problem: Problem) -> ScpResult:
    """Sequential linearization of the angular dynamics on Clarabel, then a force polish.

    Once the residual is within ``POLISH_BELOW`` tolerances (``LINE_SUPPORT_POLISH_BELOW`` when a
    knot has two stance feet or fewer), or at the last linearization, the motion is
    fixed and the forces are re-solved with the then linear, exact angular dynamics
    (:func:`planner.model.dynamics.polish_forces`); when that succeeds the residual is the
    solver's precision.
    """
    ctx = model.ctx
    sch = ctx.schedule
    o = problem.options
    m = ctx.mass
    tol = RESIDUAL_TOL_FRACTION * m * 9.81 * problem.robot.com_height_m
    com0 = interp(sch.time, fixed.time, fixed.com)
    contact = np.asarray(ctx.contact)
    forces0 = [(interp(sch.time, fixed.time, fixed.forces[leg]) * contact[:, leg:leg + 1]) for leg in range(4)]
    assert ctx.initial_feet is not None
    fh_all = np.vstack([ctx.initial_feet, fixed.footholds])
    feet0 = [fh_all[sch.foothold_at[leg]] for leg in range(4)]
    dynamics.set_linearization(ctx, feet0, com0, forces0, fixed.footholds)
    rho = ctx.params["trust_radius"]
    # the first linearization is about the coarse MILP motion, which the fine grid's kinematics
    # may not admit within the working radius: a wide first step, then the working radius
    rho.value = FIRST_TRUST_RADIUS_M
    normals, mu = normals_friction(ctx)
    line_support = bool(np.any(np.sum(contact > 0.5, axis=1) <= 2))
    polish_below = (LINE_SUPPORT_POLISH_BELOW if line_support else POLISH_BELOW) * tol  # N·m
    solve_s = 0.0
    worst = math.inf
    best_worst = math.inf
    it = 0
    polish_attempts = 0
    compiled = PartialRecompile(model.problem, SCP_CLARABEL_SETTINGS)

    def done(status: str, iterations: int, residual_nm: float, seconds: float, message: str = "",
             polished: dict[str, Any] | None = None) -> ScpResult:
        return ScpResult(status, iterations, residual_nm, seconds, message, polished,
                         partial_compiles=compiled.partial_solves,
                         full_compile_reason=compiled.full_compile_reason, polish_attempts=polish_attempts)

    def out_of_time(iterations: int) -> ScpResult:
        return done("timeout", iterations, worst, solve_s,
                    deadline.message(f"in the conic stage (linearization {iterations})"))

    for it in range(1, o.scp_iterations + 1):
        if deadline.reached():
            return out_of_time(it)
        t0 = time.perf_counter()
        try:
            compiled.solve()  # the whole problem the first time, then only the linearization's rows
        except cp.error.SolverError as exc:
            solve_s += time.perf_counter() - t0
            if deadline.reached():
                return out_of_time(it)
            return done("error", it, worst, solve_s, f"Clarabel failed: {exc}")
        solve_s += time.perf_counter() - t0
        prof = ctx.extra.setdefault("conic_profile", {"compile_s": 0.0, "solver_s": 0.0, "polish_s": 0.0})
        prof["compile_s"] += compiled.compile_s
        if model.problem.solver_stats is not None and model.problem.solver_stats.solve_time is not None:
            prof["solver_s"] += float(model.problem.solver_stats.solve_time)
        if model.problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            if deadline.reached():
                return out_of_time(it)
            return done(model.problem.status, it, worst, solve_s,
                             f"conic stage (Clarabel) status {model.problem.status} at linearization {it}")
        vals = values(ctx)
        feet = [vals["feet"][leg] for leg in range(4)]
        forces = [vals["forces"][leg] for leg in range(4)]
        exact = dynamics.exact_rate(feet, vals["com"], forces)
        worst = float(np.max(np.abs(np.asarray(ctx.ang_rate.value) - exact)))
        # with two stance feet or fewer no force can make a moment about the line through them, so
        # a residual there, however small, leaves the motion without any equilibrium force: polish
        if worst < tol and not line_support:
            return done("optimal", it, worst, solve_s)
        if worst < polish_below or it == o.scp_iterations:
            t0 = time.perf_counter()
            polish_attempts += 1
            orientation = {"yaw_deviation_nodes": vals["yaw_deviation_nodes"], "tilt": vals["tilt"],
                           "cos_nodes": np.asarray(ctx.cos_nodes.value), "sin_nodes": np.asarray(ctx.sin_nodes.value)}
            pol = dynamics.polish_forces(ctx, feet, vals["com"], vals["acc"], normals, mu, orientation,
                                         sway=line_support)
            if pol is None and line_support and not deadline.reached():
                # the re-solved sway kept out of reach of no swing point has no forces: free it there,
                # as the polish did before it kept them (HyQ trotting up 17 cm stairs, the goal 25 cm on);
                # one attempt still, at this linearization
                pol = dynamics.polish_forces(ctx, feet, vals["com"], vals["acc"], normals, mu, orientation,
                                             sway=True, swing_reach=False)
            solve_s += time.perf_counter() - t0
            ctx.extra["conic_profile"]["polish_s"] += time.perf_counter() - t0
            if pol is None and deadline.reached():
                return out_of_time(it)
            if pol is not None:
                res = float(np.max(np.abs(pol["rate"] - dynamics.exact_rate(feet, vals["com"], list(pol["forces"])))))
                return done("optimal", it, res, solve_s, polished=pol)
        if it == 1:
            rho.value = TRUST_RADIUS_M
        elif worst > 0.7 * best_worst:
            rho.value = max(0.005, float(rho.value) * 0.5)
        best_worst = min(best_worst, worst)
        dynamics.set_linearization(ctx, feet, vals["com"], forces, vals["footholds"][4:])
    return done("not_converged", it, worst, solve_s, (
        f"angular dynamics did not converge in {it} linearizations (residual {worst:.3g} N·m, "
        f"tolerance {tol:.3g} N·m), and no force distribution with exact angular dynamics exists "
        "for the last motion"))
