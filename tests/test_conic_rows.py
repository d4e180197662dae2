"""Rows the conic stage leaves out are implied: the plan satisfies them anyway.

The conic stage drops reach-polytope facets that the shrunk polytope's other facets imply
(:func:`planner.model.kinematics.implied_rows_removed`), writes the remaining rows through an
auxiliary point per knot, and the force polish keeps only the sway rows that some sway within
its bound could violate (:func:`planner.model.kinematics.sway_rows`). Each test rebuilds the
full row set of the unpruned model and checks the solved stage against it.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import HalfspaceIntersection

from planner.model import dynamics, kinematics
from planner.problem import make_problem
from planner.stages import conic, extract
from tests.model_capture import plan_keeping_conic_model

TOL = 1e-6


def _full_polytopes(ctx):  # the rows of eq. 12 without the conic stage's pruning
    saved_stage, saved = ctx.stage, ctx.extra.pop("constraint_polytopes", None)
    ctx.stage = "milp"
    try:
        return kinematics.constraint_polytopes(ctx)
    finally:
        ctx.stage = saved_stage
        ctx.extra.pop("constraint_polytopes", None)
        if saved is not None:
            ctx.extra["constraint_polytopes"] = saved


@pytest.fixture(scope="module", params=[("exp1_step_up", "hyq", None), ("flat", "go1", "trot")])
def solved(request):
    name, robot, gait = request.param
    kw = {"robot": robot}
    if gait:
        kw["gait"] = gait
    result, model = plan_keeping_conic_model(make_problem(name, **kw))
    assert result.status in ("optimal", "feasible") and result.verification.passed
    return model


def test_pruned_facets_hold_on_the_kept_polytope(solved):
    ctx = solved.ctx
    for leg, ((a_full, b_full, _), (a, b, _)) in enumerate(zip(_full_polytopes(ctx),
                                                               kinematics.constraint_polytopes(ctx), strict=True)):
        assert len(b) <= len(b_full)
        verts = HalfspaceIntersection(np.column_stack([a, -b]), np.zeros(3)).intersections
        # every vertex of what is kept satisfies every facet of the full polytope
        assert np.all(a_full @ verts.T <= b_full[:, None] + 1e-9), leg


def test_conic_plan_satisfies_every_reach_row(solved):
    ctx = solved.ctx
    full = _full_polytopes(ctx)
    contact = np.asarray(ctx.contact) > 0.5
    for leg in range(4):
        rows = np.nonzero(contact[:, leg])[0]
        a, b, c = full[leg]
        lhs, rhs = kinematics._rows(ctx, a, b, c, ctx.feet(leg)[rows], rows)
        assert np.all(np.asarray(lhs.value) <= rhs + TOL), leg


def test_polish_sway_satisfies_every_reach_row(solved):
    ctx = solved.ctx
    vals = extract.values(ctx)
    feet = [vals["feet"][leg] for leg in range(4)]
    normals, mu = conic.normals_friction(ctx)
    orientation = {"yaw_deviation_nodes": vals["yaw_deviation_nodes"], "tilt": vals["tilt"],
                   "cos_nodes": np.asarray(ctx.cos_nodes.value), "sin_nodes": np.asarray(ctx.sin_nodes.value)}
    pol = dynamics.polish_forces(ctx, feet, vals["com"], vals["acc"], normals, mu, orientation, sway=True)
    assert pol is not None and "tilt" in pol
    full = _full_polytopes(ctx)
    contact = np.asarray(ctx.contact) > 0.5
    for leg in range(4):
        rows = np.nonzero(contact[:, leg])[0]
        a, b, c = full[leg]
        lhs, rhs = kinematics._rows(ctx, a, b, c, feet[leg][rows], rows, com=vals["com"],
                                    cos_nodes=orientation["cos_nodes"], sin_nodes=orientation["sin_nodes"],
                                    tilt=pol["tilt"])
        assert np.all(np.asarray(lhs.value) <= rhs + TOL), leg
    # a swing foot carries no force, so the torque rows left out at swing knots hold
    for leg in range(4):
        assert np.allclose(pol["forces"][leg][~contact[:, leg]], 0.0)


def test_implied_rows_removed_keeps_a_needed_row_and_drops_an_implied_one():
    a = np.vstack([np.eye(3), -np.eye(3), [[1.0, 1.0, 0.0]]])
    assert list(kinematics.implied_rows_removed(a, np.array([1, 1, 1, 1, 1, 1, 3.0]))) == [0, 1, 2, 3, 4, 5]
    assert list(kinematics.implied_rows_removed(a, np.array([1, 1, 1, 1, 1, 1, 1.5]))) == [0, 1, 2, 3, 4, 5, 6]
