"""Kinematic limits: foothold polytopes (eq. 12) and the CoM box (eq. 15).

Eq. 12, per knot: each stance foot lies in its leg's reach polytope
``P_l = {x : A_l x ≤ b_l}`` (:attr:`planner.robot.Robot.reach_polytopes`: an
IK-checked inner approximation of what the leg reaches, foot relative to the
CoM in base axes). The body's orientation at knot k is
``R_k = R_ref,k · Rz(δψ_k)`` with the reference ``R_ref,k`` data
(:mod:`planner.body_reference`) and the deviation δψ_k modelled by
piecewise-linear cos/sin (:mod:`planner.model.yaw`). With ``c_l`` the leg's
nominal foot, the linear constraint is

    A_l (R_ref,kᵀ (p_l − r_k) − Rz~(δψ_k) c_l) ≤ b_l − A_l c_l − s_l,

where Rz~ uses the chords. In the conic stage the body may also roll and
pitch by a small deviation d = (δφ, δθ) about the reference
(``max_tilt_deviation_rad``), linearized about the nominal foot: the term
``− d × c_l`` joins the left-hand side. The true base-frame foot is
``c_l + Tᵀ Rz(δψ)ᵀ y`` plus the chord and linearization errors for the
constrained ``y``; the shrink ``s_l`` keeps that point inside ``P_l`` for every
yaw deviation up to D and roll and pitch deviations up to D_t. The standard
polytopes use one radius for every face (:func:`deviation_shrink_m`:
``‖A_xy‖·(2ρ sin(D/2) + √2·ε·‖c_xy‖) + D_t·ρ3 + D·D_t·‖c‖``, ρ and ρ3 the
polytope's largest horizontal and 3-D distances from ``c_l``); the long-stride
polytopes (``Options.long_stride``, a wide gap, where every centimetre of the
stride counts) one value per face (:func:`polytope_shrinks_m`): a face feels a
rotation through the polytope's extent across it (a face along x feels the yaw
through the y extent and the pitch through the z extent), bounded over the
vertices of the shrunk polytope, plus the second-order and chord-error terms.
The per-face shrink is smaller (HyQ 1.1–7.3 cm a face at 0.1/0.05 rad against
2.9–7.8 cm), but with it on the standard polytopes a level walk's first step
settled back 3 cm and Go1's trot up ``slope`` found no motion in stage 2, so the
standard model keeps the radius.
The constraint holds at every stance knot (not only at the transition),
because the verifier runs IK at every knot.

Eq. 15, generalized to the current support: the CoM's horizontal position stays
in a small box around the centroid of the stance feet (all four in the shift
phases, three when one leg swings, the stance pair when a diagonal pair
swings), in each knot's heading frame. This linear surrogate keeps the MILP's
CoM well inside the support polygon, so the conic stage with exact angular
dynamics stays feasible.
"""

from __future__ import annotations

import math

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from ..body_reference import rotation_zyx
from ..errors import InvalidInputError
from .context import ModelContext, abs_le, block_map, flat
from .gait import TROT_PAIRS
from .yaw import deviation_range, max_chord_error


def rot2(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


def heading_xy(rows, yaw: np.ndarray):  # type: ignore[no-untyped-def]
    """(n,2) components of the (n,2) rows in the heading frames Rz(yaw_k), yaw (n,) rad."""
    c, s = np.cos(yaw), np.sin(yaw)
    ex = cp.multiply(c, rows[:, 0]) + cp.multiply(s, rows[:, 1])
    ey = cp.multiply(-s, rows[:, 0]) + cp.multiply(c, rows[:, 1])
    return cp.vstack([ex, ey]).T


def deviation_shrink_m(ctx: ModelContext, radius_m: np.ndarray | float, centre_xy_m: np.ndarray | float,
                       radius3_m: np.ndarray | float = 0.0, centre_m: np.ndarray | float = 0.0) -> np.ndarray:
    """How far (m) the constrained point can be from where the model puts it: one radius for every face.

    The uniform bound (the per-face :func:`polytope_shrinks_m` replaced it in
    :func:`constraint_polytopes`; :func:`early_relief_m` still reads ``rho``/``rho3`` in this form).

    A point at horizontal ``radius_m`` from the pivot moves under any yaw deviation; the chord
    error acts on a lever ``centre_xy_m`` (the nominal foot from the CoM); the roll/pitch
    deviation d is linearized about the nominal foot (``d × c``), with an error of at most
    ``D_t·radius3_m`` (the point's 3-D distance from the nominal foot) plus the cross term
    ``D_ψ·D_t·centre_m``.
    """
    lo, hi = deviation_range(ctx)
    d = max(abs(lo), abs(hi))
    dt = float(ctx.problem.options.max_tilt_deviation_rad)
    return (2 * np.asarray(radius_m) * math.sin(d / 2) + math.sqrt(2) * max_chord_error(ctx) * np.asarray(centre_xy_m)
            + dt * np.asarray(radius3_m) + d * dt * np.asarray(centre_m))


def displacement_bounds_m(a: np.ndarray, points: np.ndarray, c: np.ndarray, yaw_rad: float, tilt_rad: float,
                          chord_error: float) -> np.ndarray:
    """(n, m) bound on how far past face ``a_i`` the true foot lies beyond the model's, for y = points[v].

    The constraint ``A y ≤ b − A c − s`` holds on ``y = R_refᵀ(p − r) − Rz~(δψ) c − d × c``;
    the true base-frame foot is ``q = Tᵀ Rzᵀ (y + Rz c + e + d × c)`` with ``T = Ry(δθ) Rx(δφ)``,
    ``|δψ| ≤ yaw_rad``, ``|δφ|, |δθ| ≤ tilt_rad`` and ``e`` the chords' error (horizontal,
    ``|e| ≤ √2·chord_error·‖c_xy‖``). Entry (v, i) bounds ``a_i·(q − c) − a_i·y`` over every
    such deviation, for ``y = points[v]`` (relative to the nominal foot ``c``):

    * ``((Rz T − I) a_i)·y``: to first order ``D_t|(e_x × a_i)·y| + D_t|(e_y × a_i)·y| +
      D_ψ|(e_z × a_i)·y|`` (linear in the deviation: its largest at a corner of the box); the
      rest of the product of the three rotations is at most ``(eˢ − 1 − s)·|y|`` with
      ``s = D_ψ + 2 D_t`` (the scalar exponential series bounds the matrix one);
    * ``(Tᵀ − I + [d]×) c + (Tᵀ Rzᵀ − I)(d × c)``: at most ``(e^{2D_t} − 1 − 2D_t)·|c| +
      (eˢ − 1)·√2 D_t·|c|``;
    * ``a_i·Tᵀ Rzᵀ e``: at most ``min(1, ‖a_i,xy‖ + e^{2D_t} − 1)·|e|``.

    The bound is convex in y, so over a polytope it is largest at a vertex.
    """
    a = np.asarray(a, float)
    w = np.asarray(points, float)
    c = np.asarray(c, float)
    eye = np.eye(3)
    lever = [np.cross(eye[j], a) for j in range(3)]  # (m,3): e_j × a_i
    first = (tilt_rad * np.abs(w @ lever[0].T) + tilt_rad * np.abs(w @ lever[1].T)
             + yaw_rad * np.abs(w @ lever[2].T))
    s = yaw_rad + 2 * tilt_rad
    c_norm = float(np.linalg.norm(c))
    rest = (math.expm1(s) - s) * np.linalg.norm(w, axis=1)
    const = ((math.expm1(2 * tilt_rad) - 2 * tilt_rad) * c_norm + math.expm1(s) * math.sqrt(2) * tilt_rad * c_norm
             + np.minimum(1.0, np.linalg.norm(a[:, :2], axis=1) + math.expm1(2 * tilt_rad))
             * math.sqrt(2) * chord_error * float(np.linalg.norm(c[:2])))
    return first + rest[:, None] + const[None, :]  # type: ignore[no-any-return]


def face_shrinks_m(a: np.ndarray, vertices: np.ndarray, c: np.ndarray, yaw_rad: float, tilt_rad: float,
                   chord_error: float) -> np.ndarray:
    """(m,) per-face shrink (m) that keeps eq. 12 exact for every deviation in range.

    The largest :func:`displacement_bounds_m` over the raw polytope's ``vertices`` (every
    constrained y lies in the raw polytope less c). Per face rather than one radius for all: a
    face along x only feels the yaw through the polytope's y extent and the pitch through its
    z extent (not through its x extent).
    """
    w = np.asarray(vertices, float) - np.asarray(c, float)
    return displacement_bounds_m(a, w, c, yaw_rad, tilt_rad, chord_error).max(axis=0)  # type: ignore[no-any-return]


def shrink_excess_m(a: np.ndarray, b: np.ndarray, c: np.ndarray, shrink: np.ndarray, yaw_rad: float,
                    tilt_rad: float, chord_error: float) -> np.ndarray | None:
    """(m,) how far past each face of ``{p : a p ≤ b}`` the true foot can get, shrink ``s`` applied.

    Face i's largest ``a_i·y + displacement_bounds_m(y)_i`` over the vertices of the shrunk
    polytope ``{a y ≤ b − a c − s}``, minus ``b_i − a_i c``: the shrink is exact when every
    entry is ≤ 0 (the bound is convex in y, so its largest over the polytope is at a vertex).
    None when the shrunk polytope's vertices cannot be computed.
    """
    from scipy.spatial import HalfspaceIntersection

    a = np.asarray(a, float)
    base = np.asarray(b, float) - a @ np.asarray(c, float)
    rel = base - np.asarray(shrink, float)
    if np.any(rel <= 0):
        return None
    try:
        verts = HalfspaceIntersection(np.column_stack([a, -rel]), np.zeros(3)).intersections
    except Exception:  # qhull failed (degenerate input)
        return None
    if not np.all(np.isfinite(verts)):
        return None
    reach = verts @ a.T + displacement_bounds_m(a, verts, c, yaw_rad, tilt_rad, chord_error)
    return reach.max(axis=0) - base  # type: ignore[no-any-return]


def polytope_shrinks_m(a: np.ndarray, b: np.ndarray, vertices: np.ndarray, c: np.ndarray, yaw_rad: float,
                       tilt_rad: float, chord_error: float, rounds: int = 10) -> np.ndarray:
    """(m,) per-face shrink of ``{p : a p ≤ b}`` (``vertices`` its vertices) about the nominal foot ``c``.

    Starts from :func:`face_shrinks_m` (exact: a point of the shrunk polytope clears face i by
    ``s_i``, and moves by at most ``s_i``), then relaxes each face by what
    :func:`shrink_excess_m` says it has to spare (a point that moves a lot toward face i may
    be far from it), keeping a smaller shrink only when its own excess is ≤ 0 everywhere.
    """
    valid = face_shrinks_m(a, vertices, c, yaw_rad, tilt_rad, chord_error)
    for _ in range(rounds):
        excess = shrink_excess_m(a, b, c, valid, yaw_rad, tilt_rad, chord_error)
        if excess is None:
            break
        cand = np.maximum(valid + excess, 0.0)
        for blend in (0.0, 0.25, 0.5, 0.75):
            s = cand + blend * (valid - cand)
            check = shrink_excess_m(a, b, c, s, yaw_rad, tilt_rad, chord_error)
            if check is not None and np.all(check <= 0.0):
                break
        else:
            break
        done = bool(np.allclose(s, valid, rtol=0.0, atol=1e-6))
        valid = s
        if done:
            break
    return valid  # type: ignore[no-any-return]


def model_polytopes(ctx: ModelContext) -> tuple:  # type: ignore[type-arg]
    """The reach polytopes this problem constrains the feet to: the long-stride ones with
    ``Options.long_stride`` (:attr:`planner.robot.Robot.stride_polytopes`), else the standard ones."""
    rob = ctx.problem.robot
    return rob.stride_polytopes if ctx.problem.options.long_stride else rob.reach_polytopes


def constraint_polytopes(ctx: ModelContext) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per leg (A (m,3), b' (m,), c (3,)): eq. 12 as ``A y ≤ b'`` on ``y = R_refᵀ(p − r) − Rz~(δψ) c``."""
    cached = ctx.extra.get("constraint_polytopes")
    if cached is not None:
        return cached  # type: ignore[no-any-return]
    rob = ctx.problem.robot
    out = []
    for leg, poly in enumerate(model_polytopes(ctx)):
        c = np.asarray(rob.nominal_feet_m[leg], float)
        a = np.asarray(poly.A, float)
        rho = float(np.max(np.linalg.norm(np.asarray(poly.vertices)[:, :2] - c[:2], axis=1)))
        rho3 = float(np.max(np.linalg.norm(np.asarray(poly.vertices) - c, axis=1)))
        if ctx.problem.options.long_stride:  # every centimetre of the stride counts: per face
            lo, hi = deviation_range(ctx)
            shrink = polytope_shrinks_m(a, np.asarray(poly.b, float), np.asarray(poly.vertices), c,
                                        max(abs(lo), abs(hi)), float(ctx.problem.options.max_tilt_deviation_rad),
                                        max_chord_error(ctx))
        else:  # one radius for every face (the standard model's, measured on every bundled terrain)
            shrink = (np.linalg.norm(a[:, :2], axis=1) * deviation_shrink_m(ctx, rho, float(np.linalg.norm(c[:2])))
                      + deviation_shrink_m(ctx, 0.0, 0.0, rho3, float(np.linalg.norm(c))))
        b = np.asarray(poly.b, float) - a @ c - shrink
        ctx.extra.setdefault("polytope_shrink", {})[leg] = (shrink, rho, rho3)
        if np.any(b <= 0.002):
            raise InvalidInputError("<options>", "max_yaw_deviation_rad",
                                    f"a yaw deviation of ±{ctx.problem.options.max_yaw_deviation_rad:g} rad "
                                    f"leaves no kinematic room for the {('LF', 'RF', 'LH', 'RH')[leg]} foot; "
                                    "use a smaller deviation")
        if ctx.stage == "conic" and ctx.problem.start_state is None:  # (a start state relieves rows: keep all)
            keep = implied_rows_removed(a, b)
            a, b = a[keep], b[keep]
        out.append((a, b, c))
    ctx.extra["constraint_polytopes"] = out
    return out


_KEEP_CACHE: dict[bytes, np.ndarray] = {}
IMPLIED_MARGIN_M = 1e-7  # a row is dropped only if every vertex clears it by this much


def implied_rows_removed(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Indices of the rows of ``{y : A y ≤ b}`` (b > 0: y = 0 strictly inside) that the others do not imply.

    The shrink of :func:`constraint_polytopes` moves every facet inwards by its own amount, so
    a facet of the reach polytope can end up outside the shrunk intersection of the others.
    The polytope is bounded, so it is the hull of its vertices (qhull's halfspace
    intersection about the interior point 0): a row that every vertex satisfies with
    :data:`IMPLIED_MARGIN_M` to spare holds on the whole polytope, whatever y is.
    """
    key = a.tobytes() + b.tobytes()
    cached = _KEEP_CACHE.get(key)
    if cached is not None:
        return cached
    keep = np.arange(len(b))
    try:
        from scipy.spatial import HalfspaceIntersection

        verts = HalfspaceIntersection(np.column_stack([a, -b]), np.zeros(3)).intersections
        if np.all(np.isfinite(verts)) and len(verts) >= 4 and np.all(a @ verts.T <= b[:, None] + 1e-9):
            slack = b - np.max(a @ verts.T, axis=1)
            keep = np.nonzero(slack <= IMPLIED_MARGIN_M)[0]
    except Exception:  # qhull failed (degenerate input): keep every row
        keep = np.arange(len(b))
    _KEEP_CACHE[key] = keep
    return keep


def lever_bounds(ctx: ModelContext) -> tuple[np.ndarray, np.ndarray]:
    """(lower (4,3), upper (4,3)) outer bounds of a stance foot relative to the CoM in R_ref axes, m."""
    lo = np.array([p.lower_m for p in model_polytopes(ctx)])
    hi = np.array([p.upper_m for p in model_polytopes(ctx)])
    lo_d, hi_d = deviation_range(ctx)
    d = max(abs(lo_d), abs(hi_d))
    r = np.maximum(np.linalg.norm(lo[:, :2], axis=1), np.linalg.norm(hi[:, :2], axis=1))
    widen = r * math.sin(d) + 1e-3
    pad = np.column_stack([widen, widen, np.zeros(4)])
    return lo - pad, hi + pad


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


def polytope_rows(ctx: ModelContext, leg: int, points, rows: np.ndarray, com=None,  # type: ignore[no-untyped-def]
                  cos_nodes=None, sin_nodes=None, tilt=None):
    """(lhs (n·m,) expression, rhs (n·m,)) of eq. 12 for (n,3) foot ``points`` at knots ``rows``.

    ``lhs ≤ rhs`` (flattened row by row, (n·m,)) is ``A(R_refᵀ(p − r) − Rz~(δψ) c) ≤ b'``,
    written as ``M_kᵀ(p − r)_k − cos δψ·u − sin δψ·v ≤ b' + c_z A_z`` with
    ``M_k = R_ref,k Aᵀ``, ``u = c_x A_x + c_y A_y`` and ``v = c_x A_y − c_y A_x``: one
    sparse operator over all rows (cvxpy canonicalizes it in one step). ``com``,
    ``cos_nodes``, ``sin_nodes`` and ``tilt`` default to the model's variables; numbers
    fix them (the force polish keeps only the body sway free).
    """
    a, b, c = constraint_polytopes(ctx)[leg]
    lhs, rhs = _rows(ctx, a, b, c, points, rows, com, cos_nodes, sin_nodes, tilt)
    relief = early_relief_m(ctx, leg, rows)
    return lhs, (rhs if relief is None else rhs + relief)


def _rows(ctx: ModelContext, a: np.ndarray, b: np.ndarray, c: np.ndarray, points, rows: np.ndarray,  # type: ignore[no-untyped-def]
          com=None, cos_nodes=None, sin_nodes=None, tilt=None):
    """:func:`polytope_rows` for the rows ``A y ≤ b'`` given as data (``a`` (m,3), ``b`` (m,), ``c`` (3,))."""
    n = len(rows)
    w = ctx.extra["yaw_interp"][rows]
    mats = ctx.ref_rotations()[rows] @ a.T  # (n,3,m)
    com = ctx.com if com is None else com
    cos_nodes = ctx.cos_nodes if cos_nodes is None else cos_nodes
    sin_nodes = ctx.sin_nodes if sin_nodes is None else sin_nodes
    tilt = ctx.tilt_deviation if tilt is None else tilt
    lhs = block_map(mats) @ flat(points - com[rows])
    u = c[0] * a[:, 0] + c[1] * a[:, 1]
    v = c[0] * a[:, 1] - c[1] * a[:, 0]
    # the chords' cos δψ·u + sin δψ·v at each row, as constant maps of the yaw nodes
    lhs = (lhs - sp.csr_matrix(np.kron(w, u[:, None])) @ cos_nodes
           - sp.csr_matrix(np.kron(w, v[:, None])) @ sin_nodes)
    if tilt is not None:
        # − A (d × c) with d × c = (c_z δθ, −c_z δφ, c_y δφ − c_x δθ)
        roll_coef = -c[2] * a[:, 1] + c[1] * a[:, 2]
        pitch_coef = c[2] * a[:, 0] - c[0] * a[:, 2]
        pick = sp.csr_matrix((np.ones(n), (np.arange(n), rows)), shape=(n, ctx.n_knots))
        lhs = (lhs - sp.kron(pick, sp.csr_matrix(roll_coef[:, None])) @ tilt[:, 0]
               - sp.kron(pick, sp.csr_matrix(pitch_coef[:, None])) @ tilt[:, 1])
    rhs = np.tile(b + c[2] * a[:, 2], n)
    return lhs, rhs


def early_relief_m(ctx: ModelContext, leg: int, rows: np.ndarray) -> np.ndarray | None:
    """(n·m,) the part of the deviation shrink that knots ``rows`` of a plan from a state do not need, m.

    The shrink of :func:`constraint_polytopes` covers the largest yaw and tilt deviation; at the
    start of a plan from a state both deviations are the state's (0 when the reference starts
    at the state's orientation; see :attr:`ModelContext.start_deviation`) and move at a bounded
    rate (yaw: linearly to the first slot boundary node; tilt:
    :data:`planner.model.yaw.TILT_RATE_BOUND_RAD_S`), so the first knots need less, and knot 0
    only the error of its own deviation: the measured stance is then not refused for a margin it
    cannot use. None for a plan from rest.
    """
    if ctx.problem.start_state is None or len(rows) == 0:
        return None
    from .yaw import TILT_RATE_BOUND_RAD_S

    constraint_polytopes(ctx)
    a, _, c = constraint_polytopes(ctx)[leg]
    full, rho, rho3 = ctx.extra["polytope_shrink"][leg]
    sch = ctx.schedule
    t = sch.time[rows] - sch.slot_start[0]
    first = float(sch.slot_start[1] - sch.slot_start[0]) if sch.n_slots else 1.0
    lo, hi = deviation_range(ctx)
    start = np.abs(ctx.start_deviation)
    u = np.clip(t / max(first, 1e-9), 0.0, 1.0)
    d_psi = start[2] * (1.0 - u) + max(abs(lo), abs(hi)) * u
    d_tilt = np.minimum(float(ctx.problem.options.max_tilt_deviation_rad),
                        float(max(start[0], start[1])) + TILT_RATE_BOUND_RAD_S * t)
    axy = np.linalg.norm(a[:, :2], axis=1)
    early = (axy[None, :] * (2 * rho * np.sin(d_psi / 2) + math.sqrt(2) * max_chord_error(ctx)
                             * float(np.linalg.norm(c[:2])))[:, None]
             + (d_tilt * rho3 + d_psi * d_tilt * float(np.linalg.norm(c)))[:, None])
    return np.maximum(full[None, :] - early, 0.0).ravel()


def sway_rows(ctx: ModelContext, leg: int, points: np.ndarray, rows: np.ndarray, com: np.ndarray,  # type: ignore[no-untyped-def]
              cos_nodes: np.ndarray, sin_nodes: np.ndarray, tilt, tilt_bound: float):
    """Eq. 12 for numeric feet, CoM and yaw: rows linear in the sway ``tilt`` (K,2) alone.

    Returns (lhs, rhs) of the rows that some sway within ``|tilt| ≤ tilt_bound`` (a constraint
    of the caller's problem) can violate, (None, None) if there is none: row i at knot k reads
    ``e_ik − g_ik·d_k ≤ rhs_i`` and holds for every such d_k when ``e_ik + ‖g_i‖₁·bound ≤ rhs_i``.
    """
    a, b, c = constraint_polytopes(ctx)[leg]
    n, m = len(rows), len(b)
    # the rows of _rows at zero sway, in numbers: A R_refᵀ(p − r) − cos δψ·u − sin δψ·v
    w = ctx.extra["yaw_interp"][rows]
    local = np.einsum("kji,kj->ki", ctx.ref_rotations()[rows], np.asarray(points, float) - np.asarray(com, float)[rows])
    u = c[0] * a[:, 0] + c[1] * a[:, 1]
    v = c[0] * a[:, 1] - c[1] * a[:, 0]
    e = (local @ a.T - np.outer(w @ np.asarray(cos_nodes, float), u)
         - np.outer(w @ np.asarray(sin_nodes, float), v)).ravel()
    rhs = np.tile(b + c[2] * a[:, 2], n)
    relief = early_relief_m(ctx, leg, rows)
    if relief is not None:
        rhs = rhs + relief
    roll_coef = -c[2] * a[:, 1] + c[1] * a[:, 2]
    pitch_coef = c[2] * a[:, 0] - c[0] * a[:, 2]
    reach = np.tile((np.abs(roll_coef) + np.abs(pitch_coef)) * tilt_bound, n)
    keep = np.nonzero(e + reach > rhs - 1e-9)[0]
    if len(keep) == 0:
        return None, None
    knot = rows[keep // m]
    i = keep % m
    g = sp.csr_matrix((np.concatenate([roll_coef[i], pitch_coef[i]]),
                       (np.tile(np.arange(len(keep)), 2), np.concatenate([2 * knot, 2 * knot + 1]))),
                      shape=(len(keep), 2 * ctx.n_knots))
    return e[keep] - g @ cp.reshape(tilt, (2 * ctx.n_knots,), order="C"), rhs[keep]


def reach_constraints(ctx: ModelContext, leg: int, points, rows: np.ndarray) -> list:  # type: ignore[no-untyped-def, type-arg]
    """Eq. 12 for (n,3) foot ``points`` (expressions) relative to the CoM at knots ``rows``.

    Conic stage: through the (n,3) point ``y = R_refᵀ(p − r) − Rz~(δψ) c − d × c`` of each
    knot as an auxiliary variable (three equality rows that each couple the foot, the CoM, the
    yaw chords and the sway), then ``A y ≤ b'`` on it (three entries per row), instead of
    every one of the m rows coupling all of those: the same feasible set with about a third of
    the matrix entries, which is what Clarabel's factorization pays for.
    """
    if ctx.stage != "conic" or len(rows) == 0:
        lhs, rhs = polytope_rows(ctx, leg, points, rows)
        return [lhs <= rhs]
    a, b, c = constraint_polytopes(ctx)[leg]
    n = len(rows)
    # the rows of A = I: the point y + (0, 0, c_z), flattened row by row (the constant c_z goes right)
    point, _ = _rows(ctx, np.eye(3), np.zeros(3), c, points, rows)
    y = cp.Variable(n * 3, name=f"reach_point_{leg}")
    stacked = sp.kron(sp.identity(n, format="csr"), sp.csr_matrix(a), format="csr")
    rhs = np.tile(b + c[2] * a[:, 2], n)
    relief = early_relief_m(ctx, leg, rows)
    return [y == point, stacked @ y <= (rhs if relief is None else rhs + relief)]


def reach_knots(ctx: ModelContext, leg: int) -> np.ndarray:
    """The knots where ``leg``'s reach polytope binds (fixed gaits): its stance knots, but for the
    last knot of a plan that rejoins another (:mod:`planner.rejoin`), which is the other plan's
    (every number there is data: its CoM, feet and orientation), checked where the stitched plan is."""
    rows = np.nonzero(np.asarray(ctx.contact)[:, leg] > 0.5)[0]
    if ctx.problem.end_state is not None:
        rows = rows[rows < ctx.n_knots - 1]
    return rows


def add_kinematics(ctx: ModelContext) -> None:
    cons = ctx.constraints
    free = ctx.is_free()
    big = float(2 * np.max(np.abs(np.asarray(ctx.problem.robot.nominal_feet_m))) + 1.0)
    for leg in range(4):
        if free:
            every = np.arange(ctx.n_knots)
            lhs, rhs = polytope_rows(ctx, leg, ctx.feet(leg), every)
            m = len(rhs) // ctx.n_knots
            relax = sp.csr_matrix(np.kron(np.eye(ctx.n_knots), np.ones((m, 1)))) @ (big * (1 - ctx.contact[:, leg]))
            cons.append(lhs <= rhs + relax)
        else:
            rows = reach_knots(ctx, leg)
            cons += reach_constraints(ctx, leg, ctx.feet(leg)[rows], rows)
    if ctx.stage == "milp":
        _add_com_box(ctx, big)


def _add_com_box(ctx: ModelContext, big: float) -> None:
    sch = ctx.schedule
    cons = ctx.constraints
    r4, r3, r2 = stability_radii(ctx)
    ctx.extra["com_box_radii_m"] = (r4, r3, r2)
    yaw = np.asarray(ctx.ref.yaw_rad)
    feet = [ctx.feet(leg)[:, :2] for leg in range(4)]
    com = ctx.com[:, :2]
    # the boxes are centred where the CoM sits over that support in the nominal stance of the
    # knot's reference tilt (the CoM of a real robot is not at the centre of its hips: Go1's is
    # several cm off; a pitched body puts the CoM h·sin θ behind its feet's centroid)
    nominal = [np.asarray(ctx.problem.robot.nominal_feet_m[leg], float) for leg in range(4)]
    zero = np.zeros_like(yaw)
    tilt = rotation_zyx(zero, np.asarray(ctx.ref.pitch_rad), np.asarray(ctx.ref.roll_rad))  # heading frame

    def offset(legs: list[int], rows: np.ndarray) -> np.ndarray:
        """(n,2) CoM minus support point in the heading frame of each row's knot."""
        point = np.asarray(support_point(nominal, legs), float)  # base axes, from the CoM
        return -(tilt[rows] @ point)[:, :2]

    def box(err_xy, rows, half, relax=None, legs=(0, 1, 2, 3)):  # type: ignore[no-untyped-def]
        e = heading_xy(err_xy, yaw[rows]) - offset(list(legs), rows)  # heading-frame components
        rhs = half if relax is None else half + relax
        cons.extend(abs_le(e[:, 0], rhs))
        cons.extend(abs_le(e[:, 1], rhs))

    # from a state mid-walk the first slot is under way: its CoM is data at knot 0 and follows
    # from that state's momentum, not from a surrogate centred on the support (the conic stage's
    # exact dynamics decide its feasibility); so does it through the next slot: the boxes of a
    # trot's two-foot support (±4 cm for HyQ) at its coarse knots are met by a motion planned
    # with them from rest, not by every state's momentum (HyQ trotting, cut 0.05 s before a
    # touchdown, or 0.25 s before it with the CoM velocity 0.1 m/s slower and 0.05 m/s sideways:
    # no MILP plan at any footstep count)
    boxed = sch.slot > 1 if ctx.problem.start_state is not None else np.ones(sch.n_knots, dtype=bool)
    shift_rows = np.nonzero(~sch.in_swing_phase & boxed)[0]
    centroid4 = (feet[0] + feet[1] + feet[2] + feet[3]) / 4
    box((com - centroid4)[shift_rows], shift_rows, r4)
    swing_rows = np.nonzero(sch.in_swing_phase & boxed)[0]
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
            box((com - cen)[rows_a], rows_a, radius, legs=legs)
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
        box((com - cen)[swing_rows], swing_rows, r3, big * (1 - single), legs=others)
    for p, (a, b) in enumerate(TROT_PAIRS):
        others = [o for o in range(4) if o not in (a, b)]
        cen = sum(feet[o] for o in others) / 2
        box((com - cen)[swing_rows], swing_rows, r2, big * (1 - pair[p]), legs=others)
    none = 1 - cp.sum(s_knot, axis=1) + pair[0] + pair[1]
    box((com - centroid4)[swing_rows], swing_rows, r4, big * (1 - none))
