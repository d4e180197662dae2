"""Body yaw: the reference yaw plus a deviation with piecewise-linear sine and cosine (eq. 12).

The reference yaw ψ_ref (:mod:`planner.body_reference`) is data; the model
chooses a deviation δψ about the body's z axis at each slot boundary (node 0,
the start, has δψ = 0, or the start state's deviation when the plan continues
another's reference), within ±``max_yaw_deviation_rad``. cos δψ and sin δψ
are replaced by chords of segments of width at most ``SEGMENT_WIDTH_RAD`` of
that range; with more than one segment a binary per node selects the chord
(Deits & Tedrake 2014), with the per-segment big-M
M = 1 + |slope|·π + |intercept|. The error bound of the chords depends on the
deviation range only, not on the size of the turn. The deviation changes by at
most ``max_yaw_step_rad`` per slot. Knots interpolate linearly between nodes.
"""

from __future__ import annotations

import math

import cvxpy as cp
import numpy as np

from .context import ModelContext, abs_le

SEGMENT_WIDTH_RAD = 0.35
TILT_RATE_BOUND_RAD_S = 0.25  # roll and pitch deviation rates: a sway, not a rocking body


def deviation_range(ctx: ModelContext) -> tuple[float, float]:
    """(lo, hi) of the yaw deviation δψ, rad."""
    d = float(ctx.problem.options.max_yaw_deviation_rad)
    return -d, d


def segments(lo: float, hi: float) -> np.ndarray:
    n = max(1, math.ceil((hi - lo) / SEGMENT_WIDTH_RAD - 1e-9))
    return np.linspace(lo, hi, n + 1)


def chords(breaks: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Slope and intercept of the cos and sin chords on each segment."""
    t0, t1 = breaks[:-1], breaks[1:]
    cs = (np.cos(t1) - np.cos(t0)) / (t1 - t0)
    ci = np.cos(t0) - cs * t0
    ss = (np.sin(t1) - np.sin(t0)) / (t1 - t0)
    si = np.sin(t0) - ss * t0
    return cs, ci, ss, si


def interpolation_matrix(ctx: ModelContext) -> np.ndarray:
    """(K, N_t+1): knot values as linear interpolation of the slot-boundary nodes."""
    sch = ctx.schedule
    k = sch.n_knots
    w = np.zeros((k, sch.n_slots + 1))
    for kk in range(k):
        j = sch.slot[kk]
        if j >= sch.n_slots:
            w[kk, sch.n_slots] = 1.0
            continue
        t0, t1 = sch.slot_start[j], sch.slot_start[j + 1]
        frac = (sch.time[kk] - t0) / (t1 - t0)
        w[kk, j] = 1 - frac
        w[kk, j + 1] = frac
    return w


def add_yaw(ctx: ModelContext) -> None:
    p = ctx.problem
    sch = ctx.schedule
    lo, hi = deviation_range(ctx)
    breaks = segments(lo, hi)
    cs, ci, ss, si = chords(breaks)
    n_nodes = sch.n_slots  # variable nodes 1..N_t
    dev = cp.Variable(n_nodes, name="yaw_deviation")
    cons = ctx.constraints
    cons += [dev >= lo, dev <= hi]
    start = ctx.start_deviation
    dev_nodes = cp.hstack([np.full(1, start[2]), dev])
    cons += abs_le(cp.diff(dev_nodes), p.options.max_yaw_step_rad)
    offset = np.zeros(sch.n_knots)  # added to the knots' interpolated deviation (knot_yaw_deviation)
    if p.end_state is not None:  # a replan that rejoins the previous plan: its deviation there
        at_node, at_join = (float(within(np.asarray(v), hi)) for v in p.end_state.yaw_deviation_rad)
        cons.append(dev[n_nodes - 1] == at_node)
        # the last knot is the joined plan's, whose yaw moves on from the node at its own rate
        # (the final phase would hold it): its deviation is data, and I ω at the knot before the
        # join sees the rate the stitched plan has
        offset[-1] = at_join - at_node
    ctx.extra["yaw_knot_offset"] = offset
    n_seg = len(cs)
    if n_seg == 1:
        c = cs[0] * dev + ci[0]
        s = ss[0] * dev + si[0]
    elif ctx.fixed is not None and ctx.fixed.yaw_segments is not None:
        fixed_seg = ctx.fixed.yaw_segments
        cons += [dev >= breaks[fixed_seg], dev <= breaks[fixed_seg + 1]]
        c = cp.multiply(cs[fixed_seg], dev) + ci[fixed_seg]
        s = cp.multiply(ss[fixed_seg], dev) + si[fixed_seg]
    else:
        z = cp.Variable((n_nodes, n_seg), boolean=True, name="yaw_segments")
        ctx.yaw_segment_choice = z
        ctx.binaries += n_nodes * n_seg
        c = cp.Variable(n_nodes, name="cos_yaw_deviation")
        s = cp.Variable(n_nodes, name="sin_yaw_deviation")
        cons.append(cp.sum(z, axis=1) == 1)
        cons.append(dev >= z @ breaks[:-1])
        cons.append(dev <= z @ breaks[1:])
        for seg in range(n_seg):
            mc = 1 + abs(cs[seg]) * math.pi + abs(ci[seg])
            ms = 1 + abs(ss[seg]) * math.pi + abs(si[seg])
            cons += abs_le(c - (cs[seg] * dev + ci[seg]), mc * (1 - z[:, seg]))
            cons += abs_le(s - (ss[seg] * dev + si[seg]), ms * (1 - z[:, seg]))
        cons += [c >= -1, c <= 1, s >= -1, s <= 1]
    if ctx.stage == "conic":  # roll and pitch sway about the reference (see planner.model.kinematics)
        tilt = cp.Variable((sch.n_knots, 2), name="tilt_deviation")
        bound = float(p.options.max_tilt_deviation_rad)
        cons += [tilt[0] == start[:2]] + abs_le(tilt, bound) + end_tilt(ctx, tilt)
        cons += tilt_acceleration_bound(tilt, sch.time, p.options.tilt_acceleration_rad_s2)
        # forward differences: a central-difference bound leaves knot-to-knot zig-zag free
        cons += abs_le(cp.multiply(1.0 / sch.dt[:, None], cp.diff(tilt, axis=0)), TILT_RATE_BOUND_RAD_S)
        ctx.tilt_deviation = tilt
    ctx.yaw_deviation_nodes = dev_nodes
    ctx.yaw_nodes = ctx.ref_nodes.yaw_rad + dev_nodes
    ctx.cos_nodes = cp.hstack([np.full(1, math.cos(start[2])), c])
    ctx.sin_nodes = cp.hstack([np.full(1, math.sin(start[2])), s])
    ctx.extra["yaw_breaks"] = breaks
    ctx.extra["yaw_var"] = dev
    ctx.extra["yaw_interp"] = interpolation_matrix(ctx)


def end_tilt(ctx: ModelContext, tilt) -> list:  # type: ignore[no-untyped-def, type-arg]
    """The roll and pitch deviation at the last two knots of a plan that rejoins another (the
    join's, :class:`planner.rejoin.JoinState`); none otherwise."""
    end = ctx.problem.end_state
    if end is None:
        return []
    k = ctx.schedule.n_knots
    bound = float(ctx.problem.options.max_tilt_deviation_rad)
    before, at = (within(np.asarray(v, float), bound) for v in end.tilt_deviation_rad)
    return abs_le(tilt[k - 2] - before, JOIN_TILT_TOLERANCE_RAD) + abs_le(tilt[k - 1] - at, JOIN_TILT_TOLERANCE_RAD)


# a deviation taken from another plan (a state it continues, a plan it rejoins) this far outside its
# bound is rounding: moved inside
DEVIATION_ROUNDING_RAD = 1e-6
# how far the sway may end from the joined plan's at the last two knots, rad. Pinned exactly, the
# window often has no motion: the joined plan's sway runs at its rate bound (TILT_RATE_BOUND_RAD_S)
# knot after knot, and with both ends pinned that path is the only one, which the joined plan's own
# rounding (rates 6e-6 rad/s over the bound) leaves outside the set (HyQ trotting up a 15° ramp,
# rejoined after 8 footsteps). A step this small at the seam changes the rate the verifier's
# central differences see by at most 2·tolerance/(2·dt), 0.01 rad/s at dt 0.05 s: I times that is
# a few hundredths of N·m·s, inside the gap between the model's and the verifier's rotation tolerances.
JOIN_TILT_TOLERANCE_RAD = 2.5e-4


def within(value: np.ndarray, bound: float) -> np.ndarray:
    """``value`` (rad) inside ±``bound`` when it is outside by no more than :data:`DEVIATION_ROUNDING_RAD`
    (left as it is when farther: the plan then has no motion, as it should not)."""
    inner = bound * (1 - 1e-9)
    v = np.asarray(value, float)
    return np.where(np.abs(v) <= bound + DEVIATION_ROUNDING_RAD, np.clip(v, -inner, inner), v)


def knot_yaw_deviation(ctx: ModelContext, deviation_nodes):  # type: ignore[no-untyped-def]
    """(K,) yaw deviation at the knots, rad, from the slot-boundary nodes (numbers or an expression):
    linear between nodes, and at the last knot of a plan that rejoins another, that plan's."""
    return ctx.extra["yaw_interp"] @ deviation_nodes + ctx.extra["yaw_knot_offset"]


def tilt_acceleration_bound(tilt, times_s: np.ndarray, bound_rad_s2: float | None) -> list:  # type: ignore[no-untyped-def, type-arg]
    """|second difference of the roll and pitch deviation| ≤ ``bound_rad_s2`` (None: no bound).

    Without it the sway's rate may reverse from one knot to the next, which the body's
    angular momentum (tied to I ω by central differences) does not see; where two plans are
    joined (a replan, the windows of a long course) such a reversal would show at the seam.
    """
    t = np.asarray(times_s, float)
    if len(t) < 3 or bound_rad_s2 is None:
        return []
    h = np.diff(t)
    rate = cp.multiply(1.0 / h[:, None], cp.diff(tilt, axis=0))
    mid = 0.5 * (h[1:] + h[:-1])
    return abs_le(cp.multiply(1.0 / mid[:, None], cp.diff(rate, axis=0)), float(bound_rad_s2))


def max_chord_error(ctx: ModelContext) -> float:
    """Upper bound on |chord − true| for cos/sin of the deviation plus the knot-interpolation error."""
    lo, hi = deviation_range(ctx)
    b = segments(lo, hi)
    w = float(np.max(np.diff(b)))
    step = min(ctx.problem.options.max_yaw_step_rad, hi - lo)
    return w * w / 8 + (1 - math.cos(step / 2))
