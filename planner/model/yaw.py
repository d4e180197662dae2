"""Body yaw with piecewise-linear sine and cosine (eq. 12's trigonometric terms).

One yaw node per slot boundary (ψ_0 is the start yaw). cos ψ and sin ψ are
replaced by chords of N segments of the yaw range [start, goal] ± a pad; a
segment binary per node selects the chord (Deits & Tedrake 2014). The
implication "segment s ⇒ c = a_s ψ + b_s" is a big-M with the per-segment
M = 1 + |slope|·π + |intercept| (a smaller M made such models infeasible).
When the range fits one segment no binary is needed. Yaw changes by at most
``max_yaw_step_rad`` per slot. Knots interpolate linearly between nodes.
"""

from __future__ import annotations

import math

import cvxpy as cp
import numpy as np

from .context import ModelContext, abs_le

SEGMENT_WIDTH_RAD = 0.35
YAW_PAD_RAD = 0.12


def yaw_range(start_yaw: float, goal_yaw: float) -> tuple[float, float]:
    lo = min(start_yaw, goal_yaw) - YAW_PAD_RAD
    hi = max(start_yaw, goal_yaw) + YAW_PAD_RAD
    return lo, hi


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
    slot_len = sch.timing.shift_s + sch.timing.swing_s
    for kk in range(k):
        j = sch.slot[kk]
        if j >= sch.n_slots:
            w[kk, sch.n_slots] = 1.0
            continue
        frac = (sch.time[kk] - j * slot_len) / slot_len
        w[kk, j] = 1 - frac
        w[kk, j + 1] = frac
    return w


def add_yaw(ctx: ModelContext) -> None:
    p = ctx.problem
    sch = ctx.schedule
    lo, hi = ctx.yaw_range
    breaks = segments(lo, hi)
    cs, ci, ss, si = chords(breaks)
    n_nodes = sch.n_slots  # variable nodes 1..N_t
    psi = cp.Variable(n_nodes, name="yaw")
    cons = ctx.constraints
    start = p.start.yaw
    nodes = cp.hstack([np.array([start]), psi])
    cons += [psi >= lo, psi <= hi]
    cons += abs_le(cp.diff(nodes), p.options.max_yaw_step_rad)
    n_seg = len(cs)
    if n_seg == 1:
        c = cs[0] * psi + ci[0]
        s = ss[0] * psi + si[0]
    elif ctx.fixed is not None and ctx.fixed.yaw_segments is not None:
        fixed_seg = ctx.fixed.yaw_segments
        cons += [psi >= breaks[fixed_seg], psi <= breaks[fixed_seg + 1]]
        c = cp.multiply(cs[fixed_seg], psi) + ci[fixed_seg]
        s = cp.multiply(ss[fixed_seg], psi) + si[fixed_seg]
    else:
        z = cp.Variable((n_nodes, n_seg), boolean=True, name="yaw_segments")
        ctx.yaw_segment_choice = z
        ctx.binaries += n_nodes * n_seg
        c = cp.Variable(n_nodes, name="cos_yaw")
        s = cp.Variable(n_nodes, name="sin_yaw")
        cons.append(cp.sum(z, axis=1) == 1)
        cons.append(psi >= z @ breaks[:-1])
        cons.append(psi <= z @ breaks[1:])
        for seg in range(n_seg):
            mc = 1 + abs(cs[seg]) * math.pi + abs(ci[seg])
            ms = 1 + abs(ss[seg]) * math.pi + abs(si[seg])
            cons += abs_le(c - (cs[seg] * psi + ci[seg]), mc * (1 - z[:, seg]))
            cons += abs_le(s - (ss[seg] * psi + si[seg]), ms * (1 - z[:, seg]))
        cons += [c >= -1, c <= 1, s >= -1, s <= 1]
    c0 = np.array([math.cos(start)])
    s0 = np.array([math.sin(start)])
    ctx.yaw_nodes = nodes
    ctx.cos_nodes = cp.hstack([c0, c])
    ctx.sin_nodes = cp.hstack([s0, s])
    ctx.extra["yaw_breaks"] = breaks
    ctx.extra["yaw_var"] = psi
    ctx.extra["yaw_interp"] = interpolation_matrix(ctx)


def max_chord_error(ctx: ModelContext) -> float:
    """Upper bound on |chord − true| for cos/sin plus the knot-interpolation error."""
    lo, hi = ctx.yaw_range
    b = segments(lo, hi)
    w = float(np.max(np.diff(b)))
    step = ctx.problem.options.max_yaw_step_rad
    return w * w / 8 + (1 - math.cos(step / 2))
