"""Approximate joint torque limits (seed 003, "G. Approximate Torque Limits").

Quasi-static legs: a stance leg's joint torques are τ = J(q)ᵀ(−λ) (the foot
pushes on the ground with −λ; leg inertia and joint accelerations are
neglected). The planner replaces J(q) by J* at the nominal configuration
(pinocchio, from the URDF) and the body yaw by the reference yaw, so the
constraint is linear: |J*ᵀ Rrefᵀ λ| ≤ f·τ_max, with τ_max the URDF effort
limits and f = ``torque_limit_fraction`` a safety factor for the difference
between J* and the Jacobian at the real configuration. The verifier computes
the exact torques at the IK configurations of the plan.
"""

from __future__ import annotations

import numpy as np

from .context import ModelContext, abs_le
from .kinematics import ref_rotation3


def add_torque_limits(ctx: ModelContext) -> None:
    rob = ctx.problem.robot
    frac = ctx.problem.options.torque_limit_fraction
    r3 = ref_rotation3(ctx.yaw_ref)
    k = ctx.n_knots
    for leg in range(4):
        jac = np.asarray(rob.foot_jacobians[leg])  # (3,3) base axes
        tau_max = frac * np.asarray(rob.torque_limits_nm[leg])
        if ctx.fixed is not None and ctx.fixed.torque_scale is not None:
            tau_max = tau_max * ctx.fixed.torque_scale[leg]
        # torque rows: (J^T R^T λ)^T = λ^T R J
        tau = ctx.forces[leg] @ (r3 @ jac)
        if isinstance(ctx.contact, np.ndarray):  # fixed gait: swing forces are zero, stance rows only
            rows = np.nonzero(ctx.contact[:, leg] > 0.5)[0]
            if len(rows):
                ctx.constraints += abs_le(tau[rows], np.tile(tau_max, (len(rows), 1)))
        else:
            ctx.constraints += abs_le(tau, np.tile(tau_max, (k, 1)))
