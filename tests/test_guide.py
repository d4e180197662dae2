"""Tests of the root guide path (planner/guide.py) and of ``gaitplan guide`` / ``gaitplan plot --guide``.

Guides are searched once per terrain (module cache). The reachability condition is checked here
independently of the guide's own raster test: each leg's foothold lies in the leg's reach polytope
placed at the pose and in a surface's inset polygon (exact H-reps), an LP finds a point of
polytope ∩ inset for the first listed surface, and the body box is compared with the surfaces under
its footprint (shapely).
"""

from __future__ import annotations

import contextlib
import functools
import io
import json
import math
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import linprog
from shapely.geometry import Polygon, box

from planner import courses
from planner.body_reference import rotation_zyx
from planner.cli import main
from planner.errors import GuideFileError, GuideInfeasibleError
from planner.guide import Guide, find_guide, guide_from_dict, load_guide, motion_checks, yaw_bounds
from planner.guide import motion_bounds as guide_motion_bounds
from planner.model.dynamics import motion_bounds
from planner.plot import plot_guide, plot_plan
from planner.robot import LEGS, load_robot
from planner.terrain import Terrain, load_terrain, terrain_from_dict

HYQ = load_robot("hyq")
GENERATED = {
    "turn_90deg_1m": courses.turn(90, 1.0),
    "turn_180deg_0m": courses.turn(180, 0.0),
    "gap_90cm": courses.gap(0.9),
    # a 0.6 m pillar (above the body box's bottom, out of the legs' reach) on the straight line
    "pillar": courses._terrain("pillar", "A 0.3 m square pillar 0.6 m high on an open floor", [
        courses._rect("floor", -0.6, 2.6, 0.0, y0=-1.0, y1=1.0),
        courses._rect("pillar", 0.9, 1.2, 0.6, y0=-0.15, y1=0.15)], "hyq", "walk", (2.0, 0.0)),
}
FOUND = ["flat", "stairs_10cm", "gap_30cm", "stepping_stones", "turn_90deg_1m", "turn_180deg_0m", "long_course",
         "detour", "pillar"]
DETOUR_HOLE = box(1.0, -0.6, 2.2, 0.8)  # x 1.0..2.2, y -0.6..0.8 (terrains/detour.json)


def run(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


@functools.cache
def terrain_of(name: str) -> Terrain:
    return terrain_from_dict(GENERATED[name]) if name in GENERATED else load_terrain(name)


@functools.cache
def guide_of(name: str) -> Guide:
    t = terrain_of(name)
    assert t.task is not None and t.task.start is not None and t.task.goal is not None
    return find_guide(t, HYQ, t.task.start, t.task.goal)


def footprint(guide: Guide, i: int) -> Polygon:
    half = np.asarray(guide.body["half_extents_m"])
    c0 = np.asarray(guide.body["center_m"])
    c, s = math.cos(guide.yaw_rad[i]), math.sin(guide.yaw_rad[i])
    x, y = guide.com_m[i, :2]
    pts = [(c0[0] + sx * half[0], c0[1] + sy * half[1]) for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    return Polygon([(x + c * px - s * py, y + s * px + c * py) for px, py in pts])


def lp_point(guide: Guide, terrain: Terrain, i: int, leg: int, surface_id: str) -> np.ndarray | None:
    """A point of (leg's polytope at pose i) ∩ (surface's inset polygon), by linear programming."""
    poly = HYQ.reach_polytopes[leg]
    rot = rotation_zyx(guide.yaw_rad[i:i + 1], guide.pitch_rad[i:i + 1], guide.roll_rad[i:i + 1])[0]
    com = guide.com_m[i]
    s = terrain.surface(surface_id)
    assert s.inset_A is not None and s.inset_b is not None
    a_ub = np.vstack([poly.A @ rot.T, s.inset_A])
    b_ub = np.concatenate([poly.b + poly.A @ rot.T @ com, s.inset_b])
    res = linprog(np.zeros(3), A_ub=a_ub, b_ub=b_ub, A_eq=s.normal[None, :], b_eq=[s.offset],
                  bounds=[(None, None)] * 3, method="highs")
    return res.x if res.status == 0 else None


# --------------------------------------------------------------------------- routes found


@pytest.mark.parametrize("name", FOUND)
def test_guide_found_and_every_pose_satisfies_the_reachability_condition(name: str) -> None:
    g, t = guide_of(name), terrain_of(name)
    assert t.task is not None and t.task.start is not None and t.task.goal is not None
    n = len(g)
    assert n >= 2 and g.time_s[0] == 0.0 and np.all(np.diff(g.time_s) > 0)
    assert g.com_m.shape == (n, 3) and g.footholds_m.shape == (n, 4, 3) and len(g.surfaces) == n
    # it starts at the start pose and ends at the goal pose
    assert g.com_m[0, :2] == pytest.approx(t.task.start.xy, abs=1e-9)
    assert g.com_m[-1, :2] == pytest.approx(t.task.goal.xy, abs=1e-9)
    assert math.remainder(g.yaw_rad[-1] - t.task.goal.yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    assert np.max(np.abs(np.diff(g.yaw_rad))) < 0.5  # unwrapped: no 2π jumps
    # consecutive poses are close (a dense guide)
    assert np.max(np.linalg.norm(np.diff(g.com_m[:, :2], axis=0), axis=1)) <= 0.1
    rots = rotation_zyx(g.yaw_rad, g.pitch_rad, g.roll_rad)
    for i in range(n):
        for leg in range(4):
            ids = g.surfaces[i][leg]
            assert ids, (name, i, LEGS[leg])
            f = g.footholds_m[i, leg]
            poly = HYQ.reach_polytopes[leg]
            assert poly.contains(rots[i].T @ (f - g.com_m[i]), tol_m=1e-7), (name, i, LEGS[leg])
            assert t.surface(ids[0]).contains(f, tol_m=1e-6, inset=True), (name, i, LEGS[leg], ids[0])
    for i in range(0, n, max(1, n // 12)):  # an LP per leg on a dozen poses, independent of the footholds
        for leg in range(4):
            assert lp_point(g, t, i, leg, g.surfaces[i][leg][0]) is not None, (name, i, LEGS[leg])
    # the body box stays above every surface under its footprint, by the clearance
    clearance = g.body["clearance_m"]
    bottom = np.array([[sx, sy, -1.0] for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    corners = np.asarray(g.body["center_m"])[None, :] + bottom * np.asarray(g.body["half_extents_m"])[None, :]
    for i in range(n):
        zb = float(np.min(g.com_m[i, 2] + corners @ rots[i][2]))
        fp = footprint(g, i)
        for s in t.surfaces:
            cut = fp.intersection(Polygon(s.vertices[:, :2]))
            if cut.is_empty or cut.area < 1e-9:
                continue
            top = max(s.height_at(x, y) for x, y in np.asarray(cut.exterior.coords))
            assert top + clearance <= zb + 1e-6, (name, i, s.id)


def test_guide_on_the_detour_walks_around_the_hole() -> None:
    g = guide_of("detour")
    # the straight line (y = 0) crosses the hole: the guide leaves it, through the corridor (y 0.8..1.8)
    assert float(np.max(g.com_m[:, 1])) > 0.9
    assert g.length_m > 3.0 + 0.8
    for i in range(len(g)):
        com = Polygon(footprint(g, i)).centroid
        assert not DETOUR_HOLE.buffer(0.15).contains(com), i  # the CoM never over (or near) the hole
        fp = footprint(g, i)
        assert fp.intersection(DETOUR_HOLE).area <= 0.05 * fp.area, i  # at most a corner sliver of the box
    corridor = [i for i in range(len(g)) if 1.0 < g.com_m[i, 0] < 2.2]
    assert corridor and all(g.com_m[i, 1] > 0.8 for i in corridor)
    assert all("corridor" in {sid for leg in g.surfaces[i] for sid in leg} for i in corridor)


def test_guide_goes_around_a_pillar_the_body_would_hit() -> None:
    g = guide_of("pillar")
    pillar = box(0.9, -0.15, 1.2, 0.15)
    assert float(np.max(np.abs(g.com_m[:, 1]))) > 0.2
    assert all(not footprint(g, i).intersects(pillar) for i in range(len(g)))


def test_guide_on_the_long_course_climbs_and_turns() -> None:
    g = guide_of("long_course")
    assert g.length_m >= 7.5
    assert g.com_m[-1, 2] - g.com_m[0, 2] == pytest.approx(0.2411, abs=0.01)  # top of the ramp
    assert g.yaw_rad[-1] == pytest.approx(math.pi / 2, abs=1e-5)
    assert float(np.min(g.pitch_rad)) < -0.03  # nose up on the step and the ramp
    reached = {sid for pose in g.surfaces for leg in pose for sid in leg}
    assert {"stone_left_2", "stone_right_2", "step", "ramp", "arm"} <= reached
    assert g.stats["total_s"] < 10.0
    assert g.arc_length_m[-1] == pytest.approx(g.length_m) and np.all(np.diff(g.arc_length_m) >= 0)
    assert g.turn_rad == pytest.approx(math.pi / 2, abs=0.3)


def test_turn_in_place_and_surfaces_near() -> None:
    g = guide_of("turn_180deg_0m")
    assert g.length_m < 0.05
    assert abs(g.yaw_rad[-1] - g.yaw_rad[0]) == pytest.approx(math.pi, abs=1e-5)
    near = g.surfaces_near(0.0, g.duration_s)
    assert all(ids == {"floor"} for ids in near)


def test_guide_of_no_motion_and_of_a_tiny_one() -> None:
    t = load_terrain("flat")
    g = find_guide(t, "hyq", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert len(g) == 1 and g.duration_s == 0.0 and g.length_m == 0.0
    assert g.reference([0.0, 1.0]).xy_m == pytest.approx(np.zeros((2, 2)))
    g = find_guide(t, "hyq", (0.0, 0.0), (0.02, 0.01, 0.05))
    assert len(g) >= 3 and 0.0 < g.duration_s < 2.0
    assert all(v <= 1.0 + 1e-6 for v in motion_checks(g).values())


# --------------------------------------------------------------------------- no guide


@pytest.mark.parametrize(
    ("name", "goal", "kind", "region_x"),
    [
        ("gap_90cm", None, "route", (0.3, 0.9)),  # a gap wider than any step
        ("island", (2.5, 0.0, 0.0), "route", (0.6, 1.2)),  # the goal on an island
        ("flat", (5.0, 0.0, 0.0), "goal", (4.9, 5.1)),  # the goal off the terrain
    ],
)
def test_no_guide_names_the_region_fast(name: str, goal: tuple[float, float, float] | None, kind: str,
                                        region_x: tuple[float, float]) -> None:
    if name == "island":
        terrain = terrain_from_dict({"schema_version": "1", "name": "island", "surfaces": [
            courses._rect("floor", -0.6, 1.0, 0.0), courses._rect("island", 2.0, 3.0, 0.0)]})
    else:
        terrain = terrain_of(name) if name in GENERATED else load_terrain(name)
    if goal is None:
        assert terrain.task is not None and terrain.task.goal is not None
        goal = (*terrain.task.goal.xy, terrain.task.goal.yaw)
    find_guide(terrain_of("flat"), HYQ, (0, 0), (0.3, 0))  # warm the imports
    t0 = time.perf_counter()
    with pytest.raises(GuideInfeasibleError) as info:
        find_guide(terrain, HYQ, (0.0, 0.0, 0.0), goal)
    elapsed = time.perf_counter() - t0
    exc = info.value
    assert exc.kind == kind
    assert exc.where_xy is not None and region_x[0] <= exc.where_xy[0] <= region_x[1]
    text = str(exc)
    assert "within reach of" in text and ("foot" in text or "feet" in text) and f"({exc.where_xy[0]:.2f}, " in text
    assert exc.legs and set(exc.legs) <= set(LEGS)
    assert elapsed < 1.5, elapsed


# --------------------------------------------------------------------------- timing, reference, JSON


@pytest.mark.parametrize("name", ["stairs_10cm", "detour", "turn_90deg_1m"])
def test_timing_respects_the_bounds(name: str) -> None:
    g = guide_of(name)
    vmax, amax = motion_bounds(HYQ.com_height_m)
    wmax, alpha = yaw_bounds(HYQ)
    assert g.bounds["velocity_m_s"] == pytest.approx(list(vmax))
    assert g.bounds["acceleration_m_s2"] == pytest.approx(list(amax))
    assert (g.bounds["yaw_rate_rad_s"], g.bounds["yaw_acceleration_rad_s2"]) == pytest.approx((wmax, alpha))
    for robot in ("hyq", "go1"):  # the guide's restated bounds are the model's
        h = load_robot(robot).com_height_m
        mine, model = guide_motion_bounds(h), motion_bounds(h)
        assert np.allclose(mine[0], model[0]) and np.allclose(mine[1], model[1])
    ratios = motion_checks(g)
    assert all(v <= 1.0 + 1e-6 for v in ratios.values()), ratios
    assert ratios["velocity"] > 0.5 or ratios["yaw_rate"] > 0.5  # and uses them: not timed absurdly slow
    # independently: segment speeds in the heading frame
    dt = np.diff(g.time_s)
    v = np.diff(g.com_m, axis=0) / dt[:, None]
    ym = 0.5 * (g.yaw_rad[1:] + g.yaw_rad[:-1])
    vx = np.cos(ym) * v[:, 0] + np.sin(ym) * v[:, 1]
    vy = -np.sin(ym) * v[:, 0] + np.cos(ym) * v[:, 1]
    assert np.all(np.abs(vx) <= vmax[0] + 1e-9) and np.all(np.abs(vy) <= vmax[1] + 1e-9)
    assert np.all(np.abs(np.diff(g.yaw_rad) / dt) <= wmax + 1e-9)
    # from rest, to rest: the first and last segments are slow
    assert np.linalg.norm(v[0]) <= 0.6 * vmax[0] and np.linalg.norm(v[-1]) <= 0.6 * vmax[0]


def test_reference_interpolates_the_guide() -> None:
    g = guide_of("long_course")
    ref = g.reference(g.time_s)
    assert ref.xy_m == pytest.approx(g.com_m[:, :2])
    assert ref.com_height_m == pytest.approx(g.com_m[:, 2])
    assert ref.yaw_rad == pytest.approx(g.yaw_rad) and ref.pitch_rad == pytest.approx(g.pitch_rad)
    t = np.linspace(-1.0, g.duration_s + 1.0, 57)
    ref = g.reference(t)
    assert ref.time_s[0] == 0.0 and ref.time_s[-1] == pytest.approx(g.duration_s)
    assert ref.rotations.shape == (57, 3, 3) and np.all(np.isfinite(ref.com_height_m))
    assert np.max(np.abs(np.diff(ref.yaw_rad))) < 0.5
    # stretched to a plan's duration: the same poses at proportional times
    end = 2.0 * g.duration_s
    ref2 = g.reference(2.0 * g.time_s, motion_end_s=end)
    assert ref2.time_s == pytest.approx(2.0 * g.time_s)
    assert ref2.xy_m == pytest.approx(g.com_m[:, :2]) and ref2.yaw_rad == pytest.approx(g.yaw_rad)
    assert g.reference([end + 1.0], motion_end_s=end).xy_m[0] == pytest.approx(g.com_m[-1, :2])


def test_json_round_trip(tmp_path: Path) -> None:
    g = guide_of("detour")
    path = g.write(tmp_path / "detour_guide.json")
    data = json.loads(path.read_text())
    assert data["schema"] == "gaitplan-guide" and data["schema_version"] == "1"
    assert data["terrain"] == "detour" and data["robot"] == "hyq" and len(data["poses"]) == len(g)
    assert set(data["poses"][0]) == {"t", "com", "yaw", "pitch", "roll", "surfaces", "footholds"}
    assert set(data["poses"][0]["surfaces"]) == set(LEGS)
    back = load_guide(path)
    assert back.time_s == pytest.approx(g.time_s, abs=1e-5)
    assert back.com_m == pytest.approx(g.com_m, abs=1e-5)
    assert back.yaw_rad == pytest.approx(g.yaw_rad, abs=1e-6)
    assert back.surfaces == g.surfaces and back.length_m == pytest.approx(g.length_m, abs=1e-5)
    assert back.footholds_m == pytest.approx(g.footholds_m, abs=1e-5)
    assert guide_from_dict(back.to_dict()).to_dict() == back.to_dict()
    with pytest.raises(GuideFileError, match="schema"):
        guide_from_dict({"schema": "something else"})
    bad = dict(data, poses=[{"t": 0.0, "com": [0, 0], "yaw": 0}])
    with pytest.raises(GuideFileError, match=r"poses\[0\]"):
        guide_from_dict(bad, source="g.json")


# --------------------------------------------------------------------------- CLI and plots


def test_cli_guide_writes_the_json_and_the_figure(tmp_path: Path) -> None:
    out, png = tmp_path / "g" / "detour.json", tmp_path / "detour.png"
    code, stdout, err = run(["guide", "detour", "-o", str(out), "--plot", str(png)])
    assert code == 0, err
    assert stdout.startswith("found: guide for hyq on terrain 'detour'") and str(out) in stdout
    assert load_guide(out).terrain == "detour"
    assert png.stat().st_size > 10_000
    fig = plot_guide(load_guide(out), load_terrain("detour"))
    top = next(ax for ax in fig.axes if ax.get_label() == "top")
    assert {a.get_gid() for a in top.get_children()} >= {"guide-path", "guide-yaw", "guide-body", "start", "goal"}


def test_cli_guide_infeasible_exits_1_with_the_reason(tmp_path: Path) -> None:
    path = tmp_path / "wide_gap.json"
    path.write_text(json.dumps(GENERATED["gap_90cm"]))
    png = tmp_path / "no_guide.png"
    code, stdout, err = run(["guide", str(path), "-o", str(tmp_path / "g.json"), "--plot", str(png)])
    assert code == 1, err
    assert stdout.startswith("infeasible: no guide (hyq, terrain 'gap_90cm'): ") and "within reach of" in stdout
    assert not (tmp_path / "g.json").exists() and png.exists()
    terrain = terrain_of("gap_90cm")
    with pytest.raises(GuideInfeasibleError) as info:
        find_guide(terrain, HYQ, (0.0, 0.0), (2.1, 0.0))
    fig = plot_guide(None, terrain, start=(0.0, 0.0, 0.0), goal=(2.1, 0.0, 0.0), failure=info.value)
    assert [ax.get_label() for ax in fig.axes] == ["top"]
    gids = {a.get_gid() for a in fig.axes[0].get_children()}
    assert {"guide-blocked", "guide-reason", "start", "goal"} <= gids


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["guide", "nowhere_terrain"], "nowhere_terrain: file not found"),
        (["guide", "flat", "--goal", "1"], "argument --goal: expected X Y [YAW], got 1 numbers"),
        (["guide", "flat", "--robot", "no_such_robot"], "'no_such_robot': robot: unknown robot name"),
        (["guide", "flat", "--plot", "g.gif"], "g.gif: --plot: unsupported figure type"),
    ],
)
def test_cli_guide_invalid_input_exits_2_with_one_line(argv: list[str], needle: str) -> None:
    code, stdout, err = run(argv)
    assert code == 2, (stdout, err)
    lines = err.splitlines()
    assert len(lines) == 1 and "Traceback" not in err and needle in lines[0], err


def test_plot_draws_the_guide_under_a_plan(tmp_path: Path) -> None:
    plan_path, png = tmp_path / "flat.json", tmp_path / "flat.png"
    code, _, err = run(["plan", "flat", "--robot", "hyq", "--gait", "trot", "--footsteps", "8", "--goal", "0.4",
                        "0", "-o", str(plan_path)])
    assert code == 0, err
    guide_path = tmp_path / "guide.json"
    assert run(["guide", "flat", "--goal", "0.4", "0", "-o", str(guide_path)])[0] == 0
    code, stdout, err = run(["plot", str(plan_path), "--guide", str(guide_path), "-o", str(png)])
    assert code == 0, err
    assert png.exists()
    from planner.plan import load_plan

    fig = plot_plan(load_plan(plan_path), load_terrain("flat"), load_guide(guide_path))
    top = next(ax for ax in fig.axes if ax.get_label() == "top")
    gids = [a.get_gid() for a in top.get_children()]
    assert "guide-path" in gids and any(str(g).startswith("foothold:") for g in gids)
    bad = tmp_path / "not_a_guide.json"
    bad.write_text("{}")
    code, _, err = run(["plot", str(plan_path), "--guide", str(bad), "-o", str(png)])
    assert code == 2 and "not_a_guide.json: schema" in err
