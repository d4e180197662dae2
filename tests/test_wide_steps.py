"""Steps that need the whole reach: gaps wider than the default deviation bounds leave room for.

The yaw and tilt deviations about the reference shrink every reach polytope by the rotation
they allow; a route whose widest gap is more than a foot's stride at the default bounds is
planned with small ones (``planner.solve.WIDE_STEP_*``), and a route that still has no plan is
answered with the gap and the stride, in numbers. The swing's straight lift-off and touch-down
points are asked for only next to a riser (``planner.model.swing``).
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from plan_checks import check_plan

from planner import courses, diagnose, solve
from planner.model.assemble import build_model
from planner.model.gait import build_schedule, make_timing
from planner.model.swing import _risers
from planner.problem import make_problem
from planner.solve import WIDE_STEP_TILT_DEVIATION_RAD, WIDE_STEP_YAW_DEVIATION_RAD, plan
from planner.terrain import DEFAULT_INSET_M, terrain_from_dict


def _problem(terrain: dict, robot: str, gait: str, **options):  # type: ignore[no-untyped-def, type-arg]
    return make_problem(terrain_from_dict(terrain), robot, gait=gait, **options)


@pytest.mark.parametrize("width", [0.2, 0.35, 0.45])
def test_widest_step_is_the_gap_between_the_insets(width: float) -> None:
    pr = _problem(courses.gap(width, "hyq", "walk"), "hyq", "walk")
    probe = solve._probe(pr, 24)
    gap, a, b = diagnose.widest_step_m(probe)  # type: ignore[misc]
    assert gap == pytest.approx(width + 2 * DEFAULT_INSET_M, abs=1e-6)
    assert {a, b} == {"near", "far"}


def test_no_widest_step_on_one_floor_and_the_smallest_on_stairs() -> None:
    flat = _problem(courses.turn(0, 1.0, robot="hyq"), "hyq", "walk")
    assert diagnose.widest_step_m(solve._probe(flat, 16)) is None
    # stairs: adjacent treads touch; only their insets separate them
    stairs = _problem(courses.stairs(0.1, 0.35, 3), "hyq", "walk")
    gap, _, _ = diagnose.widest_step_m(solve._probe(stairs, 24))  # type: ignore[misc]
    assert gap == pytest.approx(2 * DEFAULT_INSET_M, abs=1e-6)


def test_stride_grows_with_smaller_deviation_bounds() -> None:
    t = courses.gap(0.3, "hyq", "walk")
    wide = diagnose.stride_m(solve._probe(_problem(t, "hyq", "walk", max_yaw_deviation_rad=0.1,
                                                   max_tilt_deviation_rad=0.05), 24))
    tight = diagnose.stride_m(solve._probe(_problem(t, "hyq", "walk", max_yaw_deviation_rad=0.02,
                                                    max_tilt_deviation_rad=0.02), 24))
    assert 0.25 < wide < tight < 0.6
    # the shrink of a 0.1 rad yaw and 0.05 rad tilt is several centimetres a face
    assert tight - wide > 0.08


GAP_40 = courses.gap(0.4, "hyq", "walk")


@pytest.fixture(scope="module")
def gap_40_plan():  # type: ignore[no-untyped-def]
    return plan(_problem(GAP_40, "hyq", "walk"))


def test_a_40cm_gap_plans_with_small_deviation_bounds_and_says_so(gap_40_plan) -> None:  # type: ignore[no-untyped-def]
    t = GAP_40
    p = gap_40_plan
    assert p.status in ("optimal", "feasible"), p.message
    assert p.verification is not None and p.verification.passed
    assert check_plan(p, t) == []
    bounds = p.stats["deviation_bounds"]
    assert bounds["yaw_rad"] == WIDE_STEP_YAW_DEVIATION_RAD and bounds["tilt_rad"] == WIDE_STEP_TILT_DEVIATION_RAD
    assert bounds["long_stride"] is True
    assert bounds["widest_step_m"] == pytest.approx(0.46, abs=1e-3)
    assert bounds["stride_default_m"] < 0.46 < bounds["stride_m"] + 0.05
    # the body's yaw and sway stay within the small bounds about a straight, level reference
    traj = p.trajectory
    assert traj is not None
    assert np.max(np.abs(traj.yaw)) <= WIDE_STEP_YAW_DEVIATION_RAD + 1e-6
    assert np.max(np.abs(traj.pitch)) <= WIDE_STEP_TILT_DEVIATION_RAD + 1e-6
    # a foot crossed the gap in one step: some footstep lands on the far floor from the near one
    far = [s for s in p.footsteps if s.surface == "far"]
    assert far and min(s.position[0] for s in far) >= 0.70 + 0.4 + DEFAULT_INSET_M - 1e-6


@pytest.mark.parametrize(("robot", "width", "gait"), [("hyq", 0.5, "walk"), ("hyq", 0.55, "trot"),
                                                     ("go1", 0.3, "walk"), ("go1", 0.3, "trot")])
def test_wide_gaps_plan_with_the_long_stride(robot: str, width: float, gait: str) -> None:
    """HyQ's 50 cm (the issue's figure) and Go1's 30 cm gaps, on the long-stride polytopes."""
    t = courses.gap(width, robot, gait)
    p = plan(_problem(t, robot, gait))
    assert p.status in ("optimal", "feasible"), p.message
    assert p.verification is not None and p.verification.passed
    assert check_plan(p, t) == []
    assert p.stats["deviation_bounds"]["long_stride"] is True
    # one step spans the gap: from the near floor to the far one
    for leg in ("LF", "RF", "LH", "RH"):
        xs = [s.position[0] for s in p.footsteps_of(leg)]
        assert any(a < 0.70 and b > 0.70 + width for a, b in zip(xs, xs[1:], strict=False)), (leg, xs)


def test_the_standard_model_keeps_the_standard_polytopes() -> None:
    """A route without a wide gap is planned on the standard polytopes (more vertical room on stairs)."""
    pr = _problem(courses.stairs(0.1, 0.35, 2), "hyq", "walk")
    assert solve._room_for_wide_steps(pr, 20).mode == "fallback"  # type: ignore[union-attr]
    probe = solve._probe(pr, 20)
    from planner.model.kinematics import model_polytopes

    assert model_polytopes(probe) is pr.robot.reach_polytopes
    wide = solve._room_for_wide_steps(_problem(courses.gap(0.5, "hyq", "walk"), "hyq", "walk"), 28)
    assert wide is not None and wide.mode == "route" and wide.problem.options.long_stride
    assert model_polytopes(solve._probe(wide.problem, 28)) is pr.robot.stride_polytopes


def test_a_replan_keeps_the_small_deviation_bounds(gap_40_plan) -> None:  # type: ignore[no-untyped-def]
    p = solve.replan(gap_40_plan, 1.0, terrain=terrain_from_dict(GAP_40))
    assert p.status in ("optimal", "feasible"), p.message
    assert p.verification is not None and p.verification.passed
    assert p.stats["deviation_bounds"] == gap_40_plan.stats["deviation_bounds"]
    # the reference follows the previous plan's yaw (within the bound), the deviation stays within it
    traj = p.trajectory
    assert traj is not None and np.max(np.abs(traj.yaw)) <= 2 * WIDE_STEP_YAW_DEVIATION_RAD + 1e-6


def test_own_deviation_bounds_are_kept_and_the_gap_named() -> None:
    t = courses.gap(0.4, "hyq", "walk")
    p = plan(_problem(t, "hyq", "walk", max_yaw_deviation_rad=0.1, max_tilt_deviation_rad=0.04, footsteps=24))
    assert p.status == "infeasible"
    assert "deviation_bounds" not in p.stats
    m = re.search(r"crosses a (\d+) cm gap between 'near' and 'far'.*foot moves at most (\d+) cm", p.message)
    assert m, p.message
    assert int(m.group(1)) == 46 and int(m.group(2)) < 46
    assert "±0.1 rad of yaw and ±0.04 rad of tilt" in p.message
    assert "long-stride" not in p.message  # the problem's own polytopes, the standard ones


def test_swing_points_above_the_footholds_are_left_out_only_across_a_hole() -> None:
    """The conic stage leaves out the straight lift-off / touch-down points only for steps across a hole."""
    for terrain, riser in ((courses.gap(0.2, "hyq", "walk"), False), (courses.stairs(0.1, 0.4, 2), True)):
        pr = _problem(terrain, "hyq", "walk")
        n = solve.choose_footsteps(pr)
        sw, sh, fi = solve._durations(pr)
        s1 = build_schedule("walk", n, make_timing(sw, sh, fi, pr.options.dt, 1, None))
        m1 = build_model(pr, "milp", s1)
        milp = solve.solve_milp_stage(m1, pr)
        assert milp.fixed is not None, milp.status
        fine = make_timing(sw, sh, fi, pr.options.dt, None, None)
        s2 = build_schedule("walk", n, fine, swing_matrix=milp.fixed.swing)
        m2 = build_model(pr, "conic", s2, milp.fixed)
        fh = np.vstack([m2.ctx.initial_feet, milp.fixed.footholds])
        crossed = False
        for leg in range(4):
            sch = m2.ctx.schedule
            rows = np.nonzero(sch.target_foothold[leg] >= 0)[0]
            starts = [k for k in rows if k == rows[0] or sch.target_foothold[leg, k - 1] < 0]
            prev = [int(sch.foothold_at[leg, k]) for k in starts]
            nxt = [int(sch.target_foothold[leg, k]) for k in starts]
            lift, touch = _risers(m2.ctx, leg, prev, nxt)
            dz = fh[nxt, 2] - fh[prev, 2]
            xy0, xy1 = fh[prev, 0], fh[nxt, 0]
            across = (np.minimum(xy0, xy1) < 0.70) & (np.maximum(xy0, xy1) > 0.90)  # over the gap
            if not riser:
                # a step across the gap needs neither; a step on one floor keeps both
                assert np.array_equal(lift, ~across) and np.array_equal(touch, ~across)
            else:  # solid ground all the way: every step keeps them
                assert lift.all() and touch.all() and (dz > 0.01).any()
            crossed = crossed or bool(across.any())
        assert riser or crossed  # the gap case did step across it
