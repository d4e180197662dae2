"""A standalone 3D HTML page of a plan: terrain, footholds, CoM path and an animation.

:func:`plan_html` returns one self-contained HTML document: the plan and the
terrain are embedded as JSON, the renderer is a small hand-written canvas-2D
program with a perspective camera (``viewer_assets/viewer.js``, inlined), and
the page loads nothing from the network, so it opens offline from a file, on a
robot whose network is closed, or as served by the HTTP service
(``GET /v1/jobs/{id}/view``).

What the page shows: the terrain's polygons in 3D (shaded, inset polygons
dashed), the footholds as discs coloured per leg and numbered in touchdown
order (hollow: the initial stance), the CoM path, the start and the goal; and,
animated over the plan's time, the body (the CoM and a trunk sized from the
initial stance, turned by the plan's roll, pitch and yaw interpolated between
knots; the plan has no hip positions), the legs, the feet (filled in stance, hollow
in swing), the support polygon and the contact forces. Play/pause, a time
slider, the playback speed, a gait strip under the scene (click to seek) and
a readout of the CoM, the body's roll, pitch and yaw, the margin α and the
swinging legs. Drag to orbit,
shift-drag or right-drag to pan, wheel to zoom, double-click to reset the view.

A plan without a trajectory (``infeasible``, ``timeout``) gives the page of its
terrain, start and goal with the planner's reason in a banner, and no
animation.

With a root guide (:class:`planner.guide.Guide`, ``guide=``) the page also
draws it under the plan: the guide's CoM path as a polyline in
:data:`GUIDE_COLOR`, a heading tick every few centimetres of it and the
guide's certified footholds (one per pose and leg) as small points, each with
a legend entry and a "show" toggle; the guide is embedded as ``data.guide``.
Without a guide the page has no guide layer, data or control.
"""

from __future__ import annotations

import html
import json
import math
from functools import cache
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import InvalidInputError
from .plan import LEGS, Plan
from .plot import LEG_COLORS, LEG_NAMES, step_order

if TYPE_CHECKING:
    from .guide import Guide
    from .terrain import Terrain

_ASSETS = "viewer_assets"
GUIDE_COLOR = "#c51b8a"  # the guide layer (magenta: apart from the legs, the CoM, the forces and the goal)


@cache
def _asset(name: str) -> str:
    return resources.files(__package__).joinpath(_ASSETS, name).read_text(encoding="utf-8")


def _script_json(data: Any) -> str:
    """JSON that is safe inside a <script> element: no '</script>', '<!--' or line separators.

    ``<``, ``>`` and ``&`` are written as ``\\u003c`` etc., which JSON.parse reads
    back unchanged; U+2028 and U+2029 are escaped too.
    """
    text = json.dumps(data, separators=(",", ":"), allow_nan=False, ensure_ascii=False)
    for raw, escaped in (("<", "\\u003c"), (">", "\\u003e"), ("&", "\\u0026"),
                         ("\u2028", "\\u2028"), ("\u2029", "\\u2029")):
        text = text.replace(raw, escaped)
    return text


def _surfaces(terrain: Terrain | None) -> list[dict[str, Any]]:
    if terrain is None:
        return []
    return [
        {"id": s.id, "friction": s.friction, "vertices": s.vertices.tolist(), "normal": s.normal.tolist(),
         "centroid": s.centroid.tolist(),
         "inset": None if s.inset_vertices is None else s.inset_vertices.tolist()}
        for s in terrain.surfaces
    ]


def _guide_data(guide: Guide) -> dict[str, Any]:
    """The guide as the page draws it: CoM path (n,3), headings, times, footholds per leg (None: no foothold)."""
    feet = {}
    for k, leg in enumerate(LEGS):
        pts = guide.footholds_m[:, k, :]
        feet[leg] = [p.tolist() if bool(np.all(np.isfinite(p))) else None for p in pts]
    return {"com": guide.com_m.tolist(), "yaw": guide.yaw_rad.tolist(), "time": guide.time_s.tolist(),
            "footholds": feet, "length_m": float(guide.length_m), "terrain": guide.terrain, "robot": guide.robot,
            "color": GUIDE_COLOR}


def _guide_controls(guide: Guide | None) -> tuple[str, str]:
    """The legend entries and the "show" toggles of the guide layer ('' without a guide)."""
    if guide is None:
        return "", ""
    legend = (f"\n<span class='leg'><i style='background:{GUIDE_COLOR}'></i>guide path</span>"
              f"<span class='leg'><i class='small' style='background:{GUIDE_COLOR}'></i>guide footholds</span>")
    toggles = ("<label><input id=\"opt-guide\" type=\"checkbox\" checked> guide path</label>\n"
               "<label><input id=\"opt-guide-heading\" type=\"checkbox\" checked> guide headings</label>\n"
               "<label><input id=\"opt-guide-feet\" type=\"checkbox\" checked> guide footholds</label>\n")
    return legend, toggles


def _fmt(x: Any, spec: str, unit: str = "") -> str:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return "-"
    return f"{v:{spec}}{unit}" if math.isfinite(v) else "-"


def _summary_rows(plan: Plan, terrain: Terrain | None, guide: Guide | None = None) -> list[tuple[str, str]]:
    rows = [("status", plan.status), ("robot", f"{plan.robot_name} ({plan.robot_mass_kg:.1f} kg)"),
            ("gait", plan.gait), ("terrain", terrain.name if terrain is not None else plan.terrain)]
    if plan.trajectory is not None:
        rows += [("footsteps", f"{len(step_order(plan))} (+ {sum(f.index == 0 for f in plan.footsteps)} initial)"),
                 ("duration", f"{plan.duration_s:.2f} s"),
                 ("min margin α", _fmt(plan.min_margin, ".1f", " N"))]
    if plan.gait_pattern:
        rows.append(("gait pattern", plan.gait_pattern))
    stats = plan.stats
    times = ", ".join(f"{label} {_fmt(stats.get(key), '.2f', ' s')}" for label, key in
                      (("MILP", "milp_s"), ("conic", "conic_s"), ("total", "total_s")) if key in stats)
    if times:
        rows.append(("solve time", times))
    if guide is not None:
        rows.append(("guide", f"{len(guide)} poses, {guide.length_m:.2f} m, {guide.duration_s:.2f} s"))
    ver = plan.verification
    if ver is not None:
        failed = [c.name for c in ver.failed()]
        rows.append(("verification", f"passed ({len(ver.checks)} checks)" if ver.passed
                     else "FAILED: " + ", ".join(failed)))
    return rows


def _checks_table(plan: Plan) -> str:
    ver = plan.verification
    if ver is None or not ver.checks:
        return ""
    lines = []
    for c in ver.checks:
        mark = "pass" if c.passed else ("FAIL" if c.hard else "warn")
        lines.append(f"<tr class='{mark.lower()}'><td>{html.escape(c.name)}</td><td>{mark}</td>"
                     f"<td>{html.escape(_fmt(c.worst, '.4g'))}</td><td>{html.escape(_fmt(c.tolerance, '.4g'))}</td>"
                     f"<td>{html.escape(c.unit)}</td></tr>")
    return ("<details><summary>Verification checks</summary><table class='checks'><tr><th>check</th>"
            "<th>result</th><th>worst</th><th>tolerance</th><th>unit</th></tr>" + "".join(lines) + "</table></details>")


def plan_html(plan: Plan, terrain: Terrain | None, guide: Guide | None = None) -> str:
    """The standalone HTML page of ``plan`` on ``terrain`` (see the module docstring).

    ``terrain`` is the terrain the plan was made on (its polygons are drawn);
    ``None`` draws the plan alone. ``guide`` (a :class:`planner.guide.Guide`) is
    drawn under the plan; ``None``: no guide layer. The page embeds the whole
    plan JSON (the contract of :meth:`Plan.to_dict`) in
    ``<script id="gaitplan-data">`` and has a button to download it.
    """
    order = {f"{f.leg}:{f.index}": n for n, f in enumerate(step_order(plan), start=1)}
    data = {"plan": plan.to_dict(), "surfaces": _surfaces(terrain), "leg_colors": LEG_COLORS, "step_number": order}
    if guide is not None:
        data["guide"] = _guide_data(guide)
    name = terrain.name if terrain is not None else plan.terrain
    title = f"{name}: {plan.robot_name} {plan.gait} plan ({plan.status})"
    rows = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>"
                   for k, v in _summary_rows(plan, terrain, guide))
    legend = "".join(f"<span class='leg'><i style='background:{LEG_COLORS[leg]}'></i>{leg} {LEG_NAMES[leg]}</span>"
                     for leg in LEGS)
    banner = ""
    if plan.trajectory is None:
        reason = plan.message.strip() or "the planner gave no reason"
        banner = (f"<div class='banner' role='alert'><b>No motion to show: {html.escape(plan.status)}.</b> "
                  f"{html.escape(reason)}</div>")
    guide_legend, guide_toggles = _guide_controls(guide)
    return _TEMPLATE.format(
        title=html.escape(title),
        css=_asset("viewer.css"),
        banner=banner,
        rows=rows,
        checks=_checks_table(plan),
        legend=legend,
        guide_legend=guide_legend,
        guide_toggles=guide_toggles,
        data=_script_json(data),
        js=_asset("viewer.js"),
    )


def write_html(plan: Plan, terrain: Terrain | None, path: str | Path, guide: Guide | None = None) -> Path:
    """Write :func:`plan_html` (with ``guide``) to ``path`` (temporary file, then rename); returns the path."""
    path = Path(path)
    text = plan_html(plan, terrain, guide)
    tmp = path.with_name(path.name + ".tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise InvalidInputError(str(path), "-o", f"cannot write the page: {exc.strerror or exc}") from None
    return path


_TEMPLATE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<meta http-equiv="Content-Security-Policy"
 content="default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; img-src data: blob:">
<title>{title}</title>
<style>
{css}
</style>
</head>
<body>
<header><h1>{title}</h1>{banner}</header>
<main>
<section class="view">
<canvas id="scene" aria-label="3D view of the terrain, footholds and motion"></canvas>
<div class="hint">drag: orbit · shift/right-drag: pan · wheel: zoom · double-click: reset ·
 space: play/pause · ←/→: one knot</div>
<div class="controls">
<button id="play" type="button" aria-pressed="false">▶ Play</button>
<input id="time" type="range" min="0" max="1" step="0.01" value="0" aria-label="time (s)">
<select id="speed" aria-label="playback speed">
<option value="0.25">0.25×</option><option value="0.5">0.5×</option><option value="1" selected>1×</option>
<option value="2">2×</option><option value="4">4×</option></select>
<span id="t-readout" class="mono"></span>
</div>
<canvas id="gait" aria-label="gait diagram: stance per leg over time (click to seek)"></canvas>
<div id="state-readout" class="mono"></div>
</section>
<aside>
<table class="summary">{rows}</table>
<div class="legend">{legend}<span class='leg'><i class='hollow'></i>initial stance</span>
<span class='leg'><i style='background:#111'></i>CoM</span>
<span class='leg'><i style='background:#8e44ad'></i>contact force</span>{guide_legend}</div>
<fieldset><legend>show</legend>
<label><input id="opt-forces" type="checkbox" checked> contact forces</label>
<label><input id="opt-paths" type="checkbox" checked> foot paths</label>
<label><input id="opt-labels" type="checkbox"> surface names</label>
<label><input id="opt-insets" type="checkbox" checked> inset polygons</label>
{guide_toggles}<label><input id="opt-follow" type="checkbox"> follow the CoM</label>
<label><input id="opt-loop" type="checkbox"> loop</label>
</fieldset>
<p><button id="reset-view" type="button">Reset view</button>
<button id="download" type="button">Download plan JSON</button></p>
{checks}
<p class="small">Footholds are numbered in touchdown order. Forces: ground on robot; the robot's weight
 would be a 0.5 m arrow. Made by gaitplan; this page works offline.</p>
</aside>
</main>
<script type="application/json" id="gaitplan-data">{data}</script>
<script>
{js}
</script>
</body>
</html>
"""
