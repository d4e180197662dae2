"""The long-stride reach polytopes reach far enough along x at the nominal foot height for a gap.

A walk over a gap of width g with footholds inset 3 cm from both edges moves a
foot by at least g + 0.06 m between lift-off and touch-down while the body moves
only a little: the polytope's chord along base x through the nominal foot must
be about that long (plus the deviation shrink of the model). Every point used
here is checked by IK on the URDF joint limits.
"""

from __future__ import annotations

import numpy as np
import pytest

from planner.robot import LEGS, load_robot

# robot: gap the issue asks for (m), and an allowance for the deviation shrink of both x faces
# of the constraint polytope with 0.02 rad bounds (it scales with the polytope's size)
GAPS = {"hyq": 0.50, "go1": 0.30}
SHRINK_ALLOWANCE_M = {"hyq": 0.06, "go1": 0.015}
INSET_M = 0.03


@pytest.mark.parametrize("name", sorted(GAPS))
def test_stride_chord_covers_the_gap(name: str) -> None:
    robot = load_robot(name)
    need = GAPS[name] + 2 * INSET_M + SHRINK_ALLOWANCE_M[name]
    for i, leg in enumerate(LEGS):
        poly, p0 = robot.stride_polytopes[i], robot.nominal_feet_m[i]
        t_min, t_max = poly.chord(p0, np.array([1.0, 0.0, 0.0]))
        assert t_max - t_min >= need, (name, leg, t_max - t_min, need)
        # the whole chord (ends included) is reachable within the joint limits
        for t in np.linspace(t_min, t_max, 15):
            q, err = robot.leg_ik(leg, p0 + np.array([t, 0.0, 0.0]))
            assert err < 1e-4, (name, leg, t, err)
            assert np.all(q >= robot.joint_lower_rad[i]) and np.all(q <= robot.joint_upper_rad[i])
        # and so is every vertex (the polytope stays an inner approximation)
        for v in poly.vertices:
            assert robot.leg_ik(leg, v)[1] < 1e-4, (name, leg, v)
    # the standard polytopes (stairs, everything else) are not the long-stride ones: shorter
    assert robot.reach_figures().step_length_m < need


def test_stride_faces_moderate() -> None:
    """The stride costs few rows: at most 24 faces per leg (each is a row per stance knot)."""
    for name in GAPS:
        robot = load_robot(name)
        for poly in robot.stride_polytopes:
            assert len(poly.b) <= 24
        # the standard polytopes keep the 26 directions of the axes and diagonals only
        for poly in robot.reach_polytopes:
            a = np.asarray(poly.A)
            scaled = a / np.max(np.abs(a), axis=1)[:, None]
            assert np.allclose(scaled, np.round(scaled), atol=1e-9)  # entries -1, 0, 1 up to scale
