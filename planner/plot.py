"""Static figures of a plan: top view, side view, gait diagram, contact forces, margin.

:func:`plot_plan` returns one matplotlib :class:`~matplotlib.figure.Figure` with

* a **top view** (x–y, metres): the terrain surfaces (shaded by height, the
  inset polygons the planner uses dashed), the footholds coloured per leg and
  numbered in touchdown order (hollow markers: the initial stance), the CoM
  path, the start and the goal;
* a **side view** (x–z, metres): the surfaces seen from the side, the CoM
  height, the feet's swing arcs and the footholds, and the trunk as a box
  rotated by the plan's orientation at a few knots;
* the **gait diagram**: the contact schedule of each leg over time, a bar while
  the foot is in stance (as in the gait figures of Aceituno-Cabezas et al.);
* the **body orientation** over time: roll, pitch and yaw in degrees
  (``R = Rz(yaw) Ry(pitch) Rx(roll)``; a plan without roll and pitch reads 0);
* the **contact forces** per leg (newtons, ground on robot, world frame):
  one panel per leg with the normal-ish vertical component and the two
  horizontal ones;
* the **friction-cone margin** α over time (newtons).

A plan without a trajectory (status ``infeasible`` or ``timeout``) gives a
figure with the top view of the terrain, the start and the goal, and the
planner's reason in large type: it says there is no motion rather than
failing.

matplotlib is imported lazily; figures are bare ``Figure`` objects rendered by
Agg, never pyplot windows, so no display is needed. Artists carry ``gid`` values so callers and tests can find them:
``foothold:<leg>:<index>``, ``surface:<id>``, ``com-path``, ``swing:<leg>``,
``stance:<leg>``, ``orientation:<roll|pitch|yaw>``, ``body:<k>`` (the side
view's trunk at knot k), ``force:<leg>:<x|y|z>``, ``margin``; the axes carry the
``label`` ``top``, ``side``, ``gait``, ``orientation``, ``force:<leg>`` and ``margin``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import InvalidInputError
from .plan import LEGS, Footstep, Plan

if TYPE_CHECKING:  # matplotlib is imported lazily at run time
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from .guide import Guide
    from .terrain import Terrain

LEG_COLORS: dict[str, str] = {"LF": "#1f77b4", "RF": "#d62728", "LH": "#2ca02c", "RH": "#ff7f0e"}
"""One colour per leg, shared by the figure and the 3D viewer."""

LEG_NAMES: dict[str, str] = {"LF": "left front", "RF": "right front", "LH": "left hind", "RH": "right hind"}

FORMATS = (".png", ".pdf", ".svg")
"""File types :func:`save_plot` writes (chosen by the file's suffix)."""

_FIG_SIZE_IN = (16.0, 10.5)
_NO_PLAN_FIG_SIZE_IN = (11.0, 7.0)
_DPI = 110


def _require_matplotlib() -> None:
    """Import matplotlib on first use (``import planner.plot`` stays cheap)."""
    try:
        import matplotlib  # noqa: F401
    except ImportError as exc:  # pragma: no cover - a dependency of the package
        raise ImportError("gaitplan's plots need matplotlib: pip install 'matplotlib>=3.9'") from exc


def _figure(figsize: tuple[float, float]) -> Figure:
    # A bare Figure, not pyplot.figure(): pyplot's global state does not keep it
    # (no leak when many plans are plotted in one process) and no GUI backend is
    # involved at all; savefig renders with Agg, so it works headless.
    from matplotlib.figure import Figure

    return Figure(figsize=figsize, dpi=_DPI, layout="constrained")


def step_order(plan: Plan) -> list[Footstep]:
    """Footholds after the initial stance in touchdown order (ties: LF, RF, LH, RH)."""
    moved = [f for f in plan.footsteps if f.index > 0]
    return sorted(moved, key=lambda f: (f.touchdown, LEGS.index(f.leg), f.index))


# --------------------------------------------------------------------------- public API


def plot_plan(plan: Plan, terrain: Terrain | None = None, guide: Guide | None = None) -> Figure:
    """One figure of ``plan`` (see the module docstring); ``terrain`` adds the surfaces.

    ``guide`` (a :class:`planner.guide.Guide`) is drawn under the footholds in the top and side views.

    Returns a :class:`matplotlib.figure.Figure` not registered with pyplot; save
    it with ``fig.savefig(path)`` or use :func:`save_plot`.
    """
    _require_matplotlib()
    if plan.trajectory is None:
        fig = _plot_no_motion(plan, terrain)
        if guide is not None:
            _draw_guide_top(fig.axes[0], guide)
        return fig
    fig = _figure(_FIG_SIZE_IN)
    # two columns laid out independently: the views (left) and the time series (right)
    views, series = fig.subfigures(1, 2, width_ratios=(1.35, 1.0))  # type: ignore[misc]  # an array of 2
    top, side = views.subplots(2, 1, height_ratios=(1.45, 1.0))
    top.set_label("top")
    side.set_label("side")
    grid = series.add_gridspec(7, 1, height_ratios=(1.1, 1.1, 1, 1, 1, 1, 1.25))
    gait = series.add_subplot(grid[0], label="gait")
    orientation = series.add_subplot(grid[1], sharex=gait, label="orientation")
    forces = [series.add_subplot(grid[2 + i], sharex=gait, label=f"force:{leg}") for i, leg in enumerate(LEGS)]
    margin = series.add_subplot(grid[6], sharex=gait, label="margin")

    if guide is not None:
        _draw_guide_top(top, guide)
        _draw_guide_side(side, guide)
    _draw_top(top, plan, terrain)
    _draw_side(side, plan, terrain)
    _draw_gait(gait, plan)
    _draw_orientation(orientation, plan)
    _draw_forces(forces, plan)
    _draw_margin(margin, plan)
    fig.suptitle(_headline(plan), fontsize=12)
    return fig


def save_plot(plan: Plan, path: str | Path, terrain: Terrain | None = None, dpi: int = _DPI,
              guide: Guide | None = None) -> Path:
    """Draw ``plan`` with :func:`plot_plan` and write it to ``path`` (.png, .pdf or .svg).

    The file is written to a temporary name and renamed, so a reader never sees
    half a PNG. Raises :class:`~planner.errors.InvalidInputError` for another
    suffix or a folder that cannot be written.
    """
    path = Path(path)
    _check_suffix(path, "-o")
    fig = plot_plan(plan, terrain, guide)
    return _save_figure(fig, path, dpi)


def _check_suffix(path: Path, field: str) -> None:
    if path.suffix.lower() not in FORMATS:
        raise InvalidInputError(str(path), field, f"unsupported figure type {path.suffix or '(none)'!r}; "
                                f"use one of {', '.join(FORMATS)}")


def _save_figure(fig: Figure, path: Path, dpi: int, field: str = "-o") -> Path:
    _check_suffix(path, field)
    suffix = path.suffix.lower()
    tmp = path.with_name(path.name + ".tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(tmp, dpi=dpi, format=suffix[1:])
        tmp.replace(path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise InvalidInputError(str(path), field, f"cannot write the figure: {exc.strerror or exc}") from None
    return path


# --------------------------------------------------------------------------- panels


def _headline(plan: Plan) -> str:
    text = f"{plan.terrain} — {plan.robot_name} ({plan.robot_mass_kg:.1f} kg), {plan.gait} gait — {plan.status}"
    if plan.trajectory is not None:
        n = len(step_order(plan))
        text += f": {n} footsteps, {plan.duration_s:.2f} s, min margin α {plan.min_margin:.1f} N"
        if plan.verification is not None:
            text += ", verified" if plan.verification.passed else ", VERIFICATION FAILED"
    return text


def _draw_surfaces_top(ax: Axes, terrain: Terrain) -> None:
    from matplotlib.patches import Polygon

    heights = [float(s.centroid[2]) for s in terrain.surfaces]
    lo, hi = min(heights), max(heights)
    for s, z in zip(terrain.surfaces, heights, strict=True):
        shade = 0.88 - (0.38 * (z - lo) / (hi - lo) if hi > lo else 0.0)  # higher = darker
        ax.add_patch(Polygon(s.vertices[:, :2], closed=True, facecolor=(shade, shade, shade * 0.97),
                             edgecolor="0.35", linewidth=0.8, zorder=1, gid=f"surface:{s.id}"))
        if s.inset_vertices is not None:
            ax.add_patch(Polygon(s.inset_vertices[:, :2], closed=True, fill=False, edgecolor="0.45",
                                 linestyle=(0, (3, 3)), linewidth=0.6, zorder=1.5))
        # the id (and height) just inside the polygon's lowest edge, away from the CoM path
        label = s.id if abs(z) < 5e-4 else f"{s.id}, z {z:.2f} m"
        ax.annotate(label, (float(s.centroid[0]), float(np.min(s.vertices[:, 1]))), xytext=(0, 3),
                    textcoords="offset points", fontsize=6.5, color="0.25", ha="center", va="bottom",
                    zorder=1.6, annotation_clip=True, gid=f"surface-label:{s.id}")


def _pose_xy(pose: dict[str, Any]) -> tuple[float, float, float] | None:
    try:
        x, y = (float(v) for v in pose["xy"])
        return x, y, float(pose.get("yaw", 0.0))
    except (KeyError, TypeError, ValueError):
        return None


def _draw_start_goal(ax: Axes, plan: Plan) -> None:
    for name, pose, marker in (("start", plan.start, "o"), ("goal", plan.goal, "*")):
        p = _pose_xy(pose)
        if p is None:
            continue
        x, y, yaw = p
        ax.plot([x], [y], marker=marker, markersize=13 if marker == "*" else 9, color="black",
                markerfacecolor="gold" if name == "goal" else "white", linestyle="none", zorder=6,
                label=name, gid=name)
        ax.annotate("", xy=(x + 0.12 * math.cos(yaw), y + 0.12 * math.sin(yaw)), xytext=(x, y),
                    arrowprops={"arrowstyle": "->", "color": "black", "lw": 1.0}, zorder=6)


def _draw_top(ax: Axes, plan: Plan, terrain: Terrain | None) -> None:
    if terrain is not None:
        _draw_surfaces_top(ax, terrain)
    traj = plan.trajectory
    if traj is not None:
        ax.plot(traj.com[:, 0], traj.com[:, 1], color="black", linewidth=1.6, label="CoM path", zorder=4,
                gid="com-path")
        for leg in LEGS:
            ax.plot(traj.feet[leg][:, 0], traj.feet[leg][:, 1], color=LEG_COLORS[leg], linewidth=0.6,
                    alpha=0.5, zorder=3, gid=f"foot-path:{leg}")
    order = {(f.leg, f.index): n for n, f in enumerate(step_order(plan), start=1)}
    for f in plan.footsteps:
        color = LEG_COLORS[f.leg]
        initial = f.index == 0
        ax.plot([f.position[0]], [f.position[1]], marker="o", markersize=11 if not initial else 9,
                markerfacecolor="white" if initial else color, markeredgecolor=color, markeredgewidth=1.6,
                linestyle="none", zorder=5, gid=f"foothold:{f.leg}:{f.index}")
        if not initial:
            ax.annotate(str(order[(f.leg, f.index)]), (f.position[0], f.position[1]), fontsize=6.5,
                        color="white", ha="center", va="center", fontweight="bold", zorder=5.5,
                        gid=f"foothold-label:{f.leg}:{f.index}")
    _draw_start_goal(ax, plan)
    for leg in LEGS if plan.footsteps else ():  # legend entries only
        ax.plot([], [], marker="o", color=LEG_COLORS[leg], linestyle="none", label=f"{leg} ({LEG_NAMES[leg]})")
    if plan.footsteps:
        ax.plot([], [], marker="o", markerfacecolor="white", markeredgecolor="0.3", linestyle="none",
                label="initial stance")
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("Top view: footholds numbered in touchdown order, CoM path", fontsize=10)
    ax.legend(loc="upper left", fontsize=7, ncols=4, framealpha=0.85)
    ax.grid(True, linewidth=0.3, alpha=0.5)


def _draw_side(ax: Axes, plan: Plan, terrain: Terrain | None) -> None:
    from matplotlib.patches import Polygon

    if terrain is not None:
        lo = float(terrain.bounds[0][2])
        for s in terrain.surfaces:
            xs = s.vertices[:, 0]
            zs = s.vertices[:, 2]
            # the surface's x–z silhouette, with the ground below it filled down to the lowest surface
            i0, i1 = int(np.argmin(xs)), int(np.argmax(xs))
            top_pts = [(xs[i0], zs[i0]), (xs[i1], zs[i1])]
            shape = [*top_pts, (xs[i1], lo - 0.02), (xs[i0], lo - 0.02)]
            ax.add_patch(Polygon(shape, closed=True, facecolor="0.85", edgecolor="none", zorder=0.5))
            # the surface itself seen from the side: a line when level, a band when it is inclined across
            ax.add_patch(Polygon(s.vertices[:, [0, 2]], closed=True, facecolor="0.62", edgecolor="0.3",
                                 linewidth=1.2, zorder=1, gid=f"surface:{s.id}"))
    traj = plan.trajectory
    if traj is not None:
        ax.plot(traj.com[:, 0], traj.com[:, 2], color="black", linewidth=1.6, label="CoM", zorder=4,
                gid="com-path")
        for leg in LEGS:
            ax.plot(traj.feet[leg][:, 0], traj.feet[leg][:, 2], color=LEG_COLORS[leg], linewidth=1.0,
                    label=f"{leg} foot", zorder=3, gid=f"swing:{leg}")
        _draw_side_bodies(ax, plan)
    for f in plan.footsteps:
        color = LEG_COLORS[f.leg]
        ax.plot([f.position[0]], [f.position[2]], marker="o", markersize=5,
                markerfacecolor="white" if f.index == 0 else color, markeredgecolor=color, linestyle="none",
                zorder=5, gid=f"foothold:{f.leg}:{f.index}")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_title("Side view: CoM height, swing arcs and the trunk's pitch", fontsize=10)
    ax.legend(loc="center right", fontsize=7, framealpha=0.85)
    ax.grid(True, linewidth=0.3, alpha=0.5)


SIDE_BODIES = 5
"""Knots at which the side view draws the trunk (evenly spaced, first and last included)."""


def _trunk_size(plan: Plan) -> tuple[float, float]:
    """(length, height) m of the drawn trunk: 0.9 of the initial stance's front-to-hind span, height a fifth."""
    first = {f.leg: f.position for f in plan.footsteps if f.index == 0}
    if len(first) == 4:
        front = 0.5 * (np.asarray(first["LF"]) + np.asarray(first["RF"]))
        hind = 0.5 * (np.asarray(first["LH"]) + np.asarray(first["RH"]))
        length = 0.9 * float(np.linalg.norm((front - hind)[:2]))
    else:
        length = 0.6
    length = length if length > 0.05 else 0.6
    return length, 0.2 * length


def _draw_side_bodies(ax: Axes, plan: Plan) -> None:
    """The trunk at a few knots: a box rotated by (roll, pitch, yaw) about the base origin (else the CoM), on x–z."""
    from matplotlib.patches import Polygon

    from .body_reference import rotation_zyx

    traj = plan.trajectory
    assert traj is not None
    rpy = traj.orientation_rpy()
    length, height = _trunk_size(plan)
    corners = np.array([[1, 0, 1], [1, 0, -1], [-1, 0, -1], [-1, 0, 1]], float) * [length / 2, 0.0, height / 2]
    knots = sorted({int(k) for k in np.linspace(0, traj.n_knots - 1, SIDE_BODIES).round()})
    rot = rotation_zyx(rpy[knots, 2], rpy[knots, 1], rpy[knots, 0])
    centre = traj.com if traj.base_position is None else traj.base_position
    for n, k in enumerate(knots):
        pts = centre[k] + corners @ rot[n].T
        ax.add_patch(Polygon(pts[:, [0, 2]], closed=True, facecolor=(0.3, 0.32, 0.36, 0.18), edgecolor="0.2",
                             linewidth=1.0, zorder=3.5, gid=f"body:{k}",
                             label="trunk (rotated by roll, pitch, yaw)" if n == 0 else None))
        nose = centre[k] + rot[n] @ [length / 2, 0.0, 0.0]
        ax.plot([centre[k][0], nose[0]], [centre[k][2], nose[2]], color="0.2", linewidth=1.0, zorder=3.6)


def _draw_orientation(ax: Axes, plan: Plan) -> None:
    traj = plan.trajectory
    assert traj is not None
    deg = np.degrees(traj.orientation_rpy())
    for i, (name, color) in enumerate((("roll", "#17becf"), ("pitch", "#8c564b"), ("yaw", "#7f7f7f"))):
        ax.plot(traj.time, deg[:, i], color=color, linewidth=1.3, label=name, gid=f"orientation:{name}")
    ax.set_ylabel("angle (°)")
    ax.set_title("Body orientation: roll, pitch, yaw (ZYX, base to world)", fontsize=10)
    ax.legend(loc="upper right", fontsize=7, ncols=3, framealpha=0.85)
    ax.tick_params(labelbottom=False)
    ax.grid(True, linewidth=0.3, alpha=0.5)


def _intervals(contact: np.ndarray, time: np.ndarray, dt: float) -> list[tuple[float, float]]:
    """(start, width) of each run of True in ``contact``, a knot standing for [t - dt/2, t + dt/2]."""
    runs: list[tuple[float, float]] = []
    k, n = 0, len(contact)
    while k < n:
        if contact[k]:
            j = k
            while j + 1 < n and contact[j + 1]:
                j += 1
            t0 = max(float(time[0]), float(time[k]) - dt / 2)
            t1 = min(float(time[-1]), float(time[j]) + dt / 2)
            runs.append((t0, t1 - t0))
            k = j + 1
        else:
            k += 1
    return runs


def _draw_gait(ax: Axes, plan: Plan) -> None:
    traj = plan.trajectory
    assert traj is not None
    rows = list(reversed(LEGS))  # LF on top
    for row, leg in enumerate(rows):
        runs = _intervals(traj.contact[leg], traj.time, plan.dt)
        ax.broken_barh(runs, (row - 0.35, 0.7), facecolors=LEG_COLORS[leg], edgecolor="none", gid=f"stance:{leg}")
    order = {(f.leg, f.index): n for n, f in enumerate(step_order(plan), start=1)}
    for f in plan.footsteps:
        if f.index > 0:
            ax.annotate(str(order[(f.leg, f.index)]), (f.touchdown, rows.index(f.leg)), fontsize=6,
                        color="white", ha="left", va="center", xytext=(2, 0), textcoords="offset points")
    ax.set_yticks(range(len(rows)), rows)
    ax.set_ylim(-0.6, len(rows) - 0.4)
    ax.set_xlim(float(traj.time[0]), float(traj.time[-1]))
    ax.set_title(f"Gait diagram: stance per leg, {plan.gait} gait ({_short_pattern(plan.gait_pattern)})",
                 fontsize=10)
    ax.tick_params(labelbottom=False)
    ax.grid(True, axis="x", linewidth=0.3, alpha=0.5)


def _short_pattern(pattern: str, groups: int = 4) -> str:
    """The first ``groups`` slots of a gait pattern ``LF | RH | ...``, then an ellipsis."""
    parts = [p.strip() for p in pattern.split("|") if p.strip()]
    if not parts:
        return "no pattern"
    return " | ".join(parts[:groups]) + (" | …" if len(parts) > groups else "")


def _draw_forces(axes: list[Axes], plan: Plan) -> None:
    traj = plan.trajectory
    assert traj is not None
    weight = plan.robot_mass_kg * 9.81
    top = max(1.0, *(float(np.max(np.abs(traj.forces[leg]))) for leg in LEGS)) * 1.08
    for ax, leg in zip(axes, LEGS, strict=True):
        f = traj.forces[leg]
        color = LEG_COLORS[leg]
        for run in _intervals(~traj.contact[leg], traj.time, plan.dt):
            ax.axvspan(run[0], run[0] + run[1], color="0.93", zorder=0, linewidth=0)
        ax.plot(traj.time, f[:, 2], color=color, linewidth=1.5, label="$f_z$", gid=f"force:{leg}:z")
        ax.plot(traj.time, f[:, 0], color=color, linewidth=0.9, linestyle="--", label="$f_x$", gid=f"force:{leg}:x")
        ax.plot(traj.time, f[:, 1], color=color, linewidth=0.9, linestyle=":", label="$f_y$", gid=f"force:{leg}:y")
        ax.axhline(weight / 4, color="0.6", linewidth=0.6, linestyle="-.", zorder=0.5)
        ax.set_ylim(-0.25 * top, top)
        ax.set_ylabel(f"{leg} (N)")
        ax.tick_params(labelbottom=False)
        ax.grid(True, linewidth=0.3, alpha=0.5)
    axes[0].set_title("Contact forces, ground on robot, world frame (grey: swing; dash-dot: mg/4)", fontsize=10)
    axes[0].legend(loc="upper right", fontsize=7, ncols=3, framealpha=0.85)


def _draw_margin(ax: Axes, plan: Plan) -> None:
    traj = plan.trajectory
    assert traj is not None
    ax.plot(traj.time, traj.margin, color="purple", linewidth=1.4, gid="margin", label="α")
    k = int(np.argmin(traj.margin))
    ax.plot([traj.time[k]], [traj.margin[k]], marker="v", color="purple", linestyle="none")
    right_half = traj.time[k] > 0.5 * (traj.time[0] + traj.time[-1])
    ax.annotate(f"min {traj.margin[k]:.1f} N", (traj.time[k], traj.margin[k]), xytext=(-6 if right_half else 6, -10),
                textcoords="offset points", fontsize=7, color="purple", ha="right" if right_half else "left")
    ax.axhline(0.0, color="black", linewidth=0.6)
    ax.set_ylim(min(0.0, float(np.min(traj.margin))) - 5, float(np.max(traj.margin)) * 1.1 + 5)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("α (N)")
    ax.set_title("Friction-cone margin α (smallest over the stance feet)", fontsize=10)
    ax.grid(True, linewidth=0.3, alpha=0.5)


def _plot_no_motion(plan: Plan, terrain: Terrain | None) -> Figure:
    fig = _figure(_NO_PLAN_FIG_SIZE_IN)
    ax = fig.add_subplot(1, 1, 1, label="top")
    _draw_top(ax, plan, terrain)
    reason = plan.message.strip() or "the planner gave no reason"
    ax.set_title(f"No motion to show: {plan.status}", fontsize=13, color="darkred")
    import textwrap

    ax.text(0.5, 0.06, "\n".join(textwrap.wrap(reason, 95)), transform=ax.transAxes, ha="center", va="bottom",
            fontsize=9, color="darkred", bbox={"facecolor": "white", "alpha": 0.9, "edgecolor": "darkred"},
            gid="no-plan-reason", zorder=10)
    fig.suptitle(_headline(plan), fontsize=12)
    return fig


# --------------------------------------------------------------------------- simulation


def plot_simulation(report: dict[str, Any]) -> Figure:
    """Planned against simulated CoM (x, y, z) and contact forces per leg, from a rollout report.

    ``report`` is the JSON form of :class:`planner.simulate.Report` (``Report.to_dict()``
    or a report file read back). Axes labels: ``sim-com:<x|y|z>``, ``sim-force:<leg>``;
    artists ``sim-com-plan:<axis>``, ``sim-com-sim:<axis>``, ``sim-force-plan:<leg>``,
    ``sim-force-sim:<leg>``, and ``sim-fall`` where the robot fell.
    """
    series = report.get("series") if isinstance(report, dict) else None
    if not isinstance(series, dict) or not series.get("t"):
        raise InvalidInputError("report", "series", "the simulation report has no time series to plot")
    t = np.asarray(series["t"], dtype=float)
    com_plan = np.asarray(series["com_plan"], dtype=float)
    com_sim = np.asarray(series["com_sim"], dtype=float)
    f_plan = np.asarray(series["forces_plan"], dtype=float)
    f_sim = np.asarray(series["forces_sim"], dtype=float)
    c_plan = np.asarray(series["contact_plan"], dtype=bool)
    c_sim = np.asarray(series["contact_sim"], dtype=bool)
    fig = _figure((14.0, 11.0))
    grid = fig.add_gridspec(7, 1, height_ratios=[1, 1, 1, 0.9, 0.9, 0.9, 0.9], hspace=0.35)
    fall = report.get("fall_time_s") if report.get("fell") else None
    axes_com: list[Axes] = []
    for j, name in enumerate("xyz"):
        ax = fig.add_subplot(grid[j, 0], label=f"sim-com:{name}", sharex=axes_com[0] if axes_com else None)
        ax.plot(t, com_plan[:, j], color="0.3", linewidth=1.4, linestyle="--", label="plan", gid=f"sim-com-plan:{name}")
        ax.plot(t, com_sim[:, j], color="black", linewidth=1.1, label="simulated", gid=f"sim-com-sim:{name}")
        ax.set_ylabel(f"CoM {name} (m)")
        ax.grid(True, linewidth=0.3, alpha=0.5)
        ax.tick_params(labelbottom=False)
        axes_com.append(ax)
    err = np.linalg.norm(com_sim - com_plan, axis=1)
    axes_com[0].set_title(f"CoM: plan (dashed) and simulation (solid); error max {np.max(err):.3f} m", fontsize=10)
    axes_com[0].legend(loc="upper left", fontsize=7, ncols=2)
    top = max(1.0, float(np.max(np.abs(f_plan[:, :, 2]))), float(np.max(np.abs(f_sim[:, :, 2])))) * 1.08
    legs = series.get("legs") or list(LEGS)
    axes_f: list[Axes] = []
    for li, leg in enumerate(legs):
        ax = fig.add_subplot(grid[3 + li, 0], label=f"sim-force:{leg}", sharex=axes_com[0])
        color = LEG_COLORS.get(leg, "black")
        for run in _intervals(~c_plan[:, li], t, float(t[1] - t[0]) if len(t) > 1 else 0.01):
            ax.axvspan(run[0], run[0] + run[1], color="0.93", zorder=0, linewidth=0)
        ax.plot(t, f_plan[:, li, 2], color=color, linewidth=1.4, linestyle="--", label="plan $f_z$",
                gid=f"sim-force-plan:{leg}")
        ax.plot(t, f_sim[:, li, 2], color=color, linewidth=0.9, label="simulated $f_z$", gid=f"sim-force-sim:{leg}")
        miss = c_plan[:, li] != c_sim[:, li]
        if np.any(miss):
            ax.plot(t[miss], np.full(int(np.count_nonzero(miss)), -0.12 * top), linestyle="none", marker="|",
                    color="darkred", markersize=4, label="contact mismatch")
        ax.set_ylim(-0.25 * top, top)
        ax.set_ylabel(f"{leg} (N)")
        ax.grid(True, linewidth=0.3, alpha=0.5)
        ax.tick_params(labelbottom=li == len(legs) - 1)
        axes_f.append(ax)
    axes_f[0].set_title("Normal contact force f_z per leg: plan (dashed) and simulation (solid); grey: planned swing; "
                        "red ticks: contact differs from the plan", fontsize=10)
    axes_f[0].legend(loc="upper right", fontsize=7, ncols=3)
    axes_f[-1].set_xlabel("time (s)")
    if fall is not None:
        for ax in axes_com + axes_f:
            ax.axvline(float(fall), color="darkred", linewidth=1.2, gid="sim-fall")
    verdict = (f"FELL at {fall:.2f} s: {report.get('fall_reason', '')}" if fall is not None
               else "tracked without a fall")
    fig.suptitle(f"Rollout of {report.get('terrain', '?')} — {report.get('robot', '?')}, {report.get('gait', '?')} "
                 f"gait — {verdict}", fontsize=12)
    return fig


def save_simulation_plot(report: dict[str, Any], path: str | Path, dpi: int = _DPI) -> Path:
    """Draw :func:`plot_simulation` and write it to ``path`` (.png, .pdf or .svg), atomically."""
    path = Path(path)
    _check_suffix(path, "--plot")  # before drawing: a wrong name costs no figure
    return _save_figure(plot_simulation(report), path, dpi, field="--plot")
# --------------------------------------------------------------------------- guide paths

GUIDE_COLOR = "#7b3fa0"


def _draw_guide_top(ax: Axes, guide: Guide, arrows: bool = True) -> None:
    """The guide's CoM path (thick, translucent, under the footholds) and heading arrows every ~0.3 m."""
    com = guide.com_m
    ax.plot(com[:, 0], com[:, 1], color=GUIDE_COLOR, linewidth=4.0, alpha=0.35, zorder=2.2, solid_capstyle="round",
            label="guide path", gid="guide-path")
    if arrows and len(com) > 1:
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(com[:, :2], axis=0).T) + 0.3 * np.abs(
            np.diff(guide.yaw_rad)))])
        picks = np.unique(np.searchsorted(s, np.arange(0.0, s[-1] + 1e-9, 0.3)).clip(0, len(com) - 1))
        ax.quiver(com[picks, 0], com[picks, 1], np.cos(guide.yaw_rad[picks]), np.sin(guide.yaw_rad[picks]),
                  color=GUIDE_COLOR, angles="xy", scale_units="xy", scale=8.0, width=0.004, alpha=0.8,
                  zorder=2.3, gid="guide-yaw")


def _draw_guide_side(ax: Axes, guide: Guide) -> None:
    ax.plot(guide.com_m[:, 0], guide.com_m[:, 2], color=GUIDE_COLOR, linewidth=3.0, alpha=0.35, zorder=2.2,
            label="guide CoM", gid="guide-side")


def _mark_poses(ax: Axes, poses: list[tuple[str, tuple[float, float, float]]]) -> None:
    for name, (x, y, yaw) in poses:
        marker = "*" if name == "goal" else "o"
        ax.plot([x], [y], marker=marker, markersize=13 if marker == "*" else 9, color="black",
                markerfacecolor="gold" if name == "goal" else "white", linestyle="none", zorder=6, label=name,
                gid=name)
        ax.annotate("", xy=(x + 0.15 * math.cos(yaw), y + 0.15 * math.sin(yaw)), xytext=(x, y),
                    arrowprops={"arrowstyle": "->", "color": "black", "lw": 1.0}, zorder=6)


def plot_guide(guide: Guide | None, terrain: Terrain | None = None, *,
               start: tuple[float, float, float] | None = None, goal: tuple[float, float, float] | None = None,
               failure: Any = None) -> Figure:
    """A guide path: top view (surfaces, CoM path, heading arrows, body outlines) and side view (z, pitch, roll).

    With ``guide`` None, ``failure`` (a :class:`planner.errors.GuideInfeasibleError`) is drawn instead: the
    terrain, start, goal, the region that blocks (a red cross) and the reason.
    """
    _require_matplotlib()
    from matplotlib.patches import Polygon

    fig = _figure((12.0, 9.0) if guide is not None else (11.0, 6.0))
    if guide is not None:
        top, side = fig.subplots(2, 1, height_ratios=(1.6, 1.0))
        side.set_label("side")
    else:
        top = fig.add_subplot(1, 1, 1)
    top.set_label("top")
    if terrain is not None:
        _draw_surfaces_top(top, terrain)
    if guide is not None:
        start, goal = guide.start, guide.goal
        _draw_guide_top(top, guide)
        half = np.asarray(guide.body.get("half_extents_m", [0.0, 0.0, 0.0]), float)
        centre = np.asarray(guide.body.get("center_m", [0.0, 0.0, 0.0]), float)
        if half[0] > 0 and len(guide.com_m) > 1:
            s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(guide.com_m[:, :2], axis=0).T))])
            for i in np.unique(np.searchsorted(s, np.arange(0.0, s[-1] + 1e-9, 0.75)).clip(0, len(s) - 1)):
                c, sn = math.cos(guide.yaw_rad[i]), math.sin(guide.yaw_rad[i])
                corners = [(centre[0] + sx * half[0], centre[1] + sy * half[1])
                           for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
                pts = [(guide.com_m[i, 0] + c * x - sn * y, guide.com_m[i, 1] + sn * x + c * y) for x, y in corners]
                top.add_patch(Polygon(pts, closed=True, fill=False, edgecolor=GUIDE_COLOR, linewidth=0.7,
                                      alpha=0.6, zorder=2.4, gid="guide-body"))
    marks = [(n, p) for n, p in (("start", start), ("goal", goal)) if p is not None]
    _mark_poses(top, marks)
    if failure is not None and getattr(failure, "where_xy", None) is not None:
        x, y = failure.where_xy
        top.plot([x], [y], marker="X", markersize=14, color="darkred", linestyle="none", zorder=7,
                 label="blocked here", gid="guide-blocked")
    top.set_aspect("equal", adjustable="datalim")
    top.autoscale_view()
    top.set_xlabel("x (m)")
    top.set_ylabel("y (m)")
    top.grid(True, linewidth=0.3, alpha=0.5)
    top.legend(loc="upper left", fontsize=7, framealpha=0.85)
    if guide is None:
        import textwrap

        reason = str(failure) if failure is not None else "no guide"
        top.set_title("No guide path: infeasible", fontsize=12, color="darkred")
        top.text(0.5, 0.04, "\n".join(textwrap.wrap(reason, 100)), transform=top.transAxes, ha="center",
                 va="bottom", fontsize=8.5, color="darkred", zorder=10, gid="guide-reason",
                 bbox={"facecolor": "white", "alpha": 0.9, "edgecolor": "darkred"})
        return fig
    top.set_title(f"Guide path: {guide.robot} on {guide.terrain}, {guide.length_m:.2f} m, {guide.duration_s:.1f} s "
                  "(arrows: heading; outlines: body box)", fontsize=10)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(guide.com_m[:, :2], axis=0).T))])
    side.plot(s, guide.com_m[:, 2], color=GUIDE_COLOR, linewidth=1.8, label="CoM z", gid="guide-z")
    if terrain is not None:
        ground = [terrain.height_at(float(x), float(y)) for x, y in guide.com_m[:, :2]]
        side.plot(s, [np.nan if g is None else g for g in ground], color="0.35", linewidth=1.2,
                  label="terrain under the CoM", gid="guide-ground")
    side.set_xlabel("distance along the path (m)")
    side.set_ylabel("z (m)")
    twin = side.twinx()
    twin.plot(s, np.degrees(guide.pitch_rad), color="tab:blue", linewidth=1.0, linestyle="--", label="pitch",
              gid="guide-pitch")
    twin.plot(s, np.degrees(guide.roll_rad), color="tab:green", linewidth=1.0, linestyle=":", label="roll",
              gid="guide-roll")
    twin.set_ylabel("pitch, roll (deg)")
    lines = side.get_legend_handles_labels()
    more = twin.get_legend_handles_labels()
    side.legend(lines[0] + more[0], lines[1] + more[1], loc="upper left", fontsize=7, framealpha=0.85)
    side.set_title("Side view along the path: CoM height, terrain, pitch (nose down +) and roll", fontsize=10)
    side.grid(True, linewidth=0.3, alpha=0.5)
    return fig


def save_guide_plot(guide: Guide | None, path: str | Path, terrain: Terrain | None = None, dpi: int = _DPI,
                    **kwargs: Any) -> Path:
    """Draw :func:`plot_guide` and write it to ``path`` (.png, .pdf or .svg), atomically."""
    return _save_figure(plot_guide(guide, terrain, **kwargs), Path(path), dpi)
