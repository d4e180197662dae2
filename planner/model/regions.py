"""Safe regions (eq. 11): every foothold lies on one convex surface.

``H[i, r] = 1`` assigns variable foothold i to surface r; ``Σ_r H[i, r] = 1`` and
``H[i, r] ⇒ A_r f_i ≤ b_r, n_r·f_i = d_r`` on the surface's *inset* polygon
(shrunk by the terrain's safety margin). The implication is a big-M per row,
with M computed from a box that bounds the foothold (the union of its
candidate surfaces), not one global M. Surfaces out of reach of a foothold are
pruned before any binary is made: the candidate set of the q-th step of a leg
keeps the surfaces within q step lengths of the leg's start foot and within the
remaining steps (plus the stance box) of its goal foot. In the conic stage the
assignment is fixed and the constraints are exact.

Surfaces are grouped into friction-cone classes (same normal and friction):
the friction module needs one binary per class, not per surface, and none at
all on terrains where every surface shares one cone.
"""

from __future__ import annotations

from typing import Any

import cvxpy as cp
import numpy as np

from .context import ModelContext


def cone_classes(surfaces: list) -> tuple[np.ndarray, list[tuple[np.ndarray, float]]]:  # type: ignore[type-arg]
    """(R,) class index per surface and the (normal, friction) of each class."""
    classes: list[tuple[np.ndarray, float]] = []
    of = np.zeros(len(surfaces), dtype=int)
    for r, s in enumerate(surfaces):
        for c, (n, mu) in enumerate(classes):
            if np.allclose(n, s.normal, atol=1e-6) and abs(mu - s.friction) < 1e-9:
                of[r] = c
                break
        else:
            classes.append((np.asarray(s.normal, float), float(s.friction)))
            of[r] = len(classes) - 1
    return of, classes


def _xy_distance(surface, point_xy: np.ndarray) -> float:  # type: ignore[no-untyped-def]
    from shapely.geometry import Point, Polygon

    poly = Polygon(np.asarray(surface.inset_vertices)[:, :2])
    return float(poly.distance(Point(point_xy[0], point_xy[1])))


def candidates(ctx: ModelContext, step_reach_m: float, stance_radius_m: float) -> list[list[int]]:
    """Candidate surface indices of every variable foothold."""
    sch = ctx.schedule
    assert ctx.initial_feet is not None and ctx.goal_feet is not None  # type: ignore[attr-defined]
    out: list[list[int]] = []
    n_slots = sch.n_slots
    for i in range(4, sch.n_footholds):
        leg = int(sch.foothold_leg[i])
        j = int(sch.foothold_slot[i])
        n_leg = int(sch.steps_per_leg[leg])
        if sch.fixed:
            q_max = q_min = int(np.sum(sch.swing_const[: j + 1, leg]))  # type: ignore[index]
        else:  # free gait: the leg has stepped between q_min and q_max times by the end of slot j
            q_max = min(j + 1, n_leg)
            q_min = max(0, n_leg - (n_slots - 1 - j))
        p0 = ctx.initial_feet[leg, :2]
        pg = ctx.goal_feet[leg, :2]  # type: ignore[attr-defined]
        cand = []
        for r, s in enumerate(ctx.surfaces):
            d0 = _xy_distance(s, p0)
            dg = _xy_distance(s, pg)
            if d0 <= q_max * step_reach_m + 1e-9 and dg <= (n_leg - q_min) * step_reach_m + stance_radius_m:
                cand.append(r)
        out.append(cand)
    return out


def add_regions(ctx: ModelContext, cand: list[list[int]] | None = None) -> None:
    """Footholds on surfaces. MILP: binaries over ``cand``; conic: the fixed assignment."""
    sch = ctx.schedule
    n_var = sch.n_footholds - 4
    surfaces = ctx.surfaces
    n_r = len(surfaces)
    f = cp.Variable((n_var, 3), name="footholds")
    ctx.foothold_var = f
    assert ctx.initial_feet is not None and ctx.initial_surface is not None
    ctx.footholds = cp.vstack([ctx.initial_feet, f]) if n_var else cp.Constant(ctx.initial_feet)
    class_of, classes = cone_classes(surfaces)
    ctx.cone_classes = classes
    n_c = len(classes)
    class_map = np.zeros((n_r, n_c))
    class_map[np.arange(n_r), class_of] = 1.0
    init_class = class_map[ctx.initial_surface]
    cons = ctx.constraints
    if n_var == 0:
        ctx.foothold_class = init_class
        return

    if ctx.fixed is not None:  # conic stage: exact constraints on the assigned surface
        assign = ctx.fixed.surfaces
        for r in np.unique(assign):
            rows = np.nonzero(assign == r)[0]
            s = surfaces[r]
            cons.append(f[rows] @ s.inset_A.T <= np.tile(s.inset_b, (len(rows), 1)))
            cons.append(f[rows] @ s.normal == s.offset)
        ctx.foothold_class = np.vstack([init_class, class_map[assign]])
        return

    assert cand is not None
    mask = np.zeros((n_var, n_r))
    for i, c in enumerate(cand):
        mask[i, c] = 1.0
    # foothold boxes from the candidate surfaces (bounds for big-M)
    lo = np.zeros((n_var, 3))
    hi = np.zeros((n_var, 3))
    for i, c in enumerate(cand):
        pts = np.vstack([surfaces[r].inset_vertices for r in c])
        lo[i], hi[i] = pts.min(axis=0), pts.max(axis=0)
    cons += [f >= lo, f <= hi]
    ctx.extra["foothold_box"] = (lo, hi)
    single = mask.sum(axis=1) == 1
    n_free = int(np.sum(mask[~single]))
    ctx.binaries += n_free
    h: Any
    if n_free == 0:
        h = mask  # every foothold has one candidate: no binaries
    else:
        hv = cp.Variable((n_var, n_r), boolean=True, name="regions")
        ctx.region_choice = hv
        cons.append(cp.sum(hv, axis=1) == 1)
        cons.append(hv <= mask)
        h = hv
    if not isinstance(h, np.ndarray) and REGION_FORMULATION == "hull":
        _add_hull(ctx, f, h, mask)
    else:
        _add_big_m(ctx, f, h, mask, lo, hi)
    var_class = h @ class_map
    ctx.foothold_class = cp.vstack([init_class, var_class]) if not isinstance(h, np.ndarray) \
        else np.vstack([init_class, var_class])


REGION_FORMULATION = "hull"  # "hull" (convex-hull, tight LP relaxation) or "bigm" (per-row big-M)


def _add_hull(ctx: ModelContext, f, h, mask: np.ndarray) -> None:  # type: ignore[no-untyped-def]
    """Convex-hull (perspective) formulation of "foothold on one of its candidate surfaces".

    f_i = Σ_r z_ir with A_r z_ir ≤ b_r h_ir and n_r·z_ir = d_r h_ir: for h_ir = 0 the bounded
    polygon forces z_ir = 0, for h_ir = 1 z_ir = f_i lies on surface r. Its LP relaxation is
    the convex hull of the candidate polygons (Balas), much tighter than big-M.
    """
    cons = ctx.constraints
    n_var = f.shape[0]
    total = 0
    for r, s in enumerate(ctx.surfaces):
        rows = np.nonzero(mask[:, r])[0]
        if len(rows) == 0:
            continue
        z = cp.Variable((len(rows), 3), name=f"foothold_on_{r}")
        hr = h[rows, r]
        cons.append(z @ s.inset_A.T <= cp.reshape(hr, (len(rows), 1), order="C") @ s.inset_b[None, :])
        cons.append(z @ s.normal == s.offset * hr)
        sel = np.zeros((n_var, len(rows)))
        sel[rows, np.arange(len(rows))] = 1.0
        total = total + sel @ z
    cons.append(f == total)


def _add_big_m(ctx: ModelContext, f, h, mask: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:  # type: ignore[no-untyped-def]
    """Per-row big-M implications H_ir ⇒ A_r f_i ≤ b_r, n_r·f_i = d_r (M from the foothold's box)."""
    cons = ctx.constraints
    surfaces = ctx.surfaces
    for r in range(len(surfaces)):
        rows = np.nonzero(mask[:, r])[0]
        if len(rows) == 0:
            continue
        s = surfaces[r]
        a, b = s.inset_A, s.inset_b
        # per-row big-M: largest violation of a_row·x ≤ b_row over the foothold's box
        m_rows = (np.maximum(a[None, :, :] * lo[rows, None, :], a[None, :, :] * hi[rows, None, :]).sum(axis=2)
                  - b[None, :])
        n = s.normal
        m_plane = np.maximum(n * lo[rows], n * hi[rows]).sum(axis=1) - s.offset
        m_plane_neg = s.offset - np.minimum(n * lo[rows], n * hi[rows]).sum(axis=1)
        if isinstance(h, np.ndarray):
            cons.append(f[rows] @ a.T <= np.tile(b, (len(rows), 1)))
            cons.append(f[rows] @ n == s.offset)
            continue
        relax = 1 - h[rows, r]
        cons.append(f[rows] @ a.T - np.tile(b, (len(rows), 1))
                    <= cp.multiply(np.maximum(m_rows, 0), cp.reshape(relax, (len(rows), 1), order="C")))
        cons.append(f[rows] @ n - s.offset <= cp.multiply(np.maximum(m_plane, 0), relax))
        cons.append(s.offset - f[rows] @ n <= cp.multiply(np.maximum(m_plane_neg, 0), relax))


def in_flight_legs(ctx: ModelContext) -> list[int]:
    """Legs in swing at the first knot (a plan from a state mid-step)."""
    state = ctx.problem.start_state
    return [] if state is None else state.swinging


def fix_swing_targets(ctx: ModelContext) -> None:
    """A foot in swing at the start lands where the state says (its first foothold is data)."""
    state = ctx.problem.start_state
    if state is None or not state.swinging:
        return
    assert state.swing_targets_m is not None
    targets = np.asarray(state.swing_targets_m, float)
    sch = ctx.schedule
    for leg in state.swinging:
        idx = int(sch.after[1, leg])
        if idx < 4:  # the leg does not step in slot 0 (cannot happen for a validated state)
            raise ValueError(f"leg {leg} is in swing at the start but does not step in the first slot")
        ctx.constraints.append(ctx.foothold_var[idx - 4] == targets[leg])


def fix_end_footholds(ctx: ModelContext) -> None:
    """A plan that rejoins another ends with every foot on that plan's foothold at the join
    (:mod:`planner.rejoin`): each leg's last foothold is data."""
    end = ctx.problem.end_state
    if end is None:
        return
    sch = ctx.schedule
    feet = end.feet
    for leg in range(4):
        idx = int(sch.after[sch.n_slots, leg])
        if idx < 4:
            raise ValueError(f"leg {leg} does not step before the join")
        ctx.constraints.append(ctx.foothold_var[idx - 4] == feet[leg])
