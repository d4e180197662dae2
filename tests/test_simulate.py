"""Physics rollouts (planner.simulate): tracked plans stand, broken plans are caught, the CLI and figure work."""

from __future__ import annotations

import ctypes.util
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from planner.cli import main
from planner.plan import LEGS, Plan, plan_from_dict
from planner.problem import make_problem
from planner.robot import load_robot
from planner.simulate import simulate
from planner.simulate.model import build_model
from planner.solve import plan as make_plan
from planner.terrain import load_terrain

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def hyq_walk() -> Plan:
    result = make_plan(make_problem("flat", "hyq", gait="walk", footsteps=4, goal=(0.2, 0.0)))
    assert result.status in ("optimal", "feasible")
    return result


@pytest.fixture(scope="module")
def hyq_walk_report(hyq_walk: Plan) -> Any:
    return simulate(hyq_walk, load_terrain("flat"), load_robot("hyq"))


# a 15 cm gap between two floors 0.9 m wide (a terrain of the test's own, so that the planner's
# reach on the bundled gap_30cm does not decide what this test can check)
GAP = {"schema_version": "1", "name": "gap_15cm_test", "surfaces": [
    {"id": "near", "friction": 0.7, "vertices": [[-0.6, -0.45, 0], [0.45, -0.45, 0], [0.45, 0.45, 0], [-0.6, 0.45, 0]]},
    {"id": "far", "friction": 0.7, "vertices": [[0.6, -0.45, 0], [1.6, -0.45, 0], [1.6, 0.45, 0], [0.6, 0.45, 0]]}]}


@pytest.fixture(scope="module")
def gap_terrain() -> Any:
    from planner.terrain import terrain_from_dict

    return terrain_from_dict(GAP, source="test gap")


@pytest.fixture(scope="module")
def gap_trot(gap_terrain: Any) -> Plan:
    result = make_plan(make_problem(gap_terrain, "hyq", gait="trot", footsteps=12, start=(0.0, 0.0),
                                    goal=(0.8, 0.0)))
    assert result.status in ("optimal", "feasible"), result.message
    assert {f.surface for f in result.footsteps} == {"near", "far"}  # it crosses the gap
    return result


def test_model_is_the_urdf(hyq_walk: Plan) -> None:
    """Same mass, joints and effort limits as pinocchio's model; feet and terrain geoms present."""
    for name in ("hyq", "go1"):
        robot = load_robot(name)
        sim = build_model(robot, load_terrain("gap_30cm"))
        m = sim.model
        assert m.nq == robot.model.nq and m.nv == robot.model.nv and m.nu == robot.model.nv - 6
        assert abs(float(np.sum(m.body_mass)) - robot.mass_kg) < 1e-9
        assert np.allclose(m.actuator_ctrlrange[sim.actuator_of_pin, 1], robot.model.effortLimit[6:])
        assert set(sim.foot_geoms) == set(LEGS) and len(sim.terrain_geoms) == 2
        assert m.jnt_type[0] == 0  # mjJNT_FREE: the floating base
        assert m.neq == 0 and m.nmocap == 0  # no weld, no mocap body


def test_flat_walk_is_tracked(hyq_walk: Plan, hyq_walk_report: Any) -> None:
    rep = hyq_walk_report
    assert not rep.fell, rep.summary()
    assert rep.com_error_max_m <= 0.05
    assert rep.orientation_error_max_rad < 0.1
    assert rep.contact_mismatch_s < 0.5
    assert rep.goal_distance_m is not None and rep.goal_distance_m < 0.06
    assert rep.torque_max_ratio <= 1.2
    assert rep.simulated_s >= hyq_walk.duration_s
    # every planned touchdown happened, within 0.1 s of its time
    for leg in LEGS:
        errors = rep.touchdown_error_s[leg]
        assert len(errors) == len([f for f in hyq_walk.footsteps_of(leg) if f.index > 0])
        assert all(e is not None and abs(e) < 0.1 for e in errors), (leg, errors)
    data = rep.to_dict()
    json.dumps(data, allow_nan=False)
    for key in ("fell", "com_error_max_m", "com_error_rms_m", "orientation_error_max_rad", "foot_slip_max_m",
                "contact_mismatch_s", "goal_distance_m", "torque_max_ratio", "realtime_factor", "touchdown_error_s",
                "thresholds", "series"):
        assert key in data
    assert len(data["series"]["t"]) == len(data["series"]["com_sim"]) > 100


def test_go1_trot_is_tracked() -> None:
    result = make_plan(make_problem("flat", "go1", gait="trot", footsteps=4, goal=(0.15, 0.0)))
    rep = simulate(result, load_terrain("flat"), load_robot("go1"))
    assert not rep.fell, rep.summary()
    assert rep.com_error_max_m <= 0.05


def _foot_into_space(plan: Plan, terrain: Any, shift_m: float = 0.3) -> tuple[Plan, float, str]:
    """The plan with one footstep (and its swing and stance) moved ``shift_m`` to where no surface is."""
    data = plan.to_dict()
    times = np.asarray(data["trajectory"]["time"])
    for i, step in enumerate(data["footsteps"]):
        if step["index"] == 0 or step["liftoff"] is None:
            continue
        for axis, sign in ((0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0)):
            moved = list(step["position"])
            moved[axis] += sign * shift_m
            nx, ny = moved[0], moved[1]
            if any(s.contains_xy(nx + dx, ny + dy) for s in terrain.surfaces for dx in (-0.05, 0, 0.05)
                   for dy in (-0.05, 0, 0.05)):
                continue
            leg = step["leg"]
            prev = [f for f in data["footsteps"] if f["leg"] == leg and f["index"] == step["index"] - 1][0]
            start = prev["liftoff"]
            feet = np.asarray(data["trajectory"]["feet"][leg])
            ramp = np.clip((times - start) / max(step["touchdown"] - start, 1e-9), 0.0, 1.0)
            ramp[times >= step["liftoff"]] = 0.0
            feet[:, axis] += sign * shift_m * ramp
            data["trajectory"]["feet"][leg] = feet.tolist()
            data["footsteps"][i]["position"] = moved
            return (plan_from_dict(data), step["touchdown"],
                    f"{leg} footstep {step['index']} moved to ({nx:.2f}, {ny:.2f}) m")
    raise AssertionError("no footstep can be moved into empty space")


def test_gap_plan_is_tracked_and_a_foot_in_empty_space_is_caught(gap_trot: Plan, gap_terrain: Any) -> None:
    terrain, robot = gap_terrain, load_robot("hyq")
    good = simulate(gap_trot, terrain, robot)
    assert not good.fell, good.summary()
    assert good.com_error_max_m <= 0.05
    broken, touchdown, what = _foot_into_space(gap_trot, terrain)
    bad = simulate(broken, terrain, robot)
    assert bad.fell or bad.contact_mismatch_s > good.contact_mismatch_s + 0.5, (what, bad.summary())
    if bad.fell:  # because of that foot: not before it should have landed in the gap
        assert bad.fall_time_s is not None and bad.fall_time_s > touchdown - 0.1, (what, bad.summary())
    # forces halved: the controller still carries the robot (the dynamics are its own), but the
    # simulated forces are far from the plan's
    data = gap_trot.to_dict()
    for leg in LEGS:
        data["trajectory"]["forces"][leg] = (0.5 * np.asarray(data["trajectory"]["forces"][leg])).tolist()
    halved = simulate(plan_from_dict(data), terrain, robot)
    # (the planned forces of a swaying body are tracked to about 0.1 of the weight; halving them
    # adds about as much again)
    assert halved.force_error_rms_weight > 1.8 * good.force_error_rms_weight, (good.summary(), halved.summary())
    assert halved.force_error_rms_weight > 0.15


def test_bad_inputs(hyq_walk: Plan) -> None:
    from planner.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="robot"):
        simulate(hyq_walk, load_terrain("flat"), load_robot("go1"))
    no_motion = plan_from_dict({**hyq_walk.to_dict(), "status": "infeasible", "trajectory": None})
    with pytest.raises(InvalidInputError, match="no motion"):
        simulate(no_motion, load_terrain("flat"), load_robot("hyq"))


def test_simulation_figure(hyq_walk_report: Any, tmp_path: Path) -> None:
    from planner.plot import plot_simulation, save_simulation_plot

    fig = plot_simulation(hyq_walk_report.to_dict())
    labels = {ax.get_label() for ax in fig.axes}
    assert {"sim-com:x", "sim-com:y", "sim-com:z"} | {f"sim-force:{leg}" for leg in LEGS} <= labels
    gids = {a.get_gid() for ax in fig.axes for a in ax.lines}
    assert {"sim-com-plan:x", "sim-com-sim:x", "sim-force-sim:LF", "sim-force-plan:RH"} <= gids
    out = save_simulation_plot(hyq_walk_report.to_dict(), tmp_path / "sim.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# --------------------------------------------------------------------------- CLI


def test_cli_simulate(hyq_walk: Plan, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plan_path = hyq_walk.write(tmp_path / "walk.json")
    code = main(["simulate", str(plan_path), "--plot", str(tmp_path / "walk_sim.png")])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "tracked, no fall" in out and "CoM error max" in out and "x real time" in out
    report = json.loads((tmp_path / "walk.sim.json").read_text())
    assert report["fell"] is False and report["schema_version"] == "1"
    assert (tmp_path / "walk_sim.png").stat().st_size > 1000


def test_cli_plot_simulation_report(hyq_walk_report: Any, hyq_walk: Plan, tmp_path: Path) -> None:
    plan_path = hyq_walk.write(tmp_path / "walk.json")
    hyq_walk_report.write(tmp_path / "walk.sim.json")
    code = main(["plot", str(plan_path), "--simulation", str(tmp_path / "walk.sim.json"), "-o",
                 str(tmp_path / "fig.png")])
    assert code == 0
    assert (tmp_path / "fig.png").read_bytes()[:4] == b"\x89PNG"


def _run_cli(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "planner.cli", *args], cwd=ROOT, capture_output=True, text=True,
                          env={**os.environ, **(env or {})}, timeout=300)


def test_cli_simulate_bad_input(hyq_walk: Plan, tmp_path: Path) -> None:
    missing = _run_cli("simulate", str(tmp_path / "nope.json"))
    assert missing.returncode == 2 and missing.stderr.count("\n") == 1
    assert "nope.json" in missing.stderr and "Traceback" not in missing.stderr
    no_motion = tmp_path / "infeasible.json"
    no_motion.write_text(json.dumps({**hyq_walk.to_dict(), "status": "infeasible", "trajectory": None}))
    r = _run_cli("simulate", str(no_motion))
    assert r.returncode == 2 and "trajectory" in r.stderr and "no motion" in r.stderr
    plan_path = hyq_walk.write(tmp_path / "walk.json")
    r = _run_cli("simulate", str(plan_path), "--video", str(tmp_path / "walk.avi"))
    assert r.returncode == 2 and "--video" in r.stderr and ".mp4" in r.stderr
    r = _run_cli("simulate", str(plan_path), "--video", "a.mp4", "--frames", str(tmp_path / "f"))
    assert r.returncode == 2 and "not allowed with" in r.stderr
    r = _run_cli("simulate", str(plan_path), "--robot", "go1")
    assert r.returncode == 2 and r.stderr.startswith(f"gaitplan: error: {plan_path}: robot: the plan is for 'hyq'")


@pytest.mark.skipif(ctypes.util.find_library("OSMesa") is not None, reason="OSMesa is installed: it would render")
def test_cli_frames_without_an_opengl_backend(hyq_walk: Plan, tmp_path: Path) -> None:
    """With a backend whose library is missing, --frames fails at once, naming what to install."""
    plan_path = hyq_walk.write(tmp_path / "walk.json")
    r = _run_cli("simulate", str(plan_path), "--frames", str(tmp_path / "frames"), env={"MUJOCO_GL": "osmesa"})
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("gaitplan: error: --frames: offscreen rendering is not available")
    assert "libosmesa6" in r.stderr and r.stderr.count("\n") == 1
    assert not (tmp_path / "frames").exists() and not (tmp_path / "walk.sim.json").exists()


@pytest.mark.skipif(ctypes.util.find_library("EGL") is None, reason="needs EGL (Debian libegl1) to render")
def test_cli_frames(hyq_walk: Plan, tmp_path: Path) -> None:
    plan_path = hyq_walk.write(tmp_path / "walk.json")
    r = _run_cli("simulate", str(plan_path), "--frames", str(tmp_path / "frames"), "--fps", "5",
                 env={"MUJOCO_GL": "egl"})
    assert r.returncode == 0, r.stderr
    frames = sorted((tmp_path / "frames").glob("frame_*.png"))
    assert len(frames) >= 5 * hyq_walk.duration_s
    import matplotlib.image

    img = matplotlib.image.imread(frames[len(frames) // 2])
    assert img.shape[:2] == (480, 640) and float(np.std(img)) > 0.02  # not a blank image


def _ffmpeg() -> str | None:
    from planner.simulate.render import RenderUnavailable, ffmpeg_executable

    try:
        return ffmpeg_executable()
    except RenderUnavailable:
        return None


def test_video_needs_ffmpeg(monkeypatch: pytest.MonkeyPatch) -> None:
    import builtins
    import shutil

    from planner.simulate.render import RenderUnavailable, ffmpeg_executable

    real_import = builtins.__import__

    def no_imageio(name: str, *args: Any, **kwargs: Any) -> Any:
        if name == "imageio_ffmpeg":
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(shutil, "which", lambda _name: None)
    monkeypatch.setattr(builtins, "__import__", no_imageio)
    with pytest.raises(RenderUnavailable, match=r"--video: needs ffmpeg.*gaitplan\[video\]"):
        ffmpeg_executable()


@pytest.mark.skipif(ctypes.util.find_library("EGL") is None or _ffmpeg() is None,
                    reason="needs EGL (Debian libegl1) and ffmpeg (gaitplan[video])")
def test_cli_video(hyq_walk: Plan, tmp_path: Path) -> None:
    plan_path = hyq_walk.write(tmp_path / "walk.json")
    r = _run_cli("simulate", str(plan_path), "--video", str(tmp_path / "walk.mp4"), "--fps", "5",
                 env={"MUJOCO_GL": "egl"})
    assert r.returncode == 0, r.stderr
    data = (tmp_path / "walk.mp4").read_bytes()
    assert len(data) > 5000 and data[4:8] == b"ftyp"  # an MP4 container


def test_reference_uses_body_orientation_and_base_position_when_the_plan_has_them(hyq_walk: Plan) -> None:
    """Plans that carry roll, pitch and base_position per knot: the reference follows them."""
    import dataclasses

    from planner.plan import Trajectory
    from planner.simulate.reference import build_reference, initial_state, rpy_matrix

    names = {f.name for f in dataclasses.fields(Trajectory)}
    cls: Any = Trajectory
    if not {"roll", "pitch", "base_position"} <= names:  # before the plan contract had them

        @dataclasses.dataclass(frozen=True)
        class Oriented(Trajectory):
            roll: np.ndarray | None = None
            pitch: np.ndarray | None = None
            base_position: np.ndarray | None = None

        cls = Oriented
    traj = hyq_walk.trajectory
    assert traj is not None
    robot, terrain = load_robot("hyq"), load_terrain("flat")
    k = traj.n_knots
    plain = build_reference(hyq_walk, terrain, robot, 0.001)
    pitch = np.full(k, 0.05)
    base = traj.com - np.array([robot.com_offset_m[0], robot.com_offset_m[1], robot.com_offset_m[2] + 0.01])
    fields = {name: getattr(traj, name) for name in names}
    fields.update(roll=np.zeros(k), pitch=pitch, base_position=base)
    oriented = dataclasses.replace(hyq_walk, trajectory=cls(**fields))
    ref = build_reference(oriented, terrain, robot, 0.001)
    assert np.allclose(ref.rpy[:, 1], 0.05) and np.allclose(ref.rpy[:, 0], 0.0)
    plain_roll = getattr(traj, "roll", None)
    assert np.allclose(plain.rpy[0, 0], 0.0 if plain_roll is None else plain_roll[0])  # the plan's own, else level
    assert np.allclose(ref.base_pos[0], base[0], atol=1e-9)
    # a pitched body needs other joint angles for the same feet
    assert np.max(np.abs(ref.q_joints[0] - plain.q_joints[0])) > 0.01
    b0, q0 = initial_state(robot, ref.com[0], ref.rpy[0], {leg: ref.feet[leg][0] for leg in LEGS}, base[0])
    assert np.allclose(b0, base[0])
    pose = robot.foot_position("LF", q0[robot.leg_q_index["LF"] - 7])
    world = b0 + rpy_matrix(*ref.rpy[0]) @ (pose + robot.com_offset_m)
    assert np.linalg.norm(world - ref.feet["LF"][0]) < 1e-3
