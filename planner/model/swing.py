"""End-effector trajectories (eq. 13–14) and the swing-height bound.

With the gait matrix known per slot, eq. 13 ("the leg reaches f_i at the end of
its slot") and eq. 14 ("a leg that does not step stays put") hold by
construction: every knot's foot position is the foothold the leg stands on,
and a foot in swing flies from its lift-off foothold to its next one. The model
requires the swing to be reachable where it matters: the foot lifted straight
above its lift-off foothold to the other foothold's height plus
``EDGE_CLEARANCE_M`` (at the first swing knot), lowered straight onto its
touch-down foothold from that height (at the last swing knot), and the middle of
the step at that height (at mid-swing), each inside the leg's reach polytope
relative to the CoM, so a riser between the footholds is cleared without cutting
its edge. :func:`swing_positions` draws the flight between knots for the plan:
horizontal progress by a smoothstep, height rising on a half sine to the apex
(``swing_height_m`` above the higher foothold, lowered by the extractor until IK
reaches every knot) and falling to the touch-down height.
"""

from __future__ import annotations

import math
from typing import Any

import cvxpy as cp
import numpy as np

from .context import ModelContext, abs_le
from .kinematics import reach_constraints

# a swing knot next to lift-off (touch-down) is this far above the higher of the two footholds,
# straight above the lift-off (touch-down) foothold: the foot clears a step's edge next to it
EDGE_CLEARANCE_M = 0.03


def swing_height(ctx: ModelContext) -> float:
    h = ctx.problem.options.swing_height_m
    return float(h if h is not None else 0.25 * ctx.problem.robot.com_height_m)


def add_swing(ctx: ModelContext) -> None:
    if ctx.is_free():
        _stay_put_free(ctx)  # the swing-height bound: in the conic stage, where the gait matrix is fixed
        return
    cons = ctx.constraints
    up = np.array([0.0, 0.0, EDGE_CLEARANCE_M])
    for leg in range(4):
        sets = swing_point_sets(ctx, leg, ctx.footholds)
        if not sets:
            continue
        if ctx.stage == "conic":  # one block of rows per leg (one cvxpy operator, not one per point set)
            pts = cp.vstack([q for q, _ in sets]) if len(sets) > 1 else sets[0][0]
            cons += reach_constraints(ctx, leg, pts + up[None, :], np.concatenate([r for _, r in sets]))
        else:  # the MILP's rows in their order (HiGHS's search depends on it)
            for pts, rows in sets:
                cons += reach_constraints(ctx, leg, pts + up[None, :], rows)


def swing_point_sets(ctx: ModelContext, leg: int, fh: Any) -> list[tuple[Any, np.ndarray]]:
    """The points of ``leg``'s swings that must be within its reach, before the clearance
    ``EDGE_CLEARANCE_M`` is added: [((n,3) points, (n,) knots)], from the footholds ``fh`` (the
    model's expression, or numbers); [] when the leg does not step.
    """
    sch = ctx.schedule
    state = ctx.problem.start_state
    rows = np.nonzero(sch.target_foothold[leg] >= 0)[0]
    if len(rows) == 0:
        return []
    # mid-swing knot of each swing of this leg
    groups: dict[int, list[int]] = {}
    for kk in rows:
        groups.setdefault(int(sch.target_foothold[leg, kk]), []).append(int(kk))
    mids, prev, nxt, first, last, lifts, before, after = [], [], [], [], [], [], [], []
    for tgt, ks in groups.items():
        mids.append(ks[len(ks) // 2])
        before.append(ks[0] - 1)
        after.append(ks[-1] + 1)
        first.append(ks[1] if len(ks) > 2 else ks[0])
        last.append(ks[-1])
        prev.append(int(sch.foothold_at[leg, ks[0]]))
        nxt.append(tgt)
        # the rest of a swing under way at the start: its lift-off is past (the foot is
        # where the state says), only its flight to touch-down is constrained
        lifts.append(not (state is not None and not state.in_stance[leg] and ks[0] == 0))
    mids_a = np.array(mids)
    p0 = fh[np.array(prev)]
    p1 = fh[np.array(nxt)]
    riser_lift, riser_touch = _risers(ctx, leg, prev, nxt)
    if not all(lifts):  # the foot in the air at the start: the ground below it, at the target's height
        assert state is not None and state.swing_targets_m is not None
        below = np.array([*state.feet[leg, :2], state.swing_targets_m[leg][2]])
        p0 = cp.vstack([below[None, :] if not lift else fh[int(i)][None, :]
                        for lift, i in zip(lifts, prev, strict=True)])
    # the middle of the step, at the higher foothold's height plus the clearance, is within
    # reach at mid-swing (both heights: the polytope is convex, so the segment between them is)
    mid = (p0 + p1) / 2
    sets: list[tuple[Any, np.ndarray]] = [(cp.hstack([mid[:, :2], z]), mids_a) for z in (p0[:, 2:3], p1[:, 2:3])]
    # lifting straight up from p0 (coming straight down onto p1) to the height of the other
    # foothold plus a clearance: the swing clears a riser between them without cutting its edge
    # (on a grid with at least three knots per swing: with fewer, the first and last swing
    # knots are the same instant and these points would bound the whole step at once)
    # Not for a step across a hole with no riser next to the foothold: over a gap the foot may
    # move on as it rises (the extractor draws such an arc), and a foot at the rear (front) of
    # its reach at lift-off (touch-down) is not asked to reach a point above it as well.
    if sch.timing.swing_knots >= 3:
        first_a, last_a = np.array(first), np.array(last)
        lift = np.nonzero(np.asarray(lifts, dtype=bool) & riser_lift)[0]
        if len(lift):  # (a swing under way at the start has no lift-off points)
            sets += [(cp.hstack([p0[:, :2], p1[:, 2:3]])[lift], first_a[lift]), (p0[lift], first_a[lift])]
        touch = np.nonzero(riser_touch)[0]
        if len(touch):
            sets += [(cp.hstack([p1[:, :2], p0[:, 2:3]])[touch], last_a[touch]), (p1[touch], last_a[touch])]
    elif ctx.stage == "milp" and ctx.extra.get("milp_lift_points"):
        # (a retry of stage 1 after stage 2 found no motion, planner.solve) the coarse grid's
        # swing is one instant: the same points at the stance knots around it (the CoM barely
        # moves in a knot), where the step may climb a riser (its footholds' candidate surfaces
        # differ in height), so the MILP chooses footholds the fine grid can lift off from and
        # come down onto; HiGHS takes much longer with them, so not on the first attempt
        climb = _riser_possible(ctx, prev, nxt) & np.asarray(lifts, dtype=bool)
        before_a, after_a = np.array(before), np.array(after)
        lift = np.nonzero(climb & (before_a >= 0))[0]
        if len(lift):
            sets += [(cp.hstack([p0[:, :2], p1[:, 2:3]])[lift], before_a[lift])]
        touch = np.nonzero(climb & (after_a < sch.n_knots))[0]
        if len(touch):
            sets += [(cp.hstack([p1[:, :2], p0[:, 2:3]])[touch], after_a[touch])]
    return sets


def swing_reach_points(ctx: ModelContext, leg: int, footholds: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """((n,3) points m, (n,) knots) of ``leg``'s swing points for the numeric ``footholds`` (every
    foothold of the schedule, (n_footholds,3)), clearance included: the force polish keeps the
    re-solved sway within reach of them as the model does (None: the leg does not step)."""
    sets = swing_point_sets(ctx, leg, np.asarray(footholds, float))
    if not sets:
        return None
    up = np.array([0.0, 0.0, EDGE_CLEARANCE_M])
    pts = [np.asarray(q.value if isinstance(q, cp.Expression) else q, float).reshape(-1, 3) for q, _ in sets]
    return np.vstack(pts) + up[None, :], np.concatenate([np.asarray(r, int) for _, r in sets])


RISER_TOLERANCE_M = 0.01  # terrain this much above a foothold between it and the other one is a riser to clear


def _risers(ctx: ModelContext, leg: int, prev: list[int], nxt: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """((S,) bool, (S,) bool): does each swing need its straight lift-off (touch-down) points?

    Only a step across a hole (the straight line between the footholds passes over no surface)
    without a riser next to the lift-off foothold (the terrain on that line, or the touch-down
    foothold, more than :data:`RISER_TOLERANCE_M` above it; the same the other way round) goes
    without them: over a gap there is no edge to clear. Steps over solid ground keep them
    (measured: without them a level walk's first step settles back a few centimetres). The
    footholds are the numbers the stage knows: the MILP's in the conic stage (on the same
    surfaces as the stage's own; a foot in the air at a state's start counts from where it is).
    In the MILP every swing keeps them (its grid has no lift-off knots for these points anyway).
    """
    n = len(prev)
    fixed = ctx.fixed
    if ctx.stage != "conic" or fixed is None:
        return np.ones(n, dtype=bool), np.ones(n, dtype=bool)
    assert ctx.initial_feet is not None
    numbers = np.vstack([np.asarray(ctx.initial_feet, float), np.asarray(fixed.footholds, float).reshape(-1, 3)])
    p0 = numbers[np.asarray(prev, int)]
    p1 = numbers[np.asarray(nxt, int)]
    s = np.linspace(0.0, 1.0, 41)
    lift, touch = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
    for i in range(n):
        xy = (1 - s)[:, None] * p0[i, None, :2] + s[:, None] * p1[i, None, :2]
        h = ctx.problem.terrain.heights_at(xy)
        top = float(np.nanmax(h)) if np.any(np.isfinite(h)) else -math.inf
        hole = bool(np.any(~np.isfinite(h)))
        lift[i] = not hole or max(top, p1[i, 2]) > p0[i, 2] + RISER_TOLERANCE_M
        touch[i] = not hole or max(top, p0[i, 2]) > p1[i, 2] + RISER_TOLERANCE_M
    return lift, touch


def _riser_possible(ctx: ModelContext, prev: list[int], nxt: list[int]) -> np.ndarray:
    """(S,) bool: may the footholds of each swing be on surfaces of different heights (MILP stage)?

    From the candidate surfaces of both footholds (the initial ones stand on their surface):
    their heights span more than :data:`RISER_TOLERANCE_M` (a sloped surface's own span counts).
    """
    cand = ctx.extra.get("candidates")
    initial = ctx.initial_surface
    assert initial is not None
    z_lo = np.array([float(np.min(np.asarray(sf.vertices)[:, 2])) for sf in ctx.surfaces])
    z_hi = np.array([float(np.max(np.asarray(sf.vertices)[:, 2])) for sf in ctx.surfaces])

    def surfaces(i: int) -> list[int]:
        if i < 4 or cand is None:
            return [int(initial[i])] if i < 4 else list(range(len(ctx.surfaces)))
        return list(cand[i - 4])

    out = np.zeros(len(prev), dtype=bool)
    for k, (i, j) in enumerate(zip(prev, nxt, strict=True)):
        both = surfaces(i) + surfaces(j)
        out[k] = float(np.max(z_hi[both]) - np.min(z_lo[both])) > RISER_TOLERANCE_M
    return out


def swing_positions(p0: np.ndarray, p1: np.ndarray, phase: np.ndarray, apex_z: float,
                    floor_z: np.ndarray | None = None, hold: float = 0.0) -> np.ndarray:
    """Foot positions (n,3) at swing phases in [0, 1) from p0 to p1 with the given apex height.

    The foot moves horizontally by a smoothstep; with ``hold`` = 1 it first rises straight
    above p0 (no horizontal motion until the second knot) and comes down straight above p1
    (the last knot before touch-down is above p1), so the straight segments between knots
    never cut a step's edge next to a foothold (0 < hold < 1: part of that). Its height
    follows a half sine to ``apex_z``, raised at each knot to ``floor_z`` (n,) when given
    (the terrain under the neighbouring segments plus a clearance).
    """
    s = np.asarray(phase, float)
    n = len(s)
    if n >= 3 and hold > 0:
        lo = hold * s[1]
        hi = 1.0 - hold * (1.0 - s[-1])
        u = np.clip((s - lo) / max(hi - lo, 1e-9), 0.0, 1.0)
    else:
        u = s
    w = 3 * u**2 - 2 * u**3
    xy = p0[None, :2] + (p1[:2] - p0[:2])[None, :] * w[:, None]
    bump = np.sin(math.pi * s)
    z = np.where(s <= 0.5, p0[2] + (apex_z - p0[2]) * bump, p1[2] + (apex_z - p1[2]) * bump)
    if floor_z is not None:
        z = np.maximum(z, floor_z)
        z[0] = p0[2] if s[0] == 0 else z[0]
    return np.column_stack([xy, z])


def _stay_put_free(ctx: ModelContext) -> None:
    """Eq. 14 for the free gait: a leg that does not step in slot j keeps its foothold.

    The free gait has a foothold variable per leg and slot; ``|f(l, j) − f(l, j−1)| ≤ M·T_jl``
    with M per coordinate from the footholds' bounding boxes (the initial foot is a point).
    """
    sch = ctx.schedule
    lo_v, hi_v = ctx.extra["foothold_box"]
    init = np.asarray(ctx.initial_feet)
    lo = np.vstack([init, lo_v])
    hi = np.vstack([init, hi_v])
    cur = sch.after[1:, :].ravel()
    prev = sch.after[:-1, :].ravel()
    big = np.maximum(hi[cur] - lo[prev], hi[prev] - lo[cur])  # (n, 3) largest possible |difference|
    big = np.maximum(big, 0.0)
    moved = cp.reshape(ctx.swing, (len(cur), 1), order="C")
    diff = ctx.footholds[cur] - ctx.footholds[prev]
    ctx.constraints += abs_le(diff, cp.multiply(big, moved @ np.ones((1, 3))))
