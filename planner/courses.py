"""Terrain generators: stairs, ramps, gaps and open floors with a task, as terrain dicts.

Each function returns a terrain in the JSON contract (``schema_version`` "1",
see :mod:`planner.terrain`) with a ``task`` for the given robot; pass it to
:func:`planner.terrain.terrain_from_dict` or write it with ``json.dump``. The
bundled ``stairs_*``, ``ramp_*`` and ``turn_*`` terrains and the tests' variants
are made with them. Lengths in metres, angles in degrees (as a user types them),
the robot starts at the origin facing +x.
"""

from __future__ import annotations

import copy
import math
from typing import Any

WIDTH_M = 1.2  # surfaces span y in [-WIDTH_M/2, WIDTH_M/2]


def _rect(sid: str, x0: float, x1: float, z0: float, z1: float | None = None, friction: float = 0.7,
          y0: float = -WIDTH_M / 2, y1: float = WIDTH_M / 2) -> dict[str, Any]:
    """A rectangle x0..x1 by y0..y1, height z0 at x0 rising linearly to z1 at x1 (counter-clockwise)."""
    z1 = z0 if z1 is None else z1
    r = 4
    return {"id": sid, "friction": friction,
            "vertices": [[round(x0, r), round(y0, r), round(z0, r)], [round(x1, r), round(y0, r), round(z1, r)],
                         [round(x1, r), round(y1, r), round(z1, r)], [round(x0, r), round(y1, r), round(z0, r)]]}


def _terrain(name: str, description: str, surfaces: list[dict[str, Any]], robot: str, gait: str,
             goal_xy: tuple[float, float], goal_yaw: float = 0.0) -> dict[str, Any]:
    return {"schema_version": "1", "name": name, "description": description, "surfaces": surfaces,
            "task": {"robot": robot, "gait": gait, "start": {"xy": [0.0, 0.0], "yaw": 0.0},
                     "goal": {"xy": [round(goal_xy[0], 4), round(goal_xy[1], 4)], "yaw": round(goal_yaw, 6)}}}


def stairs(riser_m: float, tread_m: float, steps: int, robot: str = "hyq", gait: str = "walk",
           start_floor_m: float = 0.45, landing_m: float = 1.2, friction: float = 0.7,
           name: str | None = None, down: bool = False) -> dict[str, Any]:
    """Stairs up (or down) ``steps`` risers of ``riser_m`` with ``tread_m`` treads.

    The floor runs from x = -0.6 to ``start_floor_m``; the landing is ``landing_m`` long and the
    goal is in its middle, far enough for the goal stance to stand on it.
    """
    sign = -1.0 if down else 1.0
    surfaces = [_rect("floor", -0.6, start_floor_m, 0.0, friction=friction)]
    x = start_floor_m
    for i in range(steps):
        surfaces.append(_rect(f"step{i + 1}", x, x + tread_m, sign * riser_m * (i + 1), friction=friction))
        x += tread_m
    surfaces[-1] = _rect("landing", x - tread_m, x - tread_m + landing_m, sign * riser_m * steps, friction=friction)
    x = x - tread_m + landing_m
    goal_x = x - 0.5 * landing_m
    what = "down" if down else "up"
    desc = (f"Stairs {what}: {steps} risers of {riser_m * 100:.0f} cm, {tread_m * 100:.0f} cm treads, "
            f"floor to x = {start_floor_m} m, landing {landing_m} m long at z = {sign * riser_m * steps:.2f} m")
    return _terrain(name or f"stairs_{what}_{riser_m * 100:.0f}cm_{tread_m * 100:.0f}cm", desc, surfaces, robot,
                    gait, (goal_x, 0.0))


def ramp(angle_deg: float, run_m: float, robot: str = "hyq", gait: str = "walk", friction: float = 0.8,
         start_floor_m: float = 0.6, top_m: float = 1.2, name: str | None = None) -> dict[str, Any]:
    """A flat floor, a ramp of ``angle_deg`` over ``run_m`` horizontally, and a flat top; goal on the top."""
    rise = run_m * math.tan(math.radians(angle_deg))
    x0 = start_floor_m
    x1 = x0 + run_m
    surfaces = [_rect("floor", -0.6, x0, 0.0, friction=friction),
                _rect("ramp", x0, x1, 0.0, rise, friction=friction),
                _rect("top", x1, x1 + top_m, rise, friction=friction)]
    desc = (f"Ramp of {angle_deg:g}° over {run_m} m (rise {rise:.3f} m), friction {friction}, flat floor before "
            f"and a {top_m} m top after")
    return _terrain(name or f"ramp_{angle_deg:g}deg", desc, surfaces, robot, gait, (x1 + 0.5 * top_m, 0.0))


def gap(width_m: float, robot: str = "hyq", gait: str = "walk", floor_m: float = 1.0,
        name: str | None = None) -> dict[str, Any]:
    """Two floors with a gap of ``width_m`` in x between them; goal on the far floor."""
    x0 = 0.45 + 0.25
    surfaces = [_rect("near", -0.6, x0, 0.0), _rect("far", x0 + width_m, x0 + width_m + floor_m, 0.0)]
    desc = f"A {width_m * 100:.0f} cm gap in x between two floors (near floor to x = {x0} m)"
    return _terrain(name or f"gap_{width_m * 100:.0f}cm", desc, surfaces, robot, gait,
                    (x0 + width_m + 0.5 * floor_m, 0.0))


def turn(turn_deg: float, distance_m: float, robot: str = "hyq", gait: str = "walk",
         name: str | None = None) -> dict[str, Any]:
    """An open floor; the goal ``distance_m`` ahead (0: a turn in place) with yaw ``turn_deg``."""
    half = max(1.5, distance_m + 1.0)
    surfaces = [_rect("floor", -half, half, 0.0, y0=-half, y1=half)]
    where = "in place" if distance_m == 0 else f"while walking {distance_m} m"
    desc = f"A turn of {turn_deg:g}° {where} on an open floor {2 * half:.1f} m square"
    return _terrain(name or f"turn_{turn_deg:g}deg_{distance_m:g}m", desc, surfaces, robot, gait,
                    (distance_m, 0.0), math.radians(turn_deg))


def long_course(robot: str = "hyq", gait: str = "walk", name: str = "long_course") -> dict[str, Any]:
    """The bundled ``long_course``: floor, stepping stones, floor, a 10 cm step, a 10° ramp, a 90° left bend.

    About 8.8 m along the route (6.0 m along x, then 2.8 m along y); the goal faces +y (yaw 90°) on the
    arm after the bend. All surfaces 1.2 m wide except the 0.25 m stones.
    """
    rise = round(0.8 * math.tan(math.radians(10.0)), 4)
    top = round(0.10 + rise, 4)
    surfaces = [_rect("start_floor", -0.6, 1.5, 0.0)]
    for k, (x0, y0) in enumerate([(1.55, 0.125), (1.85, 0.125), (2.15, 0.125)], start=1):
        surfaces.append(_rect(f"stone_left_{k}", x0, x0 + 0.25, 0.0, y0=y0, y1=y0 + 0.25))
    for k, (x0, y0) in enumerate([(1.65, -0.375), (1.95, -0.375), (2.25, -0.375)], start=1):
        surfaces.append(_rect(f"stone_right_{k}", x0, x0 + 0.25, 0.0, y0=y0, y1=y0 + 0.25))
    surfaces += [
        _rect("floor2", 2.55, 3.6, 0.0),
        _rect("step", 3.6, 4.6, 0.10),
        _rect("ramp", 4.6, 5.4, 0.10, top),
        _rect("corner", 5.4, 6.6, top),
        _rect("arm", 5.4, 6.6, top, y0=0.6, y1=3.4),
    ]
    desc = ("Long course, about 8.8 m along the route: start floor x -0.6..1.5 at z = 0; six 0.25 x 0.25 m "
            "stepping stones in two staggered rows (left y 0.125..0.375: x 1.55, 1.85, 2.15; right "
            "y -0.375..-0.125: x 1.65, 1.95, 2.25; 5 cm gaps); floor x 2.55..3.6; a 10 cm step up (x 3.6..4.6 "
            f"at z = 0.1); a 10° ramp x 4.6..5.4 up to z = {top}; a corner x 5.4..6.6 and a 90° left bend into "
            "an arm x 5.4..6.6, y 0.6..3.4; goal (6.0, 2.8) facing +y.")
    return _terrain(name, desc, surfaces, robot, gait, (6.0, 2.8), math.pi / 2)


def detour(robot: str = "hyq", gait: str = "walk", name: str = "detour") -> dict[str, Any]:
    """The bundled ``detour``: a 1.2 m hole straight ahead; the only way is a 1.0 m wide corridor to its left.

    Near floor x -0.6..1.0 and far floor x 2.2..3.8 (both y -0.6..1.8), joined by a corridor x 1.0..2.2,
    y 0.8..1.8; the hole is x 1.0..2.2, y -0.6..0.8. Goal (3.0, 0) facing +x: the straight line from the
    start crosses the hole, which no step spans.
    """
    surfaces = [_rect("near_floor", -0.6, 1.0, 0.0, y0=-0.6, y1=1.8),
                _rect("corridor", 1.0, 2.2, 0.0, y0=0.8, y1=1.8),
                _rect("far_floor", 2.2, 3.8, 0.0, y0=-0.6, y1=1.8)]
    desc = ("Detour around a hole: near floor x -0.6..1.0 and far floor x 2.2..3.8 (y -0.6..1.8, z = 0) joined "
            "only by a 1.0 m wide corridor x 1.0..2.2, y 0.8..1.8; the hole x 1.0..2.2, y -0.6..0.8 lies on "
            "the straight line to the goal (3.0, 0) and is wider than any step, so the route goes left "
            "through the corridor (about 4.4 m).")
    return _terrain(name, desc, surfaces, robot, gait, (3.0, 0.0), 0.0)


def turned(terrain: dict[str, Any], degrees: float) -> dict[str, Any]:
    """A copy of ``terrain`` (a terrain dict) turned by ``degrees`` about the z axis through the origin:
    its surfaces, and its task's start and goal (positions and yaws); the name gets a suffix."""
    out = copy.deepcopy(terrain)
    th = math.radians(degrees)
    c, s = math.cos(th), math.sin(th)

    def rot(x: float, y: float) -> list[float]:
        return [round(c * x - s * y, 5), round(s * x + c * y, 5)]

    for surf in out["surfaces"]:
        surf["vertices"] = [rot(v[0], v[1]) + [v[2]] for v in surf["vertices"]]
    for end in ("start", "goal"):
        out["task"][end]["xy"] = rot(*out["task"][end]["xy"])
        out["task"][end]["yaw"] = out["task"][end]["yaw"] + th
    out["name"] = f"{out['name']}_turned_{degrees:g}deg"
    return out
