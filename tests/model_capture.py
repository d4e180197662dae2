"""Plan a problem and keep the conic model the planner solved, for tests that inspect it."""

from __future__ import annotations

import pytest

import planner.solve as solve_module
from planner.model.assemble import Model
from planner.plan import Plan
from planner.problem import Problem
from planner.stages import conic


def plan_keeping_conic_model(problem: Problem) -> tuple[Plan, Model]:
    """(the plan, the first stage-2 model solved for it) of ``planner.solve.plan(problem)``."""
    captured: dict[str, Model] = {}
    original = conic.solve_conic_stage

    def capture(problem, sched2, fixed):  # type: ignore[no-untyped-def]
        out = original(problem, sched2, fixed)
        captured.setdefault("model", out.model)
        return out

    mp = pytest.MonkeyPatch()
    mp.setattr(conic, "solve_conic_stage", capture)
    try:
        result = solve_module.plan(problem)
    finally:
        mp.undo()
    return result, captured["model"]
