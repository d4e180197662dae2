"""The force polish of a trot waits for a linearization near its exact angular dynamics.

With two stance feet, a motion far from rotational consistency admits no exact force
distribution, so :data:`planner.stages.conic.LINE_SUPPORT_POLISH_BELOW` skips the polish there.
Skipping a polish that would have failed must leave the plan exactly as it was.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import planner.solve as solve_module
from planner.problem import make_problem
from planner.stages import conic


@pytest.fixture(scope="module")
def both():
    problem = make_problem("flat", robot="hyq", gait="trot")
    with_rule = solve_module.plan(problem)
    mp = pytest.MonkeyPatch()
    mp.setattr(conic, "LINE_SUPPORT_POLISH_BELOW", math.inf)  # a polish after every linearization
    try:
        every_time = solve_module.plan(problem)
    finally:
        mp.undo()
    return with_rule, every_time


def test_trot_skips_the_polish_of_its_first_linearization(both):
    with_rule, every_time = both
    assert with_rule.verification.passed and every_time.verification.passed
    # the premise: two linearizations, the first polish finds no forces
    assert every_time.stats["scp_iterations"] == 2 and every_time.stats["force_polish_attempts"] == 2
    assert with_rule.stats["scp_iterations"] == 2
    assert with_rule.stats["force_polish_attempts"] == 1 and with_rule.stats["force_polish"]


def test_skipping_a_polish_that_fails_leaves_the_plan_as_it_was(both):
    with_rule, every_time = both
    a, b = with_rule.trajectory, every_time.trajectory
    np.testing.assert_array_equal(a.com, b.com)
    for leg in a.forces:
        np.testing.assert_array_equal(a.forces[leg], b.forces[leg])
        np.testing.assert_array_equal(a.feet[leg], b.feet[leg])
    assert with_rule.stats["objective"] == every_time.stats["objective"]
