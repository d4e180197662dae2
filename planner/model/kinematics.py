"""Kinematic limits: foothold boxes (eq. 12) and the CoM box (eq. 15).

Eq. 12: each stance foot lies in a box around the CoM plus the yaw-rotated box
centre of its leg, ``|Rrefᵀ(p_l − r − R(ψ) c_l)| ≤ d_l``. The boxes come from
the robot model (an IK-checked inner approximation of what each leg reaches,
relative to the CoM, in base axes). The box is written in the frame of the
reference yaw ψ_ref (the middle of the yaw range); its half-widths are shrunk
so that, for every yaw in the range, the constraint box stays inside the
robot's base-frame box, and by the error bound of the piecewise-linear
trigonometry. The constraint holds at every stance knot (not only at the
transition), because the verifier runs IK at every knot.

Eq. 15, generalized to the current support: the CoM's horizontal position stays
in a small box around the centroid of the stance feet (all four in the shift
phases, three when one leg swings, the stance pair when a diagonal pair
swings). This linear surrogate keeps the MILP's CoM well inside the support
polygon, so the conic stage with exact angular dynamics stays feasible.
"""

from __future__ import annotations

import math

import cvxpy as cp
import numpy as np

from .context import ModelContext, abs_le
from .gait import TROT_PAIRS
from .yaw import max_chord_error


def rot2(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


def constraint_boxes(ctx: ModelContext) -> tuple[np.ndarray, np.ndarray]:
    """(centre (4,3), half-width (4,3)) of the per-leg boxes used in eq. 12."""
    rob = ctx.problem.robot
    lo, hi = np.asarray(rob.reach_lower_m), np.asarray(rob.reach_upper_m)
    centre = (lo + hi) / 2
    half = (hi - lo) / 2
    ylo, yhi = ctx.yaw_range
    delta = max(abs(ylo - ctx.yaw_ref), abs(yhi - ctx.yaw_ref))
    c, s = math.cos(delta), math.sin(delta)
    err = max_chord_error(ctx) * np.linalg.norm(centre[:, :2], axis=1)
    dx_b = half[:, 0] - err
    dy_b = half[:, 1] - err
    det = c * c - s * s
    dx = (c * dx_b - s * dy_b) / det
    dy = (c * dy_b - s * dx_b) / det
    d = np.stack([dx, dy, half[:, 2]], axis=1)
    if np.any(d[:, :2] <= 0.005):
        from ..errors import InvalidInputError

        raise InvalidInputError("<arguments>", "goal.yaw",
                                f"a turn of {math.degrees(ylo - yhi):.0f}° within one plan leaves no "
                                "kinematic room for the feet; plan the turn in shorter pieces")
    return centre, d


def ref_rotation3(yaw_ref: float) -> np.ndarray:
    r = np.eye(3)
    r[:2, :2] = rot2(yaw_ref)
    return r


SUPPORT_SHIFT = 0.2  # β: the 3-leg target point lies this fraction from the diagonal toward the third leg


def support_point(feet: list, legs: list[int]):  # type: ignore[no-untyped-def, type-arg]
    """Linear target point for the CoM over the stance ``legs``.

    Four legs: the centroid. Three legs: the midpoint of the stance diagonal moved a
    fraction β toward the third leg (inside the support triangle, near the diagonal
    the CoM has to cross next, so the sway between steps stays small). Two legs:
    their midpoint.
    """
    if len(legs) == 4:
        return (feet[0] + feet[1] + feet[2] + feet[3]) / 4
    if len(legs) == 2:
        return (feet[legs[0]] + feet[legs[1]]) / 2
    diag = [leg for leg in legs if DIAGONAL_OF[leg] in legs]
    third = [leg for leg in legs if leg not in diag][0]
    mid = (feet[diag[0]] + feet[diag[1]]) / 2
    return (1 - SUPPORT_SHIFT) * mid + SUPPORT_SHIFT * feet[third]


DIAGONAL_OF = {0: 3, 3: 0, 1: 2, 2: 1}
# two-leg support: the CoM may leave the support line by about a_max·h/g (inverted pendulum
# with the lateral acceleration bound); this box half-width is that fraction of h
TROT_LINE_FRACTION = 0.08


def stability_radii(ctx: ModelContext) -> tuple[float, float, float]:
    """Half-widths (m) of the CoM box for 4, 3 and 2 stance legs, from the nominal stance."""
    feet = np.asarray(ctx.problem.robot.nominal_feet_m)[:, :2]

    def edge_distance(poly: np.ndarray, point: np.ndarray) -> float:
        n = len(poly)
        dists = []
        for i in range(n):
            a, b = poly[i], poly[(i + 1) % n]
            e = b - a
            nrm = np.array([e[1], -e[0]]) / np.linalg.norm(e)
            dists.append(abs(float(nrm @ (point - a))))
        return min(dists)

    quad = feet[[0, 1, 3, 2]]  # LF RF RH LH around the body
    r4 = edge_distance(quad, quad.mean(axis=0))
    r3 = math.inf
    for swing_leg in range(4):
        legs = [i for i in range(4) if i != swing_leg]
        pt = support_point(list(feet), legs)
        r3 = min(r3, edge_distance(feet[legs], pt))
    h = ctx.problem.robot.com_height_m
    return 0.45 * r4 / math.sqrt(2), 0.6 * r3 / math.sqrt(2), TROT_LINE_FRACTION * h


def add_kinematics(ctx: ModelContext) -> None:
    cons = ctx.constraints
    centre, d = constraint_boxes(ctx)
    rref = rot2(ctx.yaw_ref)
    w = ctx.extra["yaw_interp"]
    cos_k = w @ ctx.cos_nodes
    sin_k = w @ ctx.sin_nodes
    cr, sr = math.cos(ctx.yaw_ref), math.sin(ctx.yaw_ref)
    cos_rel = cr * cos_k + sr * sin_k  # cos(ψ − ψref)
    sin_rel = cr * sin_k - sr * cos_k  # sin(ψ − ψref)
    free = ctx.is_free()
    big = float(2 * np.max(np.abs(np.asarray(ctx.problem.robot.nominal_feet_m))) + 1.0)
    for leg in range(4):
        feet = ctx.feet(leg)
        delta = feet - ctx.com
        dx = delta[:, 0] * rref[0, 0] + delta[:, 1] * rref[1, 0]
        dy = delta[:, 0] * rref[0, 1] + delta[:, 1] * rref[1, 1]
        cx, cy, cz = centre[leg]
        ex = dx - (cx * cos_rel - cy * sin_rel)
        ey = dy - (cx * sin_rel + cy * cos_rel)
        ez = delta[:, 2] - cz
        if free:
            relax = big * (1 - ctx.contact[:, leg])
            for e, half in ((ex, d[leg, 0]), (ey, d[leg, 1]), (ez, d[leg, 2])):
                cons += abs_le(e, half + relax)
        else:
            rows = np.nonzero(ctx.contact[:, leg] > 0.5)[0]
            for e, half in ((ex, d[leg, 0]), (ey, d[leg, 1]), (ez, d[leg, 2])):
                cons += abs_le(e[rows], half)
    if ctx.stage == "milp":
        _add_com_box(ctx, big)


def _add_com_box(ctx: ModelContext, big: float) -> None:
    sch = ctx.schedule
    cons = ctx.constraints
    r4, r3, r2 = stability_radii(ctx)
    ctx.extra["com_box_radii_m"] = (r4, r3, r2)
    rref = rot2(ctx.yaw_ref)
    feet = [ctx.feet(leg)[:, :2] for leg in range(4)]
    com = ctx.com[:, :2]
    # the boxes are centred where the CoM sits over that support in the nominal stance (the CoM
    # of a real robot is not at the centre of its hips: Go1's is several cm off)
    nominal = [np.asarray(ctx.problem.robot.nominal_feet_m[leg][:2], float) for leg in range(4)]

    def offset(legs: list[int]) -> np.ndarray:
        return -np.asarray(support_point(nominal, legs), float)  # CoM minus support point, base axes

    def box(err_xy, half, relax=None, legs=(0, 1, 2, 3)):  # type: ignore[no-untyped-def]
        e = err_xy @ rref - offset(list(legs))[None, :]  # ref-frame components
        rhs = half if relax is None else half + relax
        cons.extend(abs_le(e[:, 0], rhs))
        cons.extend(abs_le(e[:, 1], rhs))

    shift_rows = np.nonzero(~sch.in_swing_phase)[0]
    centroid4 = (feet[0] + feet[1] + feet[2] + feet[3]) / 4
    box((com - centroid4)[shift_rows], r4)
    swing_rows = np.nonzero(sch.in_swing_phase)[0]
    if not ctx.is_free():
        cnt = ctx.contact[swing_rows]
        groups: dict[tuple[int, ...], list[int]] = {}
        for i, row in enumerate(cnt):
            groups.setdefault(tuple(int(v > 0.5) for v in row), []).append(int(swing_rows[i]))
        for stance, rows in groups.items():
            legs = [leg for leg in range(4) if stance[leg]]
            rows_a = np.array(rows)
            cen = support_point(feet, legs)
            radius = {4: r4, 3: r3, 2: r2}.get(len(legs), r2)
            box((com - cen)[rows_a], radius, legs=legs)
        return
    # free gait: which support applies at a swing knot depends on the gait binaries
    s_knot = sch.swing_of_knot(ctx.swing)[swing_rows]  # (S,4) expression
    pair = []
    for a, b in TROT_PAIRS:
        y = cp.Variable(len(swing_rows), name=f"pair_{a}{b}")
        cons += [y >= 0, y <= s_knot[:, a], y <= s_knot[:, b], y >= s_knot[:, a] + s_knot[:, b] - 1]
        pair.append(y)
    pair_of = {0: 0, 3: 0, 1: 1, 2: 1}
    for leg in range(4):
        others = [o for o in range(4) if o != leg]
        cen = support_point(feet, others)
        single = s_knot[:, leg] - pair[pair_of[leg]]
        box((com - cen)[swing_rows], r3, big * (1 - single), legs=others)
    for p, (a, b) in enumerate(TROT_PAIRS):
        others = [o for o in range(4) if o not in (a, b)]
        cen = sum(feet[o] for o in others) / 2
        box((com - cen)[swing_rows], r2, big * (1 - pair[p]), legs=others)
    none = 1 - cp.sum(s_knot, axis=1) + pair[0] + pair[1]
    box((com - centroid4)[swing_rows], r4, big * (1 - none))
