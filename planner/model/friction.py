"""Contact forces (eq. 16–18): zero in swing, in the friction cone with margin α.

Stance forces satisfy λ − α n_r ∈ FC_r for the surface r the foot stands on:
the force stays at least α newtons (along the normal) away from losing
contact or slipping; α ≥ 0 per knot is maximized. Swing forces are zero. The
MILP stage uses the square pyramid inscribed in the Coulomb cone (μ/√2 per
tangent axis, so any MILP force is inside the exact cone); the conic stage
uses the exact second-order cone ‖λ_t‖ ≤ μ (n·λ − α).

The surface a foot stands on is a decision (eq. 17–18), so the cone is
switched by the foothold's cone-class indicator with a big-M; terrains whose
surfaces share one normal and friction need no binaries here at all. In the
free gait the cone and the "zero in swing" rule are also switched by the
gait matrix (a big-M on the force bound): zeroing only the normal force would
let a margin-shifted pyramid carry tangential force on a swinging foot, so
all three components are bounded by the contact indicator.
"""

from __future__ import annotations

import math

import cvxpy as cp
import numpy as np

from .context import ModelContext, abs_le


def tangent_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = n / np.linalg.norm(n)
    ref = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = ref - (ref @ n) * n
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    return t1, t2


def tangential_norm(force_rows, normal: np.ndarray):  # type: ignore[no-untyped-def]
    """Row-wise Euclidean norm of the force components tangent to a surface of unit ``normal``."""
    t1, t2 = tangent_basis(normal)
    return cp.norm(cp.vstack([force_rows @ t1, force_rows @ t2]).T, 2, axis=1)


def force_bound(ctx: ModelContext) -> float:
    """Largest force component one foot may carry, N (the robot's full weight × 1.5)."""
    return 1.5 * ctx.mass * 9.81


# The least friction margin α at any knot, × m·g (N): every stance foot is that far inside its
# cone and carries at least that much. With α at 0 (a stance foot unloaded, the support on the
# line through the other two) the plan sits on the boundary of its equilibrium set, and the
# verifier's independent LP (inscribed 16-edge pyramids, accelerations from the trajectory)
# found it 0.007 N outside (HyQ walking up 17 cm stairs, replanned with the goal 25 cm on,
# where its tolerance is 8e-4 N). 1e-4·m·g is 0.08 N for HyQ, 0.01 N for Go1.
MIN_MARGIN_REL = 1e-4


def min_margin_n(mass_kg: float) -> float:
    """The least friction margin α of a plan, N (:data:`MIN_MARGIN_REL` × m·g)."""
    return MIN_MARGIN_REL * mass_kg * 9.81


def add_forces(ctx: ModelContext) -> None:
    """Force variables and their bounds; zero in swing."""
    k = ctx.n_knots
    fmax = force_bound(ctx)
    cons = ctx.constraints
    ctx.forces = [cp.Variable((k, 3), name=f"force_{leg}") for leg in range(4)]
    ctx.margin = cp.Variable(k, name="margin")
    cons += [ctx.margin >= min_margin_n(ctx.mass), ctx.margin <= ctx.mass * 9.81]
    for leg in range(4):
        f = ctx.forces[leg]
        if ctx.is_free():
            cons += abs_le(f, fmax * cp.vstack([ctx.contact[:, leg]] * 3).T)
        else:
            swing = np.nonzero(ctx.contact[:, leg] < 0.5)[0]
            if ctx.stage != "conic":  # the conic stage's exact cones and Newton's law bound the forces
                cons += abs_le(f, fmax)
            if len(swing):
                cons.append(f[swing] == 0)


def add_friction(ctx: ModelContext) -> None:
    sch = ctx.schedule
    k = sch.n_knots
    cons = ctx.constraints
    fmax = force_bound(ctx)
    alpha_max = ctx.mass * 9.81
    conic = ctx.stage in ("conic", "misocp")  # exact second-order cones
    n_cls = len(ctx.cone_classes)
    for leg in range(4):
        f = ctx.forces[leg]
        sel = np.zeros((k, sch.n_footholds))
        sel[np.arange(k), sch.foothold_at[leg]] = 1.0
        cls = sel @ ctx.foothold_class  # (K, C) indicator of the cone class under the foot
        const_cls = isinstance(cls, np.ndarray)
        if ctx.is_free():
            rows = np.arange(k)
        else:
            rows = np.nonzero(ctx.contact[:, leg] > 0.5)[0]
        if len(rows) == 0:
            continue
        for c, (n, mu) in enumerate(ctx.cone_classes):
            if const_cls and not np.any(cls[rows, c] > 0.5):
                continue
            use = rows if not const_cls else rows[cls[rows, c] > 0.5]
            t1, t2 = tangent_basis(n)
            fr = f[use]
            a = ctx.margin[use]
            fn = fr @ n - a
            relax = 0
            if not const_cls and n_cls > 1:
                relax = relax + (1 - cls[use, c])
            if ctx.is_free():
                relax = relax + (1 - ctx.contact[use, leg])
            if conic:
                tang = tangential_norm(fr, n)
                if isinstance(relax, int) and relax == 0:
                    cons.append(tang <= mu * fn)
                else:  # only the one-model MISOCP reference has undecided cone classes
                    assert ctx.stage == "misocp", "conic stage with undecided cone class"
                    big = (1 + mu) * fmax * math.sqrt(3) + alpha_max * (1 + mu)
                    cons.append(tang <= mu * fn + big * relax)
                    cons.append(-fn <= big * relax)
                continue
            mu_p = mu / math.sqrt(2)
            big = (1 + mu_p) * fmax * math.sqrt(3) + alpha_max * (1 + mu_p)
            rhs = 0 if isinstance(relax, int) and relax == 0 else big * relax
            cons.append(-fn <= rhs)
            cons += abs_le(fr @ t1, rhs + mu_p * fn)
            cons += abs_le(fr @ t2, rhs + mu_p * fn)
