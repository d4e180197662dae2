"""The SCIP reference (one MISOCP) bounds the two-stage plan's objective from below.

The MISOCP relaxes the angular dynamics (McCormick) and keeps everything else
of the model, so the two-stage plan is feasible for it and SCIP's optimum can
never be above the plan's objective (up to SCIP's relative gap). A planner bug
that produced an infeasible plan, or a cost evaluated differently in the two
places, breaks this inequality (both are written by one definition,
``planner.model.costs.conic_cost_terms``; ``tests/test_conic_cost.py`` checks that).
"""

from __future__ import annotations

import pytest

pytest.importorskip("pyscipopt", reason="the SCIP reference needs pyscipopt (pip install 'gaitplan[bench]')")

from planner.problem import make_problem  # noqa: E402
from planner.reference import conic_objective, misocp_reference  # noqa: E402
from planner.solve import plan  # noqa: E402


def test_scip_misocp_is_a_lower_bound_of_the_two_stage_plan() -> None:
    problem = make_problem("flat", "hyq", gait="trot", footsteps=2, goal=(0.08, 0.0), dt=0.1)
    p = plan(problem)
    assert p.status == "optimal" and p.verification is not None and p.verification.passed
    ours = conic_objective(p, problem)
    ref = misocp_reference(problem, time_limit_s=120, footsteps=2)
    assert ref["status"] in ("optimal", "optimal_inaccurate"), ref
    gap = problem.options.mip_gap
    assert ref["objective"] - gap * abs(ref["objective"]) <= ours + 1e-6, (ref, ours)
    assert ref["continuous"] > 0 and ref["constraints"] > 0
