"""Tests of the command-line interface (planner/cli.py).

``main([...])`` runs in-process; one test runs the installed console script.
The planning tests cost a few seconds each: one 8-footstep HyQ walk on the
bundled ``flat`` terrain is planned once per module and reused by the verify
tests; the infeasible cases are refused by the planner's pre-checks in
milliseconds.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from planner import cli
from planner.cli import main
from planner.robot import load_robot
from planner.terrain import bundled_terrains, load_terrain

SQUARE = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]]


def run(argv: list[str]) -> tuple[int, str, str]:
    """``main(argv)`` with stdout and stderr captured: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


def one_line(stderr: str) -> str:
    lines = stderr.splitlines()
    assert len(lines) == 1, f"expected exactly one stderr line, got {lines!r}"
    assert "Traceback" not in stderr
    return lines[0]


def terrain_dict(vertices: list[list[float]]) -> dict[str, Any]:
    return {
        "schema_version": "1",
        "name": "square",
        "surfaces": [{"id": "floor", "friction": 0.7, "vertices": vertices}],
    }


@pytest.fixture(scope="module")
def flat_plan(tmp_path_factory: pytest.TempPathFactory) -> tuple[int, str, str, Path]:
    """One plan on ``flat``: (exit code, stdout, stderr, plan path)."""
    path = tmp_path_factory.mktemp("plan") / "flat_walk.json"
    code, out, err = run(
        ["plan", "flat", "--robot", "hyq", "--gait", "walk", "--footsteps", "8",
         "--goal", "0.4", "0", "-o", str(path)]
    )
    return code, out, err, path


# ---- listings -------------------------------------------------------------------------------
def test_terrains_lists_every_bundled_terrain() -> None:
    code, out, err = run(["terrains"])
    assert code == 0, err
    names = {line.split()[0] for line in out.splitlines()[2:] if line.strip()}
    assert names == set(bundled_terrains())
    assert len(names) >= 12
    flat = next(line for line in out.splitlines() if line.startswith("flat "))
    assert flat.split()[1:4] == ["1", "trot", "1.00"]  # surfaces, task gait, distance (m)


def test_robots_prints_masses_from_the_urdf() -> None:
    code, out, err = run(["robots"])
    assert code == 0, err
    rows = {line.split()[0]: line.split() for line in out.splitlines()[2:] if line.strip()}
    assert {"hyq", "go1"} <= set(rows)
    for name, expected in (("hyq", "86.8"), ("go1", "13.1")):
        assert rows[name][1] == f"{load_robot(name).mass_kg:.1f}" == expected
        assert rows[name][2] == f"{load_robot(name).com_height_m:.3f}"


# ---- check ----------------------------------------------------------------------------------
def test_check_valid_bundled_terrain_prints_its_surfaces() -> None:
    code, out, err = run(["check", "stepping_stones"])
    assert code == 0, err
    assert err == ""
    for surface in load_terrain("stepping_stones").surfaces:
        assert surface.id in out


@pytest.mark.parametrize(
    "content,reason",
    [
        ('{"schema_version": "1", "surfaces": [', "not valid JSON"),
        (json.dumps(terrain_dict(SQUARE[::-1])), "clockwise"),
        (None, "file not found"),
    ],
    ids=["bad_json", "clockwise", "missing"],
)
def test_check_invalid_file_exits_2_with_one_line(
    tmp_path: Path, content: str | None, reason: str
) -> None:
    path = tmp_path / "broken_terrain.json"
    if content is not None:
        path.write_text(content)
    code, out, err = run(["check", str(path)])
    assert code == 2
    assert out == ""
    line = one_line(err)
    assert line.startswith("gaitplan: error: ")
    assert "broken_terrain.json" in line and reason in line


# ---- plan -----------------------------------------------------------------------------------
def test_plan_on_flat_writes_a_verified_plan(flat_plan: tuple[int, str, str, Path]) -> None:
    code, out, err, path = flat_plan
    assert code == 0, out + err
    data = json.loads(path.read_text())
    assert data["status"] in ("optimal", "feasible")
    assert data["robot"]["name"] == "hyq" and data["gait"] == "walk" and data["terrain"] == "flat"
    assert len(data["footsteps"]) == 12
    assert sum(1 for f in data["footsteps"] if f["index"] == 0) == 4
    assert data["verification"]["passed"] is True
    assert f"plan written to {path}" in out
    assert data["status"] in out and "verification: passed" in out.lower()


@pytest.mark.parametrize(
    "goal,fragment",
    [(["5", "0"], r"\d+\.\d+ m"), (["1.5", "0"], r"1\.50 m away")],
    ids=["off_the_terrain", "beyond_4_footsteps"],
)
def test_unreachable_goal_exits_1_and_writes_an_infeasible_plan(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, goal: list[str], fragment: str
) -> None:
    monkeypatch.chdir(tmp_path)
    code, out, err = run(
        ["plan", "flat", "--robot", "hyq", "--gait", "walk", "--footsteps", "4", "--goal", *goal]
    )
    assert code == 1, out + err
    path = tmp_path / "out" / "flat_hyq_walk.json"  # the default output path
    data = json.loads(path.read_text())
    assert data["status"] == "infeasible"
    assert data["goal"]["xy"] == [float(goal[0]), 0.0]
    assert re.search(fragment, data["message"]), data["message"]
    assert data["message"] in out and "plan written to out" in out


def test_plan_with_unknown_gait_exits_2() -> None:
    code, out, err = run(["plan", "flat", "--gait", "hop"])
    assert code == 2
    assert out == ""
    assert "hop" in one_line(err)


def test_plan_with_invalid_option_exits_2() -> None:
    code, out, err = run(["plan", "flat", "--gait", "trot", "--footsteps", "3"])
    assert code == 2
    assert "footsteps" in one_line(err)


def test_json_flag_keeps_solver_output_off_stdout(capfd: pytest.CaptureFixture[str]) -> None:
    with cli._solver_stdout_silenced():
        os.write(1, b"Running HiGHS (banner)\n")
    print("clean")
    assert capfd.readouterr().out == "clean\n"


# ---- verify ---------------------------------------------------------------------------------
def test_verify_written_plan_passes(flat_plan: tuple[int, str, str, Path]) -> None:
    code, out, err = run(["verify", str(flat_plan[3])])
    assert code == 0, out + err
    assert "verification: PASSED" in out


def test_verify_tampered_plan_fails_and_names_the_check(
    flat_plan: tuple[int, str, str, Path], tmp_path: Path
) -> None:
    data = json.loads(flat_plan[3].read_text())
    traj = data["trajectory"]
    stance = [k for k, c in enumerate(traj["contact"]["LF"]) if c]
    k = stance[len(stance) // 2]
    traj["feet"]["LF"][k][2] += 0.5  # a stance foot 0.5 m above the floor
    tampered = tmp_path / "tampered.json"
    tampered.write_text(json.dumps(data))
    code, out, err = run(["verify", str(tampered), "flat"])
    assert code == 1, out + err
    verdict = out.strip().splitlines()[-1]
    assert verdict.startswith("verification: FAILED") and "stance_on_surface" in verdict
    row = next(line for line in out.splitlines() if line.startswith("stance_on_surface"))
    assert "FAIL" in row


def test_verify_non_json_file_exits_2(tmp_path: Path) -> None:
    path = tmp_path / "notes.json"
    path.write_text("this is not a plan\n")
    code, out, err = run(["verify", str(path)])
    assert code == 2
    line = one_line(err)
    assert "notes.json" in line and "not valid JSON" in line


# ---- failure modes --------------------------------------------------------------------------
def test_internal_error_exits_3_with_a_hint(monkeypatch: pytest.MonkeyPatch) -> None:
    def boom(args: object) -> int:
        raise RuntimeError("something broke")

    monkeypatch.setattr(cli, "cmd_terrains", boom)
    monkeypatch.delenv("GAITPLAN_DEBUG", raising=False)
    code, _, err = run(["terrains"])
    assert code == 3
    line = one_line(err)
    assert "internal error" in line and "something broke" in line and "GAITPLAN_DEBUG=1" in line
    monkeypatch.setenv("GAITPLAN_DEBUG", "1")
    code, _, err = run(["terrains"])
    assert code == 3 and "Traceback" in err


def test_ctrl_c_exits_130(monkeypatch: pytest.MonkeyPatch) -> None:
    def interrupted(args: object) -> int:
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "cmd_robots", interrupted)
    code, _, err = run(["robots"])
    assert code == 130
    assert "interrupted" in one_line(err)


def test_console_script_help() -> None:
    script = Path(sys.executable).with_name("gaitplan")
    cmd = [str(script)] if script.exists() else [sys.executable, "-m", "planner.cli"]
    done = subprocess.run([*cmd, "--help"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    for command in ("terrains", "robots", "check", "plan", "verify"):
        assert command in done.stdout


@pytest.mark.parametrize("command", [["view"], ["export", "--format", "csv"],
                                     ["plan", "flat", "--at", "1.0", "--replan"]])
def test_a_plan_file_that_is_not_text_is_named(tmp_path: Path, command: list[str],
                                               capsys: pytest.CaptureFixture[str]) -> None:
    """A binary file given as a plan: exit 2, the file named and why, no traceback."""
    binary = tmp_path / "plan.json"
    binary.write_bytes(b"\xff\xfe\x00\x81 not a plan")
    assert main([*command, str(binary), "-o", str(tmp_path / "out.csv")]) == 2
    err = capsys.readouterr().err
    assert f"{binary}: not a text file (not UTF-8), so not a plan" in err and "Traceback" not in err
