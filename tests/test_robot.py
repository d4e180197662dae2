"""Tests of planner.robot against independent pinocchio computations on the URDFs."""

from __future__ import annotations

import json
import shutil
import time
import tomllib
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from planner.errors import RobotError
from planner.robot import LEGS, MAX_BODY_PITCH_RAD, ReachPolytope, Robot, bundled_robots, load_robot

ROBOTS = ["hyq", "go1"]
BUNDLED_DIR = Path(__file__).resolve().parents[1] / "planner" / "robots"
SIGNS = {"LF": (1, 1), "RF": (1, -1), "LH": (-1, 1), "RH": (-1, -1)}


@pytest.fixture(scope="module", params=ROBOTS)
def robot(request: pytest.FixtureRequest) -> Robot:
    return load_robot(request.param)


def fresh_model(robot: Robot) -> tuple[pin.Model, pin.Data]:
    """An independent pinocchio model of the same URDF (not the robot's own object)."""
    model = pin.buildModelFromUrdf(str(robot.urdf_path), pin.JointModelFreeFlyer())
    return model, model.createData()


def com_and_kinematics(robot: Robot) -> tuple[pin.Model, pin.Data, np.ndarray]:
    model, data = fresh_model(robot)
    pin.forwardKinematics(model, data, robot.q_nominal)
    pin.updateFramePlacements(model, data)
    com = pin.centerOfMass(model, data, robot.q_nominal).copy()
    return model, data, com


def leg_box_grid(robot: Robot, i: int, n: int) -> np.ndarray:
    axes = [np.linspace(robot.reach_lower_m[i, k], robot.reach_upper_m[i, k], n) for k in range(3)]
    return np.array(np.meshgrid(*axes, indexing="ij")).reshape(3, -1).T


# ----------------------------------------------------------------- numbers from the URDF


def test_bundled_robots() -> None:
    assert bundled_robots() == ["go1", "hyq"]


def test_masses_match_pinocchio() -> None:
    expected = {"hyq": 86.774, "go1": 13.1005}
    for name, mass in expected.items():
        robot = load_robot(name)
        model, _ = fresh_model(robot)
        assert robot.mass_kg == pytest.approx(pin.computeTotalMass(model), rel=1e-12)
        link_sum = sum(inert.mass for inert in model.inertias)
        assert robot.mass_kg == pytest.approx(link_sum, rel=1e-12)
        assert robot.mass_kg == pytest.approx(mass, abs=1e-3)


def test_effort_and_position_limits() -> None:
    hyq, go1 = load_robot("hyq"), load_robot("go1")
    np.testing.assert_allclose(hyq.torque_limits_nm, np.full((4, 3), 150.0))
    np.testing.assert_allclose(go1.torque_limits_nm, np.tile([23.7, 23.7, 35.55], (4, 1)))
    for robot in (hyq, go1):
        model, _ = fresh_model(robot)
        for i, leg in enumerate(LEGS):
            for k, jname in enumerate(robot.leg_joint_names[leg]):
                joint = model.joints[model.getJointId(jname)]
                assert robot.joint_lower_rad[i, k] == model.lowerPositionLimit[joint.idx_q]
                assert robot.joint_upper_rad[i, k] == model.upperPositionLimit[joint.idx_q]
                assert robot.torque_limits_nm[i, k] == model.effortLimit[joint.idx_v]
    # HyQ front knees bend one way, hind knees the other (URDF, not typed by hand here).
    assert hyq.joint_upper_rad[0, 2] < 0 < hyq.joint_lower_rad[2, 2]


def test_leg_joints_and_indices(robot: Robot) -> None:
    model, _ = fresh_model(robot)
    all_q = np.concatenate([robot.leg_q_index[leg] for leg in LEGS])
    assert len(set(all_q.tolist())) == 12
    for leg in LEGS:
        names = robot.leg_joint_names[leg]
        assert len(names) == 3
        ids = [model.getJointId(n) for n in names]
        # hip to knee: each joint is the parent of the next, the first hangs on the base
        assert model.parents[ids[1]] == ids[0] and model.parents[ids[2]] == ids[1]
        assert model.names[model.parents[ids[0]]] == "root_joint"
        frame = model.frames[model.getFrameId(robot.foot_frames[leg])]
        assert frame.parentJoint == ids[2]
        np.testing.assert_array_equal(robot.leg_q_index[leg], [model.joints[j].idx_q for j in ids])
        np.testing.assert_array_equal(robot.leg_v_index[leg], [model.joints[j].idx_v for j in ids])
    go1 = load_robot("go1")
    assert go1.foot_frames == {"LF": "FL_foot", "RF": "FR_foot", "LH": "RL_foot", "RH": "RR_foot"}
    assert go1.leg_joint_names["LH"] == ("RL_hip_joint", "RL_thigh_joint", "RL_calf_joint")


def test_nominal_configuration(robot: Robot) -> None:
    model, data, com = com_and_kinematics(robot)
    assert robot.q_nominal.shape == (model.nq,)
    np.testing.assert_allclose(robot.q_nominal[:2], 0.0)
    np.testing.assert_allclose(robot.q_nominal[3:7], [0, 0, 0, 1])  # identity quaternion
    z = [data.oMf[model.getFrameId(robot.foot_frames[leg])].translation[2] for leg in LEGS]
    assert min(z) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(z, 0.0, atol=1e-9)  # symmetric stances: all four feet on z = 0
    assert robot.com_height_m == pytest.approx(com[2], abs=1e-12)
    np.testing.assert_allclose(robot.com_offset_m, com - robot.q_nominal[:3], atol=1e-12)
    assert robot.leg_length_m == robot.com_height_m
    lower = model.lowerPositionLimit[7:]
    upper = model.upperPositionLimit[7:]
    assert np.all(robot.q_nominal[7:] >= lower) and np.all(robot.q_nominal[7:] <= upper)


def test_nominal_comes_from_srdf() -> None:
    hyq, go1 = load_robot("hyq"), load_robot("go1")
    np.testing.assert_allclose(hyq.q_nominal[hyq.leg_q_index["LF"]], [-0.2, 0.75, -1.5])
    np.testing.assert_allclose(hyq.q_nominal[hyq.leg_q_index["RH"]], [-0.2, -0.75, 1.5])
    np.testing.assert_allclose(go1.q_nominal[go1.leg_q_index["RF"]], [0.0, 0.8, -1.853])
    # the SRDF's base heights (0.5775 m, 0.26 m) are replaced by "feet at z = 0"
    assert hyq.q_nominal[2] == pytest.approx(0.5775, abs=1e-4)
    assert 0.24 < go1.q_nominal[2] < 0.26


def test_hip_positions_match_forward_kinematics(robot: Robot) -> None:
    model, data, com = com_and_kinematics(robot)
    for i, leg in enumerate(LEGS):
        hip_id = model.getJointId(robot.leg_joint_names[leg][0])
        np.testing.assert_allclose(
            robot.hip_positions_m[i], data.oMi[hip_id].translation - com, atol=1e-12
        )


def test_nominal_feet_match_frame_placements(robot: Robot) -> None:
    model, data, com = com_and_kinematics(robot)
    for i, leg in enumerate(LEGS):
        foot = data.oMf[model.getFrameId(robot.foot_frames[leg])].translation
        np.testing.assert_allclose(robot.nominal_feet_m[i], foot - com, atol=1e-12)
        q_leg = robot.q_nominal[robot.leg_q_index[leg]]
        np.testing.assert_allclose(robot.foot_position(leg, q_leg), foot - com, atol=1e-12)


def test_leg_ordering(robot: Robot) -> None:
    for i, leg in enumerate(LEGS):
        sx, sy = SIGNS[leg]
        for pos in (robot.hip_positions_m[i], robot.nominal_feet_m[i]):
            assert sx * pos[0] > 0 and sy * pos[1] > 0, (leg, pos)
        assert robot.nominal_feet_m[i, 2] < 0  # feet below the CoM


def test_foot_jacobians_match_pinocchio(robot: Robot) -> None:
    model, data = fresh_model(robot)
    for i, leg in enumerate(LEGS):
        fid = model.getFrameId(robot.foot_frames[leg])
        jac = pin.computeFrameJacobian(model, data, robot.q_nominal, fid, pin.LOCAL_WORLD_ALIGNED)
        expected = jac[:3, robot.leg_v_index[leg]]
        np.testing.assert_allclose(robot.foot_jacobians[i], expected, atol=1e-12)
        q_leg = robot.q_nominal[robot.leg_q_index[leg]]
        np.testing.assert_allclose(robot.leg_jacobian(leg, q_leg), expected, atol=1e-12)
        assert abs(np.linalg.det(expected)) > 1e-4  # not singular at the nominal stance


def test_leg_jacobian_matches_finite_differences(robot: Robot) -> None:
    rng = np.random.default_rng(0)
    for i, leg in enumerate(LEGS):
        lo, hi = robot.joint_lower_rad[i], robot.joint_upper_rad[i]
        q = lo + (hi - lo) * rng.uniform(0.1, 0.9, 3)
        eps = 1e-6
        num = np.column_stack(
            [
                (robot.foot_position(leg, q + eps * e) - robot.foot_position(leg, q - eps * e))
                / (2 * eps)
                for e in np.eye(3)
            ]
        )
        np.testing.assert_allclose(robot.leg_jacobian(leg, q), num, atol=1e-7)


def test_inertia_is_composite_about_com(robot: Robot) -> None:
    model, data, com = com_and_kinematics(robot)
    total = pin.Inertia.Zero()
    for j in range(1, model.njoints):
        total += data.oMi[j].act(model.inertias[j])
    assert total.mass == pytest.approx(robot.mass_kg)
    np.testing.assert_allclose(total.lever, com, atol=1e-12)
    np.testing.assert_allclose(robot.inertia_kgm2, total.inertia, atol=1e-9)
    np.testing.assert_allclose(robot.inertia_kgm2, robot.inertia_kgm2.T, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(robot.inertia_kgm2) > 0)


# ------------------------------------------------------------------------- IK and reach


def test_ik_round_trip(robot: Robot) -> None:
    rng = np.random.default_rng(1)
    for i, leg in enumerate(LEGS):
        lo, hi = robot.joint_lower_rad[i], robot.joint_upper_rad[i]
        for _ in range(10):
            q = lo + (hi - lo) * rng.uniform(0.05, 0.95, 3)
            target = robot.foot_position(leg, q)
            q_ik, err = robot.leg_ik(leg, target)
            assert err < 1e-4
            assert np.all(q_ik >= lo) and np.all(q_ik <= hi)
            assert np.linalg.norm(robot.foot_position(leg, q_ik) - target) == pytest.approx(err)


def test_reach_box_shape_and_nominal_inside(robot: Robot) -> None:
    assert robot.reach_lower_m.shape == robot.reach_upper_m.shape == (4, 3)
    h = robot.com_height_m
    width = robot.reach_upper_m - robot.reach_lower_m
    assert np.all(width > 0.05 * h)
    assert np.all(robot.reach_lower_m <= robot.nominal_feet_m + 1e-12)
    assert np.all(robot.nominal_feet_m <= robot.reach_upper_m + 1e-12)
    # the body can go both lower and higher than nominal
    assert np.all(robot.reach_lower_m[:, 2] < -h) and np.all(robot.reach_upper_m[:, 2] > -h)


def test_reach_boxes_do_not_cross(robot: Robot) -> None:
    y_base_lo = robot.reach_lower_m[:, 1] + robot.com_offset_m[1]
    y_base_hi = robot.reach_upper_m[:, 1] + robot.com_offset_m[1]
    nominal_y_base = robot.nominal_feet_m[:, 1] + robot.com_offset_m[1]
    for i, leg in enumerate(LEGS):
        if SIGNS[leg][1] > 0:
            assert y_base_lo[i] >= 0.3 * abs(nominal_y_base[i]) - 1e-12
        else:
            assert y_base_hi[i] <= -0.3 * abs(nominal_y_base[i]) + 1e-12
    front_min_x = robot.reach_lower_m[:2, 0].min()
    hind_max_x = robot.reach_upper_m[2:, 0].max()
    assert front_min_x > hind_max_x


def test_reach_box_corners_and_centre_pass_ik(robot: Robot) -> None:
    for i, leg in enumerate(LEGS):
        lo, hi = robot.reach_lower_m[i], robot.reach_upper_m[i]
        points = [*leg_box_grid(robot, i, 2), 0.5 * (lo + hi)]  # 8 corners + centre
        for p in points:
            q, err = robot.leg_ik(leg, p)
            assert err < 1e-3, (robot.name, leg, p, err)
            assert np.all(q >= robot.joint_lower_rad[i]) and np.all(q <= robot.joint_upper_rad[i])


def test_reach_box_interior_and_faces_pass_ik(robot: Robot) -> None:
    rng = np.random.default_rng(2)
    for i, leg in enumerate(LEGS):
        lo, hi = robot.reach_lower_m[i], robot.reach_upper_m[i]
        points = list(leg_box_grid(robot, i, 4)) + list(lo + (hi - lo) * rng.random((40, 3)))
        for p in points:
            q, err = robot.leg_ik(leg, p)
            assert err < 1e-3, (robot.name, leg, p, err)
            assert np.all(q >= robot.joint_lower_rad[i]) and np.all(q <= robot.joint_upper_rad[i])


def test_far_target_gives_large_error(robot: Robot) -> None:
    h = robot.leg_length_m
    for i, leg in enumerate(LEGS):
        for direction in (np.array([1.0, 0, 0]), np.array([0, 0, -1.0])):
            target = robot.nominal_feet_m[i] + 2 * h * direction
            q, err = robot.leg_ik(leg, target)
            assert err > 0.5 * h
            assert np.all(q >= robot.joint_lower_rad[i]) and np.all(q <= robot.joint_upper_rad[i])
            assert np.linalg.norm(robot.foot_position(leg, q) - target) == pytest.approx(err)


def test_ik_respects_joint_limits_for_target_beyond_limit() -> None:
    """A point reachable only by violating a joint limit is not reported as reached."""
    robot = load_robot("hyq")
    i, leg = 0, "LF"
    q = robot.q_nominal[robot.leg_q_index[leg]].copy()
    q[2] = robot.joint_upper_rad[i, 2] + 0.3  # knee bent past its limit
    target = robot.foot_position(leg, q)
    q_ik, err = robot.leg_ik(leg, target)
    assert np.all(q_ik <= robot.joint_upper_rad[i]) and np.all(q_ik >= robot.joint_lower_rad[i])
    assert err > 1e-3


# ---------------------------------------------------------------------- loading, caching


def test_cache_and_speed() -> None:
    start = time.perf_counter()
    a = load_robot("hyq")
    b = load_robot("hyq")
    assert a is b
    assert time.perf_counter() - start < 1.0
    assert load_robot(BUNDLED_DIR / "hyq.toml") is a


def test_arrays_are_read_only(robot: Robot) -> None:
    with pytest.raises(ValueError):
        robot.reach_lower_m[0, 0] = 1.0
    with pytest.raises(ValueError):
        robot.q_nominal[0] = 1.0


def test_summary_and_repr(robot: Robot) -> None:
    line = robot.summary()
    assert "\n" not in line
    assert robot.name in line and f"{robot.mass_kg:.2f} kg" in line
    assert all(leg in line for leg in LEGS)
    text = repr(robot)
    assert robot.name in text and f"{robot.mass_kg:.3f}" in text and "com_height_m" in text


def _hyq_toml(urdf: str, feet: dict[str, str] | None = None, nominal: str | None = None) -> str:
    feet = feet or {"LF": "lf_foot", "RF": "rf_foot", "LH": "lh_foot", "RH": "rh_foot"}
    nominal = nominal or (
        'srdf = "example-robot-data:hyq_description/srdf/hyq.srdf"\nstate = "standing"\n'
    )
    feet_lines = "".join(f'{leg} = "{frame}"\n' for leg, frame in feet.items())
    return (
        'name = "myhyq"\ndescription = "copy"\n'
        f"urdf = {json.dumps(urdf)}\n[feet]\n{feet_lines}[nominal]\n{nominal}"
    )


def test_user_toml_with_absolute_urdf(tmp_path: Path) -> None:
    ref = load_robot("hyq")
    path = tmp_path / "myhyq.toml"
    path.write_text(_hyq_toml(ref.urdf_path.as_posix()))
    robot = load_robot(path)
    assert robot.name == "myhyq" and robot is not ref
    assert robot.mass_kg == ref.mass_kg
    np.testing.assert_allclose(robot.q_nominal, ref.q_nominal)
    np.testing.assert_allclose(robot.reach_lower_m, ref.reach_lower_m)
    np.testing.assert_allclose(robot.reach_upper_m, ref.reach_upper_m)
    assert load_robot(str(path)) is robot


def test_user_toml_relative_urdf_and_explicit_joints(tmp_path: Path) -> None:
    ref = load_robot("hyq")
    shutil.copy(ref.urdf_path, tmp_path / "robot.urdf")
    joints = "".join(
        f"{name} = {float(ref.q_nominal[ref.leg_q_index[leg][k]])!r}\n"
        for leg in LEGS
        for k, name in enumerate(ref.leg_joint_names[leg])
    )
    path = tmp_path / "explicit.toml"
    path.write_text(_hyq_toml("robot.urdf", nominal=f"[nominal.joints]\n{joints}"))
    assert tomllib.loads(path.read_text())["nominal"]["joints"]["lf_haa_joint"] == -0.2
    robot = load_robot(path)
    np.testing.assert_allclose(robot.q_nominal, ref.q_nominal)
    np.testing.assert_allclose(robot.hip_positions_m, ref.hip_positions_m)


def _error(path_or_name: str | Path) -> RobotError:
    with pytest.raises(RobotError) as info:
        load_robot(path_or_name)
    return info.value


def test_unknown_robot_name() -> None:
    err = _error("spot")
    assert "spot" in str(err) and "hyq" in str(err) and "go1" in str(err)
    assert "unknown robot" in err.reason


def test_missing_robot_file(tmp_path: Path) -> None:
    err = _error(tmp_path / "nothere.toml")
    assert "nothere.toml" in err.source and "not found" in err.reason


def test_bad_toml(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text('name = "x"\nurdf = \n[feet\n')
    err = _error(path)
    assert err.source == str(path.resolve()) and "not valid TOML" in err.reason


def test_missing_urdf(tmp_path: Path) -> None:
    path = tmp_path / "nourdf.toml"
    path.write_text(_hyq_toml("does_not_exist.urdf"))
    err = _error(path)
    assert err.source == str(path.resolve()) and err.field == "urdf"
    assert "not found" in err.reason and "does_not_exist.urdf" in err.reason
    path.write_text(_hyq_toml("example-robot-data:nothing/here.urdf"))
    assert _error(path).field == "urdf"


def test_unparsable_urdf(tmp_path: Path) -> None:
    (tmp_path / "broken.urdf").write_text("<robot name='x'><link name='a'></robot")
    path = tmp_path / "broken.toml"
    path.write_text(_hyq_toml("broken.urdf"))
    err = _error(path)
    assert err.field == "urdf" and "cannot parse URDF" in err.reason


def test_wrong_foot_frame(tmp_path: Path) -> None:
    urdf = load_robot("hyq").urdf_path.as_posix()
    path = tmp_path / "wrongfoot.toml"
    feet = {"LF": "lf_fot", "RF": "rf_foot", "LH": "lh_foot", "RH": "rh_foot"}
    path.write_text(_hyq_toml(urdf, feet=feet))
    err = _error(path)
    assert err.field == "feet.LF" and "'lf_fot'" in err.reason and "lf_foot" in err.reason
    assert "wrongfoot.toml" in str(err)


def test_leg_without_three_joints(tmp_path: Path) -> None:
    urdf = load_robot("hyq").urdf_path.as_posix()
    path = tmp_path / "hipfoot.toml"
    feet = {"LF": "lf_hipassembly", "RF": "rf_foot", "LH": "lh_foot", "RH": "rh_foot"}
    path.write_text(_hyq_toml(urdf, feet=feet))
    err = _error(path)
    assert err.field == "feet.LF" and "exactly 3" in err.reason


def test_swapped_legs_are_rejected(tmp_path: Path) -> None:
    urdf = load_robot("hyq").urdf_path.as_posix()
    path = tmp_path / "swapped.toml"
    feet = {"LF": "rf_foot", "RF": "lf_foot", "LH": "lh_foot", "RH": "rh_foot"}
    path.write_text(_hyq_toml(urdf, feet=feet))
    err = _error(path)
    assert err.field == "feet.LF" and "front-left" in err.reason


def test_unknown_nominal_joint_and_missing_state(tmp_path: Path) -> None:
    urdf = load_robot("hyq").urdf_path.as_posix()
    path = tmp_path / "nominal.toml"
    path.write_text(_hyq_toml(urdf, nominal="[nominal.joints]\nlf_hax_joint = 0.1\n"))
    err = _error(path)
    assert err.field == "nominal.joints" and "lf_hax_joint" in err.reason
    state = 'srdf = "example-robot-data:hyq_description/srdf/hyq.srdf"\nstate = "sitting"\n'
    path.write_text(_hyq_toml(urdf, nominal=state))
    err = _error(path)
    assert err.field == "nominal.state" and "sitting" in err.reason and "standing" in err.reason


def test_missing_and_unknown_keys(tmp_path: Path) -> None:
    urdf = load_robot("hyq").urdf_path.as_posix()
    path = tmp_path / "keys.toml"
    path.write_text(_hyq_toml(urdf).replace('RH = "rh_foot"\n', ""))
    assert _error(path).field == "feet.RH"
    path.write_text("masss = 3\n" + _hyq_toml(urdf))
    err = _error(path)
    assert err.field == "masss" and "unknown key" in err.reason


# ------------------------------------------------------------------------ reach polytope


def polytope_points(poly: ReachPolytope) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices, edge mid-points, face centroids), recomputed from A, b and the vertices."""
    verts = poly.vertices
    on_face = np.abs(verts @ poly.A.T - poly.b) < 1e-8  # (v, m)
    edges = [
        0.5 * (verts[j] + verts[k])
        for j in range(len(verts))
        for k in range(j + 1, len(verts))
        if np.count_nonzero(on_face[j] & on_face[k]) >= 2
    ]
    centroids = [verts[on_face[:, i]].mean(axis=0) for i in range(len(poly.b))]
    return verts, np.array(edges), np.array(centroids)


def random_interior(poly: ReachPolytope, rng: np.random.Generator, n: int) -> np.ndarray:
    weights = rng.dirichlet(np.full(len(poly.vertices), 0.3), size=n)
    return weights @ poly.vertices


def test_reach_polytope_shape(robot: Robot) -> None:
    assert len(robot.reach_polytopes) == 4
    for i, poly in enumerate(robot.reach_polytopes):
        m = len(poly.b)
        assert poly.A.shape == (m, 3) and poly.b.shape == (m,) and poly.vertices.shape[1] == 3
        assert m > 6, (robot.name, LEGS[i], m)
        np.testing.assert_allclose(np.linalg.norm(poly.A, axis=1), 1.0, atol=1e-12)
        # no duplicated normals, no redundant face: every face holds >= 3 vertices
        assert len({tuple(np.round(a, 9)) for a in poly.A}) == m
        on_face = np.abs(poly.vertices @ poly.A.T - poly.b) < 1e-8
        assert np.all(on_face.sum(axis=0) >= 3)
        assert np.all(on_face.sum(axis=1) >= 3)  # each vertex is a corner
        assert np.all(poly.vertices @ poly.A.T <= poly.b + 1e-9)
        # strictly inside: the nominal foot
        assert np.all(poly.A @ robot.nominal_feet_m[i] < poly.b - 1e-3 * robot.com_height_m)
        np.testing.assert_allclose(poly.lower_m, poly.vertices.min(axis=0))
        np.testing.assert_allclose(poly.upper_m, poly.vertices.max(axis=0))
        with pytest.raises(ValueError):
            poly.b[0] = 1.0
        text = repr(poly)
        assert f"{m} faces" in text and f"{len(poly.vertices)} vertices" in text


def test_reach_polytope_at_least_the_box(robot: Robot) -> None:
    """At least as large as the reach box along each axis through the nominal foot."""
    h = robot.com_height_m
    for i, poly in enumerate(robot.reach_polytopes):
        lo, hi = robot.reach_lower_m[i], robot.reach_upper_m[i]
        p0 = robot.nominal_feet_m[i]
        for k, axis in enumerate(np.eye(3)):
            t_min, t_max = poly.chord(p0, axis)
            assert p0[k] + t_max >= hi[k] - 1e-9 and p0[k] + t_min <= lo[k] + 1e-9
            assert poly.contains(np.where(np.arange(3) == k, hi[k], p0))
            assert poly.contains(np.where(np.arange(3) == k, lo[k], p0))
        # box corners: inside, or (HyQ's two upper corners nearest the body centre,
        # where the box touches the edge of the reachable set) at most 0.03 h out
        outside = [float((poly.A @ c - poly.b).max()) for c in leg_box_grid(robot, i, 2)]
        assert max(outside) < 0.03 * h, (robot.name, LEGS[i], outside)
        assert sum(d <= 1e-9 for d in outside) >= 6
        # and it reaches further than the box: larger in every axis, up and down
        assert np.all(poly.upper_m - poly.lower_m > hi - lo + 0.02 * robot.com_height_m)
        t_min, t_max = poly.chord(p0, np.array([0.0, 0.0, 1.0]))
        assert p0[2] + t_max > hi[2] + 0.05 * robot.com_height_m


def test_reach_polytope_points_pass_ik(robot: Robot) -> None:
    rng = np.random.default_rng(3)
    for i, leg in enumerate(LEGS):
        poly = robot.reach_polytopes[i]
        verts, edges, centroids = polytope_points(poly)
        assert len(edges) == len(verts) + len(poly.b) - 2  # Euler: V - E + F = 2
        for p in [*verts, *edges, *centroids, *random_interior(poly, rng, 20)]:
            q, err = robot.leg_ik(leg, p)
            assert err < 1e-4, (robot.name, leg, p, err)
            assert np.all(q >= robot.joint_lower_rad[i]) and np.all(q <= robot.joint_upper_rad[i])
            assert np.linalg.norm(robot.foot_position(leg, q) - p) < 1e-4


def test_reach_polytope_ik_check_can_fail(robot: Robot) -> None:
    """The vertex check discriminates: the polytope grown by 50 % has unreachable vertices."""
    for i, leg in enumerate(LEGS):
        poly = robot.reach_polytopes[i]
        p0 = robot.nominal_feet_m[i]
        grown = p0 + 1.5 * (poly.vertices - p0)
        errors = [robot.leg_ik(leg, p)[1] for p in grown]
        assert max(errors) > 1e-3, (robot.name, leg)


def test_reach_polytope_separation(robot: Robot) -> None:
    """Same rules as the boxes: own side of the sagittal plane, front and hind apart."""
    nominal_y_base = robot.nominal_feet_m[:, 1] + robot.com_offset_m[1]
    for i, leg in enumerate(LEGS):
        y_base = robot.reach_polytopes[i].vertices[:, 1] + robot.com_offset_m[1]
        assert np.all(SIGNS[leg][1] * y_base >= 0.3 * abs(nominal_y_base[i]) - 1e-9)
    front_min_x = min(p.lower_m[0] for p in robot.reach_polytopes[:2])
    hind_max_x = max(p.upper_m[0] for p in robot.reach_polytopes[2:])
    assert front_min_x > hind_max_x


def test_reach_polytope_contains(robot: Robot) -> None:
    rng = np.random.default_rng(4)
    for i, poly in enumerate(robot.reach_polytopes):
        p0 = robot.nominal_feet_m[i]
        assert poly.contains(p0)
        for v in poly.vertices:
            assert poly.contains(v)
            assert not poly.contains(v + 1e-6 * (v - p0) / np.linalg.norm(v - p0))
            assert poly.contains(v + 1e-6 * (v - p0) / np.linalg.norm(v - p0), tol_m=1e-5)
        for p in random_interior(poly, rng, 20):
            assert poly.contains(p)
        # outside the bounding box: never contained
        for k in range(3):
            assert not poly.contains(np.where(np.arange(3) == k, poly.upper_m[k] + 1e-6, p0))
            assert not poly.contains(np.where(np.arange(3) == k, poly.lower_m[k] - 1e-6, p0))


def section_points(poly: ReachPolytope, y0: float) -> np.ndarray:
    """Vertices of the polytope's section y = y0: where its edges cross the plane."""
    verts = poly.vertices
    on_face = np.abs(verts @ poly.A.T - poly.b) < 1e-8
    out = []
    for j in range(len(verts)):
        for k in range(j + 1, len(verts)):
            if np.count_nonzero(on_face[j] & on_face[k]) < 2:
                continue
            yj, yk = verts[j, 1] - y0, verts[k, 1] - y0
            if yj * yk <= 0 and yj != yk:
                out.append(verts[j] + (verts[k] - verts[j]) * yj / (yj - yk))
    return np.array(out)


def test_reach_figures(robot: Robot) -> None:
    level, pitched = robot.reach_figures(0.0), robot.reach_figures(MAX_BODY_PITCH_RAD)
    assert MAX_BODY_PITCH_RAD == pytest.approx(np.radians(25.0))
    assert pitched.pitch_rad == MAX_BODY_PITCH_RAD and level.pitch_rad == 0.0
    assert level.step_length_m > 0 and level.riser_m > 0
    assert pitched.riser_m > level.riser_m
    assert pitched.step_length_m == level.step_length_m == level.step_lengths_m.min()
    # at least the box along the axes, so at least the box's step and riser ...
    box_width = robot.reach_upper_m - robot.reach_lower_m
    assert level.step_length_m >= box_width[:, 0].min() - 1e-9
    box_riser = robot.reach_upper_m[:2, 2].min() - robot.reach_lower_m[2:, 2].max()
    assert level.riser_m >= box_riser - 1e-9
    # ... and more: that is the point of the polytope
    assert level.step_length_m > 1.3 * box_width[:, 0].min()
    assert level.riser_m > 1.5 * box_riser
    for figures in (level, pitched):
        c, s = np.cos(figures.pitch_rad), np.sin(figures.pitch_rad)
        heights = []
        for i, leg in enumerate(LEGS):
            poly, p0 = robot.reach_polytopes[i], robot.nominal_feet_m[i]
            foot = figures.riser_feet_m[i]
            assert foot[1] == pytest.approx(p0[1]) and poly.contains(foot, tol_m=1e-7)
            _, err = robot.leg_ik(leg, foot)  # the extreme foot positions are reachable
            assert err < 1e-4, (robot.name, leg, foot, err)
            # independent optimum: the best vertex of the section y = nominal y
            g = section_points(poly, p0[1]) @ np.array([s, 0.0, c])
            best = g.max() if SIGNS[leg][0] > 0 else g.min()
            height = s * foot[0] + c * foot[2]
            assert height == pytest.approx(best, abs=1e-7)
            heights.append(height)
        assert figures.riser_m == pytest.approx(min(heights[:2]) - max(heights[2:]), abs=1e-12)


def test_step_length_chord_ends(robot: Robot) -> None:
    level = robot.reach_figures()
    for i, leg in enumerate(LEGS):
        poly, p0 = robot.reach_polytopes[i], robot.nominal_feet_m[i]
        t_min, t_max = poly.chord(p0, np.array([1.0, 0.0, 0.0]))
        assert t_min < 0 < t_max and t_max - t_min == pytest.approx(level.step_lengths_m[i])
        for t, beyond in ((t_min, -1e-6), (t_max, 1e-6)):
            end = p0 + np.array([t, 0.0, 0.0])
            assert poly.contains(end) and not poly.contains(end + np.array([beyond, 0.0, 0.0]))
            _, err = robot.leg_ik(leg, end)
            assert err < 1e-4, (robot.name, leg, end, err)
