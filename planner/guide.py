"""Root guide path: a sequence of base poses from start to goal that satisfies the reachability condition.

After Tonneau et al. (RB-PRM) and Fernbach et al. (guide paths for contact
planning): before contacts are planned, the robot's root is routed through
the set of poses where

(a) the **body box** is clear of the terrain: every surface under the box's
    footprint is at least ``clearance_m`` below the box's lowest corner (the
    terrain is read as a height field: at each point the highest surface
    counts, so a surface hidden under another one is not used);
(b) **every leg reaches a surface**: the leg's reach polytope
    (:attr:`planner.robot.Robot.reach_polytopes`), placed at the pose,
    contains a point of some surface's inset polygon.

Body box (from the URDF, :func:`body_box`): in base axes relative to the CoM,
x from the hindmost hip − 0.1 h to the foremost hip + 0.1 h, y likewise from
the hips, z from the lowest hip − 0.15 h to the highest hip + 0.15 h, with h
the nominal CoM height (HyQ: 0.85 × 0.52 × 0.16 m). Default clearance 0.05 h.

Reachability test, per leg and pose: the polytope is cut into vertical lines
(base z) on a grid of 8 × 8 base-xy points plus the nominal foot (:func:`reach_lines`), each
with its exact chord ``[t_lo, t_hi]`` in the polytope. A line reaches surface
``s`` when its intersection ``t*`` with ``s``'s plane lies in the chord and
that point lies in ``s``'s inset polygon (read from a raster of the terrain
whose cells are entirely inside the inset: an inner test, so the point found
is a certified foothold, returned in :attr:`Guide.footholds_m`). A reach
missed between lines is missed (conservative).

Pose: the search runs over (x, y, yaw); the CoM height, pitch and roll follow
from the terrain as :mod:`planner.body_reference` makes them: a plane fitted
through the mean terrain heights under each nominal foot's step window, the
body following :data:`planner.body_reference.TILT_FOLLOW` of its slope
(clipped), the CoM the nominal height above it along its normal.

Search (why a lattice, not an RB-RRT): the lattice of (x, y, yaw) poses
(``grid_m``, ``yaw_bins``, anchored at the start pose) is explored by a flood
fill from the start, one vectorized evaluation per wave (about 10 µs a pose),
first inside a tube around the straight start-goal segment (radius twice the
farthest nominal foot's distance from the CoM) that doubles its radius while
the fill was cut by it and either the goal is not reached or the best route
runs along the tube's wall; then Dijkstra (``scipy.sparse.csgraph``)
over the valid poses found. Deterministic, complete at its resolution, and it
proves "no route" as fast as it finds one (an RRT can only time out). Moves:
16 directions (8 neighbours and the knight moves) and ±1 yaw bin. Edge cost:
length × (1 + lateral and backward penalties relative to the heading) + a turn
cost per radian, times (1 + a penalty per support point over no surface inset:
the CoM, the 4 nominal feet, the body box's corners and side mid-points), so
routes keep feet and body over ground when they can (they walk around holes
rather than along their rims). The lattice path is then shortcut (straight
segments checked at half the grid spacing, no more support points off the
ground than the lattice path had there), resampled at the grid spacing,
smoothed (moving average of x, y, yaw, then of z, pitch, roll; where a pose
fails after smoothing, or has more support points off the ground, it and its
neighbours take a narrower window: half, a quarter, none; an interpolated pose
that still fails is dropped, so consecutive poses are at most one lattice move
apart), and timed.smoothing takes its unsmoothed value), and timed.

Timing: time-optimal along the path (forward-backward pass on the samples)
under the CoM velocity and acceleration bounds of
:func:`planner.model.dynamics.motion_bounds` (restated here as :func:`motion_bounds`, so that a guide
does not import the model) in the heading frame, and a yaw
rate and yaw acceleration bound derived from them (:func:`yaw_bounds`: the
nominal feet move about the CoM no faster than the lateral CoM bounds:
ω ≤ v_y / r, α ≤ a_y / r, r the largest horizontal distance of a nominal foot
from the CoM; HyQ 0.75 rad/s, 1.9 rad/s²), scaled by ``speed_fraction``.
Starts and ends at rest. The bounds hold for the samples' finite differences:
segment velocity (heading frame of the segment) within the velocity bounds,
difference of consecutive segment velocities over their mean duration within
the acceleration bounds.

No guide: :class:`planner.errors.GuideInfeasibleError` with the region and the
legs (or the surface the body would hit), in a few tens of milliseconds to a
few tenths of a second: the flood fill stops when the poses reachable from the
start are exhausted; the reason names the first lattice point beyond them,
toward the goal, where no heading is valid, and the legs that reach nothing
there facing the goal.

JSON (:meth:`Guide.to_dict`, :func:`guide_from_dict`, :func:`load_guide`)::

    {"schema": "gaitplan-guide", "schema_version": "1",
     "terrain": "detour", "robot": "hyq",
     "start": {"xy": [x, y], "yaw": yaw}, "goal": {"xy": [x, y], "yaw": yaw},
     "length_m": 4.62, "duration_s": 12.3,
     "bounds": {"velocity_m_s": [vx, vy, vz], "acceleration_m_s2": [ax, ay, az],
                "yaw_rate_rad_s": w, "yaw_acceleration_rad_s2": a, "speed_fraction": 1.0},
     "body_box": {"center_m": [x, y, z], "half_extents_m": [x, y, z], "clearance_m": c},
     "poses": [{"t": 0.0, "com": [x, y, z], "yaw": 0.0, "pitch": 0.0, "roll": 0.0,
                "surfaces": {"LF": ["floor"], "RF": [...], "LH": [...], "RH": [...]},
                "footholds": {"LF": [x, y, z], ...}}, ...],
     "stats": {"total_s": 0.49, "setup_s": ..., "search_s": ..., "smooth_s": ..., "grid_m": 0.048,
               "yaw_bins": 16, "lattice_poses": ..., "evaluated_poses": 42765, "valid_poses": ...,
               "lattice_path_poses": ..., "waypoints": ..., "smoothing_reverted": ..., "dropped_poses": 0}}

``t`` in seconds, ``com`` the CoM in metres (world), angles in radians (ZYX:
``R = Rz(yaw) Ry(pitch) Rx(roll)``, yaw unwrapped along the path),
``surfaces`` the ids of the surfaces each leg's polytope reaches at that pose
(candidates for that leg's footholds nearby), ``footholds`` one certified
reachable point per leg (on the first surface listed).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.ndimage import distance_transform_edt, maximum_filter
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from .body_reference import MAX_BODY_ROLL_RAD, TILT_FOLLOW, BodyReference, rotation_zyx
from .errors import GuideFileError, GuideInfeasibleError, InvalidInputError
from .robot import LEGS, MAX_BODY_PITCH_RAD, Robot, load_robot
from .terrain import Pose2D, Terrain

__all__ = [
    "BodyBox",
    "Guide",
    "body_box",
    "find_guide",
    "guide_from_dict",
    "load_guide",
    "motion_checks",
    "reach_lines",
    "yaw_bounds",
]

SCHEMA = "gaitplan-guide"
SCHEMA_VERSION = "1"

_LATERAL_COST = 1.0  # extra cost per metre walked sideways (relative to the heading)
_BACKWARD_COST = 1.0  # extra cost per metre walked backwards
_TURN_COST_M_PER_RAD = 0.4  # a radian of turn costs like 0.4 m of walking
_SUPPORT_COST = 4.0  # extra cost (fraction of the step) when all 13 support points are over no inset
_WINDOW_SAMPLES = 7
_N_SUPPORT = 13.0  # support points: CoM, 4 nominal feet, 4 body box corners, 4 side mid-points
_CHUNK = 4096
_MOVES = ((1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1),
          (2, 1), (1, 2), (-1, 2), (-2, 1), (-2, -1), (-1, -2), (1, -2), (2, -1))
_TURN_LENGTH_M = 0.3  # metres per radian when sampling a path by (position, yaw) length


# --------------------------------------------------------------------------- robot-derived geometry


@dataclass(frozen=True)
class BodyBox:
    """The body as a box in base axes: ``center_m`` (3,) relative to the CoM, ``half_extents_m`` (3,)."""

    center_m: np.ndarray
    half_extents_m: np.ndarray
    clearance_m: float

    def corners(self) -> np.ndarray:
        """(8,3) corners in base axes relative to the CoM (the bottom four first)."""
        sx = np.array([-1, 1, 1, -1, -1, 1, 1, -1], float)
        sy = np.array([-1, -1, 1, 1, -1, -1, 1, 1], float)
        sz = np.array([-1, -1, -1, -1, 1, 1, 1, 1], float)
        return self.center_m[None, :] + np.stack([sx, sy, sz], axis=1) * self.half_extents_m[None, :]


def body_box(robot: Robot, clearance_m: float | None = None) -> BodyBox:
    """The body box of ``robot`` (see the module docstring) and the clearance (default 0.05 h)."""
    h = float(robot.com_height_m)
    hips = np.asarray(robot.hip_positions_m, float)
    lo = hips.min(axis=0) - np.array([0.1 * h, 0.1 * h, 0.15 * h])
    hi = hips.max(axis=0) + np.array([0.1 * h, 0.1 * h, 0.15 * h])
    clear = 0.05 * h if clearance_m is None else float(clearance_m)
    return BodyBox(center_m=0.5 * (lo + hi), half_extents_m=0.5 * (hi - lo), clearance_m=clear)


# The CoM bounds of planner.model.dynamics.motion_bounds, restated so that a guide does not import the
# model (cvxpy: about a second); tests/test_guide.py checks that both give the same bounds.
_HYQ_COM_HEIGHT_M = 0.527
_VEL_BOUND_HYQ = (0.5, 0.4, 0.5)  # m/s
_ACC_BOUND_HYQ = (2.0, 1.0, 0.6)  # m/s²


def motion_bounds(com_height_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(velocity m/s, acceleration m/s²) CoM bounds, as :func:`planner.model.dynamics.motion_bounds`."""
    scale = math.sqrt(com_height_m / _HYQ_COM_HEIGHT_M)
    return np.array(_VEL_BOUND_HYQ) * scale, np.array(_ACC_BOUND_HYQ)


def yaw_bounds(robot: Robot) -> tuple[float, float]:
    """(yaw rate rad/s, yaw acceleration rad/s²): the lateral CoM bounds over the farthest nominal foot."""
    vmax, amax = motion_bounds(robot.com_height_m)
    r = float(np.max(np.hypot(robot.nominal_feet_m[:, 0], robot.nominal_feet_m[:, 1])))
    return float(vmax[1]) / r, float(amax[1]) / r


@dataclass(frozen=True)
class _Lines:
    """Vertical (base z) lines through one leg's reach polytope: base xy (L,2), chord (L,), nominal first."""

    xy: np.ndarray
    t_lo: np.ndarray
    t_hi: np.ndarray


def reach_lines(robot: Robot, per_axis: int = 8) -> list[_Lines]:
    """Per leg, the vertical lines (base axes) cutting its reach polytope and their chords.

    A ``per_axis`` × ``per_axis`` grid over the polytope's xy bounding box plus
    the nominal foot's line (first), sorted by distance to the nominal foot;
    lines whose chord is shorter than 1 cm are dropped.
    """
    out = []
    for leg_i, poly in enumerate(robot.reach_polytopes):
        lo, hi = poly.lower_m, poly.upper_m
        gx = np.linspace(lo[0], hi[0], per_axis + 2)[1:-1]
        gy = np.linspace(lo[1], hi[1], per_axis + 2)[1:-1]
        nom = np.asarray(robot.nominal_feet_m[leg_i, :2], float)
        pts = np.vstack([nom[None, :], np.stack(np.meshgrid(gx, gy), axis=-1).reshape(-1, 2)])
        rhs = poly.b[None, :] - pts @ poly.A[:, :2].T  # (L, F): a_z t <= rhs
        az = poly.A[:, 2][None, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            up = np.where(az > 1e-12, rhs / az, np.inf).min(axis=1)
            down = np.where(az < -1e-12, rhs / az, -np.inf).max(axis=1)
        flat_ok = np.all(np.where(np.abs(az) <= 1e-12, rhs >= 0, True), axis=1)
        keep = flat_ok & (up - down >= 0.01)
        order = np.argsort(np.hypot(*(pts - nom).T), kind="stable")
        order = order[keep[order]]
        out.append(_Lines(xy=pts[order], t_lo=down[order], t_hi=up[order]))
    return out


# --------------------------------------------------------------------------- terrain raster


class _Raster:
    """The terrain as a height field on square cells.

    ``top[iy, ix]``: index of the highest surface over the cell centre (−1: none);
    ``foot[iy, ix]``: that surface's index if the whole cell lies in its inset
    polygon (−1 otherwise), so a point found in such a cell is a valid foothold.
    Heights are exact (the surface's plane), read through these indices.
    """

    def __init__(self, terrain: Terrain, lo: np.ndarray, hi: np.ndarray, cell: float) -> None:
        self.cell = cell
        self.x0, self.y0 = float(lo[0]), float(lo[1])
        self.nx = int(math.ceil((hi[0] - lo[0]) / cell)) + 1
        self.ny = int(math.ceil((hi[1] - lo[1]) / cell)) + 1
        surfaces = terrain.surfaces
        self.ids = [s.id for s in surfaces]
        n = np.array([s.normal for s in surfaces])
        off = np.array([s.offset for s in surfaces])
        # z = p0 + p1 x + p2 y on each plane
        self.plane = np.stack([off / n[:, 2], -n[:, 0] / n[:, 2], -n[:, 1] / n[:, 2]], axis=1)
        self.normal = n
        self.offset = off
        xs = self.x0 + (np.arange(self.nx) + 0.5) * cell
        ys = self.y0 + (np.arange(self.ny) + 0.5) * cell
        top = np.full((self.ny, self.nx), -1, dtype=np.int32)
        topz = np.full((self.ny, self.nx), -np.inf)
        for si, s in enumerate(surfaces):
            vlo, vhi = s.vertices[:, :2].min(axis=0), s.vertices[:, :2].max(axis=0)
            ix0, ix1 = _span(vlo[0], vhi[0], self.x0, cell, self.nx)
            iy0, iy1 = _span(vlo[1], vhi[1], self.y0, cell, self.ny)
            if ix0 >= ix1 or iy0 >= iy1:
                continue
            X, Y = np.meshgrid(xs[ix0:ix1], ys[iy0:iy1])
            Z = self.plane[si, 0] + self.plane[si, 1] * X + self.plane[si, 2] * Y
            P = np.stack([X, Y, Z], axis=-1)
            inside = np.all(P @ s.A.T <= s.b + 1e-9, axis=-1)
            sub_z = topz[iy0:iy1, ix0:ix1]
            better = inside & (Z > sub_z)
            sub_z[better] = Z[better]
            top[iy0:iy1, ix0:ix1][better] = si
        foot = np.full_like(top, -1)
        for si, s in enumerate(surfaces):
            if s.inset_A is None or s.inset_b is None:
                continue
            mask = top == si
            if not mask.any():
                continue
            iy, ix = np.nonzero(mask)
            X, Y = xs[ix], ys[iy]
            Z = self.plane[si, 0] + self.plane[si, 1] * X + self.plane[si, 2] * Y
            margin = (cell / math.sqrt(2.0)) / float(s.normal[2]) + 1e-9
            ok = np.all(np.stack([X, Y, Z], axis=-1) @ s.inset_A.T <= s.inset_b - margin, axis=-1)
            foot[iy[ok], ix[ok]] = si
        self.top = top
        self.foot = foot
        self.topz = topz
        self._maxcache: dict[int, np.ndarray] = {}

    def index(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(flat cell index, in-bounds mask) of points (any shape)."""
        fx = (x - self.x0) * (1.0 / self.cell)
        fy = (y - self.y0) * (1.0 / self.cell)
        ok = (fx >= 0) & (fx < self.nx) & (fy >= 0) & (fy < self.ny)
        ix = np.clip(fx, 0, self.nx - 1).astype(np.int64)
        iy = np.clip(fy, 0, self.ny - 1).astype(np.int64)
        return iy * self.nx + ix, ok

    def lookup(self, grid: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Surface index of ``grid`` (``top`` or ``foot``) at points, −1 outside the raster."""
        idx, ok = self.index(x, y)
        return np.where(ok, grid.ravel()[idx], -1)

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Height of the highest surface at points (nan: no surface)."""
        s = self.lookup(self.top, x, y)
        sc = np.maximum(s, 0)
        z = self.plane[sc, 0] + self.plane[sc, 1] * x + self.plane[sc, 2] * y
        return np.where(s >= 0, z, np.nan)

    def max_height_map(self, half_cells: int) -> np.ndarray:
        """Highest surface within ±half_cells cells of each cell (−inf: none), conservative per cell."""
        if half_cells not in self._maxcache:
            z = np.where(np.isfinite(self.topz), self.topz, -1e9)
            # a cell's own plane varies within the cell: add the slope over half a diagonal
            slope = np.hypot(self.plane[:, 1], self.plane[:, 2])
            pad = np.where(self.top >= 0, slope[np.maximum(self.top, 0)] * self.cell * 0.75, 0.0)
            self._maxcache[half_cells] = maximum_filter(z + pad, size=2 * half_cells + 1, mode="constant",
                                                        cval=-1e9)
        return self._maxcache[half_cells]


def _span(a: float, b: float, origin: float, cell: float, n: int) -> tuple[int, int]:
    i0 = max(0, int(math.floor((a - origin) / cell)) - 1)
    i1 = min(n, int(math.ceil((b - origin) / cell)) + 1)
    return i0, i1


# --------------------------------------------------------------------------- pose evaluation


@dataclass
class _Check:
    """Result of the reachability test on N poses."""

    valid: np.ndarray  # (N,) bool
    leg_ok: np.ndarray  # (N,4) bool
    body_ok: np.ndarray  # (N,) bool
    body_hit: np.ndarray  # (N,) surface index the body would hit (−1)
    unsupported: np.ndarray  # (N,) how many of the 13 support points are over no inset
    surfaces: list[list[tuple[int, ...]]] | None = None  # per pose, per leg: surface indices reached
    footholds: np.ndarray | None = None  # (N,4,3) a reachable foothold per leg (nan: none)


class _Evaluator:
    """Derives the pose (z, pitch, roll) from the terrain and tests the reachability condition, vectorized."""

    def __init__(self, terrain: Terrain, robot: Robot, raster: _Raster, box: BodyBox, lines: list[_Lines]) -> None:
        self.terrain = terrain
        self.robot = robot
        self.raster = raster
        self.box = box
        self.lines = lines
        self.h = float(robot.com_height_m)
        self.nom = np.asarray(robot.nominal_feet_m, float)
        lo, hi = np.asarray(robot.reach_lower_m), np.asarray(robot.reach_upper_m)
        self.window = 0.5 * float(np.min(hi[:, 0] - lo[:, 0]))
        design = np.column_stack([np.ones(4), self.nom[:, 0], self.nom[:, 1]])
        self.fit = np.linalg.pinv(design)  # (3,4)
        corners = box.corners()
        self.bottom = corners[:4]
        self.disc_r = float(np.max(np.hypot(corners[:, 0], corners[:, 1])))
        self.disc_cells = int(math.ceil(self.disc_r / raster.cell))
        # distance (m) from each cell to the nearest foothold cell, and each leg's footprint disc
        self.far = distance_transform_edt(raster.foot < 0) * raster.cell + raster.cell
        centers, radii, groups, chords = [], [], [], []
        for leg, poly in enumerate(robot.reach_polytopes):
            c2 = 0.5 * (poly.lower_m[:2] + poly.upper_m[:2])
            centers.append(c2)
            radii.append(float(np.max(np.hypot(*(poly.vertices[:, :2] - c2).T))) + raster.cell)
            chords.append(float(max(abs(poly.upper_m[2]), abs(poly.lower_m[2]))))
            m = len(lines[leg].xy)
            cuts = [0, 1, 7, 25, m]
            groups.append([np.arange(a, min(b, m)) for a, b in zip(cuts[:-1], cuts[1:], strict=True) if a < min(b, m)])
        self.disc_c = np.array(centers)
        self.disc_rad = np.array(radii)
        self.chord_max = np.array(chords)
        self.groups = groups
        step = 3 * raster.cell
        bx = np.arange(corners[:, 0].min(), corners[:, 0].max() + step / 2, step)
        by = np.arange(corners[:, 1].min(), corners[:, 1].max() + step / 2, step)
        self.body_samples = np.stack(np.meshgrid(bx, by), axis=-1).reshape(-1, 2)
        b4 = self.bottom[:, :2]
        mids = 0.5 * (b4 + np.roll(b4, -1, axis=0))
        self.support_points = np.vstack([[[0.0, 0.0]], self.nom[:, :2], b4, mids])

    # ---------------------------------------------------------------- pose from the terrain

    def derive(self, xy: np.ndarray, yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(z, pitch, roll) of N poses from the terrain under the nominal feet (see the module docstring)."""
        c, s = np.cos(yaw), np.sin(yaw)
        u = np.linspace(-self.window, self.window, _WINDOW_SAMPLES)
        bx = self.nom[:, 0][:, None] + u[None, :]  # (4,W)
        by = np.broadcast_to(self.nom[:, 1][:, None], bx.shape)
        wx = xy[:, 0, None, None] + c[:, None, None] * bx[None] - s[:, None, None] * by[None]
        wy = xy[:, 1, None, None] + s[:, None, None] * bx[None] + c[:, None, None] * by[None]
        hz = self.raster.height(wx, wy)  # (N,4,W)
        cnt = np.sum(~np.isnan(hz), axis=2)
        with np.errstate(invalid="ignore"):
            mean = np.where(cnt > 0, np.nansum(hz, axis=2) / np.maximum(cnt, 1), np.nan)  # (N,4)
        filled = mean.copy()
        for leg in range(4):
            same = [0, 1] if leg < 2 else [2, 3]
            m_same = mean[:, same]
            c_same = np.sum(~np.isnan(m_same), axis=1)
            v_same = np.nansum(np.nan_to_num(m_same, nan=0.0), axis=1) / np.maximum(c_same, 1)
            c_all = np.sum(~np.isnan(mean), axis=1)
            v_all = np.nansum(np.nan_to_num(mean, nan=0.0), axis=1) / np.maximum(c_all, 1)
            fill = np.where(c_same > 0, v_same, np.where(c_all > 0, v_all, 0.0))
            filled[:, leg] = np.where(np.isnan(mean[:, leg]), fill, mean[:, leg])
        coef = filled @ self.fit.T  # (N,3): base, gx, gy
        base, gx, gy = coef[:, 0], coef[:, 1], coef[:, 2]
        pitch = np.clip(-TILT_FOLLOW * np.arctan(gx), -MAX_BODY_PITCH_RAD, MAX_BODY_PITCH_RAD)
        roll = np.clip(TILT_FOLLOW * np.arctan(gy), -MAX_BODY_ROLL_RAD, MAX_BODY_ROLL_RAD)
        z = base + self.h * np.sqrt(1.0 + gx**2 + gy**2)
        return z, pitch, roll

    # ---------------------------------------------------------------- the reachability condition

    def _line_hits(self, com: np.ndarray, rot: np.ndarray, lines: _Lines, sel: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For the lines ``sel`` of one leg at N poses: (hit (N,L), surface (N,L), point (N,L,3))."""
        r = self.raster
        q = lines.xy[sel]
        lo, hi = lines.t_lo[sel], lines.t_hi[sel]
        o = com[:, None, :] + rot[:, None, :, 0] * q[None, :, 0, None] + rot[:, None, :, 1] * q[None, :, 1, None]
        d = rot[:, :, 2]
        tm = 0.5 * (lo + hi)
        p0 = o + tm[None, :, None] * d[:, None, :]
        s0 = r.lookup(r.top, p0[..., 0], p0[..., 1])
        sc = np.maximum(s0, 0)
        n0, n1, n2 = r.normal[sc, 0], r.normal[sc, 1], r.normal[sc, 2]
        denom = n0 * d[:, None, 0] + n1 * d[:, None, 1] + n2 * d[:, None, 2]
        num = r.offset[sc] - (n0 * o[..., 0] + n1 * o[..., 1] + n2 * o[..., 2])
        t = num / np.where(np.abs(denom) > 1e-9, denom, 1e-9)
        p = o + t[..., None] * d[:, None, :]
        s1 = r.lookup(r.foot, p[..., 0], p[..., 1])
        hit = (s0 >= 0) & (s1 == s0) & (t >= lo[None, :] - 1e-9) & (t <= hi[None, :] + 1e-9)
        return hit, s0, p

    def check(self, xy: np.ndarray, z: np.ndarray, yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray,
              full: bool = False) -> _Check:
        """The reachability condition at N poses; ``full`` also lists every surface reached and a foothold.

        Without ``full`` a pose's later legs are not tested once a leg fails (their ``leg_ok`` is False).
        """
        n = len(yaw)
        rot = rotation_zyx(yaw, pitch, roll)
        com = np.column_stack([xy, z])
        leg_ok = np.zeros((n, 4), bool)
        surfaces: list[list[tuple[int, ...]]] | None = [[() for _ in range(4)] for _ in range(n)] if full else None
        footholds = np.full((n, 4, 3), np.nan) if full else None
        for leg in range(4):
            lines = self.lines[leg]
            if full:
                hit, surf, pts = self._line_hits(com, rot, lines, np.arange(len(lines.xy)))
                leg_ok[:, leg] = hit.any(axis=1)
                assert surfaces is not None and footholds is not None
                for i in np.flatnonzero(leg_ok[:, leg]):
                    j = int(np.argmax(hit[i]))  # lines are sorted by distance to the nominal foot
                    first = int(surf[i, j])
                    rest = sorted({int(v) for v in surf[i][hit[i]]} - {first})
                    surfaces[i][leg] = (first, *rest)
                    footholds[i, leg] = pts[i, j]
                continue
            alive = leg_ok[:, :leg].all(axis=1) if leg else np.ones(n, bool)
            ok = np.zeros(n, bool)
            todo = np.flatnonzero(alive)
            if len(todo):  # a necessary test first: a foothold cell within the polytope's footprint disc
                cx = com[todo, 0] + rot[todo, 0, 0] * self.disc_c[leg, 0] + rot[todo, 0, 1] * self.disc_c[leg, 1]
                cy = com[todo, 1] + rot[todo, 1, 0] * self.disc_c[leg, 0] + rot[todo, 1, 1] * self.disc_c[leg, 1]
                idx, inb = self.raster.index(cx, cy)
                shift = self.chord_max[leg] * np.hypot(rot[todo, 0, 2], rot[todo, 1, 2])
                todo = todo[inb & (self.far.ravel()[idx] <= self.disc_rad[leg] + shift)]
            for group in self.groups[leg]:
                if not len(todo):
                    break
                for a in range(0, len(todo), _CHUNK):
                    idx = todo[a:a + _CHUNK]
                    h2, _, _ = self._line_hits(com[idx], rot[idx], lines, group)
                    ok[idx] = h2.any(axis=1)
                todo = todo[~ok[todo]]
            leg_ok[:, leg] = ok
        body_ok, body_hit = self._body(com, rot)
        unsupported = self._unsupported(xy, yaw)
        valid = body_ok & leg_ok.all(axis=1)
        return _Check(valid, leg_ok, body_ok, body_hit, unsupported, surfaces, footholds)

    def _body(self, com: np.ndarray, rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r = self.raster
        zb = com[:, 2] + np.min(rot[:, 2, :] @ self.bottom.T, axis=1)
        need = zb - self.box.clearance_m
        disc = r.max_height_map(self.disc_cells)
        idx, inb = r.index(com[:, 0], com[:, 1])
        ok = np.where(inb, disc.ravel()[idx] <= need, False)
        hit = np.full(len(zb), -1, dtype=np.int64)
        todo = np.flatnonzero(~ok)
        if len(todo):
            near = r.max_height_map(2)
            c, s = rot[todo, 0, 0], rot[todo, 1, 0]
            nrm = np.hypot(c, s)
            c, s = c / nrm, s / nrm
            bs = self.body_samples
            wx = com[todo, 0, None] + c[:, None] * bs[None, :, 0] - s[:, None] * bs[None, :, 1]
            wy = com[todo, 1, None] + s[:, None] * bs[None, :, 0] + c[:, None] * bs[None, :, 1]
            i2, in2 = r.index(wx, wy)
            hz = np.where(in2, near.ravel()[i2], -1e9)
            worst = np.argmax(hz, axis=1)
            ok[todo] = hz[np.arange(len(todo)), worst] <= need[todo]
            bad = ~ok[todo]
            if bad.any():
                # name the highest surface under the body's footprint
                tw = r.lookup(r.top, wx[bad, :], wy[bad, :])
                zz = np.where(tw >= 0, r.topz.ravel()[r.index(wx[bad, :], wy[bad, :])[0]], -np.inf)
                hit[todo[bad]] = tw[np.arange(int(bad.sum())), np.argmax(zz, axis=1)]
        return ok, hit

    def _unsupported(self, xy: np.ndarray, yaw: np.ndarray) -> np.ndarray:
        """How many support points (CoM, nominal feet, body box corners and side mid-points) are over no inset."""
        sp = self.support_points
        c, s = np.cos(yaw), np.sin(yaw)
        px = xy[:, 0, None] + c[:, None] * sp[None, :, 0] - s[:, None] * sp[None, :, 1]
        py = xy[:, 1, None] + s[:, None] * sp[None, :, 0] + c[:, None] * sp[None, :, 1]
        return np.sum(self.raster.lookup(self.raster.foot, px, py) < 0, axis=1).astype(np.int8)

    def evaluate(self, xy: np.ndarray, yaw: np.ndarray, full: bool = False
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, _Check]:
        """Derive (z, pitch, roll) and check, in chunks: (z, pitch, roll, check)."""
        z, pitch, roll = self.derive(xy, yaw)
        return z, pitch, roll, self.check(xy, z, yaw, pitch, roll, full=full)


# --------------------------------------------------------------------------- the guide


@dataclass(frozen=True, eq=False)
class Guide:
    """A timed root path from start to goal (see the module docstring).

    Attributes:
        time_s: (n,) times, seconds, from 0 (at rest) to the duration (at rest).
        com_m: (n,3) CoM positions, world, metres.
        yaw_rad, pitch_rad, roll_rad: (n,) base orientation (ZYX), yaw unwrapped along the path.
        length_m: length of the CoM path (3D), metres.
        surfaces: per pose, per leg (:data:`LEGS` order), the ids of the surfaces the leg reaches.
        footholds_m: (n,4,3) one reachable foothold per pose and leg (on its first listed surface).
        terrain, robot: names of the terrain and the robot.
        start, goal: (x, y, yaw) asked for.
        bounds: the timing bounds used (see the JSON fields).
        body: the body box and clearance used.
        stats: search statistics and times, seconds.
    """

    time_s: np.ndarray
    com_m: np.ndarray
    yaw_rad: np.ndarray
    pitch_rad: np.ndarray
    roll_rad: np.ndarray
    length_m: float
    surfaces: tuple[tuple[tuple[str, ...], ...], ...]
    footholds_m: np.ndarray
    terrain: str = ""
    robot: str = ""
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    goal: tuple[float, float, float] = (0.0, 0.0, 0.0)
    bounds: dict[str, Any] = field(default_factory=dict)
    body: dict[str, Any] = field(default_factory=dict)
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def arc_length_m(self) -> np.ndarray:
        """(n,) CoM path length from the start to each pose, metres."""
        return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self.com_m, axis=0), axis=1))])

    @property
    def turn_rad(self) -> float:
        """Total turn along the guide, sum of |Δyaw|, rad."""
        return float(np.sum(np.abs(np.diff(self.yaw_rad))))

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1]) if len(self.time_s) else 0.0

    def __len__(self) -> int:
        return len(self.time_s)

    def reference(self, times_s: np.ndarray, motion_end_s: float | None = None) -> BodyReference:
        """The guide interpolated at ``times_s`` as a :class:`BodyReference` (yaw unwrapped).

        Without ``motion_end_s`` the guide's own timing is used (times clipped to [0, duration]); with it,
        the guide is stretched or compressed in time so that it ends at ``motion_end_s`` (a plan's end of
        the last swing): guide time = t × duration / motion_end_s. The returned ``time_s`` are the
        (clipped) ``times_s`` asked for.
        """
        asked = np.atleast_1d(np.asarray(times_s, float))
        if motion_end_s is not None and motion_end_s > 0:
            t = np.clip(asked * (self.duration_s / float(motion_end_s)), 0.0, self.duration_s)
            asked = np.clip(asked, 0.0, float(motion_end_s))
        else:
            t = np.clip(asked, 0.0, self.duration_s)
            asked = t
        tt = self.time_s

        def at(v: np.ndarray) -> np.ndarray:
            return np.interp(t, tt, v) if len(tt) > 1 else np.full(len(t), float(v[0]))

        xy = np.column_stack([at(self.com_m[:, 0]), at(self.com_m[:, 1])])
        return BodyReference(time_s=asked, xy_m=xy, yaw_rad=at(self.yaw_rad), pitch_rad=at(self.pitch_rad),
                             roll_rad=at(self.roll_rad), com_height_m=at(self.com_m[:, 2]))

    def surfaces_near(self, t0_s: float, t1_s: float) -> tuple[set[str], ...]:
        """Per leg, the surfaces reached at the poses with time in [t0_s, t1_s] (the nearest pose if none)."""
        sel = np.flatnonzero((self.time_s >= t0_s) & (self.time_s <= t1_s))
        if not len(sel):
            sel = np.array([int(np.argmin(np.abs(self.time_s - 0.5 * (t0_s + t1_s))))])
        return tuple({sid for i in sel for sid in self.surfaces[i][leg]} for leg in range(4))

    def to_dict(self) -> dict[str, Any]:
        """The guide JSON object (module docstring); :func:`guide_from_dict` reads it back."""
        poses = []
        for i in range(len(self.time_s)):
            feet = {}
            for leg_i, leg in enumerate(LEGS):
                f = self.footholds_m[i, leg_i]
                feet[leg] = [round(float(v), 5) for v in f] if np.all(np.isfinite(f)) else None
            poses.append({
                "t": round(float(self.time_s[i]), 5),
                "com": [round(float(v), 5) for v in self.com_m[i]],
                "yaw": round(float(self.yaw_rad[i]), 6),
                "pitch": round(float(self.pitch_rad[i]), 6),
                "roll": round(float(self.roll_rad[i]), 6),
                "surfaces": {leg: list(self.surfaces[i][k]) for k, leg in enumerate(LEGS)},
                "footholds": feet,
            })
        return {
            "schema": SCHEMA,
            "schema_version": SCHEMA_VERSION,
            "terrain": self.terrain,
            "robot": self.robot,
            "start": {"xy": [self.start[0], self.start[1]], "yaw": self.start[2]},
            "goal": {"xy": [self.goal[0], self.goal[1]], "yaw": self.goal[2]},
            "length_m": round(float(self.length_m), 5),
            "duration_s": round(self.duration_s, 5),
            "bounds": self.bounds,
            "body_box": self.body,
            "poses": poses,
            "stats": self.stats,
        }

    def to_json(self, indent: int | None = None) -> str:
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    def write(self, path: str | Path) -> Path:
        """Write the guide JSON atomically (temp file then rename); returns the path."""
        from .plan import write_text_atomically

        return write_text_atomically(path, self.to_json(indent=1))


def guide_from_dict(data: Any, source: str = "<dict>") -> Guide:
    """Read a guide JSON object; raises :class:`GuideFileError` naming the field."""

    def fail(fld: str, why: str) -> GuideFileError:
        return GuideFileError(source, fld, why)

    if not isinstance(data, dict):
        raise fail("", "the top level must be a JSON object")
    if data.get("schema") != SCHEMA:
        raise fail("schema", f"expected {SCHEMA!r}, got {str(data.get('schema'))[:40]!r}: not a guide file")
    if data.get("schema_version") != SCHEMA_VERSION:
        raise fail("schema_version", f"unknown version {str(data.get('schema_version'))[:20]!r}; "
                   f"this gaitplan reads {SCHEMA_VERSION!r}")
    poses = data.get("poses")
    if not isinstance(poses, list) or not poses:
        raise fail("poses", "must be a non-empty list of pose objects")
    t, com, yaw, pitch, roll, surf, feet = [], [], [], [], [], [], []
    for i, p in enumerate(poses):
        where = f"poses[{i}]"
        try:
            t.append(float(p["t"]))
            c = [float(v) for v in p["com"]]
            if len(c) != 3:
                raise ValueError("com needs 3 numbers")
            com.append(c)
            yaw.append(float(p["yaw"]))
            pitch.append(float(p.get("pitch", 0.0)))
            roll.append(float(p.get("roll", 0.0)))
            s = p.get("surfaces", {})
            surf.append(tuple(tuple(str(v) for v in s.get(leg, [])) for leg in LEGS))
            f = p.get("footholds", {})
            feet.append([[float(v) for v in f[leg]] if f.get(leg) is not None else [math.nan] * 3 for leg in LEGS])
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise fail(where, f"invalid pose ({type(exc).__name__}: {exc})") from None
        if not all(math.isfinite(v) for v in (t[-1], yaw[-1], pitch[-1], roll[-1], *com[-1])):
            raise fail(where, "numbers must be finite")
    tt = np.array(t)
    if np.any(np.diff(tt) < 0):
        raise fail("poses", "times must not decrease")

    def pose3(key: str) -> tuple[float, float, float]:
        raw = data.get(key) or {}
        try:
            xy = raw.get("xy", [0.0, 0.0])
            return float(xy[0]), float(xy[1]), float(raw.get("yaw", 0.0))
        except (TypeError, ValueError, IndexError, AttributeError):
            raise fail(key, "must be {\"xy\": [x, y], \"yaw\": yaw}") from None

    com_a = np.array(com)
    length = data.get("length_m")
    if not isinstance(length, int | float):
        length = float(np.sum(np.linalg.norm(np.diff(com_a, axis=0), axis=1)))
    return Guide(time_s=tt, com_m=com_a, yaw_rad=np.array(yaw), pitch_rad=np.array(pitch), roll_rad=np.array(roll),
                 length_m=float(length), surfaces=tuple(surf), footholds_m=np.array(feet, float),
                 terrain=str(data.get("terrain", "")), robot=str(data.get("robot", "")),
                 start=pose3("start"), goal=pose3("goal"), bounds=dict(data.get("bounds") or {}),
                 body=dict(data.get("body_box") or {}), stats=dict(data.get("stats") or {}))


def load_guide(path: str | Path) -> Guide:
    """Read a guide JSON file; raises :class:`GuideFileError` naming the file and field."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise GuideFileError(str(path), "", f"cannot read file ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise GuideFileError(str(path), "", "not a text file (not UTF-8), so not a guide") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise GuideFileError(str(path), "", f"not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})"
                             ) from None
    return guide_from_dict(data, source=str(path))


# --------------------------------------------------------------------------- search


def _as_pose(value: Any, name: str) -> tuple[float, float, float]:
    if isinstance(value, Pose2D):
        out = (float(value.xy[0]), float(value.xy[1]), float(value.yaw))
    else:
        try:
            vals = [float(v) for v in value]
        except (TypeError, ValueError):
            raise InvalidInputError("<arguments>", name, f"expected (x, y) or (x, y, yaw), got {value!r}") from None
        if len(vals) not in (2, 3):
            raise InvalidInputError("<arguments>", name, f"expected 2 or 3 numbers, got {len(vals)}")
        out = (vals[0], vals[1], vals[2] if len(vals) == 3 else 0.0)
    if not all(math.isfinite(v) for v in out):
        raise InvalidInputError("<arguments>", name, "values must be finite numbers")
    return out


def _legs_text(legs: list[str]) -> str:
    if len(legs) == 1:
        return f"the {legs[0]} foot"
    return "the " + ", ".join(legs[:-1]) + f" and {legs[-1]} feet"


def _why_pose(ev: _Evaluator, chk: _Check, i: int) -> tuple[str, tuple[str, ...]]:
    """Why pose i fails: (text, failing legs)."""
    legs = [LEGS[k] for k in range(4) if not chk.leg_ok[i, k]]
    parts = []
    if legs:
        parts.append(f"no surface within reach of {_legs_text(legs)}")
    if not chk.body_ok[i]:
        hit = int(chk.body_hit[i])
        what = f"surface {ev.raster.ids[hit]!r}" if hit >= 0 else "the terrain"
        parts.append(f"the body box would hit {what}")
    return " and ".join(parts) or "the pose fails", tuple(legs)


def _segment(a: np.ndarray, b: np.ndarray, step_m: float) -> np.ndarray:
    """Poses (x, y, yaw) from a to b (both included) at most ``step_m`` apart in (position, yaw) length."""
    d = float(np.hypot(*(b[:2] - a[:2])))
    n = max(1, int(math.ceil(math.hypot(d, _TURN_LENGTH_M * abs(b[2] - a[2])) / step_m)))
    s = np.linspace(0.0, 1.0, n + 1)
    return a[None, :] + s[:, None] * (b - a)[None, :]


class _Search:
    def __init__(self, ev: _Evaluator, start: tuple[float, float, float], goal: tuple[float, float, float],
                 lo: np.ndarray, hi: np.ndarray, grid: float, bins: int) -> None:
        self.ev, self.grid, self.bins = ev, grid, bins
        self.start, self.goal = start, goal
        i0 = int(math.floor((lo[0] - start[0]) / grid))
        i1 = int(math.ceil((hi[0] - start[0]) / grid))
        j0 = int(math.floor((lo[1] - start[1]) / grid))
        j1 = int(math.ceil((hi[1] - start[1]) / grid))
        self.xs = start[0] + grid * np.arange(i0, i1 + 1)
        self.ys = start[1] + grid * np.arange(j0, j1 + 1)
        self.i_start, self.j_start = -i0, -j0
        self.yaws = start[2] + 2 * math.pi * np.arange(bins) / bins
        self.nx, self.ny = len(self.xs), len(self.ys)

    def node(self, k: int, j: int, i: int) -> int:
        return (k * self.ny + j) * self.nx + i

    def prepare(self) -> None:
        """Lattice state before the fill: cells too far from every foothold are invalid, the start is valid."""
        ev, r = self.ev, self.ev.raster
        far = distance_transform_edt(r.foot < 0) * r.cell  # distance to the nearest foothold cell
        reach = min(float(np.max(np.hypot(p.vertices[:, 0], p.vertices[:, 1]))) for p in ev.robot.reach_polytopes)
        X, Y = np.meshgrid(self.xs, self.ys)
        idx, inb = r.index(X, Y)
        near = (inb & (far.ravel()[idx] <= reach + r.cell)).ravel()
        # distance of each cell from the straight segment start-goal: the fill starts in a tube around it
        sx, sy, gx, gy = self.start[0], self.start[1], self.goal[0], self.goal[1]
        seg = np.array([gx - sx, gy - sy])
        seg_len2 = float(seg @ seg)
        u = np.clip(((X - sx) * seg[0] + (Y - sy) * seg[1]) / seg_len2, 0.0, 1.0) if seg_len2 > 0 else 0.0 * X
        self.tube = np.hypot(X - (sx + u * seg[0]), Y - (sy + u * seg[1])).ravel()
        total = self.bins * self.ny * self.nx
        self.state = np.zeros(total, np.int8)  # 0 unknown, 1 valid, 2 invalid
        self.unsup = np.zeros(total, np.int8)
        self.state[np.tile(~near, self.bins)] = 2
        start = self.node(0, self.j_start, self.i_start)
        _, _, _, chk0 = ev.evaluate(np.array([[self.xs[self.i_start], self.ys[self.j_start]]]), self.yaws[:1])
        self.unsup[start] = chk0.unsupported[0]
        self.state[start] = 1
        self.n_evaluated = 1
        r_feet = float(np.max(np.hypot(ev.nom[:, 0], ev.nom[:, 1])))
        self.limit = 2.0 * r_feet
        self.cut = False
        self.deferred: np.ndarray | None = None
        self.valid = self.state == 1

    def flood(self) -> None:
        """Flood fill from the valid poses: evaluate the lattice poses next to them, wave by wave.

        Only the valid poses connected to the start and the invalid ones bordering them are evaluated.
        The fill stays inside a tube of radius ``self.limit`` around the straight segment from start to
        goal (first twice the farthest nominal foot's distance from the CoM: HyQ 1.06 m); ``self.cut``
        says whether the tube stopped it. :func:`find_guide` doubles the radius and fills on while the
        goal is not reached, or the route found runs along the tube's wall, and the fill was cut.
        """
        ev = self.ev
        cells = self.ny * self.nx
        state, unsup = self.state, self.unsup
        # the first fill starts next to the start; a later one from the poses the tube kept out
        frontier = np.flatnonzero(state == 1)
        pending: np.ndarray | None = self.deferred if self.deferred is not None else None
        kept_out = []
        while len(frontier) or pending is not None:
            if pending is not None:
                nb, pending = pending, None
            else:
                nb = np.unique(self.neighbours(frontier))
            nb = nb[state[nb] == 0]
            inside = self.tube[nb % cells] <= self.limit
            kept_out.append(nb[~inside])
            nb = nb[inside]
            if not len(nb):
                break
            k = nb // cells
            j = (nb // self.nx) % self.ny
            i = nb % self.nx
            xy = np.column_stack([self.xs[i], self.ys[j]])
            ok = np.zeros(len(nb), bool)
            for a in range(0, len(nb), 4 * _CHUNK):
                sl = slice(a, a + 4 * _CHUNK)
                _, _, _, chk = ev.evaluate(xy[sl], self.yaws[k[sl]])
                ok[sl] = chk.valid
                unsup[nb[sl]] = chk.unsupported
            self.n_evaluated += len(nb)
            state[nb] = np.where(ok, 1, 2)
            frontier = nb[ok]
        rest = np.unique(np.concatenate(kept_out)) if kept_out else np.zeros(0, np.int64)
        self.deferred = rest[state[rest] == 0]
        self.cut = len(self.deferred) > 0
        self.valid = state == 1

    def can_grow(self) -> bool:
        return self.cut and self.limit <= float(self.tube.max())

    def on_wall(self, nodes: list[int]) -> bool:
        """True if a lattice path comes within two grid steps of the tube's wall."""
        cells = self.ny * self.nx
        d = self.tube[np.asarray(nodes, dtype=np.int64) % cells]
        return bool(np.max(d) >= self.limit - 2.0 * self.grid)

    def goal_nodes(self) -> np.ndarray:
        """Lattice nodes near the goal pose (±2 cells, ±1 yaw bin), nearest first."""
        gi, gj = self.cell_of(self.goal[0], self.goal[1])
        gk = int(round((self.goal[2] - self.start[2]) / (2 * math.pi / self.bins))) % self.bins
        out = []
        for dk in (0, 1, -1):
            for dj in (0, 1, -1, 2, -2):
                for di in (0, 1, -1, 2, -2):
                    i, j, k = gi + di, gj + dj, (gk + dk) % self.bins
                    if 0 <= i < self.nx and 0 <= j < self.ny:
                        out.append((abs(di) + abs(dj) + abs(dk), self.node(k, j, i)))
        out.sort()
        return np.array([n for _, n in out], dtype=np.int64)

    def neighbours(self, nodes: np.ndarray) -> np.ndarray:
        """Lattice neighbours (the moves and ±1 yaw bin) of ``nodes``, inside the lattice."""
        k = nodes // (self.ny * self.nx)
        j = (nodes // self.nx) % self.ny
        i = nodes % self.nx
        out = []
        for dx, dy in _MOVES:
            i2, j2 = i + dx, j + dy
            ok = (i2 >= 0) & (i2 < self.nx) & (j2 >= 0) & (j2 < self.ny)
            out.append(((k * self.ny + j2) * self.nx + i2)[ok])
        for dk in (1, -1):
            out.append((((k + dk) % self.bins) * self.ny + j) * self.nx + i)
        return np.concatenate(out)

    def graph(self) -> tuple[Any, np.ndarray]:
        """(csr graph over the valid nodes, their lattice node ids)."""
        vid = np.flatnonzero(self.valid)
        pos = np.full(len(self.valid), -1, np.int64)
        pos[vid] = np.arange(len(vid))
        k = vid // (self.ny * self.nx)
        j = (vid // self.nx) % self.ny
        i = vid % self.nx
        src_l, dst_l, w_l = [], [], []
        yaw = self.yaws[k]
        hx, hy = np.cos(yaw), np.sin(yaw)
        sup = 1.0 + _SUPPORT_COST * self.unsup[vid] / _N_SUPPORT
        for dx, dy in _MOVES:
            i2, j2 = i + dx, j + dy
            ok = (i2 >= 0) & (i2 < self.nx) & (j2 >= 0) & (j2 < self.ny)
            n2 = np.where(ok, (k * self.ny + j2) * self.nx + i2, 0)
            ok &= self.valid[n2]
            length = self.grid * math.hypot(dx, dy)
            cos_t = (dx * hx + dy * hy) / math.hypot(dx, dy)
            sin_t = np.sqrt(np.maximum(0.0, 1.0 - cos_t**2))
            factor = 1.0 + _LATERAL_COST * sin_t + _BACKWARD_COST * np.maximum(0.0, -cos_t)
            sup2 = 1.0 + _SUPPORT_COST * self.unsup[n2] / _N_SUPPORT
            w = length * factor * 0.5 * (sup + sup2)
            src_l.append(pos[vid[ok]])
            dst_l.append(pos[n2[ok]])
            w_l.append(w[ok])
        turn = _TURN_COST_M_PER_RAD * 2 * math.pi / self.bins
        for dk in (1, -1):
            k2 = (k + dk) % self.bins
            n2 = (k2 * self.ny + j) * self.nx + i
            ok = self.valid[n2]
            sup2 = 1.0 + _SUPPORT_COST * self.unsup[n2] / _N_SUPPORT
            src_l.append(pos[vid[ok]])
            dst_l.append(pos[n2[ok]])
            w_l.append((turn * 0.5 * (sup + sup2))[ok])
        src, dst, w = np.concatenate(src_l), np.concatenate(dst_l), np.concatenate(w_l)
        g = csr_matrix((w, (src, dst)), shape=(len(vid), len(vid)))
        return g, vid

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        return int(round((x - self.xs[0]) / self.grid)), int(round((y - self.ys[0]) / self.grid))

    def xyyaw(self, node: int) -> np.ndarray:
        k = node // (self.ny * self.nx)
        j = (node // self.nx) % self.ny
        i = node % self.nx
        return np.array([self.xs[i], self.ys[j], self.yaws[k]])


def _probe_failure(ev: _Evaluator, search: _Search, reached_xy: np.ndarray, goal: tuple[float, float, float]
                   ) -> tuple[str, tuple[float, float], tuple[str, ...]]:
    """Name the region beyond the reachable set, toward the goal: (text, where, legs)."""
    g = np.array(goal[:2])
    d = g - reached_xy
    dist = float(np.hypot(*d))
    u = d / dist if dist > 1e-9 else np.array([1.0, 0.0])
    yaws = search.yaws
    for step in range(1, 12):
        p = reached_xy + u * search.grid * step
        xy = np.repeat(p[None, :], len(yaws), axis=0)
        _, _, _, chk = ev.evaluate(xy, yaws, full=True)  # full: every leg tested, for the reason
        if chk.valid.any():
            continue
        fails = (~chk.leg_ok).sum(axis=0)
        always = [LEGS[k] for k in range(4) if fails[k] == len(yaws)]
        where = (float(p[0]), float(p[1]))
        heading = math.atan2(float(u[1]), float(u[0]))
        kf = int(np.argmin(np.abs(np.remainder(yaws - heading + math.pi, 2 * math.pi) - math.pi)))
        facing = [LEGS[k] for k in range(4) if not chk.leg_ok[kf, k]]
        at = f"no pose near ({where[0]:.2f}, {where[1]:.2f}) satisfies the reachability condition: "
        parts = []
        if facing:
            parts.append(f"facing the goal, no surface is within reach of {_legs_text(facing)}")
        elif not chk.body_ok[kf]:
            hit = int(chk.body_hit[kf])
            what = f"surface {ev.raster.ids[hit]!r}" if hit >= 0 else "the terrain"
            parts.append(f"facing the goal, the body box would hit {what}")
        if always and always != facing:
            parts.append(f"at every heading, none is within reach of {_legs_text(always)}")
        if not parts:
            legs = [LEGS[k] for k in range(4) if fails[k] > 0]
            parts.append(f"at every heading one of {', '.join(legs)} reaches no surface or the body hits one")
        legs_out = tuple(facing or always)
        return at + "; ".join(parts), where, legs_out
    where = (float(reached_xy[0]), float(reached_xy[1]))
    return (f"the poses reachable from the start end near ({where[0]:.2f}, {where[1]:.2f}) and no lattice "
            "route joins them to the goal"), where, ()


def _moving_average(v: np.ndarray, half: int) -> np.ndarray:
    """Centred moving average with the window shrinking at the ends (the end values stay)."""
    n = len(v)
    if half <= 0 or n < 3:
        return v.copy()
    cs = np.concatenate([np.zeros((1,) + v.shape[1:]), np.cumsum(v, axis=0)])
    i = np.arange(n)
    h = np.minimum(half, np.minimum(i, n - 1 - i))
    total = cs[i + h + 1] - cs[i - h]
    return total / (2 * h + 1).reshape((-1,) + (1,) * (v.ndim - 1))


def _time_path(com: np.ndarray, yaw: np.ndarray, vmax: np.ndarray, amax: np.ndarray, wmax: float,
               alpha_max: float) -> np.ndarray:
    """Times (n,) of the samples: time-optimal under the bounds (see the module docstring), at rest at both ends."""
    n = len(yaw)
    if n < 2:
        return np.zeros(n)
    dp = np.diff(com, axis=0)
    dpsi = np.diff(yaw)
    ym = 0.5 * (yaw[1:] + yaw[:-1])
    c, s = np.cos(ym), np.sin(ym)
    hd = np.column_stack([c * dp[:, 0] + s * dp[:, 1], -s * dp[:, 0] + c * dp[:, 1], dp[:, 2]])
    du = np.sqrt(np.sum(dp**2, axis=1) + (_TURN_LENGTH_M * dpsi) ** 2)
    du = np.maximum(du, 1e-12)
    tan = np.abs(hd) / du[:, None]
    tpsi = np.abs(dpsi) / du
    with np.errstate(divide="ignore"):
        rate = np.minimum(np.min(np.where(tan > 1e-12, vmax[None, :] / tan, np.inf), axis=1),
                          np.where(tpsi > 1e-12, wmax / tpsi, np.inf))
        acc = np.minimum(np.min(np.where(tan > 1e-12, amax[None, :] / tan, np.inf), axis=1),
                         np.where(tpsi > 1e-12, alpha_max / tpsi, np.inf))
    cap = np.empty(n)
    cap[0] = cap[-1] = 0.0
    cap[1:-1] = np.minimum(rate[:-1], rate[1:])
    times = np.zeros(n)
    for _ in range(60):
        v = cap.copy()
        for i in range(n - 1):
            v[i + 1] = min(v[i + 1], math.sqrt(v[i] ** 2 + 2 * acc[i] * du[i]))
        for i in range(n - 2, -1, -1):
            v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2 * acc[i] * du[i]))
        dt = 2 * du / np.maximum(v[:-1] + v[1:], 1e-12)
        times = np.concatenate([[0.0], np.cumsum(dt)])
        bad = _bound_violations(com, yaw, times, vmax, amax, wmax, alpha_max)
        if not bad.any():
            break
        cap[bad] *= 0.85
        if bad[0] and n > 2:  # at rest at the ends: slow the neighbouring sample instead
            cap[1] *= 0.85
        if bad[-1] and n > 2:
            cap[-2] *= 0.85
        cap[0] = cap[-1] = 0.0
    return times


def _bound_violations(com: np.ndarray, yaw: np.ndarray, times: np.ndarray, vmax: np.ndarray, amax: np.ndarray,
                      wmax: float, alpha_max: float, tol: float = 1e-6) -> np.ndarray:
    """(n,) True at the nodes where the finite-difference acceleration exceeds a bound (ends at rest)."""
    dt = np.diff(times)
    vel = np.diff(com, axis=0) / dt[:, None]
    om = np.diff(yaw) / dt
    zero3 = np.zeros((1, 3))
    vv = np.vstack([zero3, vel, zero3])
    ww = np.concatenate([[0.0], om, [0.0]])
    dd = np.concatenate([[0.0], dt, [0.0]])
    mid = 0.5 * (dd[:-1] + dd[1:])  # (n,)
    a = (vv[1:] - vv[:-1]) / mid[:, None]
    c, s = np.cos(yaw), np.sin(yaw)
    ah = np.column_stack([c * a[:, 0] + s * a[:, 1], -s * a[:, 0] + c * a[:, 1], a[:, 2]])
    al = (ww[1:] - ww[:-1]) / mid
    bad = np.any(np.abs(ah) > amax[None, :] * (1 + tol) + 1e-9, axis=1) | (np.abs(al) > alpha_max * (1 + tol) + 1e-9)
    return bad


def motion_checks(guide: Guide) -> dict[str, float]:
    """Largest ratio of each finite-difference rate of ``guide`` to its bound (<= 1 when timed right).

    Keys: ``velocity``, ``acceleration``, ``yaw_rate``, ``yaw_acceleration``; the rates as in the module
    docstring (segment velocity in the heading frame of the segment's mean yaw; acceleration from
    consecutive segment velocities, at rest before and after).
    """
    b = guide.bounds
    vmax, amax = np.array(b["velocity_m_s"]), np.array(b["acceleration_m_s2"])
    wmax, amx = float(b["yaw_rate_rad_s"]), float(b["yaw_acceleration_rad_s2"])
    t, p, y = guide.time_s, guide.com_m, guide.yaw_rad
    if len(t) < 2:
        return {"velocity": 0.0, "acceleration": 0.0, "yaw_rate": 0.0, "yaw_acceleration": 0.0}
    dt = np.diff(t)
    vel = np.diff(p, axis=0) / dt[:, None]
    ym = 0.5 * (y[1:] + y[:-1])
    c, s = np.cos(ym), np.sin(ym)
    vh = np.column_stack([c * vel[:, 0] + s * vel[:, 1], -s * vel[:, 0] + c * vel[:, 1], vel[:, 2]])
    om = np.diff(y) / dt
    zero3 = np.zeros((1, 3))
    vv = np.vstack([zero3, vel, zero3])
    ww = np.concatenate([[0.0], om, [0.0]])
    dd = np.concatenate([[0.0], dt, [0.0]])
    mid = 0.5 * (dd[:-1] + dd[1:])
    a = (vv[1:] - vv[:-1]) / mid[:, None]
    c, s = np.cos(y), np.sin(y)
    ah = np.column_stack([c * a[:, 0] + s * a[:, 1], -s * a[:, 0] + c * a[:, 1], a[:, 2]])
    al = (ww[1:] - ww[:-1]) / mid
    return {"velocity": float(np.max(np.abs(vh) / vmax[None, :])),
            "acceleration": float(np.max(np.abs(ah) / amax[None, :])),
            "yaw_rate": float(np.max(np.abs(om)) / wmax),
            "yaw_acceleration": float(np.max(np.abs(al)) / amx)}


def _route(ev: _Evaluator, search: _Search, pos: np.ndarray, vid: np.ndarray, dist: np.ndarray, pred: np.ndarray,
           g3: tuple[float, float, float], grid: float) -> tuple[np.ndarray | None, list[int]]:
    """The lattice route to the nearest reached goal node whose last step to the exact goal passes:
    (poses (m,3) with the exact goal last, lattice nodes), or (None, [])."""
    cands = [int(nd) for nd in search.goal_nodes() if pos[nd] >= 0 and np.isfinite(dist[pos[nd]])]
    for nd in cands[:12]:
        path_nodes = [nd]
        cur = int(pos[nd])
        while pred[cur] >= 0:
            cur = int(pred[cur])
            path_nodes.append(int(vid[cur]))
        path_nodes.reverse()
        way = np.array([search.xyyaw(n) for n in path_nodes])
        way[:, 2] = np.concatenate([[way[0, 2]], way[0, 2] + np.cumsum(
            (np.diff(way[:, 2]) + math.pi) % (2 * math.pi) - math.pi)])
        gy = way[-1, 2] + ((g3[2] - way[-1, 2] + math.pi) % (2 * math.pi) - math.pi)
        goal_pose = np.array([g3[0], g3[1], gy])
        tail = _segment(way[-1], goal_pose, grid / 2)
        _, _, _, chk = ev.evaluate(tail[:, :2], tail[:, 2])
        if chk.valid.all():
            out = np.vstack([way, goal_pose[None, :]]) if np.any(np.abs(way[-1] - goal_pose) > 1e-9) else way
            return out, path_nodes
    return None, []


def find_guide(terrain: Terrain, robot: Robot | str, start: Pose2D | tuple[float, ...],
               goal: Pose2D | tuple[float, ...], *, grid_m: float | None = None, yaw_bins: int = 16,
               clearance_m: float | None = None, speed_fraction: float = 1.0, smooth_m: float | None = None,
               lines_per_axis: int = 8) -> Guide:
    """A root guide from ``start`` to ``goal`` over ``terrain`` (see the module docstring).

    Args:
        terrain: the terrain.
        robot: a :class:`Robot` or a robot name / TOML path.
        start, goal: CoM poses, :class:`Pose2D` or (x, y) / (x, y, yaw), metres and radians.
        grid_m: lattice spacing (default 0.09 h, at least 3 cm: HyQ 4.8 cm, Go1 3 cm).
        yaw_bins: yaw headings of the lattice (default 16, 22.5°).
        clearance_m: body box clearance above the terrain (default 0.05 h).
        speed_fraction: fraction of the velocity and yaw-rate bounds the timing may use (0 < f <= 1).
        smooth_m: half-width of the moving average of x, y, yaw, metres (default 0.6 h); z, pitch and
            roll are smoothed over half of it.
        lines_per_axis: resolution of the reach test (vertical lines per axis through each polytope).

    Raises:
        GuideInfeasibleError: the start or goal pose fails the reachability condition, or no route joins them.
        InvalidInputError: a malformed pose or option.
    """
    t_begin = time.perf_counter()
    rob = load_robot(robot) if isinstance(robot, str) else robot
    s3, g3 = _as_pose(start, "start"), _as_pose(goal, "goal")
    h = float(rob.com_height_m)
    grid = max(0.03, round(0.09 * h, 3)) if grid_m is None else float(grid_m)
    for name, val, ok in (("grid_m", grid, 0.005 <= grid <= 0.5), ("yaw_bins", yaw_bins, 4 <= yaw_bins <= 72),
                          ("speed_fraction", speed_fraction, 0.0 < speed_fraction <= 1.0)):
        if not ok:
            raise InvalidInputError("<arguments>", name, f"out of range: {val!r}")
    smooth = 0.6 * h if smooth_m is None else float(smooth_m)
    cell = min(0.02, grid / 2)
    box = body_box(rob, clearance_m)
    lines = reach_lines(rob, lines_per_axis)
    reach = max(float(np.max(np.hypot(p.vertices[:, 0], p.vertices[:, 1]))) for p in rob.reach_polytopes)
    tlo, thi = terrain.bounds
    lo = np.minimum(np.minimum(tlo[:2], s3[:2]), g3[:2]) - 0.5 * h
    hi = np.maximum(np.maximum(thi[:2], s3[:2]), g3[:2]) + 0.5 * h
    raster = _Raster(terrain, lo - reach - 2 * cell, hi + reach + 2 * cell, cell)
    ev = _Evaluator(terrain, rob, raster, box, lines)
    t_setup = time.perf_counter()

    for name, p in (("start", s3), ("goal", g3)):
        _, _, _, chk = ev.evaluate(np.array([p[:2]]), np.array([p[2]]), full=True)
        if not chk.valid[0]:
            text, legs = _why_pose(ev, chk, 0)
            raise GuideInfeasibleError(
                f"the {name} pose ({p[0]:.2f}, {p[1]:.2f}, yaw {p[2]:.2f}) fails the reachability condition: "
                f"{text}", (p[0], p[1]), legs, name)

    search = _Search(ev, s3, g3, lo, hi, grid, yaw_bins)
    search.prepare()
    start_node = search.node(0, search.j_start, search.i_start)
    goal_nodes = search.goal_nodes()
    while True:
        search.flood()
        if search.can_grow() and not (len(goal_nodes) and search.valid[goal_nodes].any()):
            search.limit *= 2.0  # the goal is not reached yet and the tube cut the fill
            continue
        graph, vid = search.graph()
        pos = np.full(len(search.valid), -1, np.int64)
        pos[vid] = np.arange(len(vid))
        dist, pred = dijkstra(graph, indices=int(pos[start_node]), return_predecessors=True)
        chosen, nodes = _route(ev, search, pos, vid, dist, pred, g3, grid)
        if search.can_grow() and (chosen is None or search.on_wall(nodes)):
            search.limit *= 2.0  # the tube cut the fill and the route (if any) runs along its wall
            continue
        break
    t_search = time.perf_counter()
    if chosen is None:
        reached = np.isfinite(dist)
        rn = vid[reached]
        rxy = np.column_stack([search.xs[rn % search.nx], search.ys[(rn // search.nx) % search.ny]])
        best = rxy[int(np.argmin(np.hypot(rxy[:, 0] - g3[0], rxy[:, 1] - g3[1])))]
        text, where, legs = _probe_failure(ev, search, best, g3)
        raise GuideInfeasibleError(
            f"no guide from ({s3[0]:.2f}, {s3[1]:.2f}) to ({g3[0]:.2f}, {g3[1]:.2f}): the poses reachable from "
            f"the start end near ({best[0]:.2f}, {best[1]:.2f}); {text}", where, legs, "route")

    way = _shortcut(ev, chosen, grid)
    guide_poses, info = _finish(ev, way, grid, smooth)
    com, yaw, pitch, roll, chk = guide_poses
    vmax, amax = _bounds(rob)
    wmax, alpha = yaw_bounds(rob)
    vmax_t = vmax * speed_fraction
    wmax_t = wmax * speed_fraction
    times = _time_path(com, yaw, vmax_t, amax, wmax_t, alpha)
    length = float(np.sum(np.linalg.norm(np.diff(com, axis=0), axis=1)))
    assert chk.surfaces is not None and chk.footholds is not None
    ids = raster.ids
    surfaces = tuple(tuple(tuple(ids[k] for k in chk.surfaces[i][leg]) for leg in range(4)) for i in range(len(yaw)))
    t_end = time.perf_counter()
    stats = {
        "total_s": round(t_end - t_begin, 4),
        "setup_s": round(t_setup - t_begin, 4),
        "search_s": round(t_search - t_setup, 4),
        "smooth_s": round(t_end - t_search, 4),
        "grid_m": grid,
        "yaw_bins": yaw_bins,
        "lattice_poses": int(len(search.valid)),
        "evaluated_poses": int(search.n_evaluated),
        "valid_poses": int(search.valid.sum()),
        "lattice_path_poses": int(len(chosen)),
        "waypoints": int(len(way)),
        **info,
    }
    return Guide(
        time_s=times, com_m=com, yaw_rad=yaw, pitch_rad=pitch, roll_rad=roll, length_m=length,
        surfaces=surfaces, footholds_m=chk.footholds, terrain=terrain.name, robot=rob.name,
        start=s3, goal=g3,
        bounds={"velocity_m_s": [float(v) for v in vmax_t], "acceleration_m_s2": [float(v) for v in amax],
                "yaw_rate_rad_s": float(wmax_t), "yaw_acceleration_rad_s2": float(alpha),
                "speed_fraction": speed_fraction},
        body={"center_m": [round(float(v), 5) for v in box.center_m],
              "half_extents_m": [round(float(v), 5) for v in box.half_extents_m],
              "clearance_m": round(box.clearance_m, 5)},
        stats=stats,
    )


def _bounds(robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    v, a = motion_bounds(robot.com_height_m)
    return np.asarray(v, float), np.asarray(a, float)


def _shortcut(ev: _Evaluator, way: np.ndarray, grid: float) -> np.ndarray:
    """Greedy shortcut: from each kept waypoint, jump to the farthest of a few candidates whose segment passes."""
    m = len(way)
    if m <= 2:
        return way
    _, _, _, chk = ev.evaluate(way[:, :2], way[:, 2])
    unsup = chk.unsupported
    keep = [0]
    i = 0
    while i < m - 1:
        cands = sorted({min(m - 1, i + 2**e) for e in range(1, 12)} | {m - 1}, reverse=True)
        cands = [j for j in cands if j > i + 1]
        best = i + 1
        if cands:
            segs = [_segment(way[i], way[j], grid / 2) for j in cands]
            allp = np.vstack(segs)
            _, _, _, c2 = ev.evaluate(allp[:, :2], allp[:, 2])
            a = 0
            for j, sg in zip(cands, segs, strict=True):
                ok = bool(c2.valid[a:a + len(sg)].all())
                ok = ok and int(c2.unsupported[a:a + len(sg)].max()) <= int(unsup[i:j + 1].max())
                a += len(sg)
                if ok:
                    best = j
                    break
        keep.append(best)
        i = best
    return way[keep]


def _finish(ev: _Evaluator, way: np.ndarray, grid: float, smooth: float
            ) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, _Check], dict[str, Any]]:
    """Resample, smooth, derive z/pitch/roll, re-check; (com, yaw, pitch, roll, full check), info."""
    pieces = [_segment(way[i], way[i + 1], grid) for i in range(len(way) - 1)]
    raw = np.vstack([pieces[0]] + [p[1:] for p in pieces[1:]]) if pieces else way.copy()
    if len(raw) == 2:  # one step: add its middle, so the timing can speed up and slow down (at rest at both ends)
        raw = np.vstack([raw[0], 0.5 * (raw[0] + raw[1]), raw[1]])
    n = len(raw)
    half = int(round(smooth / grid))
    _, _, _, raw_chk = ev.evaluate(raw[:, :2], raw[:, 2])
    # smoothing windows from the widest to none: where a pose fails (or has more support points off the
    # ground than the unsmoothed path), it and its neighbourhood take the next narrower window
    levels = sorted({half, half // 2, half // 4, 0}, reverse=True)
    versions = [_moving_average(raw, h) for h in levels]
    sm = versions[0].copy()
    _, _, _, chk = ev.evaluate(sm[:, :2], sm[:, 2])
    level = np.zeros(n, np.int64)
    for _ in range(2 * len(levels)):
        bad = np.flatnonzero(~chk.valid | (chk.unsupported > raw_chk.unsupported))
        bad = bad[level[bad] < len(levels) - 1]
        if not len(bad):
            break
        mask = np.zeros(n, bool)
        for b in bad:
            w = max(1, levels[level[b]])
            mask[max(0, b - w):b + w + 1] = True
        level[mask] = np.minimum(level[mask] + 1, len(levels) - 1)
        for li in np.unique(level[mask]):
            sel = mask & (level == li)
            sm[sel] = versions[li][sel]
        _, _, _, chk = ev.evaluate(sm[:, :2], sm[:, 2])
    reverted = int(np.count_nonzero(level))
    keep = chk.valid.copy()
    keep[0] = keep[-1] = True
    sm = sm[keep]
    z, pitch, roll = ev.derive(sm[:, :2], sm[:, 2])
    half2 = max(1, int(round(0.5 * smooth / grid)))
    zs, ps, rs = _moving_average(z, half2), _moving_average(pitch, half2), _moving_average(roll, half2)
    chk = ev.check(sm[:, :2], zs, sm[:, 2], ps, rs)
    bad = ~chk.valid
    zs[bad], ps[bad], rs[bad] = z[bad], pitch[bad], roll[bad]
    chk = ev.check(sm[:, :2], zs, sm[:, 2], ps, rs, full=True)
    keep2 = chk.valid.copy()
    keep2[0] = keep2[-1] = True
    dropped = int((~keep).sum() + (~keep2).sum())
    sm, zs, ps, rs = sm[keep2], zs[keep2], ps[keep2], rs[keep2]
    if not keep2.all():
        chk = ev.check(sm[:, :2], zs, sm[:, 2], ps, rs, full=True)
    # drop repeated poses (a zero-length step would have no time)
    d = np.concatenate([[1.0], np.abs(np.diff(sm, axis=0)).sum(axis=1) + np.abs(np.diff(zs))])
    uniq = d > 1e-12
    uniq[-1] = True
    if not uniq.all():
        sm, zs, ps, rs = sm[uniq], zs[uniq], ps[uniq], rs[uniq]
        chk = ev.check(sm[:, :2], zs, sm[:, 2], ps, rs, full=True)
    com = np.column_stack([sm[:, :2], zs])
    return (com, sm[:, 2].copy(), ps, rs, chk), {"smoothing_reverted": reverted, "dropped_poses": dropped}
