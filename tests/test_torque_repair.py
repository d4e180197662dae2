"""Torque repair: exact joint torques at the plan's IK, the time it costs, and replans of a repaired plan.

HyQ trotting over a 45 cm gap: the nominal Jacobians of the approximate torque limits do not bound
the exact torques of its first motion, so the verifier's torque check sends it back to stage 2 with
the Jacobians at the plan's IK configurations (:mod:`planner.stages.torque_repair`).

The fixture lets HiGHS search to optimality (``milp_improve_s=None``, and not stopped when the
stage 2 beside it ends): with the default stops a slower machine ends on the MIP start, a
different motion whose torques the nominal Jacobians happen to bound, and the plan under test
would depend on the machine's speed.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from planner import courses
from planner.body_reference import rotation_zyx
from planner.plan import LEGS
from planner.problem import make_problem
from planner.solve import _previous_torque_maps, plan, replan
from planner.stages.torque_repair import exact_torques
from planner.state import state_at
from planner.terrain import terrain_from_dict


@pytest.fixture(scope="module")
def gap_trot():
    terrain = terrain_from_dict(courses.gap(0.45, "hyq", "trot"))
    problem = make_problem(terrain, "hyq", gait="trot", milp_improve_s=None, milp_stop_with_stage2=False)
    result = plan(problem)
    assert result.status == "optimal" and result.verification.passed, result.message
    assert result.stats.get("torque_repairs", 0) >= 1, "this plan is meant to need a torque repair"
    return problem, terrain, result


def _torques_knot_by_knot(problem, plan_):
    """The exact torque ratios and maps, one knot and one IK at a time (the reference)."""
    rob = problem.robot
    tr = plan_.trajectory
    rpy = tr.orientation_rpy()
    rots = rotation_zyx(rpy[:, 2], rpy[:, 1], rpy[:, 0])
    ratios = np.zeros((4, 3))
    maps = np.zeros((4, len(tr.time), 3, 3))
    for leg, name in enumerate(LEGS):
        for k in range(len(tr.time)):
            rz = rots[k]
            if not tr.contact[name][k]:
                maps[leg, k] = rz @ np.asarray(rob.foot_jacobians[leg])
                continue
            q, _ = rob.leg_ik(name, rz.T @ (np.asarray(tr.feet[name][k]) - np.asarray(tr.com[k])))
            jac = rob.leg_jacobian(name, q)
            maps[leg, k] = rz @ jac
            tau = jac.T @ (rz.T @ np.asarray(tr.forces[name][k]))
            ratios[leg] = np.maximum(ratios[leg], np.abs(tau) / np.asarray(rob.torque_limits_nm[leg]))
    return ratios, maps


def test_exact_torques_are_the_per_knot_ik_torques(gap_trot):
    problem, _, result = gap_trot
    ratios, maps = exact_torques(problem, result)
    ref_ratios, ref_maps = _torques_knot_by_knot(problem, result)
    assert np.allclose(ratios, ref_ratios, atol=1e-9)
    assert np.allclose(maps, ref_maps, atol=1e-9)
    # the verified plan keeps every joint within its URDF limit
    assert float(np.max(ratios)) <= 1.0 + 1e-6
    # from a later knot on: the same maps there, none before
    _, later = exact_torques(problem, result, first_knot=30)
    assert np.allclose(later[:, 30:], ref_maps[:, 30:], atol=1e-9)
    assert not np.any(later[:, :30])


def test_plan_time_counts_the_repairs(gap_trot):
    _, _, result = gap_trot
    s = result.stats
    # everything but verification: the repair's stage-2 solves run inside the verification step
    assert s["plan_s"] == pytest.approx(s["total_s"] - s["verify_s"], abs=1e-9)
    assert s["plan_s"] > s["conic_s"] + s["milp_s"]


def test_a_replan_of_a_repaired_plan_starts_from_its_torque_maps(gap_trot):
    problem, terrain, previous = gap_trot
    goal = (problem.goal.xy[0] + 0.05, problem.goal.xy[1], problem.goal.yaw)
    again = replan(previous, 1.0, goal=goal, terrain=terrain)
    assert again.status in ("optimal", "feasible") and again.verification.passed, again.message
    assert again.stats["replan_path"] == "fixed_integers"
    # the previous motion's Jacobians were enough: no repair round of its own
    assert again.stats.get("torque_repairs", 0) == 0
    assert again.stats["plan_s"] == pytest.approx(again.stats["total_s"] - again.stats["verify_s"], abs=1e-9)

    _, t_cut = state_at(previous, 1.0)
    k_cut = int(np.argmin(np.abs(np.asarray(previous.trajectory.time) - t_cut)))
    times = np.asarray(previous.trajectory.time)[k_cut:] - previous.trajectory.time[k_cut]
    maps = _previous_torque_maps(problem, previous, k_cut, times)
    _, ref_maps = _torques_knot_by_knot(problem, previous)
    assert maps.shape == (4, len(times), 3, 3)
    assert np.allclose(maps, ref_maps[:, k_cut:], atol=1e-9)
    # between knots: the nearest knot's map
    halfway = _previous_torque_maps(problem, previous, k_cut, times[:-1] + 0.4 * previous.dt)
    assert np.allclose(halfway, ref_maps[:, k_cut:-1], atol=1e-9)
    # a plan that needed no repair leaves the replan on the nominal Jacobians
    unrepaired = dataclasses.replace(previous, stats={k: v for k, v in previous.stats.items()
                                                      if k != "torque_repairs"})
    assert _previous_torque_maps(problem, unrepaired, k_cut, times) is None


def test_a_repair_linearizes_about_the_motion_it_repairs(monkeypatch):
    """The repair's stage 2 changes only the torque rows: its SCP starts from the CoM, footholds
    and forces of the stage-2 plan whose torques failed (on the fine grid), not from the MILP's."""
    from planner.stages import conic

    seen = []
    real = conic.solve_conic_stage

    def recording(problem, schedule, fixed):
        stage = real(problem, schedule, fixed)
        seen.append((fixed, stage))
        return stage

    monkeypatch.setattr(conic, "solve_conic_stage", recording)
    problem = make_problem(terrain_from_dict(courses.gap(0.45, "hyq", "trot")), "hyq", gait="trot",
                           milp_improve_s=None, milp_stop_with_stage2=False)  # the optimum (module docstring)
    result = plan(problem)
    assert result.status == "optimal"
    assert result.verification is not None and result.verification.passed
    assert result.stats["torque_repairs"] >= 1 and len(seen) >= 2
    # the repair is the first stage 2 with the plan's own Jacobians; the stage 2 before it is the
    # plan it repairs (a stage 2 that ran beside HiGHS's search for a start HiGHS then bettered
    # comes before both)
    i = next(k for k, (f, _) in enumerate(seen) if f.torque_jacobians is not None)
    assert i >= 1
    (first_fixed, first), (repair_fixed, _) = seen[i - 1], seen[i]
    ctx = first.model.ctx
    assert len(first_fixed.time) < ctx.n_knots  # the first stage 2 linearizes about the coarse MILP motion
    np.testing.assert_array_equal(repair_fixed.time, ctx.schedule.time)
    np.testing.assert_allclose(repair_fixed.com, np.asarray(ctx.com.value))
    np.testing.assert_allclose(repair_fixed.footholds, np.asarray(ctx.footholds.value)[4:])
    forces = first.scp.polished["forces"] if first.scp.polished is not None else np.stack(
        [np.asarray(f.value) for f in ctx.forces])
    np.testing.assert_allclose(repair_fixed.forces, forces)
    # the integers are the MILP's, the Jacobians the verified plan's
    np.testing.assert_array_equal(repair_fixed.surfaces, first_fixed.surfaces)
    assert repair_fixed.torque_jacobians is not None and first_fixed.torque_jacobians is None
