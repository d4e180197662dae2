"""The planner end to end: plans that the independent verifier accepts, and honest statuses.

Plans are computed once per module (they take seconds) and checked for physics
and content: every hard verifier check, goal reached, each leg's footsteps in
order, the gait pattern, forces balancing gravity. Infeasible queries must come
back ``infeasible`` quickly with a reason naming the cause.
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from planner.errors import InvalidInputError
from planner.plan import LEGS, plan_from_dict
from planner.problem import make_problem
from planner.robot import load_robot
from planner.solve import plan
from planner.terrain import load_terrain, terrain_from_dict
from planner.verify import verify

G = np.array([0.0, 0.0, -9.81])


@pytest.fixture(scope="module")
def flat_walk():
    return plan(make_problem("flat", "hyq", gait="walk", footsteps=8, goal=(0.45, 0.0)))


@pytest.fixture(scope="module")
def flat_trot():
    return plan(make_problem("flat", "hyq", gait="trot", footsteps=8, goal=(0.35, 0.0)))


def _physics(p, mass_kg):  # independent of the model: Newton at every knot, zero swing forces
    tr = p.trajectory
    total = sum(tr.forces[leg] for leg in LEGS)
    newton = np.max(np.linalg.norm(mass_kg * (tr.com_acceleration - G) - total, axis=1))
    swing_force = max(float(np.max(np.linalg.norm(tr.forces[leg][~tr.contact[leg]], axis=1), initial=0.0))
                      for leg in LEGS)
    return newton, swing_force


@pytest.mark.parametrize("which", ["flat_walk", "flat_trot"])
def test_plan_is_verified_and_physical(which, request):
    p = request.getfixturevalue(which)
    assert p.status in ("optimal", "feasible"), p.message
    assert p.verification is not None and p.verification.passed, [c for c in p.verification.checks if not c.passed]
    newton, swing_force = _physics(p, p.robot_mass_kg)
    assert newton < 1e-3 * p.robot_mass_kg * 9.81
    assert swing_force < 1e-6
    # goal reached within the stated tolerance
    final = p.trajectory.com[-1, :2]
    assert np.linalg.norm(final - np.asarray(p.goal["xy"])) <= 0.03 + 1e-6
    # robust: every knot keeps a friction margin (no stance leg left unloaded in the 3-leg phases)
    assert p.min_margin > 0.05 * p.robot_mass_kg * 9.81
    # the robot ends at rest
    assert np.linalg.norm(p.trajectory.com_velocity[-1]) < 1e-6
    # stance forces in the exact friction cone of the floor (mu 0.7, normal +z)
    for leg in LEGS:
        f = p.trajectory.forces[leg][p.trajectory.contact[leg]]
        assert np.all(np.linalg.norm(f[:, :2], axis=1) <= 0.7 * f[:, 2] + 1e-6)


def test_footsteps_in_order_and_walk_pattern(flat_walk):
    p = flat_walk
    for leg in LEGS:
        steps = p.footsteps_of(leg)
        assert [s.index for s in steps] == list(range(len(steps)))
        assert steps[0].touchdown == 0.0
        for a, b in zip(steps, steps[1:], strict=False):
            assert a.liftoff is not None and b.touchdown > a.liftoff
            # walking forward; a first step may settle back by up to a centimetre while the CoM
            # shifts over the support triangle and the body sways (the plan stays verified)
            assert b.position[0] >= a.position[0] - 0.01
    swing = np.column_stack([~p.trajectory.contact[leg] for leg in LEGS])
    assert swing.sum(axis=1).max() == 1  # one leg at a time
    assert p.gait_pattern.split(" | ")[:4] == ["LF", "RH", "RF", "LH"]


def test_trot_moves_diagonal_pairs_together(flat_trot):
    tr = flat_trot.trajectory
    swing = np.column_stack([~tr.contact[leg] for leg in LEGS])
    for row in swing[swing.any(axis=1)]:
        legs = {LEGS[i] for i in np.nonzero(row)[0]}
        assert legs in ({"LF", "RH"}, {"RF", "LH"})


def test_plan_json_round_trip_verifies_the_same(flat_walk):
    p = flat_walk
    again = plan_from_dict(p.to_dict())
    from planner.robot import load_robot
    from planner.terrain import load_terrain

    v = verify(again, load_terrain("flat"), load_robot("hyq"))
    assert v.passed
    assert p.stats["angular_residual_max_nm"] < 1e-3 * p.robot_mass_kg * 9.81 * 0.6
    assert {"build_s", "milp_s", "conic_s", "total_s", "binaries", "constraints", "objective"} <= set(p.stats)


def test_goal_too_far_is_infeasible_fast_with_distance():
    t0 = time.perf_counter()
    p = plan(make_problem("flat", "hyq", gait="walk", footsteps=4, goal=(1.4, 0.0)))
    assert time.perf_counter() - t0 < 5.0
    assert p.status == "infeasible"
    assert "away but at most" in p.message and "footsteps" in p.message


def test_gap_wider_than_reach_is_infeasible_fast():
    terrain = terrain_from_dict({
        "schema_version": "1", "name": "gap_1m",
        "surfaces": [
            {"id": "near", "friction": 0.7, "vertices": [[-1, -0.6, 0], [0.6, -0.6, 0], [0.6, 0.6, 0], [-1, 0.6, 0]]},
            {"id": "far", "friction": 0.7, "vertices": [[1.6, -0.6, 0], [3, -0.6, 0], [3, 0.6, 0], [1.6, 0.6, 0]]},
        ],
    })
    t0 = time.perf_counter()
    p = plan(make_problem(terrain, "go1", start=(0.0, 0.0), goal=(2.2, 0.0), gait="walk", footsteps=40))
    assert time.perf_counter() - t0 < 5.0
    assert p.status == "infeasible"
    assert "near" in p.message and "far" in p.message


def test_start_off_the_terrain_is_infeasible_with_reason():
    p = plan(make_problem("flat", "hyq", start=(-5.0, 0.0), goal=(-4.6, 0.0), footsteps=4))
    assert p.status == "infeasible"
    assert "start stance not on any surface" in p.message


def test_bad_options_are_refused():
    with pytest.raises(InvalidInputError, match="gait"):
        make_problem("flat", "hyq", gait="hop")
    with pytest.raises(InvalidInputError, match="footsteps"):
        make_problem("flat", "hyq", gait="free", footsteps=6)
    with pytest.raises(InvalidInputError, match="unknown option"):
        make_problem("flat", "hyq", footstep=8)


def test_plan_respects_the_approximate_torque_limits(flat_trot):
    # recomputed here at the nominal Jacobian (the planner's J*), in the reference-yaw frame (yaw 0)
    from planner.robot import load_robot

    rob = load_robot("hyq")
    from planner.problem import Options

    frac = Options().torque_limit_fraction
    for i, leg in enumerate(LEGS):
        tau = flat_trot.trajectory.forces[leg] @ np.asarray(rob.foot_jacobians[i])
        assert np.all(np.abs(tau) <= frac * np.asarray(rob.torque_limits_nm[i]) + 1e-6)


@pytest.mark.parametrize(("robot", "gait", "payload"), [("hyq", "trot", 120.0), ("go1", "walk", 60.0)])
def test_payload_beyond_the_torque_limits_is_infeasible_naming_torque(robot, gait, payload):
    p = plan(make_problem("flat", robot, gait=gait, payload_kg=payload))
    assert p.status == "infeasible" and p.trajectory is None
    assert "torque" in p.message and f"{payload:g} kg payload" in p.message
    assert "binaries" not in p.stats  # decided by the pre-check, before any model was built
    # the same robot without the payload plans the same gait
    assert plan(make_problem("flat", robot, gait=gait, footsteps=4, goal=(0.1, 0.0))).status in ("optimal", "feasible")


def test_free_gait_is_never_worse_than_walk():
    # walk is a special case of the free gait (same slots, one leg per slot, front leg first)
    kw = dict(footsteps=4, goal=(0.15, 0.0))
    walk = plan(make_problem("flat", "hyq", gait="walk", **kw))
    free = plan(make_problem("flat", "hyq", gait="free", **kw))
    # walk on flat ground has no binaries: its MILP is an LP, solved to optimality
    assert walk.status == "optimal", walk.message
    # the free gait starts from the walk pattern (its MIP start) and can only improve on it, also when
    # its search stops at milp_improve_s without proving optimality (status feasible)
    assert free.status in ("optimal", "feasible"), free.message
    assert free.verification is not None and free.verification.passed
    tol = 1e-4 * abs(walk.stats["objective_milp"]) + 1e-6
    assert free.stats["objective_milp"] <= walk.stats["objective_milp"] + tol
    # the free plan's legs never leave the rules: at most two in the air, and then a diagonal pair
    swing = np.column_stack([~free.trajectory.contact[leg] for leg in LEGS])
    assert swing.sum(axis=1).max() <= 2
    for row in swing[swing.sum(axis=1) == 2]:
        assert tuple(row) in ((True, False, False, True), (False, True, True, False))
    assert free.gait_pattern and len(free.gait_pattern.split(" | ")) == 4



def test_payload_enters_the_dynamics_and_the_plan_file(tmp_path):
    # 20 kg on HyQ: a plan whose forces carry robot + payload, verified against the same total mass
    p = plan(make_problem("flat", "hyq", gait="trot", footsteps=4, goal=(0.1, 0.0), payload_kg=20.0))
    assert p.status in ("optimal", "feasible"), p.message
    assert p.payload_kg == 20.0 and p.verification is not None and p.verification.passed
    total = sum(p.trajectory.forces[leg] for leg in LEGS)
    weight = (p.robot_mass_kg + 20.0) * 9.81
    assert np.allclose(total[0, 2] - p.total_mass_kg * p.trajectory.com_acceleration[0, 2], weight, rtol=1e-3)
    again = plan_from_dict(json.loads(p.to_json()))
    assert again.payload_kg == 20.0
    assert verify(again, load_terrain("flat"), load_robot("hyq")).passed


def test_stage2_failure_returns_the_stage1_motion_marked_infeasible(monkeypatch):
    from planner.stages import conic

    def failing_scp(model, fixed, problem):
        return conic.ScpResult("infeasible", 1, float("inf"), 0.0, "conic stage (Clarabel) status infeasible (forced)")

    monkeypatch.setattr(conic, "run_scp", failing_scp)
    p = plan(make_problem("flat", "hyq", gait="trot", footsteps=4, goal=(0.1, 0.0)))
    assert p.status == "infeasible"
    assert "stage 2 failed" in p.message and "stage-1 (MILP) motion" in p.message and "not executable" in p.message
    assert p.stats["stage"] == "milp" and p.trajectory is not None
    # the MILP's contacts are there to inspect: 4 initial footholds plus the 4 planned footsteps
    assert len(p.footsteps) == 8
    assert p.verification is not None  # what the verifier thinks of the stage-1 motion is reported
    assert plan_from_dict(json.loads(p.to_json())).status == "infeasible"


@pytest.mark.parametrize(("terrain", "kw"), [("flat", dict(footsteps=4, goal=(0.1, 0.0))),
                                            ("exp3_stones", dict(footsteps=4, goal=(0.2, 0.0)))])
def test_stage2_never_increases_constraint_violation(monkeypatch, terrain, kw):
    from planner.stages import conic

    final = plan(make_problem(terrain, "hyq", gait="trot", **kw))
    monkeypatch.setattr(conic, "run_scp", lambda model, fixed, problem: conic.ScpResult(
        "infeasible", 1, float("inf"), 0.0, "stage 2 skipped by the test"))
    stage1 = plan(make_problem(terrain, "hyq", gait="trot", **kw))
    assert final.verification is not None and stage1.verification is not None
    failed1 = {c.name for c in stage1.verification.failed()}
    failed2 = {c.name for c in final.verification.failed()}
    assert failed2 <= failed1 and not failed2
    assert "angular_momentum_residual" in failed1  # the MILP has no angular dynamics: stage 2 adds them


def test_free_gait_finds_the_only_feasible_gait():
    # with 38 kg on Go1 (13 kg) no diagonal pair can carry the robot within the torque limits, three
    # legs can: trot is infeasible, walk plans, and the free gait must discover a gait without pairs
    kw = dict(footsteps=4, goal=(0.08, 0.0), payload_kg=38.0)
    trot = plan(make_problem("flat", "go1", gait="trot", **kw))
    assert trot.status == "infeasible" and "torque" in trot.message
    walk = plan(make_problem("flat", "go1", gait="walk", **kw))
    assert walk.status in ("optimal", "feasible") and walk.verification.passed, walk.message
    free = plan(make_problem("flat", "go1", gait="free", **kw))
    assert free.status in ("optimal", "feasible"), free.message
    assert free.verification is not None and free.verification.passed
    swing = np.column_stack([~free.trajectory.contact[leg] for leg in LEGS])
    assert swing.sum(axis=1).max() == 1  # never two legs in the air: no diagonal pair
    assert "+" not in free.gait_pattern


@pytest.mark.parametrize("more_counts", [True, False])
def test_a_stage2_retry_without_a_mip_start_searches_only_when_no_other_count_follows(monkeypatch, more_counts):
    """Stage 2 fails (forced) on the MILP's contacts; the retry's MILP (one more knot per swing)
    gets no MIP start (forced). With more footstep counts to come, it ends there; without, HiGHS
    searches for the retry's plan as before."""
    from planner import solve
    from planner.stages import conic
    from planner.stages import milp as milp_stage

    monkeypatch.setattr(conic, "run_scp", lambda model, fixed, problem: conic.ScpResult(
        "infeasible", 1, float("inf"), 0.0, "conic stage (Clarabel) status infeasible (forced)"))
    real_start = milp_stage.mip_start
    calls: list[int] = []

    def start(ctx, seed=None):
        calls.append(ctx.schedule.n_knots)
        return real_start(ctx, seed) if len(calls) == 1 else (lambda value: None)

    monkeypatch.setattr(milp_stage, "mip_start", start)
    problem = make_problem("exp3_stones", "hyq", gait="trot", footsteps=4, goal=(0.2, 0.0))
    p = solve._plan_with(problem, 4, time.perf_counter(), more_counts=more_counts)
    # the retry's MILP has more knots; without more counts, the one with lift-off points follows
    assert len(calls) == (2 if more_counts else 3) and calls[1] > calls[0]
    assert p.status == "infeasible" and p.stats["stage"] == "milp" and p.trajectory is not None
    assert "forced" in p.message
    if more_counts:
        assert p.stats["milp_status"] == "no_start" and p.stats["milp_solve_s"] == 0.0
        assert "no MIP start; more footsteps next" in p.stats["stage2_retry_no_start"]
        assert "(tried 1 MILP knot(s) per swing)" in p.message  # only the first attempt reached stage 2
    else:
        assert p.stats["milp_status"] in ("optimal", "improve_limit")  # HiGHS found the retry's contacts
        assert "stage2_retry_no_start" not in p.stats
        assert "(tried 1 MILP knot(s) per swing, 2 MILP knot(s) per swing, " in p.message


def test_the_footstep_loop_goes_on_past_a_retry_without_a_start_and_searches_at_its_last_count(monkeypatch):
    """Stage 2 fails (forced) at every count and only the MILP with one knot per swing gets a
    MIP start: each count's retries end without a search, except at the last count tried."""
    from planner import solve
    from planner.stages import conic
    from planner.stages import milp as milp_stage

    monkeypatch.setattr(conic, "run_scp", lambda model, fixed, problem: conic.ScpResult(
        "infeasible", 1, float("inf"), 0.0, "conic stage (Clarabel) status infeasible (forced)"))
    real_start = milp_stage.mip_start
    monkeypatch.setattr(milp_stage, "mip_start", lambda ctx, seed=None: (
        real_start(ctx, seed) if ctx.schedule.timing.swing_knots == 1 else (lambda value: None)))
    searched: list[tuple[int, bool]] = []  # (knots per swing, search without a start) per MILP
    real_stage = solve.solve_milp_stage

    def stage(model, problem, seed=None, search_without_start=True, **kw):
        searched.append((model.ctx.schedule.timing.swing_knots, search_without_start))
        return real_stage(model, problem, seed, search_without_start, **kw)

    monkeypatch.setattr(solve, "solve_milp_stage", stage)
    p = plan(make_problem("exp3_stones", "hyq", gait="trot", goal=(0.3, 0.0)))
    tried = p.stats["footstep_counts_tried"]
    assert len(tried) == solve.FOOTSTEP_RETRIES + 1 and tried == sorted(tried)
    last = searched[2 * solve.FOOTSTEP_RETRIES:]
    assert searched[:2 * solve.FOOTSTEP_RETRIES] == [(1, True), (2, False)] * solve.FOOTSTEP_RETRIES
    assert last[0] == (1, True) and len(last) >= 2 and all(flag for _, flag in last)
    assert p.status == "infeasible" and "forced" in p.message and "no_start" not in str(p.stats)


def test_stage2_beside_the_milp_search_gives_the_plan_stage2_after_it_gives(monkeypatch):
    """Exp. 4 trot: HiGHS searches from its start for ``milp_improve_s`` and ends on it. Stage 2
    for the start runs beside the search on two cores and is used; on one core it runs after the
    search. The plans are the same, footholds, motion and forces."""
    import planner.highs_milp as hm

    plans = {}
    for cores in (2, 1):
        monkeypatch.setattr(hm, "_usable_cores", lambda cores=cores: cores)
        # the search for milp_improve_s either way (not stopped when the stage 2 beside it ends)
        plans[cores] = plan(make_problem("exp4_uneven", "hyq", gait="trot", milp_improve_s=1.0,
                                         milp_stop_with_stage2=False))
    beside, after = plans[2], plans[1]
    assert beside.stats["conic_beside_milp"] == "used" and beside.stats["conic_beside_milp_s"] > 0.0
    assert "conic_beside_milp" not in after.stats
    assert beside.stats["milp_status"] == after.stats["milp_status"] == "improve_limit"
    assert beside.verification.passed and after.verification.passed
    assert beside.stats["objective"] == after.stats["objective"]
    assert [(s.leg, s.surface) for s in beside.footsteps] == [(s.leg, s.surface) for s in after.footsteps]
    assert np.array_equal([s.position for s in beside.footsteps], [s.position for s in after.footsteps])
    assert np.array_equal(beside.trajectory.com, after.trajectory.com)
    for leg in beside.trajectory.forces:
        assert np.array_equal(beside.trajectory.forces[leg], after.trajectory.forces[leg])


def test_same_decisions_compares_every_input_of_stage2():
    from dataclasses import replace

    from planner.model.context import Fixed
    from planner.stages.milp import same_decisions

    rng = np.random.default_rng(3)
    a = Fixed(swing=np.eye(4), surfaces=np.array([0, 1, 2]), yaw_segments=None, footholds=rng.random((3, 3)),
              com=rng.random((5, 3)), time=np.arange(5.0), forces=rng.random((4, 5, 3)), yaw=np.zeros(3))
    assert same_decisions(a, replace(a))
    nudged = a.com.copy()
    nudged[2, 1] += 1e-12
    assert not same_decisions(a, replace(a, com=nudged))
    assert not same_decisions(a, replace(a, surfaces=np.array([0, 1, 1])))
    assert not same_decisions(a, replace(a, yaw_segments=np.zeros(3, int)))


def test_when_highs_betters_its_start_the_plan_is_the_better_of_the_two_stage2_plans(monkeypatch):
    """HyQ trotting over a 50 cm gap: HiGHS betters its MIP start. The stage 2 for the start,
    beside the search, is held back until HiGHS has closed its gap (``milp_improve_s=None``), so
    both stage-2 plans exist; the plan is the one with the lower conic objective, and a plan from
    the start says so in its status and message."""
    import planner.highs_milp as hm
    from planner import courses
    from planner.stages import conic

    monkeypatch.setattr(hm, "_usable_cores", lambda: 2)
    real = conic.solve_conic_stage
    calls = []

    def held_back_first(problem, schedule, fixed):
        calls.append(fixed)
        if len(calls) == 1:  # the stage 2 beside the search: HiGHS ends first
            time.sleep(6.0)
        return real(problem, schedule, fixed)

    monkeypatch.setattr(conic, "solve_conic_stage", held_back_first)
    terrain = terrain_from_dict(courses.gap(0.5, "hyq", "trot"))
    p = plan(make_problem(terrain, "hyq", gait="trot", milp_improve_s=None))
    s = p.stats
    assert s["milp_status"] == "optimal" and "milp_plan_from" in s, s  # the premise: HiGHS bettered its start
    assert s["objective_milp"] < s["objective_mip_start"] - 1e-6
    assert p.verification is not None and p.verification.passed, p.verification.failed
    start, search = s["objective_conic_start"], s["objective_conic_search"]
    if s["milp_plan_from"] == "start":
        assert start < search
        assert p.status == "feasible" and "the MIP start's stage-2 plan" in p.message
        assert "the plan is the start's" in p.message
        assert s["conic_beside_milp"] == "used"
    else:
        assert search <= start
        assert p.status == "optimal"
    # the plan's own objective is the chosen stage 2's (no torque repair re-solved it here)
    if not s.get("torque_repairs"):
        assert s["objective"] == pytest.approx(min(start, search), abs=1e-9)
