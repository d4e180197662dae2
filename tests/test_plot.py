"""Tests of the plan figure (planner/plot.py) and of ``gaitplan plot`` / ``gaitplan plan --plot``.

One small HyQ trot on the bundled ``flat`` terrain (8 footsteps, 0.4 m, a few
seconds) is planned once for the module through ``gaitplan plan --plot``; the
tests read the figure's content from the Figure object (axes, titles, labels,
the artists' gids and data), not only that a file exists. The infeasible plan
comes from the planner's pre-check, in milliseconds.
"""

from __future__ import annotations

import contextlib
import io
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from planner.cli import main
from planner.plan import LEGS, Plan, load_plan
from planner.plot import plot_plan, save_plot, step_order
from planner.terrain import load_terrain

LABELS = {"top", "side", "gait", "orientation", "margin", *(f"force:{leg}" for leg in LEGS)}


def run(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def planned(tmp_path_factory: pytest.TempPathFactory) -> tuple[Plan, Path, Path, str]:
    """(plan, plan JSON path, the --plot PNG path, stdout) of one `gaitplan plan ... --plot`."""
    folder = tmp_path_factory.mktemp("plot")
    path, png = folder / "flat_trot.json", folder / "flat_trot.png"
    code, out, err = run(["plan", "flat", "--robot", "hyq", "--gait", "trot", "--footsteps", "8",
                          "--goal", "0.4", "0", "-o", str(path), "--plot", str(png)])
    assert code == 0, err
    return load_plan(path), path, png, out


@pytest.fixture(scope="module")
def flat_terrain():  # type: ignore[no-untyped-def]
    return load_terrain("flat")


@pytest.fixture(scope="module")
def figure(planned, flat_terrain):  # type: ignore[no-untyped-def]
    return plot_plan(planned[0], flat_terrain)


def axes_by_label(fig) -> dict:  # type: ignore[no-untyped-def]
    return {ax.get_label(): ax for ax in fig.axes}


def gids(ax, prefix: str) -> list[str]:  # type: ignore[no-untyped-def]
    found = {a.get_gid() for a in ax.findobj() if isinstance(a.get_gid(), str) and a.get_gid().startswith(prefix)}
    return sorted(found)


def png_pixels(path: Path) -> np.ndarray:
    from matplotlib import image

    return np.asarray(image.imread(path))


# ---- the figure's content -------------------------------------------------------------------
def test_figure_has_every_panel_with_titles_and_units(figure) -> None:  # type: ignore[no-untyped-def]
    axes = axes_by_label(figure)
    assert set(axes) == LABELS
    top, side, gait, margin = axes["top"], axes["side"], axes["gait"], axes["margin"]
    assert (top.get_xlabel(), top.get_ylabel()) == ("x (m)", "y (m)")
    assert (side.get_xlabel(), side.get_ylabel()) == ("x (m)", "z (m)")
    assert (margin.get_xlabel(), margin.get_ylabel()) == ("time (s)", "α (N)")
    assert "Top view" in top.get_title() and "Side view" in side.get_title()
    assert "Gait diagram" in gait.get_title() and "trot" in gait.get_title()
    assert "margin" in margin.get_title().lower()
    assert "Contact forces" in axes["force:LF"].get_title()
    for leg in LEGS:
        assert axes[f"force:{leg}"].get_ylabel() == f"{leg} (N)"
    assert "flat" in figure._suptitle.get_text() and "optimal" in figure._suptitle.get_text()


def test_top_view_draws_every_foothold_numbered_in_touchdown_order(planned, figure) -> None:  # type: ignore[no-untyped-def]
    plan = planned[0]
    top = axes_by_label(figure)["top"]
    drawn = gids(top, "foothold:")
    assert len(drawn) == len(plan.footsteps) == 12  # 4 initial + 8 planned
    assert drawn == sorted(f"foothold:{f.leg}:{f.index}" for f in plan.footsteps)
    for f in plan.footsteps:  # each marker is where the foothold is, in its leg's colour
        (line,) = [a for a in top.lines if a.get_gid() == f"foothold:{f.leg}:{f.index}"]
        assert np.allclose(line.get_xydata(), [f.position[:2]])
    numbers = {t.get_gid(): t.get_text() for t in top.texts if (t.get_gid() or "").startswith("foothold-label:")}
    order = step_order(plan)
    assert len(numbers) == len(order) == 8
    assert [numbers[f"foothold-label:{f.leg}:{f.index}"] for f in order] == [str(n) for n in range(1, 9)]
    touchdowns = [f.touchdown for f in order]
    assert touchdowns == sorted(touchdowns)
    com = next(a for a in top.lines if a.get_gid() == "com-path")
    assert np.allclose(com.get_xydata(), plan.trajectory.com[:, :2])
    assert gids(top, "surface:") == ["surface:floor"]
    assert {"start", "goal"} <= {a.get_gid() for a in top.lines}


def test_side_view_has_swing_arcs_reaching_above_the_ground(planned, figure) -> None:  # type: ignore[no-untyped-def]
    plan = planned[0]
    side = axes_by_label(figure)["side"]
    assert len(gids(side, "foothold:")) == len(plan.footsteps)
    for leg in LEGS:
        (arc,) = [a for a in side.lines if a.get_gid() == f"swing:{leg}"]
        z = arc.get_ydata()
        assert np.allclose(z, plan.trajectory.feet[leg][:, 2])
        assert z.max() > 0.05  # the foot lifts in swing
    com = next(a for a in side.lines if a.get_gid() == "com-path")
    assert np.allclose(com.get_ydata(), plan.trajectory.com[:, 2])


def test_gait_diagram_matches_the_contact_schedule(planned, figure) -> None:  # type: ignore[no-untyped-def]
    plan = planned[0]
    traj = plan.trajectory
    gait = axes_by_label(figure)["gait"]
    assert [t.get_text() for t in gait.get_yticklabels()] == ["RH", "LH", "RF", "LF"]  # LF on top
    for leg in LEGS:
        (bars,) = [c for c in gait.collections if c.get_gid() == f"stance:{leg}"]
        widths = sum(p.get_extents().width for p in bars.get_paths())  # data units: the paths are untransformed
        stance = np.count_nonzero(traj.contact[leg]) * plan.dt
        assert widths == pytest.approx(stance, abs=1.01 * plan.dt)  # the first and last half-knots are clipped
        assert len(bars.get_paths()) == len(plan.footsteps_of(leg))  # one stance bar per foothold


def test_force_and_margin_panels_plot_the_plan_data(planned, figure) -> None:  # type: ignore[no-untyped-def]
    traj = planned[0].trajectory
    axes = axes_by_label(figure)
    for leg in LEGS:
        ax = axes[f"force:{leg}"]
        for i, c in enumerate("xyz"):
            (line,) = [a for a in ax.lines if a.get_gid() == f"force:{leg}:{c}"]
            assert np.allclose(line.get_xdata(), traj.time)
            assert np.allclose(line.get_ydata(), traj.forces[leg][:, i])
    (alpha,) = [a for a in axes["margin"].lines if a.get_gid() == "margin"]
    assert np.allclose(alpha.get_ydata(), traj.margin)
    assert any(t.get_text() == f"min {traj.margin.min():.1f} N" for t in axes["margin"].texts)


def test_orientation_panel_plots_roll_pitch_yaw_in_degrees(planned, figure) -> None:  # type: ignore[no-untyped-def]
    traj = planned[0].trajectory
    ax = axes_by_label(figure)["orientation"]
    assert "orientation" in ax.get_title().lower() and ax.get_ylabel() == "angle (°)"
    for i, name in enumerate(("roll", "pitch", "yaw")):
        (line,) = [a for a in ax.lines if a.get_gid() == f"orientation:{name}"]
        assert np.allclose(line.get_xdata(), traj.time)
        assert np.allclose(line.get_ydata(), np.degrees(traj.orientation_rpy()[:, i]))
    assert gids(axes_by_label(figure)["side"], "body:")  # the trunk drawn in the side view


def test_a_pitched_plan_shows_its_pitch_and_a_pitched_trunk(planned, flat_terrain) -> None:  # type: ignore[no-untyped-def]
    plan = planned[0]
    k = plan.trajectory.n_knots
    pitch = np.linspace(0.0, -0.35, k)  # nose up by 20°, as on a ramp up
    roll = np.full(k, 0.05)
    pitched = replace(plan, trajectory=replace(plan.trajectory, pitch=pitch, roll=roll,
                                               yaw=np.zeros(k), base_position=None))
    fig = plot_plan(pitched, flat_terrain)
    axes = axes_by_label(fig)
    (line,) = [a for a in axes["orientation"].lines if a.get_gid() == "orientation:pitch"]
    assert np.allclose(line.get_ydata(), np.degrees(pitch))
    (line,) = [a for a in axes["orientation"].lines if a.get_gid() == "orientation:roll"]
    assert np.allclose(line.get_ydata(), np.degrees(roll))
    bodies = [p for p in axes["side"].patches if (p.get_gid() or "").startswith("body:")]
    assert 3 <= len(bodies) <= 5 and f"body:{k - 1}" in {b.get_gid() for b in bodies}
    for body in bodies:
        knot = int(body.get_gid().split(":")[1])
        xz = body.get_xy()  # front top, front bottom, hind bottom, hind top (closed)
        front, hind = 0.5 * (xz[0] + xz[1]), 0.5 * (xz[2] + xz[3])
        assert np.allclose(0.5 * (front + hind), pitched.trajectory.com[knot, [0, 2]])
        # positive pitch is nose down: the front is higher when the pitch is negative
        assert np.arctan2(-(front[1] - hind[1]), front[0] - hind[0]) == pytest.approx(pitch[knot], abs=1e-9)


def test_plot_of_an_old_plan_without_roll_and_pitch(planned, flat_terrain) -> None:  # type: ignore[no-untyped-def]
    plan = planned[0]
    old = replace(plan, trajectory=replace(plan.trajectory, roll=None, pitch=None, base_position=None))
    ax = axes_by_label(plot_plan(old, flat_terrain))["orientation"]
    (line,) = [a for a in ax.lines if a.get_gid() == "orientation:pitch"]
    assert np.allclose(line.get_ydata(), 0.0)


def test_plot_without_terrain_still_draws_the_plan(planned) -> None:  # type: ignore[no-untyped-def]
    fig = plot_plan(planned[0])
    top = axes_by_label(fig)["top"]
    assert gids(top, "surface:") == []
    assert len(gids(top, "foothold:")) == len(planned[0].footsteps)


# ---- files and the CLI ----------------------------------------------------------------------
def test_plan_with_plot_flag_writes_the_png(planned) -> None:  # type: ignore[no-untyped-def]
    _, _, png, out = planned
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"figure written to {png}" in out
    pixels = png_pixels(png)
    assert pixels.shape[0] > 800 and pixels.shape[1] > 1200  # 16 x 10.5 in at 110 dpi
    assert len(np.unique(pixels.reshape(-1, pixels.shape[-1])[::97], axis=0)) > 20  # a picture, not a blank


def test_cli_plot_default_output_next_to_the_plan(planned, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    plan_path = tmp_path / "p.json"
    plan_path.write_text(planned[1].read_text())
    code, out, err = run(["plot", str(plan_path), "flat"])
    assert code == 0, err
    assert (tmp_path / "p.png").read_bytes()[:4] == b"\x89PNG"
    assert out.strip() == f"figure written to {tmp_path / 'p.png'}"


def test_cli_plot_errors_name_the_file(planned, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    data = json.loads(planned[1].read_text())
    data["terrain"] = "my_own_field"
    plan_path = tmp_path / "elsewhere.json"
    plan_path.write_text(json.dumps(data))
    code, out, err = run(["plot", str(plan_path)])
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "elsewhere.json" in err and "my_own_field" in err and "gaitplan plot" in err
    assert not (tmp_path / "elsewhere.png").exists()
    code, _, err = run(["plot", str(planned[1]), "-o", str(tmp_path / "x.gif")])
    assert code == 2 and "x.gif" in err and ".png" in err
    code, _, err = run(["plot", str(tmp_path / "missing.json")])
    assert code == 2 and "missing.json" in err


def test_infeasible_plan_gives_a_figure_that_says_so(tmp_path: Path) -> None:
    # 4 footsteps cannot cover the 1 m of `flat`: the pre-check refuses it in milliseconds
    plan_path, png = tmp_path / "none.json", tmp_path / "none.png"
    code, out, err = run(["plan", "flat", "--gait", "trot", "--footsteps", "4", "-o", str(plan_path),
                          "--plot", str(png)])
    assert code == 1, err
    plan = load_plan(plan_path)
    assert plan.trajectory is None
    assert png.read_bytes()[:4] == b"\x89PNG"
    fig = plot_plan(plan, load_terrain("flat"))
    axes = axes_by_label(fig)
    assert set(axes) == {"top"}
    assert "No motion to show: infeasible" in axes["top"].get_title()
    (reason,) = [t for t in axes["top"].texts if t.get_gid() == "no-plan-reason"]
    assert plan.message.split()[0] in reason.get_text() and "footsteps" in reason.get_text()
    assert gids(axes["top"], "surface:") == ["surface:floor"]
    code, out, err = run(["plot", str(plan_path), "-o", str(tmp_path / "again.png")])
    assert code == 1 and "no motion" in out and (tmp_path / "again.png").exists()


def test_save_plot_refuses_an_unknown_suffix(planned, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from planner.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="unsupported figure type"):
        save_plot(planned[0], tmp_path / "plan.jpg")
    path = save_plot(planned[0], tmp_path / "sub" / "plan.svg")
    assert "<svg" in path.read_text()[:1000]
    assert not list(tmp_path.glob("*.tmp"))
