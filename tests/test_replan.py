"""Planning from the robot's state and replanning (issue 13, item 1 and 2).

A replanned plan starts exactly at the state of the previous plan at the cut
(the verifier's ``start_state`` check and these tests compare the first knot),
is verified as a whole, and says which path it took.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from planner.errors import InvalidInputError
from planner.plan import LEGS, plan_from_dict
from planner.problem import make_problem
from planner.robot import load_robot
from planner.solve import plan, replan
from planner.state import StartState, start_state_from, state_at
from planner.terrain import load_terrain
from planner.verify import verify


def _assert_starts_at(new, state):
    tr = new.trajectory
    assert tr is not None
    assert np.allclose(tr.com[0], state.com_m, atol=1e-6)
    assert np.allclose(tr.com_velocity[0], state.com_velocity_m_s, atol=1e-6)
    assert np.allclose(tr.angular_momentum[0], state.angular_momentum_nms, atol=1e-5)
    rpy = tr.orientation_rpy()[0]
    assert np.allclose(rpy[:2], state.rpy_rad[:2], atol=1e-6)
    assert abs((rpy[2] - state.rpy_rad[2] + np.pi) % (2 * np.pi) - np.pi) < 1e-6
    for leg, name in enumerate(LEGS):
        assert np.allclose(tr.feet[name][0], state.feet_m[leg], atol=1e-6), name
        assert bool(tr.contact[name][0]) == state.in_stance[leg], name
    check = {c.name: c for c in new.verification.checks}["start_state"]
    assert check.passed and "no start state" not in check.detail


def test_replan_mid_walk_reuses_the_contacts_and_starts_at_the_state(trot):
    state, t_cut = state_at(trot, 1.0)
    assert all(state.in_stance) and np.linalg.norm(state.com_velocity_m_s) > 0.05  # moving, not at rest
    goal = (trot.goal["xy"][0] + 0.05, trot.goal["xy"][1])
    new = replan(trot, 1.0, goal=goal)
    assert new.status in ("optimal", "feasible") and new.verification.passed, new.message
    assert new.stats["replan_path"] == "fixed_integers"
    assert new.stats["replan_from_s"] == pytest.approx(t_cut)
    _assert_starts_at(new, state)
    # the contacts still to come are the previous plan's, on the same surfaces, shifted in time
    left = sorted((s for s in trot.footsteps if s.touchdown > t_cut + 1e-9), key=lambda s: (s.touchdown, s.leg))
    landed = sorted((s for s in new.footsteps if s.touchdown > 1e-9), key=lambda s: (s.touchdown, s.leg))
    assert [(s.leg, s.surface) for s in landed] == [(s.leg, s.surface) for s in left]
    assert [s.touchdown for s in landed] == pytest.approx([s.touchdown - t_cut for s in left], abs=1e-9)
    assert np.linalg.norm(new.trajectory.com[-1, :2] - np.asarray(goal)) <= 0.03 + 1e-6
    # round trip: the state travels with the plan and the verifier checks it from the JSON alone
    again = plan_from_dict(json.loads(new.to_json()))
    assert again.start["state"]["in_stance"] == [True] * 4
    assert verify(again, load_terrain("flat"), load_robot("hyq")).passed


@pytest.mark.parametrize("window", [8, None], ids=["rejoining", "whole_rest"])
def test_replan_with_feet_in_swing_finishes_the_step(trot, window):
    state, t_cut = state_at(trot, 0.25)
    swinging = [LEGS[i] for i in range(4) if not state.in_stance[i]]
    assert sorted(swinging) == ["LF", "RH"] and state.swing_remaining_s > 0
    new = replan(trot, 0.25, replan_window_footsteps=window)
    assert new.status in ("optimal", "feasible") and new.verification.passed, new.message
    assert ("replan_window" in new.stats) == (window is not None), new.stats.get("replan_window_failed")
    _assert_starts_at(new, state)
    for name in swinging:
        leg = LEGS.index(name)
        first = new.footsteps_of(name)[0]
        # the first footstep of a foot in the air is where it lands, when the state says
        assert first.touchdown == pytest.approx(state.swing_remaining_s, abs=1e-9)
        assert np.allclose(first.position, state.swing_targets_m[leg], atol=1e-6)
        k_land = int(np.argmin(np.abs(new.trajectory.time - first.touchdown)))
        assert not new.trajectory.contact[name][:k_land].any() and new.trajectory.contact[name][k_land]


def test_replan_runs_the_milp_when_the_contacts_cannot_be_reused(trot):
    left = sum(1 for s in trot.footsteps if s.touchdown > 1.0 + 1e-9)
    new = replan(trot, 1.0, footsteps=left + 2)
    assert new.stats["replan_path"] == "milp"
    assert f"{left + 2} footsteps asked" in new.stats["replan_reason"]
    assert new.status in ("optimal", "feasible") and new.verification.passed, new.message
    _assert_starts_at(new, state_at(trot, 1.0)[0])
    assert len([s for s in new.footsteps if s.touchdown > 1e-9]) == left + 2
    # the MILP started from the previous contacts: every one still to come seeded a foothold
    assert new.stats["milp_seeded_footsteps"] == left


@pytest.mark.parametrize("at_s", [1.05, 1.3])
def test_the_replan_milp_plans_from_a_state_in_swing(trot, at_s):
    # cut with two feet in the air (0.25 s and 0.05 s before they land): a coarse MILP knot over
    # the rest of the swing carried the state's velocity unchanged to the touchdown, and the next
    # support's CoM box came before the state's momentum could be turned; no MILP plan at any
    # footstep count
    state, t_cut = state_at(trot, at_s)
    assert not all(state.in_stance)
    left = sum(1 for s in trot.footsteps if s.touchdown > t_cut + 1e-9)
    new = replan(trot, at_s, footsteps=left + 2)
    assert new.stats["replan_path"] == "milp"
    assert new.status in ("optimal", "feasible") and new.verification.passed, new.message
    _assert_starts_at(new, state)
    for leg in state.swinging:  # the feet in the air land where they were going
        first = min((s for s in new.footsteps if s.leg == LEGS[leg] and s.touchdown > 1e-9), key=lambda s: s.touchdown)
        assert np.allclose(first.position, state.swing_targets_m[leg], atol=1e-6)


def test_a_plan_from_a_measured_state_off_the_previous_plan(trot):
    # the robot 0.1 m/s slower and drifting 0.05 m/s sideways, cut 0.25 s before two feet land:
    # the MILP's CoM boxes of the next support, met by a motion planned with them from rest,
    # left no plan at any footstep count
    import dataclasses

    state, _ = state_at(trot, 1.1)
    assert not all(state.in_stance)
    measured = dataclasses.replace(state, com_velocity_m_s=tuple(np.add(state.com_velocity_m_s, (-0.1, 0.05, 0.0))))
    goal = (trot.goal["xy"][0], trot.goal["xy"][1], trot.goal["yaw"])
    new = plan(make_problem("flat", "hyq", gait="trot", start_state=measured, goal=goal))
    assert new.status in ("optimal", "feasible") and new.verification.passed, new.message
    _assert_starts_at(new, measured)


@pytest.mark.parametrize("window", [8, None], ids=["rejoining", "whole_rest"])
def test_a_replan_from_a_measured_state_keeps_the_previous_contacts(trot, window):
    # the robot 2 cm ahead of the plan and 0.05 m/s faster at t = 1 s: only the conic stage runs,
    # on the previous plan's contacts, and the plan starts at the measured state, not the plan's
    planned, t_cut = state_at(trot, 1.0)
    measured = dataclasses.replace(planned, com_m=tuple(np.add(planned.com_m, (0.02, 0.0, 0.0))),
                                   com_velocity_m_s=tuple(np.add(planned.com_velocity_m_s, (0.05, 0.0, 0.0))),
                                   shift_remaining_s=None)  # the gait clock is the plan's, whatever the robot says
    new = replan(trot, 1.0, start_state=measured.to_dict(), replan_window_footsteps=window)
    assert new.status in ("optimal", "feasible") and new.verification.passed, new.message
    assert ("replan_window" in new.stats) == (window is not None), new.stats.get("replan_window_failed")
    assert new.stats["replan_path"] == "fixed_integers" and new.stats["replan_state"] == "measured"
    _assert_starts_at(new, measured)
    assert np.linalg.norm(np.asarray(new.trajectory.com[0]) - planned.com_m) == pytest.approx(0.02, abs=1e-6)
    assert new.start["state"]["shift_remaining_s"] == pytest.approx(planned.shift_remaining_s)
    left = sorted((s for s in trot.footsteps if s.touchdown > t_cut + 1e-9), key=lambda s: (s.touchdown, s.leg))
    landed = sorted((s for s in new.footsteps if s.touchdown > 1e-9), key=lambda s: (s.touchdown, s.leg))
    assert [(s.leg, s.surface) for s in landed] == [(s.leg, s.surface) for s in left]
    assert replan(trot, 1.0).stats["replan_state"] == "previous_plan"


@pytest.mark.parametrize("window", [8, None], ids=["rejoining", "whole_rest"])
def test_a_measured_swing_target_off_the_plan_is_where_the_foot_lands(trot, window):
    # mid-swing, the robot measures its swinging feet landing 3 cm farther on than planned
    planned, _ = state_at(trot, 1.1)
    swinging = [leg for leg in range(4) if not planned.in_stance[leg]]
    assert swinging
    targets = np.array(planned.swing_targets_m, float)
    targets[swinging, 0] += 0.03
    measured = dataclasses.replace(planned, swing_targets_m=tuple(map(tuple, targets)))
    new = replan(trot, 1.1, start_state=measured, replan_window_footsteps=window)
    assert new.status in ("optimal", "feasible") and new.verification.passed, new.message
    assert ("replan_window" in new.stats) == (window is not None), new.stats.get("replan_window_failed")
    assert new.stats["replan_path"] == "fixed_integers"
    for leg in swinging:
        first = min((s for s in new.footsteps if s.leg == LEGS[leg] and s.touchdown > 1e-9), key=lambda s: s.touchdown)
        assert np.allclose(first.position, targets[leg], atol=1e-6), LEGS[leg]
        assert first.touchdown == pytest.approx(planned.swing_remaining_s, abs=1e-9)


def test_a_measured_state_a_replan_cannot_continue_is_refused_with_the_field_named(trot):
    planned, t_cut = state_at(trot, 1.0)
    assert all(planned.in_stance)
    lifted = dataclasses.replace(planned, in_stance=(False, True, True, False), swing_targets_m=planned.feet_m,
                                 swing_remaining_s=0.2)
    with pytest.raises(InvalidInputError) as exc:
        replan(trot, 1.0, start_state=lifted)
    assert exc.value.field == "start_state.in_stance"
    assert "LF+RF+LH+RH in stance" in exc.value.reason and "RF+LH" in exc.value.reason
    with pytest.raises(InvalidInputError) as exc:
        replan(trot, 1.0, start_state=dataclasses.replace(planned, gait_phase=1 - planned.gait_phase))
    assert exc.value.field == "start_state.gait_phase"
    with pytest.raises(InvalidInputError) as exc:
        replan(trot, 1.0, start_state={**planned.to_dict(), "com_m": [0.0, 0.0]})
    assert exc.value.field == "start_state.com_m"


def test_a_plan_from_a_measured_state_before_a_wide_gap_gets_the_small_deviation_bounds():
    # HyQ walking toward a 45 cm gap, its state at 0.3 of the plan with the CoM 2 cm on: the
    # first plan crossed with the small deviation bounds and the long stride, which a plan from
    # a state did not get (no plan with 24, 36 or 52 footsteps)
    import dataclasses

    from planner import courses
    from planner.terrain import terrain_from_dict

    tdict = courses.gap(0.45, "hyq", "walk")
    terrain = terrain_from_dict(tdict)
    first = plan(make_problem(terrain, "hyq", gait="walk"))
    assert first.status in ("optimal", "feasible") and first.verification.passed, first.message
    assert first.stats["deviation_bounds"]["long_stride"]
    state, _ = state_at(first, round(0.3 * float(first.trajectory.time[-1]), 2))
    measured = dataclasses.replace(state, com_m=tuple(np.add(state.com_m, (0.02, 0.0, 0.0))))
    goal = tdict["task"]["goal"]
    new = plan(make_problem(terrain, "hyq", gait="walk", start_state=measured,
                            goal=(goal["xy"][0], goal["xy"][1], goal.get("yaw", 0.0))))
    assert new.status in ("optimal", "feasible") and new.verification.passed, new.message
    assert new.stats["deviation_bounds"]["long_stride"]
    _assert_starts_at(new, measured)


def _stairs_plan(riser_m: float, tread_m: float, robot: str, gait: str):
    """(terrain dict, terrain, verified plan) up three risers of ``riser_m`` on ``tread_m`` treads."""
    from planner import courses
    from planner.terrain import terrain_from_dict

    tdict = courses.stairs(riser_m, tread_m, 3, robot=robot, gait=gait)
    terrain = terrain_from_dict(tdict)
    first = plan(make_problem(terrain, robot, gait=gait))
    assert first.status in ("optimal", "feasible") and first.verification.passed, first.message
    return tdict, terrain, first


@pytest.fixture(scope="module")
def go1_stairs_trot():
    """Go1 trotting up three 7 cm risers of 25 cm treads (:func:`_stairs_plan`)."""
    return _stairs_plan(0.07, 0.25, "go1", "trot")


def test_a_measured_state_faster_than_the_velocity_bound_is_planned_back_within_it(go1_stairs_trot):
    # Go1 trotting up 7 cm stairs, measured 0.1 m/s faster than its plan: 0.36 m/s along x where
    # the planner's bound is 0.33, so knot 0 broke the bound and there was no plan at any count
    import dataclasses

    from planner.model.dynamics import motion_bounds

    tdict, terrain, first = go1_stairs_trot
    state, _ = state_at(first, 2.0)
    measured = dataclasses.replace(state, com_velocity_m_s=tuple(np.add(state.com_velocity_m_s, (0.1, 0.0, 0.0))))
    vmax, amax = motion_bounds(load_robot("go1").com_height_m)
    assert measured.com_velocity_m_s[0] > vmax[0]
    goal = tdict["task"]["goal"]
    new = plan(make_problem(terrain, "go1", gait="trot", start_state=measured,
                            goal=(goal["xy"][0], goal["xy"][1], goal.get("yaw", 0.0))))
    assert new.status in ("optimal", "feasible") and new.verification.passed, new.message
    _assert_starts_at(new, measured)
    vx = np.abs(np.asarray(new.trajectory.com_velocity)[:, 0])
    t = np.asarray(new.trajectory.time)
    # within the bound once the start's excess has come down at half the acceleration bound
    late = t >= (measured.com_velocity_m_s[0] - vmax[0]) / (0.5 * amax[0]) + 1e-6
    assert late.any() and vx[late].max() <= vmax[0] * 1.001  # (heading = x here: the stairs go along x)


def test_a_goal_moved_farther_gets_more_footsteps(trot):
    # the goal 50 cm beyond the previous one: the 12 footsteps left cannot reach it (the MILP
    # proved it) and the replan gave up; it now tries more, as a plan does
    at_s = 1.12
    state, t_cut = state_at(trot, at_s)
    left = sum(1 for s in trot.footsteps if s.touchdown > t_cut + 1e-9)
    goal = (trot.goal["xy"][0] + 0.5, trot.goal["xy"][1], trot.goal["yaw"])
    new = replan(trot, at_s, goal=goal)
    assert new.status in ("optimal", "feasible") and new.verification.passed, new.message
    assert new.stats["replan_path"] == "milp"
    assert new.stats["footsteps"] > left
    _assert_starts_at(new, state)
    assert np.linalg.norm(new.trajectory.com[-1, :2] - np.asarray(goal[:2])) <= 0.03 + 1e-6


def test_a_replan_asked_for_a_footstep_count_keeps_it(trot):
    # the count a user asks for is not grown: with too few for the goal the replan says so
    goal = (trot.goal["xy"][0] + 0.5, trot.goal["xy"][1], trot.goal["yaw"])
    new = replan(trot, 1.12, goal=goal, footsteps=12)
    assert new.status == "infeasible"
    assert "footstep_counts_tried" not in new.stats
    assert "12 footsteps" in new.message


def test_the_replan_milp_start_rounds_to_the_previous_surfaces():
    """The MIP start takes a seeded foothold's surface whatever the relaxation says (if a candidate)."""
    from planner.model.assemble import build_model
    from planner.model.gait import build_schedule, make_timing
    from planner.model.rounding import mip_start, seed_from_steps
    from planner.solve import _durations

    pr = make_problem("exp3_stones", "hyq", gait="walk", footsteps=8)
    sw, sh, fi = _durations(pr)
    m = build_model(pr, "milp", build_schedule("walk", 8, make_timing(sw, sh, fi, pr.options.dt, 1, None)))
    ctx = m.ctx
    cand = ctx.extra["candidates"]
    # each leg's second footstep (foothold variables in schedule order: walk LF, RH, RF, LH)
    # seeded with a candidate other than the one the relaxation's point is nearest to
    ids = [s.id for s in ctx.surfaces]
    per_leg = {}
    for leg in range(4):
        var = [int(ctx.schedule.after[j + 1, leg]) - 4 for j in range(ctx.schedule.n_slots)
               if ctx.schedule.swing_const[j, leg] > 0.5]
        first, second = var[0], var[1]
        per_leg[leg] = [ids[cand[first][0]], ids[cand[second][-1]] if leg else "no_such_surface"]
    seed = seed_from_steps(ctx, per_leg)
    assert len(seed) == 7  # two per leg; the unknown id seeds nothing
    far = np.full(ctx.foothold_var.shape, 1e3)  # a relaxation far from every surface

    def value(var):
        return far if var is ctx.foothold_var else np.zeros(var.shape)

    h = mip_start(ctx, seed)(value)[ctx.region_choice]
    for i, r in seed.items():
        assert h[i, r] == 1.0 and h[i].sum() == 1.0
    unseeded = mip_start(ctx)(value)[ctx.region_choice]
    assert any(unseeded[i, r] == 0.0 for i, r in seed.items())  # the seed changed the rounding


def test_a_walk_replanned_in_the_middle_of_a_swing():
    walk = plan(make_problem("flat", "go1", gait="walk", footsteps=8, goal=(0.25, 0.0)))
    assert walk.verification.passed, walk.message
    lifts = sorted(s.liftoff for s in walk.footsteps if s.liftoff is not None)
    t = lifts[1] + 0.1  # inside the second step's swing
    state, _ = state_at(walk, t)
    assert sum(not s for s in state.in_stance) == 1
    new = replan(walk, t)
    assert new.status in ("optimal", "feasible") and new.verification.passed, new.message
    _assert_starts_at(new, state)


def test_plan_from_a_hand_made_state():
    # standing still with the feet off the nominal stance and the body yawed 0.2 rad
    p0 = make_problem("flat", "hyq", gait="trot", footsteps=4, goal=(0.15, 0.0, 0.2))
    nominal = np.asarray(p0.robot.nominal_feet_m)
    c, s = np.cos(0.2), np.sin(0.2)
    rz = np.array([[c, -s], [s, c]])
    feet = np.column_stack([(nominal[:, :2] + np.array([0.03, 0.0])) @ rz.T, np.zeros(4)])
    state = StartState(feet_m=tuple(map(tuple, feet)), in_stance=(True,) * 4,
                       com_m=(0.0, 0.0, float(p0.robot.com_height_m)), rpy_rad=(0.0, 0.0, 0.2))
    p = plan(make_problem("flat", "hyq", gait="trot", footsteps=4, goal=(0.15, 0.0, 0.2), start_state=state))
    assert p.status in ("optimal", "feasible") and p.verification.passed, p.message
    _assert_starts_at(p, state)


def test_the_verifier_catches_a_plan_that_does_not_start_at_its_state(trot):
    new = replan(trot, 1.0)
    tr = new.trajectory
    com = tr.com.copy()
    com[0, 0] += 0.01
    bad = dataclasses.replace(new, trajectory=dataclasses.replace(tr, com=com))
    v = verify(bad, load_terrain("flat"), load_robot("hyq"))
    check = {c.name: c for c in v.checks}["start_state"]
    assert not check.passed and "CoM off by 0.01" in check.detail


@pytest.mark.parametrize(("change", "field", "why"), [
    ({"feet_m": [[0, 0, 0]] * 3}, "start_state.feet_m", "4 rows"),
    ({"in_stance": [False, True, True, False]}, "start_state.swing_targets_m", "in swing"),
    ({"in_stance": [False, True, True, True], "swing_targets_m": [[0, 0, 0]] * 4, "swing_remaining_s": 0.1},
     "start_state.in_stance", "LF+RH"),
    ({"in_stance": [False] * 4}, "start_state.swing_targets_m", "swing"),
    ({"com_m": [0, float("nan"), 0.5]}, "start_state.com_m", "NaN"),
    ({"speed": 1.0}, "start_state.speed", "unknown field"),
])
def test_bad_start_states_name_the_field(change, field, why):
    base = {"feet_m": [[0.37, 0.2, 0], [0.37, -0.2, 0], [-0.37, 0.2, 0], [-0.37, -0.2, 0]],
            "in_stance": [True] * 4, "com_m": [0, 0, 0.56]}
    with pytest.raises(InvalidInputError) as exc:
        start_state_from({**base, **change}, "trot")
    assert exc.value.field == field and why in str(exc.value)


def test_a_stance_foot_off_the_ground_is_refused_with_the_foot_named():
    p0 = make_problem("flat", "hyq", gait="trot", footsteps=4, goal=(0.1, 0.0))
    feet = np.column_stack([np.asarray(p0.robot.nominal_feet_m)[:, :2], np.zeros(4)])
    feet[2, 2] = 0.05
    state = StartState(feet_m=tuple(map(tuple, feet)), in_stance=(True,) * 4, com_m=(0.0, 0.0, 0.56))
    p = plan(make_problem("flat", "hyq", gait="trot", footsteps=4, goal=(0.1, 0.0), start_state=state))
    assert p.status == "infeasible" and "LH stance foot" in p.message and "5.0 cm" in p.message


def test_replan_refuses_what_it_cannot_do(trot):
    with pytest.raises(InvalidInputError) as exc:
        replan(trot, trot.duration_s + 1.0)
    assert exc.value.field == "at_time_s"
    with pytest.raises(InvalidInputError) as exc:
        replan(dataclasses.replace(trot, gait="free"), 1.0)
    assert exc.value.field == "gait" and "walk and trot" in str(exc.value)


def test_the_reference_starts_turning_at_the_states_rate():
    from planner.body_reference import BodyReference, euler_rates, rotation_zyx, start_at_orientation
    from planner.body_reference import angular_velocity as omega_of

    t = np.linspace(0.0, 1.0, 2001)  # fine: the blend's own curvature must not show in one step
    flat = BodyReference(time_s=t, xy_m=np.zeros((len(t), 2)), yaw_rad=np.zeros(len(t)), pitch_rad=np.zeros(len(t)),
                         roll_rad=np.zeros(len(t)), com_height_m=np.full(len(t), 0.5))
    rpy = np.array([0.02, -0.03, 0.4])
    omega = np.array([0.1, -0.3, 0.2])  # world frame, rad/s
    ref = start_at_orientation(flat, rpy, 0.78, omega)
    assert np.allclose([ref.roll_rad[0], ref.pitch_rad[0], ref.yaw_rad[0]], rpy, atol=1e-12)
    rot = rotation_zyx(ref.yaw_rad[:3], ref.pitch_rad[:3], ref.roll_rad[:3])
    assert np.allclose(omega_of(rot, t[:3])[0], omega, atol=5e-3)  # the reference turns at the state's rate
    # and ends on the tail within the blend
    k = int(np.searchsorted(t, 0.8))
    assert np.allclose([ref.roll_rad[k], ref.pitch_rad[k]], 0.0, atol=1e-9)
    still = start_at_orientation(flat, rpy, 0.78)
    assert np.allclose(np.diff([still.pitch_rad[0], still.pitch_rad[1]]), 0.0, atol=1e-6)
    assert np.allclose(euler_rates(np.zeros(3), omega), omega)  # level body: Euler rates are ω


def test_state_at_carries_the_bodys_angular_velocity(trot):
    state, t_cut = state_at(trot, 1.0)
    tr = trot.trajectory
    k = int(np.argmin(np.abs(tr.time - t_cut)))
    from planner.body_reference import angular_velocity, rotation_zyx

    rpy = tr.orientation_rpy()
    omega = angular_velocity(rotation_zyx(rpy[:, 2], rpy[:, 1], rpy[:, 0]), tr.time)[k]
    assert np.allclose(state.angular_velocity_rad_s, omega, atol=1e-12)
    assert start_state_from(state.to_dict(), "trot").angular_velocity_rad_s == state.angular_velocity_rad_s


def test_the_start_rate_is_measured_against_the_next_time_even_with_repeated_times():
    # a stage samples the reference at its knots and at its slot boundaries: times repeat
    from planner.body_reference import BodyReference, start_at_orientation

    t = np.concatenate([np.linspace(0.0, 1.0, 2001), [0.0, 0.5, 1.0]])
    yaw = 0.3 * t  # the reference already turns at 0.3 rad/s
    ref = BodyReference(time_s=t, xy_m=np.zeros((len(t), 2)), yaw_rad=yaw, pitch_rad=0 * t, roll_rad=0 * t,
                        com_height_m=0 * t + 0.5)
    out = start_at_orientation(ref, np.zeros(3), 0.78, np.array([0.0, 0.0, 0.3]))
    assert np.allclose(out.yaw_rad, yaw, atol=1e-12)  # the state turns as the reference does: nothing to add


@pytest.fixture(scope="module")
def go1_ramp_walk():
    from planner import courses
    from planner.terrain import terrain_from_dict

    terrain = terrain_from_dict(courses.ramp(12, 1.0, robot="go1", gait="walk"))
    p = plan(make_problem(terrain, "go1", gait="walk"))
    assert p.status in ("optimal", "feasible") and p.verification.passed, p.message
    assert p.trajectory.reference_rpy is not None
    return terrain, p


def test_a_replan_on_a_ramp_continues_the_previous_plans_reference(go1_ramp_walk):
    # Halfway up a 12° ramp the body sways about a pitched reference. A replan that moved the
    # reference to the state's orientation linearized the reach rows about other frames than the
    # previous plan's and found the previous contacts infeasible, and the MILP found nothing.
    from planner.body_reference import deviation_from

    terrain, first = go1_ramp_walk
    at = 0.5 * float(first.trajectory.time[-1])
    state, t_cut = state_at(first, at)
    goal = (first.goal["xy"][0] + 0.05, first.goal["xy"][1])
    new = replan(first, at, goal=goal, terrain=terrain)
    assert new.status in ("optimal", "feasible") and new.verification.passed, new.message
    assert new.stats["replan_path"] == "fixed_integers", new.stats.get("replan_reason")
    assert new.stats["replan_reference"] == "continued"
    _assert_starts_at(new, state)
    k_cut = int(np.argmin(np.abs(first.trajectory.time - t_cut)))
    old_ref, new_ref = first.trajectory.reference_rpy[k_cut:], new.trajectory.reference_rpy
    n = min(len(old_ref), len(new_ref))
    assert np.allclose(new_ref[:n], old_ref[:n], atol=1e-9)  # the same frames from the cut on
    assert abs(old_ref[0, 1]) > 0.1  # pitched with the ramp, not level
    d_old = deviation_from(old_ref[0], first.trajectory.orientation_rpy()[k_cut])
    d_new = deviation_from(new_ref[0], new.trajectory.orientation_rpy()[0])
    assert np.linalg.norm(d_old) > 1e-3  # the body was off its reference at the cut ...
    assert np.allclose(d_new, d_old, atol=1e-6)  # ... and the replan starts at that deviation


def test_a_replan_near_the_tilt_bound_continues_the_reference_with_the_states_rate(go1_stairs_trot):
    # Go1 trotting up 7 cm stairs, cut at 1 s: the pitch deviation is 0.047 of its 0.05 rad bound,
    # rising at 0.13 rad/s by the previous plan's central difference (the state's rate) and at
    # 0.056 rad/s after the cut, up to the bound. A knot 0 whose I ω takes the forward difference to
    # knot 1 cannot reach the state's rate within the bound: with the interior knots' tolerance
    # there, and again with twice it, the continued reference was infeasible whatever the
    # contacts. Knot 0's I ω is now the state's own (its orientation and angular velocity).
    tdict, terrain, first = go1_stairs_trot
    state, _ = state_at(first, 1.0)
    goal = tdict["task"]["goal"]
    new = replan(first, 1.0, goal=(goal["xy"][0] + 0.05, goal["xy"][1], goal.get("yaw", 0.0)), terrain=terrain)
    assert new.status in ("optimal", "feasible") and new.verification.passed, new.message
    assert new.stats["replan_path"] == "fixed_integers", new.stats.get("replan_reason")
    assert new.stats["replan_reference"] == "continued"
    _assert_starts_at(new, state)
    s = new.stats
    assert s["body_rotation_error_max_nms"] <= s["body_rotation_tolerance_nms"] * (1 + 1e-5)
    # knot 0 is the state's: its momentum against I ω at the state's own rate, which the verifier
    # checks (within the previous plan's own tie there), not a first step that cannot continue it
    assert s["body_rotation_start_error_nms"] <= 2.5 * s["body_rotation_tolerance_nms"]
    assert "body_rotation_start_tolerance_nms" not in s
    assert {c.name: c for c in new.verification.checks}["body_rotation"].passed


@pytest.mark.parametrize("window", [8, None], ids=["rejoining", "whole_rest"])
def test_a_replan_at_a_slot_boundary_with_the_yaw_deviation_at_its_bound_keeps_the_previous_contacts(go1_ramp_walk,
                                                                                                     window):
    # 0.7 of the way up the ramp the cut is at a slot boundary where the yaw deviation sits at its
    # 0.1 rad bound and its rate steps from -0.11 to +0.04 rad/s: the state's (central) rate points
    # out of the bound. Both references used to be infeasible with the previous contacts, and the
    # MILP found no plan; replanning a plan from its own state with its own goal must succeed.
    terrain, first = go1_ramp_walk
    at = round(0.7 * float(first.trajectory.time[-1]), 2)
    state, _ = state_at(first, at)
    new = replan(first, at, terrain=terrain, replan_window_footsteps=window)
    assert new.status in ("optimal", "feasible") and new.verification.passed, new.message
    assert new.stats["replan_path"] == "fixed_integers", new.stats.get("replan_reason")
    assert ("replan_window" in new.stats) == (window is not None), new.stats.get("replan_window_failed")
    _assert_starts_at(new, state)


def test_a_measured_state_with_no_plan_about_the_previous_references_is_planned_from_the_state(go1_ramp_walk):
    # Go1 walking up a 12° ramp, measured 2 cm aside and 0.1 m/s faster at half its plan: neither
    # the previous contacts nor a MILP about the previous references (30, 40 and 56 footsteps)
    # have a plan; the state planned as a plan from rest is (its own reference and count) has one
    terrain, walk = go1_ramp_walk
    at = 0.5 * float(walk.trajectory.time[-1])
    planned, t_cut = state_at(walk, at)
    measured = dataclasses.replace(planned, com_m=tuple(np.add(planned.com_m, (0.0, 0.02, 0.0))),
                                   com_velocity_m_s=tuple(np.add(planned.com_velocity_m_s, (0.1, 0.0, 0.0))))
    new = replan(walk, at, terrain=terrain, start_state=measured)
    assert new.status in ("optimal", "feasible") and new.verification.passed, new.message
    assert new.stats["replan_path"] == "plan_from_state", new.stats.get("replan_path")
    assert "the MILP about the previous references found none" in new.stats["replan_reason"]
    assert new.stats["replan_milp_failed"] and new.stats["replan_reference"] == "terrain"
    assert new.stats["replan_milp_footsteps_tried"][0] == len([s for s in walk.footsteps if s.touchdown > t_cut + 1e-9])
    _assert_starts_at(new, measured)


@pytest.fixture(scope="module")
def hyq_stairs_trot():
    """HyQ trotting up three 17 cm risers of 35 cm treads (:func:`_stairs_plan`)."""
    return _stairs_plan(0.17, 0.35, "hyq", "trot")


def test_a_goal_moved_back_on_stairs_keeps_the_previous_contacts_about_the_continued_reference(hyq_stairs_trot):
    # HyQ trotting up 17 cm stairs, cut at 0.4 of its plan, the goal 30 cm nearer: about a
    # reference from the terrain and the new goal the previous contacts were infeasible and the
    # MILP's stage 2 failed (18 s, no plan); about the previous plan's own reference, held after
    # its end, the previous contacts plan.
    tdict, terrain, first = hyq_stairs_trot
    at = round(0.4 * float(first.trajectory.time[-1]), 2)
    state, _ = state_at(first, at)
    goal = tdict["task"]["goal"]
    new_goal = (goal["xy"][0] - 0.3, goal["xy"][1], goal.get("yaw", 0.0))
    new = replan(first, at, goal=new_goal, terrain=terrain)
    assert new.status in ("optimal", "feasible") and new.verification.passed, new.message
    assert new.stats["replan_path"] == "fixed_integers", new.stats.get("replan_reason")
    assert new.stats["replan_reference"] == "continued"
    _assert_starts_at(new, state)
    assert np.linalg.norm(new.trajectory.com[-1, :2] - np.asarray(new_goal[:2])) <= 0.03 + 1e-6  # the new goal


def test_a_goal_moved_on_up_stairs_gets_new_contacts_about_the_continued_reference(hyq_stairs_trot):
    # the goal 25 cm onward: the previous contacts cannot reach it, and the MILP's contacts about
    # the new goal's reference give no stage-2 motion from this state (no plan, when the MILP
    # planned about that reference alone); about the previous plan's own reference they do
    tdict, terrain, first = hyq_stairs_trot
    at = round(0.4 * float(first.trajectory.time[-1]), 2)
    state, _ = state_at(first, at)
    goal = tdict["task"]["goal"]
    new_goal = (goal["xy"][0] + 0.25, goal["xy"][1], goal.get("yaw", 0.0))
    new = replan(first, at, goal=new_goal, terrain=terrain)
    assert new.status in ("optimal", "feasible") and new.verification.passed, new.message
    assert new.stats["replan_path"] == "milp", new.stats.get("replan_reason")
    assert new.stats["replan_reference"] == "continued"
    _assert_starts_at(new, state)
    assert np.linalg.norm(new.trajectory.com[-1, :2] - np.asarray(new_goal[:2])) <= 0.03 + 1e-6


def test_a_goal_moved_on_up_stairs_walking_plans_with_every_stance_foot_loaded():
    # HyQ walking up 17 cm stairs, the goal 25 cm on: the MILP's contacts about the continued
    # reference gave a plan with a stance foot unloaded (friction margin 0.002 N) that the
    # verifier's LP found 0.007 N outside equilibrium; with the least margin every stance foot
    # carries, it verifies
    from planner.model.friction import min_margin_n

    tdict, terrain, first = _stairs_plan(0.17, 0.35, "hyq", "walk")
    at = round(0.4 * float(first.trajectory.time[-1]), 2)
    goal = tdict["task"]["goal"]
    new_goal = (goal["xy"][0] + 0.25, goal["xy"][1], goal.get("yaw", 0.0))
    new = replan(first, at, goal=new_goal, terrain=terrain)
    assert new.status in ("optimal", "feasible") and new.verification.passed, new.message
    assert new.stats["replan_path"] == "milp"
    assert not [f for f in new.stats.get("replan_milp_failed", []) if "failed verification" in f]
    margin = np.asarray(new.trajectory.margin)
    assert margin.min() >= min_margin_n(new.robot_mass_kg) * (1 - 1e-4)
    assert np.linalg.norm(new.trajectory.com[-1, :2] - np.asarray(new_goal[:2])) <= 0.03 + 1e-6


def test_a_reference_the_replan_cannot_follow_falls_back_to_one_moved_to_the_state(trot):
    # a plan file whose recorded reference turns 0.6 rad away shortly after the cut (six times the
    # yaw deviation bound): about it no motion exists, whatever the contacts; about the reference
    # moved to the state's orientation (with the previous plan's heading) the contacts still plan
    data = json.loads(trot.to_json())
    tr = trot.trajectory
    k_cut = int(np.argmin(np.abs(tr.time - 1.0)))
    ref = np.asarray(data["trajectory"]["reference_rpy"], float)
    ref[k_cut + 6:, 2] += 0.6
    data["trajectory"]["reference_rpy"] = ref.tolist()
    odd = plan_from_dict(data)
    state, _ = state_at(odd, 1.0)
    new = replan(odd, 1.0, goal=(trot.goal["xy"][0] + 0.05, trot.goal["xy"][1]))
    assert new.status in ("optimal", "feasible") and new.verification.passed, new.message
    assert new.stats["replan_path"] == "fixed_integers", new.stats.get("replan_reason")
    assert new.stats["replan_reference"] == "moved_to_state"
    _assert_starts_at(new, state)


def test_a_continued_reference_is_kept_only_while_the_states_deviation_is_within_the_bounds(trot):
    from planner.body_reference import ContinuedReference, reference_from_trajectory
    from planner.model.assemble import stage_reference
    from planner.model.gait import build_schedule, make_timing

    state, t_cut = state_at(trot, 1.0)
    tr = trot.trajectory
    k = int(np.argmin(np.abs(tr.time - t_cut)))
    ref_rpy = np.asarray(tr.reference_rpy)[k:]
    continued = ContinuedReference(reference_from_trajectory(tr.time[k:] - t_cut, tr.com[k:], ref_rpy[:, 2],
                                                             ref_rpy[:, 1], ref_rpy[:, 0]))
    schedule = build_schedule("trot", 4, make_timing(0.3, 0.1, 0.2, 0.05, None))
    bound = make_problem("flat", "hyq", gait="trot").options.max_tilt_deviation_rad

    def at(rpy):
        s = dataclasses.replace(state, rpy_rad=tuple(float(v) for v in rpy))
        problem = dataclasses.replace(make_problem("flat", "hyq", gait="trot", start_state=s), reference=continued)
        ref, _, dev = stage_reference(problem, schedule)
        return np.array([ref.roll_rad[0], ref.pitch_rad[0], ref.yaw_rad[0]]), dev

    inside = ref_rpy[0] + np.array([0.5 * bound, 0.0, 0.0])
    ref0, dev = at(inside)
    assert np.allclose(ref0, ref_rpy[0], atol=1e-12)  # the reference is the previous plan's ...
    assert np.allclose(dev, [0.5 * bound, 0.0, 0.0], atol=1e-9)  # ... the state off it by its deviation
    outside = ref_rpy[0] + np.array([0.0, 2.0 * bound, 0.0])
    ref0, dev = at(outside)
    assert np.allclose(ref0, outside, atol=1e-12)  # moved to the state's orientation instead
    assert np.allclose(dev, 0.0)


def test_the_reference_travels_with_the_plan_file_and_an_older_file_still_replans(trot):
    again = plan_from_dict(json.loads(trot.to_json()))
    assert np.allclose(again.trajectory.reference_rpy, trot.trajectory.reference_rpy, atol=1e-6)
    # a plan written before the reference was recorded: replanned about a reference moved to the
    # state's orientation, still from the state and verified
    data = json.loads(trot.to_json())
    del data["trajectory"]["reference_rpy"]
    older = plan_from_dict(data)
    assert older.trajectory.reference_rpy is None
    state, _ = state_at(older, 1.0)
    new = replan(older, 1.0, goal=(trot.goal["xy"][0] + 0.05, trot.goal["xy"][1]))
    assert new.status in ("optimal", "feasible") and new.verification.passed, new.message
    _assert_starts_at(new, state)
