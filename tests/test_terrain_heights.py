"""The vectorized terrain height query and the reference pose built on it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner import body_reference
from planner.robot import load_robot
from planner.terrain import load_terrain

TERRAINS = ["stairs_20cm", "exp4_uneven", "roof", "gap_30cm", "ramp_20deg", "detour", "exp2_gap_and_step"]


@pytest.mark.parametrize("name", TERRAINS)
def test_heights_at_equals_height_at(name):
    terrain = load_terrain(name)
    lo, hi = terrain.bounds
    rng = np.random.default_rng(7)
    pts = rng.uniform(lo[:2] - 0.2, hi[:2] + 0.2, size=(400, 2))
    # and points on the surfaces' edges and corners, where the tolerance decides
    for s in terrain.surfaces:
        v = np.asarray(s.vertices)[:, :2]
        pts = np.vstack([pts, v, 0.5 * (v + np.roll(v, 1, axis=0))])
    got = terrain.heights_at(pts)
    want = np.array([np.nan if (h := terrain.height_at(float(x), float(y))) is None else h for x, y in pts])
    assert np.array_equal(np.isnan(got), np.isnan(want))
    assert np.allclose(got[~np.isnan(want)], want[~np.isnan(want)], atol=1e-12)


def _pitch_roll_scalar(terrain, robot, xy, yaw, window):
    """The reference's plane fit at one pose, point by point (the definition)."""
    nom = np.asarray(robot.nominal_feet_m)
    c, s = math.cos(yaw), math.sin(yaw)
    rz = np.array([[c, -s], [s, c]])
    h = np.full(4, np.nan)
    for leg in range(4):
        hs = [terrain.height_at(*(xy + rz @ (nom[leg, :2] + np.array([u, 0.0]))))
              for u in np.linspace(-window, window, 7)]
        hs = [v for v in hs if v is not None]
        if hs:
            h[leg] = np.mean(hs)
    h = body_reference._fill_gaps(h)
    coef, *_ = np.linalg.lstsq(np.column_stack([np.ones(4), nom[:, 0], nom[:, 1]]), h, rcond=None)
    return coef


@pytest.mark.parametrize("name", ["stairs_20cm", "roof", "gap_30cm"])
def test_reference_pose_fits_the_plane_the_definition_gives(name):
    terrain = load_terrain(name)
    robot = load_robot("hyq")
    task = terrain.task
    times = np.linspace(0.0, 6.0, 61)
    ref = body_reference.reference_pose(terrain, robot, np.asarray(task.start.xy), task.start.yaw,
                                        np.asarray(task.goal.xy), task.goal.yaw, times, 5.0, 0.0)
    lo, hi = np.asarray(robot.reach_lower_m), np.asarray(robot.reach_upper_m)
    window = 0.5 * float(np.min(hi[:, 0] - lo[:, 0]))
    for k in range(0, len(times), 6):
        base, gx, gy = _pitch_roll_scalar(terrain, robot, ref.xy_m[k], float(ref.yaw_rad[k]), window)
        assert ref.pitch_rad[k] == pytest.approx(np.clip(-body_reference.TILT_FOLLOW * math.atan(gx),
                                                         -body_reference.MAX_BODY_PITCH_RAD,
                                                         body_reference.MAX_BODY_PITCH_RAD), abs=1e-12)
        assert ref.com_height_m[k] == pytest.approx(base + robot.com_height_m * math.sqrt(1 + gx**2 + gy**2),
                                                    abs=1e-12)
