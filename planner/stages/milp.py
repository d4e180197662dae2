"""Stage 1: the MILP on HiGHS (gait matrix, surface assignment, yaw segments).

:func:`solve_milp_stage` solves a built stage-1 model through
:mod:`planner.highs_milp` (relax-and-round MIP start, then branch and bound) and
returns a :class:`MilpStage`; :func:`fixed_from_milp` reads the integer
decisions (and the continuous motion, the conic stage's first linearization
point) out of the solved model.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from .. import deadline
from ..highs_milp import solve_milp
from ..model.assemble import Model
from ..model.context import Fixed, ModelContext
from ..model.rounding import mip_start, seed_from_steps
from ..problem import Problem


@dataclass(frozen=True)
class BesideStart:
    """Stage 2 for the MIP start, run beside HiGHS's search, when HiGHS then bettered the start.

    Attributes:
        fixed: the start's integer decisions (and motion).
        answer: what ``conic_beside`` returned for them.
        overlap_s: the seconds it ran while HiGHS searched (in both the MILP's and its own time).
    """

    fixed: Fixed
    answer: Any
    overlap_s: float


@dataclass(frozen=True)
class MilpStage:
    """Outcome of stage 1.

    Attributes:
        status: optimal | improve_limit | stalled | stopped_with_beside | timeout_with_plan | timeout | no_start |
            infeasible | error: ...
        objective: MILP objective (nan without a plan).
        mip_gap: relative gap HiGHS reports.
        seconds: compile + MIP start + branch and bound, s.
        profile: per-part seconds and counts for ``Plan.stats`` (milp_compile_s, milp_start_s,
            milp_solve_s, milp_nodes, objective_mip_start; milp_closed_at_start when the MIP start
            was within the gaps of the LP relaxation's bound and HiGHS did not run).
        fixed: the integer decisions for stage 2 (None without a plan).
        beside: what ``conic_beside`` returned for the MIP start, when HiGHS's answer is that
            start (the same integers and the same motion): the caller's stage 2, done while
            HiGHS searched (None otherwise).
        beside_start: when HiGHS's answer is not the start, what ran beside the search for the
            start (:class:`BesideStart`; None otherwise), for the caller to compare with the
            stage 2 of HiGHS's answer.
    """

    status: str
    objective: float
    mip_gap: float
    seconds: float
    profile: dict[str, Any] = field(default_factory=dict)
    fixed: Fixed | None = None
    beside: Any = None
    beside_start: BesideStart | None = None

    @property
    def has_plan(self) -> bool:
        return self.fixed is not None


def solve_milp_stage(model: Model, problem: Problem, seed_surfaces: dict[int, list[str]] | None = None,
                     search_without_start: bool = True,
                     conic_beside: Callable[[Fixed], Any] | None = None) -> MilpStage:
    """Solve the stage-1 model ``model`` with the options of ``problem``.

    ``conic_beside``: stage 2 for a set of integer decisions. While HiGHS's branch and bound
    searches from the MIP start (on a second core), it runs for the start's decisions; when
    HiGHS ends on that start, exactly, its answer is :attr:`MilpStage.beside` and the caller
    need not run it again. HiGHS ends on its start whenever it finds nothing better (Exp. 4's
    rows, every time). ``profile["conic_beside_milp"]`` says ``used`` or ``discarded``, with
    the seconds the two ran side by side (``conic_beside_milp_s``) or the discarded run's
    (``conic_beside_discarded_s``).

    ``search_without_start`` False: no branch and bound when the MIP start fails (status
    ``no_start``, see :func:`planner.highs_milp.solve_milp`).

    ``seed_surfaces``: leg -> surface ids of its coming footsteps (a replan's previous contacts,
    shifted): the MIP start rounds those footholds to them (:func:`planner.model.rounding.
    seed_from_steps`); ``profile["milp_seeded_footsteps"]`` counts them.
    """
    o = problem.options
    seed = seed_from_steps(model.ctx, seed_surfaces) if seed_surfaces and not model.ctx.is_free() else None
    ctx = model.ctx

    def beside() -> tuple[Fixed, Any]:
        start = fixed_from_milp(ctx)  # the MIP start, in the variables while HiGHS searches
        assert conic_beside is not None
        return start, conic_beside(start)

    res = solve_milp(model.problem, time_limit_s=deadline.limited(o.time_limit_s), mip_rel_gap=float(o.mip_gap),
                     mip_abs_gap=float(o.mip_abs_gap), rounding=mip_start(ctx, seed),
                     improve_limit_s=o.milp_improve_s, stall_s=o.milp_stall_s,
                     search_without_start=search_without_start,
                     beside_search=beside if conic_beside is not None else None,
                     stop_with_beside=o.milp_stop_with_stage2)
    profile: dict[str, Any] = {"milp_compile_s": res.compile_s, "milp_start_s": res.start_s,
                               "milp_solve_s": res.solve_s, "milp_nodes": res.nodes,
                               "objective_mip_start": res.start_objective}
    if res.info.get("closed_at_start"):  # the start was within the gaps of the relaxation: no branch and bound
        profile["milp_closed_at_start"] = True
    if seed is not None:
        profile["milp_seeded_footsteps"] = len(seed)
    has_plan = res.status in ("optimal", "improve_limit", "stalled", "stopped_with_beside", "timeout_with_plan")
    fixed = fixed_from_milp(ctx) if has_plan else None
    used = None
    other = None
    if "beside_search" in res.info:
        start, answer = res.info["beside_search"]
        overlap_s = min(res.solve_s, res.info["beside_search_s"])
        if fixed is not None and same_decisions(start, fixed):
            used = answer
            profile.update(conic_beside_milp="used", conic_beside_milp_s=overlap_s)
        else:
            other = BesideStart(start, answer, overlap_s)
            profile.update(conic_beside_milp="discarded", conic_beside_discarded_s=res.info["beside_search_s"])
    return MilpStage(status=res.status, objective=res.objective, mip_gap=res.mip_gap,
                     seconds=res.compile_s + res.start_s + res.solve_s, profile=profile,
                     fixed=fixed, beside=used, beside_start=other if o.milp_stop_with_stage2 else None)


def same_decisions(a: Fixed, b: Fixed) -> bool:
    """Are ``a`` and ``b`` the same stage-2 input: integers, motion and forces, exactly?"""
    pairs = [(getattr(a, f.name), getattr(b, f.name)) for f in fields(Fixed)]
    return all((x is None and y is None) or (x is not None and y is not None and np.array_equal(x, y))
               for x, y in pairs)


def fixed_from_milp(ctx: ModelContext) -> Fixed:
    sch = ctx.schedule
    swing = (np.round(np.asarray(ctx.swing.value)).astype(float) if ctx.is_free()
             else np.asarray(sch.swing_const, float))
    cand = ctx.extra["candidates"]
    if ctx.region_choice is not None:
        h = np.asarray(ctx.region_choice.value)
        var_surf = np.array([c[int(np.argmax(h[i, c]))] for i, c in enumerate(cand)], dtype=int)
    else:
        var_surf = np.array([c[0] for c in cand], dtype=int)
    fh = np.asarray(ctx.footholds.value)
    # map MILP footholds (per step, or per leg and slot in the free gait) to the stage-2 steps
    surf2, fh2 = [], []
    for j in range(sch.n_slots):
        for leg in range(4):
            if swing[j, leg] > 0.5:
                idx = int(sch.after[j + 1, leg])
                surf2.append(var_surf[idx - 4])
                fh2.append(fh[idx])
    segs = None
    if ctx.yaw_segment_choice is not None:
        segs = np.argmax(np.asarray(ctx.yaw_segment_choice.value), axis=1)
    return Fixed(swing=swing, surfaces=np.array(surf2, dtype=int), yaw_segments=segs,
                 footholds=np.array(fh2).reshape(-1, 3), com=np.asarray(ctx.com.value),
                 time=sch.time.copy(), forces=np.stack([np.asarray(f.value) for f in ctx.forces]),
                 yaw=np.asarray(ctx.yaw_deviation_nodes.value))
