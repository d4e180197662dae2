"""Terrain generators: stairs, ramps, gaps and open floors with a task, as terrain dicts.

Each function returns a terrain in the JSON contract (``schema_version`` "1",
see :mod:`planner.terrain`) with a ``task`` for the given robot; pass it to
:func:`planner.terrain.terrain_from_dict` or write it with ``json.dump``. The
bundled ``stairs_*``, ``ramp_*`` and ``turn_*`` terrains and the tests' variants
are made with them. Lengths in metres, angles in degrees (as a user types them),
the robot starts at the origin facing +x.
"""

from __future__ import annotations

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
