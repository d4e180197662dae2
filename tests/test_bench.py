"""The benchmark harness (``gaitplan bench``): it runs, its plans are valid, it writes its table.

No timed assertions: machines are noisy. The targets live in the benchmark and the README.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from planner import bench
from planner.cli import main
from planner.robot import load_robot
from planner.terrain import Terrain, terrain_from_dict

QUICK_SUITES = "paper,scaling,replan"


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> tuple[int, str, dict[str, Any]]:
    """``gaitplan bench --quick`` once for the module: (exit code, stdout, JSON report)."""
    out = tmp_path_factory.mktemp("bench") / "sub" / "bench.json"
    buf, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(err):
        code = main(["bench", "--suite", QUICK_SUITES, "--quick", "--json", str(out)])
    return code, buf.getvalue(), json.loads(out.read_text(encoding="utf-8"))


def _rows(report: dict[str, Any]) -> list[dict[str, Any]]:
    return [r for s in report["suites"].values() for r in s["rows"]]


def test_quick_bench_runs_and_writes_its_json(quick: tuple[int, str, dict[str, Any]]) -> None:
    code, stdout, report = quick
    assert code == 0
    assert report["schema"] == bench.SCHEMA
    assert report["date"] and "bench" in report["command"] and "--quick" in report["command"]
    machine = report["machine"]
    for key in ("platform", "cpu", "cores", "python", "versions"):
        assert machine[key], key
    assert {"cvxpy", "highspy", "clarabel"} <= set(machine["versions"])
    assert set(report["suites"]) == set(QUICK_SUITES.split(","))
    assert report["config"]["repeats"] == 1 and report["config"]["warmup"] == 0
    for row in _rows(report):
        for key in ("scenario", "robot", "gait", "surfaces", "footsteps", "binaries", "constraints",
                    "status", "mip_gap", "min_margin_n", "verified", "plan_s", "stages", "runs"):
            assert key in row, key
        assert set(row["stages"]) == {k for k, _ in bench.STAGE_KEYS}
        assert row["runs"] and all("stats" in run and "total_s" in run["stats"] for run in row["runs"])
    assert "report written to" in stdout


def test_every_feasible_plan_passed_verification(quick: tuple[int, str, dict[str, Any]]) -> None:
    runs = [run for row in _rows(quick[2]) for run in row["runs"]]
    feasible = [run for run in runs if run["status"] in ("optimal", "feasible")]
    assert feasible, "the quick bench should find at least one plan (the small stepping-stone cell)"
    for run in feasible:
        assert run["verified"] is True, run["failed_checks"]
        assert run["min_margin_n"] is not None and math.isfinite(run["min_margin_n"])
        assert math.isfinite(run["plan_s"]) and run["plan_s"] > 0


def test_replan_reports_cold_and_warm_plans(quick: tuple[int, str, dict[str, Any]]) -> None:
    (row,) = quick[2]["suites"]["replan"]["rows"]
    assert len(row["runs"]) == 2  # one cold plan, one replan from its state at t = 1 s, goal moved
    assert row["runs"][0]["start_xy"] != row["runs"][1]["start_xy"]
    assert row["runs"][1]["replan_path"] in ("fixed_integers", "milp")
    # the replan plans the footsteps the cold plan had left after 1 s, not all of them again
    assert row["runs"][1]["stats"]["footsteps"] < row["runs"][0]["stats"]["footsteps"]
    assert "cold_s" in row and "cold total s" in quick[1]


def test_table_puts_the_paper_figure_beside_the_paper_rows(quick: tuple[int, str, dict[str, Any]]) -> None:
    stdout = quick[1]
    lines = [ln for ln in stdout.splitlines() if ln.startswith("| Exp. 1 walk | hyq")]
    assert lines, stdout
    assert "0.47" in lines[0]  # the paper's mean for Exp. 1, walk
    assert "| paper s | speed-up |" in stdout
    assert "where the time goes" in stdout
    assert quick[2]["suites"]["paper"]["rows"][0]["paper_s"] == 0.47
    assert any(t["target"].startswith("every paper row") for t in quick[2]["targets"])


def test_paper_suite_has_the_papers_rows() -> None:
    rows = bench.suite_scenarios("paper")
    assert [(r.name, r.paper_s) for r in rows] == [
        ("Exp. 1 walk", 0.47), ("Exp. 2 walk", 0.64), ("Exp. 3 walk", 0.44),
        ("Exp. 4 walk", 0.48), ("Exp. 4 trot", 0.51), ("Exp. 4 free", 1.62)]
    assert {r.robot for r in bench.suite_scenarios("robots")} == {"go1"}
    assert len(bench.suite_scenarios("scaling")) == len(bench.SCALING_SURFACES) * len(bench.SCALING_FOOTSTEPS)


def test_stage_profile_prints_a_dash_for_missing_keys() -> None:
    stats = {"footsteps": 8, "build_s": 0.1, "milp_s": 0.2, "total_s": 0.5, "verify_s": 0.2}
    run = {"status": "infeasible", "message": "", "plan_s": bench.plan_time_s(stats), "wall_s": 0.5,
           "verified": None, "failed_checks": [], "min_margin_n": None, "gait_pattern": "", "stats": stats}
    sc = bench.Scenario(suite="paper", name="Exp. 1 walk", terrain="exp1_step_up", paper_s=0.47, target_s=0.47)
    row = bench._row(sc, [run], bench.stepping_stone_field(3, footsteps=8), 0)
    report = bench.new_report(["paper"], repeats=1, warmup=0)
    report["suites"]["paper"] = {"rows": [row]}
    text = bench.format_report(report)
    profile = [ln for ln in text.splitlines() if ln.startswith("| paper | Exp. 1 walk")]
    assert profile and " - |" in profile[0]
    assert row["meets_target"] is False  # no plan: never meets a target, however fast


def test_plan_time_is_plan_s_else_total_minus_verify() -> None:
    assert bench.plan_time_s({"plan_s": 1.5, "total_s": 2.0, "verify_s": 0.5}) == 1.5
    assert bench.plan_time_s({"total_s": 2.0, "verify_s": 0.5}) == 1.5
    assert bench.plan_time_s({"total_s": 2.0}) == 2.0
    assert math.isnan(bench.plan_time_s({}))


@pytest.mark.parametrize("n_surfaces", bench.SCALING_SURFACES)
@pytest.mark.parametrize("footsteps", bench.SCALING_FOOTSTEPS)
def test_stepping_stone_field_is_a_valid_terrain_with_n_surfaces(n_surfaces: int, footsteps: int) -> None:
    terrain = bench.stepping_stone_field(n_surfaces, seed=3, footsteps=footsteps)
    assert isinstance(terrain, Terrain) and len(terrain.surfaces) == n_surfaces
    again = terrain_from_dict(terrain.to_dict())  # through the normal validator once more
    assert len(again.surfaces) == n_surfaces
    assert terrain.task is not None and terrain.task.footsteps == footsteps
    assert terrain.task.goal is not None
    assert terrain.task.goal.xy[0] == pytest.approx(bench.goal_distance_m(footsteps))
    ids = [s.id for s in terrain.surfaces]
    assert ids[0] == "start_pad" and ids[-1] == "goal_pad"
    areas = [s.area_m2 for s in terrain.surfaces]
    assert min(areas[0], areas[-1]) > 2 * max(areas[1:-1])  # start and goal on larger pads


def test_stepping_stone_field_is_reproducible_for_a_fixed_seed() -> None:
    a = bench.stepping_stone_field(20, seed=11, footsteps=16).to_dict()
    b = bench.stepping_stone_field(20, seed=11, footsteps=16).to_dict()
    c = bench.stepping_stone_field(20, seed=12, footsteps=16).to_dict()
    assert a == b
    assert a["surfaces"] != c["surfaces"]


def test_goal_distance_grows_with_the_footsteps() -> None:
    dists = [bench.goal_distance_m(n) for n in bench.SCALING_FOOTSTEPS]
    assert dists == sorted(dists) and len(set(dists)) == len(dists)


@pytest.mark.parametrize(("n_surfaces", "footsteps"), [(5, 8), (10, 24), (20, 16), (40, 24)])
def test_stones_are_reachable_one_from_the_next_for_hyq(n_surfaces: int, footsteps: int) -> None:
    hyq = load_robot("hyq")
    step_m = float(np.min(np.asarray(hyq.reach_upper_m)[:, 0] - np.asarray(hyq.reach_lower_m)[:, 0]))
    z_reach_m = float(np.max(np.asarray(hyq.reach_upper_m)[:, 2] - np.asarray(hyq.reach_lower_m)[:, 2]))
    terrain = bench.stepping_stone_field(n_surfaces, seed=bench.SCALING_SEED, footsteps=footsteps)
    nom = np.asarray(hyq.nominal_feet_m)[:, :2]
    for lane_sign in (1.0, -1.0):  # the left and right foot lanes, start pad to goal pad
        y = lane_sign * 0.325
        lane = [s for s in terrain.surfaces
                if s.id in ("start_pad", "goal_pad") or abs(float(np.mean(s.vertices[:, 1])) - y) < 0.05]
        lane.sort(key=lambda s: float(np.min(s.vertices[:, 0])))
        assert lane[0].id == "start_pad" and lane[-1].id == "goal_pad"
        for a, b in zip(lane, lane[1:], strict=False):
            gap = float(np.min(b.vertices[:, 0]) - np.max(a.vertices[:, 0]))
            assert 0 < gap < step_m, (a.id, b.id, gap)
            assert abs(float(b.vertices[0, 2] - a.vertices[0, 2])) < z_reach_m
    # the start and goal stances stand over surfaces
    task = terrain.task
    assert task is not None and task.start is not None and task.goal is not None
    for x, y in np.asarray(task.start.xy) + nom:
        assert terrain.surfaces_under(float(x), float(y))
    for x, y in np.asarray(task.goal.xy) + nom[:2]:  # the goal stance's front feet: on the goal pad
        assert [s.id for s in terrain.surfaces_under(float(x), float(y))] == ["goal_pad"]


def test_bench_refuses_an_unknown_suite(tmp_path: Path) -> None:
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(["bench", "--suite", "nope", "--json", str(tmp_path / "b.json")])
    assert code == 2 and "nope" in err.getvalue()
    with pytest.raises(ValueError):
        bench.stepping_stone_field(2)
