"""Replans that rejoin the previous plan (planner.rejoin): the next footsteps planned from the
state, then the previous plan as it was.

The stitched plan must start at the state, be the previous plan knot for knot from the join on,
be verified as a whole, and say that it rejoined; a window that cannot be planned or verified
falls back to replanning the whole rest, saying why.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from planner import courses
from planner.errors import InvalidInputError
from planner.plan import LEGS
from planner.problem import make_problem
from planner.solve import plan, replan
from planner.state import state_at
from planner.terrain import terrain_from_dict


@pytest.fixture(scope="module")
def walk():  # type: ignore[no-untyped-def]
    p = plan(make_problem("flat", "hyq", gait="walk"))
    assert p.status in ("optimal", "feasible") and p.verification.passed, p.message
    return p


@pytest.fixture(scope="module")
def go1_ramp():  # type: ignore[no-untyped-def]
    terrain = terrain_from_dict(courses.ramp(12, 1.0, robot="go1", gait="walk"))
    p = plan(make_problem(terrain, "go1", gait="walk"))
    assert p.status in ("optimal", "feasible") and p.verification.passed, p.message
    return p, terrain


def _assert_rejoins(new, previous, state, t_cut: float) -> dict:
    """The stitched plan starts at ``state`` and is ``previous`` from the join on; returns the window stats."""
    assert new.status in ("optimal", "feasible") and new.verification.passed, new.message
    window = new.stats["replan_window"]
    tr, old = new.trajectory, previous.trajectory
    t_old = np.asarray(old.time)
    k_cut = int(np.argmin(np.abs(t_old - t_cut)))
    k_join = int(np.argmin(np.abs(t_old - window["previous_join_s"])))
    assert window["previous_join_s"] == pytest.approx(window["join_s"] + t_cut)
    # one knot per knot of the previous plan after the cut, and its end
    assert tr.n_knots == old.n_knots - k_cut
    assert window["knots"] == k_join - k_cut + 1 < tr.n_knots
    j = k_join - k_cut  # the join in the new plan
    assert np.allclose(tr.com[0], state.com_m, atol=1e-6)
    assert np.allclose(tr.com_velocity[0], state.com_velocity_m_s, atol=1e-6)
    for name in ("com", "com_velocity", "com_acceleration", "angular_momentum", "margin"):
        assert np.array_equal(np.asarray(getattr(tr, name))[j:], np.asarray(getattr(old, name))[k_join:]), name
    assert np.array_equal(tr.orientation_rpy()[j:], old.orientation_rpy()[k_join:])
    for leg in LEGS:
        assert np.array_equal(np.asarray(tr.feet[leg])[j:], np.asarray(old.feet[leg])[k_join:]), leg
        assert np.array_equal(np.asarray(tr.forces[leg])[j:], np.asarray(old.forces[leg])[k_join:]), leg
    # the window ends in the previous plan's state: the knot before the join continues into it
    # by the plan's own integration (r⁺ = r + Δt ṙ + Δt²/2 r̈), as the verifier's dynamics check reads it
    dt = new.dt
    pred = tr.com[j - 1] + dt * tr.com_velocity[j - 1] + 0.5 * dt**2 * tr.com_acceleration[j - 1]
    assert np.allclose(pred, tr.com[j], atol=1e-6)
    # the contacts to come are the previous plan's, one footstep per foothold (a foot standing
    # across the join is one footstep), and every foothold after the window is the previous one
    left = sorted((s for s in previous.footsteps if s.touchdown > t_cut + 1e-9), key=lambda s: (s.touchdown, s.leg))
    landed = sorted((s for s in new.footsteps if s.touchdown > 1e-9), key=lambda s: (s.touchdown, s.leg))
    assert [(s.leg, s.surface) for s in landed] == [(s.leg, s.surface) for s in left]
    assert [s.touchdown for s in landed] == pytest.approx([s.touchdown - t_cut for s in left], abs=1e-9)
    assert new.stats["footsteps"] == len(left)
    n = window["footsteps"]
    for s_new, s_old in zip(landed[n:], left[n:], strict=True):
        assert np.allclose(s_new.position, s_old.position, atol=1e-9)
    for leg in LEGS:  # each leg's last window footstep is the previous foothold it stands on at the join
        mine = [s for s in landed[:n] if s.leg == leg]
        theirs = [s for s in left[:n] if s.leg == leg]
        assert mine and np.allclose(mine[-1].position, theirs[-1].position, atol=1e-5), leg
    assert {c.name for c in new.verification.checks} >= {"integration_consistency", "angular_momentum_residual",
                                                         "body_rotation", "start_state", "goal_reached"}
    return window


def test_a_trot_replanned_with_its_goal_rejoins_the_plan_after_the_window(trot):
    state, t_cut = state_at(trot, 1.0)
    new = replan(trot, 1.0)
    window = _assert_rejoins(new, trot, state, t_cut)
    assert window["footsteps"] == 4 and new.stats["replan_path"] == "fixed_integers"  # the default: one per leg
    assert new.stats["replan_reference"] == "continued"
    assert "replan_window_failed" not in new.stats
    # the window's own conic objective is reported as the window's, not as the plan's
    assert "objective" not in new.stats and np.isfinite(new.stats["replan_window_objective"])


def test_a_measured_walk_state_off_the_plan_is_absorbed_by_the_window(walk):
    # 2 cm aside and 0.05 m/s faster sideways at t = 2 s: the window plans from there, and the
    # plan after it is the previous plan's, knot for knot
    planned, t_cut = state_at(walk, 2.0)
    measured = dataclasses.replace(planned, com_m=tuple(np.add(planned.com_m, (0.0, 0.02, 0.0))),
                                   com_velocity_m_s=tuple(np.add(planned.com_velocity_m_s, (0.0, 0.05, 0.0))))
    new = replan(walk, 2.0, start_state=measured)
    _assert_rejoins(new, walk, measured, t_cut)
    assert new.stats["replan_state"] == "measured"
    # the first knots are not the previous plan's: the window moved the body back onto it
    k_cut = int(np.argmin(np.abs(np.asarray(walk.trajectory.time) - t_cut)))
    assert abs(new.trajectory.com[1, 1] - walk.trajectory.com[k_cut + 1, 1]) > 0.01


def test_a_shorter_window_plans_fewer_knots_and_still_rejoins(walk):
    state, t_cut = state_at(walk, 1.0)
    four = replan(walk, 1.0)  # the default
    eight = replan(walk, 1.0, replan_window_footsteps=8)
    w4 = _assert_rejoins(four, walk, state, t_cut)
    w8 = _assert_rejoins(eight, walk, state, t_cut)
    assert (w4["footsteps"], w8["footsteps"]) == (4, 8)
    assert w4["knots"] < w8["knots"]


def test_a_go1_ramp_walk_rejoins(go1_ramp):
    previous, terrain = go1_ramp
    at = round(0.4 * float(previous.trajectory.time[-1]), 2)
    planned, t_cut = state_at(previous, at)
    measured = dataclasses.replace(planned, com_m=tuple(np.add(planned.com_m, (0.02, 0.0, 0.0))))
    new = replan(previous, at, terrain=terrain, start_state=measured)
    _assert_rejoins(new, previous, measured, t_cut)


@pytest.mark.parametrize("off", [None, 0])
def test_without_a_window_the_whole_rest_is_replanned(trot, off):
    new = replan(trot, 1.0, replan_window_footsteps=off)
    assert new.status in ("optimal", "feasible") and new.verification.passed, new.message
    assert "replan_window" not in new.stats and "replan_window_failed" not in new.stats
    assert new.stats["replan_path"] == "fixed_integers" and np.isfinite(new.stats["objective"])


def test_a_ramp_trot_whose_sway_runs_at_its_rate_bound_rejoins_from_its_own_state():
    # HyQ trotting up a 15° ramp sways at its tilt-rate bound knot after knot. The force polish
    # re-solves that sway; it used to keep only the stance feet within reach, so the plan's own
    # motion left the swing points of its model (up to 4 cm) and a window on its own contacts
    # from its own state had no motion. The polish now keeps the swing points too.
    terrain = terrain_from_dict(courses.ramp(15, 1.2, robot="hyq", gait="trot"))
    previous = plan(make_problem(terrain, "hyq", gait="trot"))
    assert previous.status in ("optimal", "feasible") and previous.verification.passed, previous.message
    at = 4.1
    state, t_cut = state_at(previous, at)
    new = replan(previous, at, terrain=terrain, replan_window_footsteps=8)  # the window that had no motion
    _assert_rejoins(new, previous, state, t_cut)


def test_a_moved_goal_replans_the_whole_rest(trot):
    goal = (trot.goal["xy"][0] + 0.05, trot.goal["xy"][1])
    new = replan(trot, 1.0, goal=goal)
    assert new.status in ("optimal", "feasible") and new.verification.passed, new.message
    assert "replan_window" not in new.stats
    assert np.linalg.norm(new.trajectory.com[-1, :2] - np.asarray(goal)) <= 0.03 + 1e-6


def test_too_few_footsteps_left_for_the_window_says_so_and_replans_the_rest(trot):
    late = float(trot.trajectory.time[-1]) - 1.0
    new = replan(trot, late, replan_window_footsteps=8)
    assert new.status in ("optimal", "feasible") and new.verification.passed, new.message
    assert "replan_window" not in new.stats
    assert "no more than the window's 8" in new.stats["replan_window_failed"]


def test_a_window_that_cannot_rejoin_falls_back_to_the_whole_rest(trot, monkeypatch):
    # a join state 30 cm off the previous plan (as if the plan's state were corrupt) cannot be
    # reached: the window has no plan, the whole rest is replanned, and the stats say why
    import planner.rejoin as rejoin

    real = rejoin.join_state

    def far(previous, k_touchdown):  # type: ignore[no-untyped-def]
        s = real(previous, k_touchdown)
        return dataclasses.replace(s, com_m=tuple(np.add(s.com_m, (0.3, 0.0, 0.0))))

    monkeypatch.setattr(rejoin, "join_state", far)
    new = replan(trot, 1.0)
    assert new.status in ("optimal", "feasible") and new.verification.passed, new.message
    assert "replan_window" not in new.stats
    assert "infeasible" in new.stats["replan_window_failed"]
    assert new.stats["replan_path"] == "fixed_integers"


def test_a_window_failing_only_joint_torque_is_repaired_on_its_knots_and_still_rejoins(trot, monkeypatch):
    # the first verification of the stitched plan says joint_torque failed (and nothing else): a
    # repair round re-solves the window with the exact Jacobians, and the stitched plan is verified again
    import planner.stages.torque_repair as repair

    real = repair.verify
    seen = []

    def torque_fails_once(plan_, terrain, robot):  # type: ignore[no-untyped-def]
        report = real(plan_, terrain, robot)
        seen.append(plan_.trajectory.n_knots)
        if len(seen) == 1:
            checks = tuple(dataclasses.replace(c, passed=False) if c.name == "joint_torque" else c
                           for c in report.checks)
            return dataclasses.replace(report, checks=checks, passed=False)
        return report

    monkeypatch.setattr(repair, "verify", torque_fails_once)
    state, t_cut = state_at(trot, 1.0)
    new = replan(trot, 1.0)
    _assert_rejoins(new, trot, state, t_cut)
    assert new.stats["torque_repairs"] == 1
    k_cut = int(np.argmin(np.abs(np.asarray(trot.trajectory.time) - t_cut)))
    assert seen == [trot.trajectory.n_knots - k_cut] * 2  # both times the whole stitched plan


@pytest.mark.parametrize("value", [2, -1, 4.5, True, "8"])
def test_a_bad_window_names_the_option(trot, value):
    with pytest.raises(InvalidInputError) as err:
        replan(trot, 1.0, replan_window_footsteps=value)
    assert "replan_window_footsteps" in str(err.value) and "at least 4" in str(err.value)


def test_the_join_state_is_for_the_conic_stage_only(trot):
    from planner.model.assemble import build_model
    from planner.model.gait import build_schedule, make_timing
    from planner.rejoin import join_state

    problem = dataclasses.replace(make_problem("flat", "hyq", gait="trot", footsteps=4),
                                  end_state=join_state(trot, 20))
    sched = build_schedule("trot", 4, make_timing(0.45, 0.14, 0.14, 0.05, 1))
    with pytest.raises(ValueError, match="conic stage only"):
        build_model(problem, "milp", sched)
