"""Approximate joint torque limits (seed 003, "G. Approximate Torque Limits").

Quasi-static legs: a stance leg's joint torques are τ = J(q)ᵀ(−λ) (the foot
pushes on the ground with −λ; leg inertia and joint accelerations are
neglected). The planner replaces J(q) by J* at the nominal configuration
(pinocchio, from the URDF) and the body orientation by the knot's reference
orientation, so the constraint is linear: |J*ᵀ R_refᵀ λ| ≤ f·τ_max, with τ_max the URDF effort
limits and f = ``torque_limit_fraction`` a safety factor for the difference
between J* and the Jacobian at the real configuration. The verifier computes
the exact torques at the IK configurations of the plan.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np

from .context import ModelContext, abs_le, block_map, flat


def torque_rows(ctx: ModelContext, leg: int, force):  # type: ignore[no-untyped-def]
    """(K, 3) joint torques of ``leg`` as a linear expression of its (K, 3) force, N·m.

    Row k is λ_kᵀ M_k with M_k = R_ref,k J: the nominal Jacobian J* in knot k's reference
    orientation, or, after a torque repair, the Jacobian at the previous plan's IK configuration
    of knot k in that knot's orientation (``Fixed.torque_jacobians``).
    """
    rob = ctx.problem.robot
    fixed = ctx.fixed
    if fixed is not None and fixed.torque_jacobians is not None:
        m = fixed.torque_jacobians[leg]  # (K, 3, 3)
    else:
        m = ctx.ref_rotations() @ np.asarray(rob.foot_jacobians[leg])
    k = m.shape[0]
    return cp.reshape(block_map(m) @ flat(force), (k, 3), order="C")


def torque_bounds(ctx: ModelContext, leg: int) -> np.ndarray:
    """(3,) the model's torque limit per joint of ``leg``: fraction × URDF limit × repair scale, N·m."""
    tau_max = ctx.problem.options.torque_limit_fraction * np.asarray(ctx.problem.robot.torque_limits_nm[leg])
    if ctx.fixed is not None and ctx.fixed.torque_scale is not None:
        tau_max = tau_max * ctx.fixed.torque_scale[leg]
    return tau_max  # type: ignore[no-any-return]


def add_torque_limits(ctx: ModelContext) -> None:
    k = ctx.n_knots
    for leg in range(4):
        tau_max = torque_bounds(ctx, leg)
        tau = torque_rows(ctx, leg, ctx.forces[leg])
        if isinstance(ctx.contact, np.ndarray):  # fixed gait: swing forces are zero, stance rows only
            rows = np.nonzero(ctx.contact[:, leg] > 0.5)[0]
            if len(rows):
                ctx.constraints += abs_le(tau[rows], np.tile(tau_max, (len(rows), 1)))
        else:
            ctx.constraints += abs_le(tau, np.tile(tau_max, (k, 1)))
