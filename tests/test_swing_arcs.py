"""The extractor's terrain query under swing segments (planner.stages.extract)."""

import math

import numpy as np

from planner.problem import make_problem
from planner.stages.extract import _segment_ground, _segments_ground


def test_the_ground_under_each_segment_is_the_highest_surface_it_crosses() -> None:
    # exp1_step_up: floor z = 0 to x = 0.45, step z = 0.1 to x = 1.25, landing z = 0.2 to x = 2.2 (y ±0.6)
    problem = make_problem("exp1_step_up", "hyq", gait="walk")
    xy = np.array([[0.0, 0.0], [0.40, 0.1],   # floor only
                   [0.50, 0.1],               # across the step's edge (x = 0.45)
                   [1.30, 0.1],               # across the landing's edge (x = 1.25)
                   [1.30, 0.1],               # zero length, on the landing
                   [1.30, 0.9],               # from the landing out over no surface (y > 0.6)
                   [1.30, 1.5]])              # over no surface at all
    ground = _segments_ground(problem, xy)
    assert ground.shape == (6,)
    np.testing.assert_allclose(ground[:5], [0.0, 0.1, 0.2, 0.2, 0.2], atol=1e-12)
    assert ground[5] == -math.inf
    # the batched query is the per-segment one, segment by segment
    for i in range(len(xy) - 1):
        assert ground[i] == _segment_ground(problem, xy[i], xy[i + 1])


def test_a_segment_whose_ends_are_over_no_surface_sees_the_surfaces_between_them() -> None:
    # both ends beyond the terrain's sides (|y| > 0.6): only the samples along the segment see the floor / step
    problem = make_problem("exp1_step_up", "hyq", gait="walk")
    xy = np.array([[0.30, 0.65], [0.30, -0.65], [0.46, 0.65]])
    np.testing.assert_allclose(_segments_ground(problem, xy), [0.0, 0.1], atol=1e-12)
