"""Body orientation per knot: the reference pose, its use in the model, and the plans it allows.

The reference (``planner.body_reference``) is checked on generated terrains against
what the terrain says (slope, heading, turn); the plans are generated variants of
the kinds the bundled terrains cover (other riser heights, tread depths, ramp
angles, turn angles, both robots), checked by the verifier and by
``tests/plan_checks.py``.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from plan_checks import check_plan
from scipy.spatial.transform import Rotation

from planner import courses
from planner.body_reference import (
    TILT_FOLLOW,
    angular_velocity,
    euler_zyx,
    reference_pose,
    rotation_zyx,
    total_turn_rad,
)
from planner.diagnose import riser_reach_m
from planner.model.swing import EDGE_CLEARANCE_M
from planner.plan import plan_from_dict
from planner.problem import make_problem
from planner.robot import load_robot
from planner.solve import plan
from planner.terrain import terrain_from_dict
from planner.verify import verify


def _reference(terrain_dict: dict, robot: str, times: np.ndarray, end_s: float,  # type: ignore[no-untyped-def, type-arg]
               smooth_s: float = 0.5):
    terr = terrain_from_dict(terrain_dict)
    task = terr.task
    assert task is not None and task.start is not None and task.goal is not None
    return reference_pose(terr, load_robot(robot), np.asarray(task.start.xy), task.start.yaw,
                          np.asarray(task.goal.xy), task.goal.yaw, times, end_s, smooth_s)


def test_rotation_convention_matches_scipy_zyx() -> None:
    rng = np.random.default_rng(3)
    ypr = rng.uniform([-math.pi, -1.2, -1.2], [math.pi, 1.2, 1.2], size=(20, 3))
    r = rotation_zyx(ypr[:, 0], ypr[:, 1], ypr[:, 2])
    np.testing.assert_allclose(r, Rotation.from_euler("ZYX", ypr).as_matrix(), atol=1e-12)
    yaw, pitch, roll = euler_zyx(r)
    np.testing.assert_allclose(np.column_stack([yaw, pitch, roll]), ypr, atol=1e-9)


def test_angular_velocity_of_a_steady_turn() -> None:
    t = np.linspace(0.0, 2.0, 41)
    rate = 0.3  # rad/s about z
    r = rotation_zyx(rate * t, np.zeros_like(t), np.full_like(t, 0.2))
    omega = angular_velocity(r, t)
    np.testing.assert_allclose(omega, np.tile([0.0, 0.0, rate], (41, 1)), atol=1e-9)


def test_reference_turns_in_place_at_rest_at_both_ends() -> None:
    t = np.linspace(0.0, 10.0, 201)
    ref = _reference(courses.turn(180, 0.0), "hyq", t, 9.0)
    assert ref.yaw_rad[0] == pytest.approx(0.0)
    # the shortest way round from 0 to ±π: a half turn either way (the file's yaw has 6 decimals),
    # reached by the end of the motion
    assert abs(ref.yaw_rad[-1]) == pytest.approx(math.pi, abs=1e-6)
    assert np.all(np.diff(np.abs(ref.yaw_rad)) >= -1e-12)
    np.testing.assert_allclose(ref.pitch_rad, 0.0, atol=1e-12)
    np.testing.assert_allclose(ref.xy_m, 0.0, atol=1e-12)
    omega = angular_velocity(ref.rotations, t)
    assert abs(omega[0, 2]) < 0.02 and abs(omega[-1, 2]) < 1e-9  # starts and ends at rest (smoothstep)


@pytest.mark.parametrize("angle_deg", [12.0, 20.0])
def test_reference_pitches_up_a_ramp(angle_deg: float) -> None:
    d = courses.ramp(angle_deg, 2.0)
    terr = terrain_from_dict(d)
    goal_x = terr.task.goal.xy[0]  # type: ignore[union-attr]
    # the time at which the reference CoM is in the middle of the ramp: progress is a smoothstep
    t = np.linspace(0.0, 1.0, 2001)
    ref = _reference(d, "hyq", t, 1.0, smooth_s=0.01)
    i = int(np.argmin(np.abs(ref.xy_m[:, 0] - (0.6 + 1.0))))
    assert 1.2 < ref.xy_m[i, 0] < 2.0 and goal_x > 2.6
    expected = -TILT_FOLLOW * math.radians(angle_deg)  # nose up is negative pitch (ZYX about +y)
    assert ref.pitch_rad[i] == pytest.approx(expected, abs=math.radians(1.0))
    assert np.all(ref.pitch_rad <= 1e-12)
    # the CoM height follows the ramp: nominal height above the terrain along the normal
    h = load_robot("hyq").com_height_m
    ramp_z = (ref.xy_m[i, 0] - 0.6) * math.tan(math.radians(angle_deg))
    assert ref.com_height_m[i] == pytest.approx(ramp_z + h / math.cos(math.radians(angle_deg)), abs=0.02)


def test_reference_faces_the_heading_on_a_long_sideways_move() -> None:
    d = courses.turn(0.0, 0.0)
    d["task"]["goal"]["xy"] = [0.0, 3.0]  # 3 m to the left, start and goal yaw 0
    t = np.linspace(0.0, 1.0, 101)
    ref = _reference(d, "hyq", t, 1.0)
    assert ref.yaw_rad[50] == pytest.approx(math.pi / 2, abs=1e-6)
    assert ref.yaw_rad[0] == pytest.approx(0.0) and ref.yaw_rad[-1] == pytest.approx(0.0)
    rob = load_robot("hyq")
    assert total_turn_rad(rob, np.zeros(2), 0.0, np.array([0.0, 3.0]), 0.0) == pytest.approx(math.pi)
    assert total_turn_rad(rob, np.zeros(2), 0.0, np.array([0.3, 0.0]), 1.0) == pytest.approx(1.0)


def test_riser_reach_is_the_polytope_chord_and_names_the_limit() -> None:
    for name in ("hyq", "go1"):
        rob = load_robot(name)
        reach = riser_reach_m(rob)
        for i, poly in enumerate(rob.reach_polytopes):
            nominal = np.asarray(rob.nominal_feet_m[i])
            lo, hi = poly.chord(nominal, np.array([0.0, 0.0, 1.0]))
            assert hi - lo >= reach - 1e-12
            # both ends of the chord are reachable: the riser figure is no outer bound
            for t in (lo, hi):
                _, err = rob.leg_ik(("LF", "RF", "LH", "RH")[i], nominal + np.array([0.0, 0.0, t]) * 0.999)
                assert err < 1e-3
    # a riser beyond it is refused at once, naming the height and the limit
    go1 = load_robot("go1")
    limit_cm = (riser_reach_m(go1) - EDGE_CLEARANCE_M) * 100  # the swing clears the higher foothold
    too_high = round(riser_reach_m(go1) + 0.01, 2)
    p = plan(make_problem(terrain_from_dict(courses.stairs(too_high, 0.6, 2, robot="go1")), "go1"))
    assert p.status == "infeasible"
    assert f"a {too_high * 100:.1f} cm riser is more than the {limit_cm:.1f} cm go1 climbs" in p.message
    assert p.stats["total_s"] < 2.0


# generated variants of each kind, other parameters than the bundled terrains
VARIANTS = {
    "hyq-turn-135-in-place-trot": (courses.turn(135, 0.0, robot="hyq"), "hyq", "trot"),
    "go1-turn-90-walking-walk": (courses.turn(-90, 0.5, robot="go1"), "go1", "walk"),
    "go1-ramp-12-trot": (courses.ramp(12, 0.5, robot="go1"), "go1", "trot"),
    "hyq-stairs-12cm-45cm-walk": (courses.stairs(0.12, 0.45, 2), "hyq", "walk"),
    # courses that do not run along +x, and down
    "go1-stairs-8cm-turned-135-walk": (courses.turned(courses.stairs(0.08, 0.25, 3, robot="go1"), 135), "go1", "walk"),
    "hyq-ramp-down-20-trot": (courses.ramp(-20, 1.0, robot="hyq", gait="trot"), "hyq", "trot"),
}


@pytest.fixture(scope="module")
def variant_plans() -> dict:  # type: ignore[type-arg]
    return {key: plan(make_problem(terrain_from_dict(d), robot, gait=gait))
            for key, (d, robot, gait) in VARIANTS.items()}


@pytest.mark.parametrize("key", list(VARIANTS))
def test_variant_plans_verify(key: str, variant_plans: dict) -> None:  # type: ignore[type-arg]
    d, robot, _ = VARIANTS[key]
    p = variant_plans[key]
    assert p.status in ("optimal", "feasible"), p.message
    assert p.verification is not None and p.verification.passed, [
        (c.name, c.worst, c.detail) for c in p.verification.failed()]
    assert check_plan(p, d) == []
    tr = p.trajectory
    assert tr is not None and tr.roll is not None and tr.pitch is not None and tr.base_position is not None
    goal_yaw = d["task"]["goal"]["yaw"]
    assert tr.yaw[-1] == pytest.approx(goal_yaw, abs=0.1)
    # within the model's bound up to the conic solver's precision
    assert p.stats["body_rotation_error_max_nms"] <= p.stats["body_rotation_tolerance_nms"] * (1 + 1e-5)


def test_stairs_variant_pitches_nose_up_and_clears_the_risers(variant_plans: dict) -> None:  # type: ignore[type-arg]
    p = variant_plans["hyq-stairs-12cm-45cm-walk"]
    tr = p.trajectory
    assert tr is not None
    assert float(np.min(tr.pitch)) < math.radians(-5)  # nose up while climbing
    check = {c.name: c for c in p.verification.checks}["swing_path"]  # type: ignore[union-attr]
    assert check.passed and "none below the terrain" in check.detail


def test_turn_plan_carries_the_rotation_in_its_angular_momentum(variant_plans: dict) -> None:  # type: ignore[type-arg]
    p = variant_plans["hyq-turn-135-in-place-trot"]
    tr = p.trajectory
    assert tr is not None
    inertia_zz = load_robot("hyq").inertia_kgm2[2][2]
    rate = np.gradient(np.unwrap(tr.yaw), tr.time)
    peak = int(np.argmax(np.abs(rate)))
    # the body spins at up to tens of degrees per second: L_z follows I_zz·ψ̇ there
    assert abs(rate[peak]) > 0.1
    spin = inertia_zz * rate[peak]
    assert tr.angular_momentum[peak, 2] == pytest.approx(spin, abs=0.1 * abs(spin) + 0.7)
    # zeroing the angular momentum (a plan that turns without the momentum to do it) fails the verifier
    d = p.to_dict()
    d["trajectory"]["angular_momentum"] = [[0.0, 0.0, 0.0]] * len(tr.time)
    d["trajectory"]["angular_momentum_rate"] = [[0.0, 0.0, 0.0]] * len(tr.time)
    bad = verify(plan_from_dict(d), terrain_from_dict(VARIANTS["hyq-turn-135-in-place-trot"][0]), load_robot("hyq"))
    failed = {c.name for c in bad.failed()}
    assert "body_rotation" in failed


def test_verifier_uses_the_full_orientation(variant_plans: dict) -> None:  # type: ignore[type-arg]
    d, robot, _ = VARIANTS["hyq-stairs-12cm-45cm-walk"]
    p = variant_plans["hyq-stairs-12cm-45cm-walk"]
    tr = p.trajectory
    assert tr is not None and p.verification is not None and p.verification.passed
    # the same plan with a level body claimed: the pitched feet are no longer where IK reaches them
    pitched = np.abs(np.asarray(tr.pitch)) > math.radians(5)
    assert pitched.any()
    flat = replace(p, trajectory=replace(tr, pitch=np.where(pitched, -np.asarray(tr.pitch) * 2, tr.pitch)))
    report = verify(flat, terrain_from_dict(d), load_robot(robot))
    assert "kinematics_ik" in {c.name for c in report.failed()}


def test_verifier_catches_a_swing_through_a_riser(variant_plans: dict) -> None:  # type: ignore[type-arg]
    d, robot, _ = VARIANTS["hyq-stairs-12cm-45cm-walk"]
    p = variant_plans["hyq-stairs-12cm-45cm-walk"]
    tr = p.trajectory
    assert tr is not None
    terr = terrain_from_dict(d)
    # a swing that climbs a riser, flattened to a straight line from lift-off to touch-down
    for leg in ("LF", "RF", "LH", "RH"):
        c = np.asarray(tr.contact[leg])
        feet = np.asarray(tr.feet[leg]).copy()
        k = 1
        while k < len(c):
            if c[k - 1] and not c[k]:
                start = k - 1
                end = k
                while end < len(c) and not c[end]:
                    end += 1
                if end < len(c) and feet[end, 2] - feet[start, 2] > 0.1:
                    for j in range(start + 1, end):
                        s = (j - start) / (end - start)
                        feet[j] = (1 - s) * feet[start] + s * feet[end]
                    bad_feet = {**tr.feet, leg: feet}
                    report = verify(replace(p, trajectory=replace(tr, feet=bad_feet)), terr, load_robot(robot))
                    check = {x.name: x for x in report.checks}["swing_path"]
                    assert not check.passed and check.worst > 0.01, check
                    assert "below the terrain" in check.detail
                    return
                k = end
            k += 1
    raise AssertionError("no riser-climbing swing found")


def test_plan_json_round_trip_keeps_orientation(variant_plans: dict) -> None:  # type: ignore[type-arg]
    p = variant_plans["go1-ramp-12-trot"]
    back = plan_from_dict(p.to_dict())
    assert back.trajectory is not None and p.trajectory is not None
    np.testing.assert_allclose(back.trajectory.orientation_rpy(), p.trajectory.orientation_rpy(), atol=1e-9)
    np.testing.assert_allclose(back.trajectory.base_position, p.trajectory.base_position, atol=1e-9)  # type: ignore[arg-type]
    # the base is the CoM minus the rotated CoM offset of the URDF
    rpy = p.trajectory.orientation_rpy()
    r = rotation_zyx(rpy[:, 2], rpy[:, 1], rpy[:, 0])
    offset = np.asarray(load_robot("go1").com_offset_m)
    np.testing.assert_allclose(p.trajectory.base_position, p.trajectory.com - r @ offset, atol=1e-9)  # type: ignore[arg-type]
    # an old plan without roll and pitch reads as a level body
    d = p.to_dict()
    del d["trajectory"]["roll"], d["trajectory"]["pitch"]
    old = plan_from_dict(d)
    assert old.trajectory is not None
    np.testing.assert_allclose(old.trajectory.orientation_rpy()[:, :2], 0.0)


def test_a_turned_course_is_walked_along_its_own_axis(variant_plans: dict) -> None:  # type: ignore[type-arg]
    p = variant_plans["go1-stairs-8cm-turned-135-walk"]
    tr = p.trajectory
    assert tr is not None
    axis = np.array([math.cos(math.radians(135)), math.sin(math.radians(135))])
    along = np.asarray(tr.com)[:, :2] @ axis
    across = np.asarray(tr.com)[:, :2] @ np.array([-axis[1], axis[0]])
    assert along[-1] > 1.5 and float(np.max(np.abs(across))) < 0.1  # up the stairs, not beside them
    assert np.allclose(np.unwrap(tr.yaw), math.radians(135), atol=0.15)
    last = {s.leg: s for s in sorted(p.footsteps, key=lambda s: s.index)}  # each leg's last foothold
    assert all(s.surface == "landing" and s.position[2] == pytest.approx(0.24, abs=0.01) for s in last.values())
    assert float(np.asarray(tr.com)[-1, 2] - np.asarray(tr.com)[0, 2]) > 0.2
    assert float(np.min(tr.pitch)) < math.radians(-3)  # nose up on the way


def test_a_ramp_down_is_walked_nose_down(variant_plans: dict) -> None:  # type: ignore[type-arg]
    p = variant_plans["hyq-ramp-down-20-trot"]
    tr = p.trajectory
    assert tr is not None
    drop = math.tan(math.radians(20)) * 1.0
    last = {s.leg: s for s in sorted(p.footsteps, key=lambda s: s.index)}  # each leg's last foothold
    assert all(s.surface == "top" and s.position[2] == pytest.approx(-drop, abs=0.01) for s in last.values())
    assert float(np.asarray(tr.com)[-1, 2] - np.asarray(tr.com)[0, 2]) < -0.7 * drop
    assert float(np.max(tr.pitch)) > math.radians(10)  # nose down on the ramp (pitch about +y)
