"""Relax-and-round MIP start of the MILP stage (see :mod:`planner.highs_milp`).

From the LP relaxation's values: each variable foothold goes to the candidate
surface nearest to its relaxed position (horizontal distance to the inset
polygon plus the distance to the plane), each yaw node to the segment that
contains its relaxed yaw, and the free gait's matrix to the walk's crawl order
(walk is a special case of the free gait, so this start is always admissible
for the gait rules). The callback's ``fixed_before`` names what it sets whatever
the relaxation says (the free gait's matrix), so the relaxation is solved with it
already fixed. For walk and trot, an alternative start puts each foothold on the
candidate surface nearest to the foot of the body's reference pose instead
(:func:`nominal_footholds_xy`); the driver keeps the better of the two. That start needs
nothing from the relaxation when the surfaces are the model's only binaries (no yaw
segments): it is then tried first (``before_relaxation``), and on two cores its LP is solved
while the relaxation is.
"""

from __future__ import annotations

from collections.abc import Callable

import cvxpy as cp
import numpy as np

from .context import ModelContext
from .gait import fixed_gait_matrix
from .kinematics import rot2
from .regions import _xy_distance


def mip_start(ctx: ModelContext, seed: dict[int, int] | None = None,
              ) -> Callable[[Callable[[cp.Variable], np.ndarray]], dict[cp.Variable, np.ndarray]]:
    """The rounding callback for ``planner.highs_milp.solve_milp`` of this model.

    ``seed``: variable foothold index -> surface index (into ``ctx.surfaces``) to round that
    foothold to whatever the relaxation says, when the surface is among its candidates (a
    replan's previous contacts, :func:`seed_from_steps`).
    """
    seeded = {i: r for i, r in (seed or {}).items() if r in ctx.extra["candidates"][i]}

    def rounding(value: Callable[[cp.Variable], np.ndarray]) -> dict[cp.Variable, np.ndarray]:
        out: dict[cp.Variable, np.ndarray] = {}
        if ctx.region_choice is not None:
            f = value(ctx.foothold_var)
            h = np.zeros(ctx.region_choice.shape)
            for i, cand in enumerate(ctx.extra["candidates"]):
                if i in seeded:
                    h[i, seeded[i]] = 1.0
                    continue
                def dist(r: int, p: np.ndarray = f[i]) -> float:
                    s = ctx.surfaces[r]  # candidates always have an inset polygon
                    return _xy_distance(s, p[:2]) + abs(float(s.normal @ p) - s.offset)
                h[i, min(cand, key=dist)] = 1.0
            if ctx.is_free():  # the start's gait is the walk: a leg that does not step keeps its surface
                walk = fixed_gait_matrix("walk", ctx.schedule.n_slots)
                surface = [int(r) for r in np.asarray(ctx.initial_surface)]
                for j in range(ctx.schedule.n_slots):
                    for leg in range(4):
                        i = 4 * j + leg  # free-gait foothold (leg, slot j), minus the 4 initial ones
                        if walk[j, leg] > 0.5:
                            surface[leg] = int(np.argmax(h[i]))
                        elif surface[leg] in ctx.extra["candidates"][i]:
                            h[i] = 0.0
                            h[i, surface[leg]] = 1.0
            out[ctx.region_choice] = h
        if ctx.yaw_segment_choice is not None:
            psi = value(ctx.extra["yaw_var"])
            breaks = ctx.extra["yaw_breaks"]
            n_seg = len(breaks) - 1
            seg = np.clip(np.searchsorted(breaks, psi) - 1, 0, n_seg - 1)
            z = np.zeros((len(psi), n_seg))
            z[np.arange(len(psi)), seg] = 1.0
            out[ctx.yaw_segment_choice] = z
        if ctx.is_free():
            out[ctx.swing] = fixed_gait_matrix("walk", ctx.schedule.n_slots)
        return out

    # the start's gait does not depend on the relaxation: fixed before the first LP, which is
    # then the walk's relaxation (half the simplex iterations of the free gait's)
    rounding.fixed_before = (  # type: ignore[attr-defined]
        {ctx.swing: fixed_gait_matrix("walk", ctx.schedule.n_slots)} if ctx.is_free() else {})
    if ctx.region_choice is not None and not ctx.is_free():
        nominal = nominal_footholds_xy(ctx)

        def nominal_choice() -> np.ndarray:
            """Each foothold on the candidate surface nearest to where the body's reference pose
            puts that foot (a replan's seeded surfaces kept)."""
            h = np.zeros(ctx.region_choice.shape)
            for i, cand in enumerate(ctx.extra["candidates"]):
                r = seeded.get(i)
                if r is None:
                    r = min(cand, key=lambda c: _xy_distance(ctx.surfaces[c], nominal[i]))
                h[i, r] = 1.0
            return h

        if ctx.yaw_segment_choice is None:  # the surfaces are all its binaries: no relaxation needed
            rounding.before_relaxation = (  # type: ignore[attr-defined]
                lambda: {ctx.region_choice: nominal_choice()},)
        else:
            def at_nominal_feet(value: Callable[[cp.Variable], np.ndarray],
                                main: dict[cp.Variable, np.ndarray]) -> dict[cp.Variable, np.ndarray]:
                """``main`` (the rounding's start, its yaw segments) with the reference pose's surfaces."""
                return {**main, ctx.region_choice: nominal_choice()}

            rounding.alternatives = (at_nominal_feet,)  # type: ignore[attr-defined]
    return rounding


def nominal_footholds_xy(ctx: ModelContext) -> np.ndarray:
    """(n, 2) where each variable foothold of a fixed gait would be, m: the reference base pose
    (:attr:`ModelContext.ref_nodes`, at the slot boundaries) at the middle of the foothold's
    stance, its xy plus the leg's nominal foot offset turned by its yaw.

    The relaxation of a terrain with many similar surfaces (a stepping-stone field) spreads each
    foot over several of them, and the surfaces nearest to the relaxed feet need not admit a
    motion at all; the feet of the reference pose walk the route at the nominal stance.
    """
    sch = ctx.schedule
    swing = np.asarray(sch.swing_const, float)
    nominal = np.asarray(ctx.problem.robot.nominal_feet_m, float)[:, :2]
    ref = ctx.ref_nodes
    out = np.zeros((ctx.foothold_var.shape[0], 2))
    for j in range(sch.n_slots):
        for leg in range(4):
            if swing[j, leg] < 0.5:
                continue
            later = [jj for jj in range(j + 1, sch.n_slots) if swing[jj, leg] > 0.5]
            end = later[0] if later else sch.n_slots  # the boundary where this stance ends
            mid = min(len(ref.yaw_rad) - 1, (j + 1 + end) // 2)
            out[int(sch.after[j + 1, leg]) - 4] = ref.xy_m[mid] + rot2(float(ref.yaw_rad[mid])) @ nominal[leg]
    return out


def seed_from_steps(ctx: ModelContext, surfaces_per_leg: dict[int, list[str]]) -> dict[int, int]:
    """{variable foothold index: surface index} for a fixed gait from each leg's next surfaces, in order.

    ``surfaces_per_leg``: leg -> the surface ids of its coming footsteps (a previous plan's,
    shifted to this plan's start); a leg's footholds take them in turn, slot by slot, until
    its list runs out. Ids not in ``ctx.surfaces`` are skipped (no seed for that foothold).
    """
    sch = ctx.schedule
    index = {s.id: i for i, s in enumerate(ctx.surfaces)}
    queue = {leg: list(ids) for leg, ids in surfaces_per_leg.items()}
    out: dict[int, int] = {}
    swing = np.asarray(sch.swing_const, float)
    for j in range(sch.n_slots):
        for leg in range(4):
            if swing[j, leg] > 0.5 and queue.get(leg):
                sid = queue[leg].pop(0)
                if sid in index:
                    out[int(sch.after[j + 1, leg]) - 4] = index[sid]
    return out
