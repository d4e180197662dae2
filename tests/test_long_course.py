"""Long courses planned window by window along the guide, stitched into one plan (issue 14, item 2 and 3).

The user does nothing different: ``plan(make_problem(terrain))`` of a long course or of a
route around a hole comes back as one plan in the plan contract, verified as a whole.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from planner import courses
from planner.long_course import needs_windows
from planner.plan import LEGS, plan_from_dict
from planner.problem import make_problem
from planner.robot import load_robot
from planner.solve import choose_footsteps, plan
from planner.terrain import terrain_from_dict
from planner.verify import verify


def _floor(length_m: float, robot: str = "hyq", gait: str = "trot"):
    d = courses._terrain("long_floor", f"a {length_m} m floor", [courses._rect("floor", -0.6, length_m + 0.8, 0.0)],
                         robot, gait, (length_m, 0.0))
    return terrain_from_dict(d)


def _check_stitched(p, terrain, robot):
    assert p.status in ("optimal", "feasible") and p.verification.passed, p.message
    assert p.stats["long_course"] and p.stats["window_count"] >= 2
    tr = p.trajectory
    # one clock from 0 on the plan's grid, one footstep list numbered per leg
    assert np.allclose(tr.time, np.arange(len(tr.time)) * p.dt, atol=1e-9)
    for leg in LEGS:
        steps = p.footsteps_of(leg)
        assert [s.index for s in steps] == list(range(len(steps)))
        assert steps[0].touchdown == 0.0
        for a, b in zip(steps, steps[1:], strict=False):
            assert a.liftoff is not None and a.liftoff < b.touchdown
    # starts and ends at rest, at the goal
    assert np.allclose(tr.com_velocity[0], 0, atol=1e-9) and np.linalg.norm(tr.com_velocity[-1]) < 1e-6
    assert np.linalg.norm(tr.com[-1, :2] - np.asarray(p.goal["xy"])) <= 0.03 + 1e-6
    # the verifier agrees from the JSON alone
    again = plan_from_dict(json.loads(p.to_json()))
    assert verify(again, terrain, robot).passed


def test_which_courses_go_window_by_window():
    def long(problem):
        return needs_windows(problem, choose_footsteps(problem))

    assert not long(make_problem("flat"))
    assert not long(make_problem("stepping_stones"))  # stones beside the centre line carry the feet
    assert not long(make_problem("gap_30cm"))  # a gap the robot steps over
    assert long(make_problem("detour"))  # a hole across the stance on the straight line
    assert long(make_problem("long_course"))
    assert long(make_problem(_floor(3.0)))
    assert not long(make_problem(_floor(3.0), footsteps=24))  # a footstep count asked: one MILP


def test_a_straight_course_in_windows():
    terrain = _floor(3.0)
    p = plan(make_problem(terrain))
    _check_stitched(p, terrain, load_robot("hyq"))
    spans = [(w["from_m"], w["to_m"]) for w in p.stats["windows"] if w["status"] in ("optimal", "feasible")]
    assert spans[0][0] == 0.0 and spans[-1][1] == pytest.approx(p.stats["guide_length_m"], abs=1e-6)
    assert all(b[0] >= a[0] for a, b in zip(spans, spans[1:], strict=False))  # windows move forward
    assert p.duration_s > 4.0 and len(p.footsteps) > 40


def test_the_detour_goes_around_the_hole():
    p = plan(make_problem("detour", "hyq", gait="trot"))
    terrain = make_problem("detour").terrain
    _check_stitched(p, terrain, load_robot("hyq"))
    com = p.trajectory.com
    assert com[:, 1].max() > 0.9  # through the corridor (y 0.8..1.8)
    over_hole = (com[:, 0] > 1.0) & (com[:, 0] < 2.2)
    assert np.all(com[over_hole, 1] > 0.8 - 0.35)  # the body stays beside the hole
    for s in p.footsteps:
        assert s.surface in ("near_floor", "corridor", "far_floor")


def test_no_guide_is_infeasible_with_the_region_named_quickly():
    d = courses._terrain("moat", "a 1.5 m moat", [courses._rect("near", -0.6, 1.0, 0.0),
                                                  courses._rect("far", 2.5, 4.0, 0.0)], "hyq", "walk", (3.2, 0.0))
    p = plan(make_problem(terrain_from_dict(d)))
    assert p.status == "infeasible" and p.trajectory is None
    assert p.message.startswith("no guide path from start to goal")
    assert p.stats["total_s"] < 5.0


def test_a_stitched_plan_that_fails_the_verifier_is_planned_again_with_other_seams(monkeypatch):
    from planner import long_course
    from planner.plan import Check, Verification

    terrain = _floor(3.0)
    seen = []
    real = long_course._plan_windows

    def windows(problem, plan_window, guide, commit, stats, t0):
        seen.append(commit)
        out = real(problem, plan_window, guide, commit, stats, t0)
        if len(seen) == 1:  # as if a seam had failed the body-rotation check
            bad = Verification(passed=False, checks=(Check("body_rotation", False, 1.0, 0.5, "N·m·s"),))
            return out.with_verification(bad, status="infeasible", message="the stitched plan failed verification")
        return out

    monkeypatch.setattr(long_course, "_plan_windows", windows)
    p = plan(make_problem(terrain))
    assert seen == [long_course.COMMIT_FOOTSTEPS, long_course.SEAM_RETRY_COMMIT_FOOTSTEPS]
    assert [a["commit_footsteps"] for a in p.stats["attempts"]] == seen
    assert p.stats["attempts"][0]["failed_checks"] == ["body_rotation"]
    assert p.status in ("optimal", "feasible") and p.verification.passed


def test_windows_are_cut_inside_the_four_leg_support_so_the_seams_keep_the_body_rotation():
    """A 2.7 m trot up a 20° ramp (windows because of its length). Cut on the touch-down knot, a
    slot boundary where the yaw's rate changes from one knot to the next, every seam of both
    attempts failed ``body_rotation``: the state's angular momentum matched the average of the two
    rates, the next window could only match one of them. Cut one knot into the support, it passes."""
    from planner import long_course

    d = courses.ramp(20, 1.4, robot="hyq", gait="trot", friction=0.7, start_floor_m=0.8, top_m=1.0)
    terrain = terrain_from_dict(d)
    cuts = []
    real = long_course.cut_time

    def recorded(window_plan, commit):
        cut = real(window_plan, commit)
        cuts.append((window_plan, commit, cut))
        return cut

    long_course.cut_time = recorded
    try:
        p = plan(make_problem(terrain))
    finally:
        long_course.cut_time = real
    _check_stitched(p, terrain, load_robot("hyq"))
    assert len(p.stats["attempts"]) == 1  # no seam failed
    assert cuts
    for wp, commit, cut in cuts:
        tr = wp.trajectory
        t = np.asarray(tr.time)
        k = int(np.argmin(np.abs(t - cut)))
        landing = sorted(s.touchdown for s in wp.footsteps if s.touchdown > 1e-9)[commit - 1]
        assert t[k - 1] == pytest.approx(landing, abs=1e-9)  # one knot after the commit-th touch-down
        assert all(tr.contact[leg][k - 1] and tr.contact[leg][k] for leg in LEGS)  # every foot down
