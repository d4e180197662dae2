"""Reference base pose per knot: yaw, pitch, roll and CoM height, as data for the model.

The MICP keeps its kinematic constraints linear by writing them in a frame it
does not choose: before the MILP, :func:`reference_pose` computes for every
knot time a reference base orientation ``R_ref = Rz(ψ) Ry(θ) Rx(φ)`` (yaw,
pitch, roll; ZYX) and a reference CoM height. The model then constrains each
foot relative to the CoM in that knot's frame, and the piecewise-linear yaw
(with its binaries) models only a small deviation δψ about the body's z axis:
the plan's orientation at knot k is ``R_ref,k · Rz(δψ_k)``.

How the reference is made (this is the one function a searched guide path
replaces):

- progress ``s(t) = smoothstep(min(1, t / T))`` with ``T`` the end of the last
  swing, so the reference starts and ends at rest (the plan's angular momentum
  is zero there and must equal the body's rotation);
- CoM xy: the straight line from start to goal, ``xy(s)``;
- yaw: from the start yaw to the goal yaw along the shortest turn (any turn,
  180° in place included). When the goal is more than a body length away and
  the heading of the motion differs from both the start and the goal yaw by
  more than :data:`HEADING_TURN_RAD`, the body turns to that heading by
  mid-course and on to the goal yaw after, as a legged robot walks forward
  rather than sideways over long distances;
- pitch and roll: the plane fitted (least squares) through the terrain heights
  under the four nominal feet at the reference pose, each foot's height the
  mean of the top surface heights over its step window along the body axis
  (so a riser edge ramps the pitch in over a step instead of switching it); a
  foot over a gap takes the heights of the feet at its end of the body. The
  body follows :data:`TILT_FOLLOW` of the plane's slope (the rest is taken by
  the legs: a body pitched by the full slope moves the CoM downhill of the
  support by ``h·sin θ``), clipped to :data:`planner.robot.MAX_BODY_PITCH_RAD`
  and :data:`MAX_BODY_ROLL_RAD`, then smoothed in time over one slot;
- CoM height: the fitted plane's height under the CoM plus the nominal CoM
  height measured along the plane's normal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .robot import MAX_BODY_PITCH_RAD, Robot
from .terrain import Terrain

HEADING_TURN_RAD = math.radians(45.0)
TILT_FOLLOW = 0.7
MAX_BODY_ROLL_RAD = math.radians(20.0)
_WINDOW_SAMPLES = 7


def wrap_angle(a: float) -> float:
    """The angle in [−π, π), rad."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def rotation_zyx(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """(K,3,3) rotation matrices Rz(yaw) Ry(pitch) Rx(roll) (base axes to world), angles in rad."""
    yaw, pitch, roll = (np.atleast_1d(np.asarray(a, float)) for a in (yaw, pitch, roll))
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp_, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    r = np.empty((yaw.shape[0], 3, 3))
    r[:, 0, 0] = cy * cp_
    r[:, 0, 1] = cy * sp * sr - sy * cr
    r[:, 0, 2] = cy * sp * cr + sy * sr
    r[:, 1, 0] = sy * cp_
    r[:, 1, 1] = sy * sp * sr + cy * cr
    r[:, 1, 2] = sy * sp * cr - cy * sr
    r[:, 2, 0] = -sp
    r[:, 2, 1] = cp_ * sr
    r[:, 2, 2] = cp_ * cr
    return r


def euler_zyx(r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(yaw, pitch, roll) rad of (K,3,3) rotation matrices, the inverse of :func:`rotation_zyx`."""
    yaw = np.arctan2(r[:, 1, 0], r[:, 0, 0])
    pitch = np.arcsin(np.clip(-r[:, 2, 0], -1.0, 1.0))
    roll = np.arctan2(r[:, 2, 1], r[:, 2, 2])
    return yaw, pitch, roll


def angular_velocity(rotations: np.ndarray, times_s: np.ndarray) -> np.ndarray:
    """(K,3) world-frame angular velocity (rad/s) of a sequence of rotations, central differences.

    ω_k = log(R_{k+1} R_{k−1}ᵀ) / (t_{k+1} − t_{k−1}), one-sided at the ends.
    """
    from scipy.spatial.transform import Rotation

    r = np.asarray(rotations, float)
    t = np.asarray(times_s, float)
    k = len(t)
    if k < 2:
        return np.zeros((k, 3))
    nxt = np.minimum(np.arange(k) + 1, k - 1)
    prv = np.maximum(np.arange(k) - 1, 0)
    delta = np.einsum("kij,klj->kil", r[nxt], r[prv])  # R_next R_prevᵀ
    vec = Rotation.from_matrix(delta).as_rotvec()
    return vec / (t[nxt] - t[prv])[:, None]


def difference_matrix(times_s: np.ndarray) -> np.ndarray:
    """(K,K) matrix D with (D x)_k the central difference of x at knot k (one-sided at the ends), 1/s."""
    t = np.asarray(times_s, float)
    k = len(t)
    d = np.zeros((k, k))
    if k < 2:
        return d
    for i in range(k):
        a, b = max(i - 1, 0), min(i + 1, k - 1)
        d[i, b] += 1.0 / (t[b] - t[a])
        d[i, a] -= 1.0 / (t[b] - t[a])
    return d


@dataclass(frozen=True)
class BodyReference:
    """Reference base pose at given times (arrays of K rows).

    Attributes:
        time_s: (K,) knot times, seconds.
        xy_m: (K,2) reference CoM position in the plane, metres.
        yaw_rad, pitch_rad, roll_rad: (K,) reference orientation, rad (ZYX).
        com_height_m: (K,) reference CoM height (world z), metres.
    """

    time_s: np.ndarray
    xy_m: np.ndarray
    yaw_rad: np.ndarray
    pitch_rad: np.ndarray
    roll_rad: np.ndarray
    com_height_m: np.ndarray

    @property
    def rotations(self) -> np.ndarray:
        """(K,3,3) R_ref = Rz(yaw) Ry(pitch) Rx(roll), base axes to world."""
        return rotation_zyx(self.yaw_rad, self.pitch_rad, self.roll_rad)

    @property
    def yaw_rotations(self) -> np.ndarray:
        """(K,3,3) Rz(yaw) alone: the heading frame of each knot."""
        z = np.zeros_like(self.yaw_rad)
        return rotation_zyx(self.yaw_rad, z, z)


def goal_yaw_unwrapped(start_yaw: float, goal_yaw: float) -> float:
    """The goal yaw taken the shortest way round from the start yaw, rad."""
    return start_yaw + wrap_angle(goal_yaw - start_yaw)


def yaw_waypoints(robot: Robot, start_xy: np.ndarray, start_yaw: float, goal_xy: np.ndarray,
                  goal_yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """(progress (n,), yaw (n,)) points of the piecewise-linear reference yaw, rad."""
    g = goal_yaw_unwrapped(start_yaw, goal_yaw)
    d = np.asarray(goal_xy, float) - np.asarray(start_xy, float)
    feet = np.asarray(robot.nominal_feet_m)
    body_length = float(feet[:2, 0].mean() - feet[2:, 0].mean())
    if float(np.hypot(*d)) > body_length:
        heading = math.atan2(float(d[1]), float(d[0]))
        h = start_yaw + wrap_angle(heading - start_yaw)
        if abs(wrap_angle(h - start_yaw)) > HEADING_TURN_RAD and abs(wrap_angle(h - g)) > HEADING_TURN_RAD:
            h2 = h + round((g - h) / (2 * math.pi)) * 2 * math.pi  # the branch of h nearest the goal yaw
            if abs(g - h2) < abs(g - h):
                h = h2
            return np.array([0.0, 0.5, 1.0]), np.array([start_yaw, h, g])
    return np.array([0.0, 1.0]), np.array([start_yaw, g])


def total_turn_rad(robot: Robot, start_xy: np.ndarray, start_yaw: float, goal_xy: np.ndarray,
                   goal_yaw: float) -> float:
    """Total yaw change of the reference, rad (for the footstep count)."""
    _, yaws = yaw_waypoints(robot, start_xy, start_yaw, goal_xy, goal_yaw)
    return float(np.sum(np.abs(np.diff(yaws))))


def _fill_gaps(h: np.ndarray) -> np.ndarray:
    """Legs over no surface take the mean of their end of the body (front/hind), else of all."""
    out = h.copy()
    for leg in range(4):
        if np.isnan(out[leg]):
            same_end = h[[0, 1]] if leg < 2 else h[[2, 3]]
            pick = same_end[~np.isnan(same_end)]
            if not len(pick):
                pick = h[~np.isnan(h)]
            out[leg] = float(np.mean(pick)) if len(pick) else 0.0
    return out


def _smooth(values: np.ndarray, times: np.ndarray, width_s: float) -> np.ndarray:
    """Moving average of ``values`` over ±width_s/2 in time (non-uniform grid)."""
    if width_s <= 0 or len(values) < 3:
        return values
    out = np.empty_like(values)
    for i, t in enumerate(times):
        sel = np.abs(times - t) <= width_s / 2 + 1e-12
        out[i] = float(np.mean(values[sel]))
    return out


def reference_pose(terrain: Terrain, robot: Robot, start_xy: np.ndarray, start_yaw: float,
                   goal_xy: np.ndarray, goal_yaw: float, times_s: np.ndarray, motion_end_s: float,
                   smooth_s: float) -> BodyReference:
    """The reference base pose at ``times_s`` (see the module docstring).

    Args:
        terrain, robot: the problem's terrain and robot.
        start_xy, start_yaw, goal_xy, goal_yaw: start and goal CoM pose (m, rad).
        times_s: (K,) times at which to evaluate, seconds.
        motion_end_s: time by which the reference reaches the goal (end of the last swing), s.
        smooth_s: width of the moving average applied to pitch and roll, seconds.
    """
    t = np.asarray(times_s, float)
    u = np.clip(t / max(motion_end_s, 1e-9), 0.0, 1.0)
    s = 3 * u**2 - 2 * u**3
    start_xy = np.asarray(start_xy, float)
    goal_xy = np.asarray(goal_xy, float)
    xy = start_xy[None, :] + s[:, None] * (goal_xy - start_xy)[None, :]
    prog, yaws = yaw_waypoints(robot, start_xy, start_yaw, goal_xy, goal_yaw)
    yaw = np.interp(s, prog, yaws)
    nom = np.asarray(robot.nominal_feet_m)
    lo, hi = np.asarray(robot.reach_lower_m), np.asarray(robot.reach_upper_m)
    window = 0.5 * float(np.min(hi[:, 0] - lo[:, 0]))
    design = np.column_stack([np.ones(4), nom[:, 0], nom[:, 1]])
    # the mean top height under each nominal foot's step window, every knot at once
    c, sn = np.cos(yaw), np.sin(yaw)
    u = np.linspace(-window, window, _WINDOW_SAMPLES)
    local = nom[None, :, None, :2] + np.stack([u, np.zeros_like(u)], axis=1)[None, None, :, :]  # (1,4,S,2)
    wx = c[:, None, None] * local[..., 0] - sn[:, None, None] * local[..., 1] + xy[:, 0, None, None]
    wy = sn[:, None, None] * local[..., 0] + c[:, None, None] * local[..., 1] + xy[:, 1, None, None]
    h = terrain.heights_at(np.column_stack([wx.ravel(), wy.ravel()])).reshape(wx.shape)  # (K,4,S)
    with np.errstate(invalid="ignore"):
        counts = np.sum(np.isfinite(h), axis=2)
        heights = np.where(counts > 0, np.nansum(h, axis=2) / np.maximum(counts, 1), np.nan)  # (K,4)
    heights = np.array([_fill_gaps(row) for row in heights]) if np.isnan(heights).any() else heights
    coef = np.linalg.pinv(design) @ heights.T  # least squares through the four feet, per knot
    base, gx, gy = coef[0], coef[1], coef[2]
    pitch = np.clip(-TILT_FOLLOW * np.arctan(gx), -MAX_BODY_PITCH_RAD, MAX_BODY_PITCH_RAD)
    roll = np.clip(TILT_FOLLOW * np.arctan(gy), -MAX_BODY_ROLL_RAD, MAX_BODY_ROLL_RAD)
    pitch = _smooth(pitch, t, smooth_s)
    roll = _smooth(roll, t, smooth_s)
    tilt = np.sqrt(1.0 + gx**2 + gy**2)
    height = base + float(robot.com_height_m) * tilt
    return BodyReference(time_s=t, xy_m=xy, yaw_rad=yaw, pitch_rad=pitch, roll_rad=roll, com_height_m=height)


def sample_reference(ref: BodyReference, times_s: np.ndarray) -> BodyReference:
    """``ref`` at ``times_s`` (linear interpolation, held at its first and last pose)."""
    t = np.asarray(times_s, float)
    src = np.asarray(ref.time_s, float)

    def at(v: np.ndarray) -> np.ndarray:
        return np.interp(t, src, np.asarray(v, float))

    xy = np.column_stack([at(ref.xy_m[:, 0]), at(ref.xy_m[:, 1])])
    return BodyReference(time_s=t, xy_m=xy, yaw_rad=at(ref.yaw_rad), pitch_rad=at(ref.pitch_rad),
                         roll_rad=at(ref.roll_rad), com_height_m=at(ref.com_height_m))


def euler_rates(rpy_rad: np.ndarray, omega_world_rad_s: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) rates (rad/s) of the ZYX angles ``rpy_rad`` turning at the world-frame ω."""
    roll, pitch, yaw = (float(v) for v in rpy_rad)
    wx, wy, wz = (float(v) for v in omega_world_rad_s)
    a = math.cos(yaw) * wx + math.sin(yaw) * wy  # = cos θ · roll rate
    pitch_rate = -math.sin(yaw) * wx + math.cos(yaw) * wy
    roll_rate = a / max(math.cos(pitch), 1e-6)
    return np.array([roll_rate, pitch_rate, wz + math.sin(pitch) * roll_rate])


def start_at_orientation(ref: BodyReference, rpy_rad: np.ndarray, blend_s: float,
                         omega_world_rad_s: np.ndarray | None = None) -> BodyReference:
    """``ref`` moved to start at the orientation ``rpy_rad`` (roll, pitch, yaw) at time 0.

    The difference at time 0 fades out over ``blend_s`` seconds: by a smoothstep (no rate at
    time 0 from the blend itself) or, given the body's angular velocity ``omega_world_rad_s``
    at time 0, by the cubic Hermite blend that also starts at that rate (a body that pitches or
    turns at the start keeps doing so in the reference, so the plan's deviation need not make
    up the rate). The yaw difference is taken the shortest way round and the yaw stays continuous.
    """
    t = np.asarray(ref.time_s, float)
    u = np.clip(t / max(blend_s, 1e-9), 0.0, 1.0)
    fade = 1.0 - (3 * u**2 - 2 * u**3)  # Hermite h00: 1 → 0, no slope at either end
    slope = blend_s * (u**3 - 2 * u**2 + u)  # blend_s · h10: 0 → 0, slope 1 at the start, 0 at the end
    i0 = int(np.argmin(t))
    d_roll = float(rpy_rad[0] - ref.roll_rad[i0])
    d_pitch = float(rpy_rad[1] - ref.pitch_rad[i0])
    d_yaw = wrap_angle(float(rpy_rad[2] - ref.yaw_rad[i0]))
    shift = float(rpy_rad[2]) - float(ref.yaw_rad[i0]) - d_yaw  # a whole number of turns: the state's branch
    rate = np.zeros(3)
    later = np.flatnonzero(t > t[i0] + 1e-9)  # (the times may repeat and need not be sorted)
    if omega_world_rad_s is not None and len(later):
        i1 = int(later[np.argmin(t[later])])
        h = float(t[i1] - t[i0])
        ref_rate = np.array([ref.roll_rad[i1] - ref.roll_rad[i0], ref.pitch_rad[i1] - ref.pitch_rad[i0],
                             ref.yaw_rad[i1] - ref.yaw_rad[i0]]) / max(h, 1e-9)
        rate = euler_rates(np.asarray(rpy_rad, float), np.asarray(omega_world_rad_s, float)) - ref_rate
    return BodyReference(time_s=t, xy_m=ref.xy_m,
                         yaw_rad=np.asarray(ref.yaw_rad) + d_yaw * fade + rate[2] * slope + shift,
                         pitch_rad=np.asarray(ref.pitch_rad) + d_pitch * fade + rate[1] * slope,
                         roll_rad=np.asarray(ref.roll_rad) + d_roll * fade + rate[0] * slope,
                         com_height_m=ref.com_height_m)


def reference_from_trajectory(time_s: np.ndarray, com_m: np.ndarray, yaw_rad: np.ndarray, pitch_rad: np.ndarray,
                              roll_rad: np.ndarray) -> BodyReference:
    """A reference that follows a planned motion (e.g. the rest of a previous plan)."""
    com = np.asarray(com_m, float)
    return BodyReference(time_s=np.asarray(time_s, float), xy_m=com[:, :2], yaw_rad=np.asarray(yaw_rad, float),
                         pitch_rad=np.asarray(pitch_rad, float), roll_rad=np.asarray(roll_rad, float),
                         com_height_m=com[:, 2])


@dataclass(frozen=True)
class ContinuedReference:
    """The reference of the plan a start state was taken from, from that state on (time 0).

    The state's orientation is then this reference's at time 0 times the deviation the plan
    had there, within its bounds. A plan from that state starts at that deviation and writes the
    body's orientation about the same frames as the plan it continues (the reach polytopes'
    rows are linearized about them, so the rest of that plan is a motion within them), instead
    of moving the reference to the state's orientation over the first slot
    (:func:`start_at_orientation`, the fallback when the deviation is outside the bounds).
    """

    poses: BodyReference

    def reference(self, times_s: np.ndarray, motion_end_s: float | None = None) -> BodyReference:
        """The poses at ``times_s`` (held after their end; ``motion_end_s`` is not used)."""
        return sample_reference(self.poses, times_s)


def deviation_from(ref_rpy_rad: np.ndarray, rpy_rad: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) rad of the deviation D = R_refᵀ R, R = R_ref Rz(δψ) Ry(δθ) Rx(δφ), of the
    orientation ``rpy_rad`` from the reference ``ref_rpy_rad`` (both roll, pitch, yaw, rad)."""
    a, b = np.asarray(ref_rpy_rad, float), np.asarray(rpy_rad, float)
    d = np.swapaxes(rotation_zyx(a[2], a[1], a[0]), 1, 2) @ rotation_zyx(b[2], b[1], b[0])
    yaw, pitch, roll = euler_zyx(d)
    return np.array([float(roll[0]), float(pitch[0]), float(yaw[0])])


@dataclass(frozen=True)
class BlendedReference:
    """A reference whose yaw starts on ``head`` and hands over to ``tail`` within ``blend_s`` seconds.

    ``head`` is a :class:`BodyReference` over time from 0 (e.g. the rest of the plan a window
    starts from: the body keeps its angular velocity at the start); ``tail`` anything with
    ``reference(times_s, motion_end_s)`` (a guide) or a :class:`BodyReference`. The weight of
    the head falls from 1 to 0 by a smoothstep over ``blend_s`` (yaw blended on the head's branch).
    """

    head: BodyReference
    tail: object
    blend_s: float

    def reference(self, times_s: np.ndarray, motion_end_s: float | None = None) -> BodyReference:
        t = np.asarray(times_s, float)
        tail = self.tail
        if hasattr(tail, "reference"):
            b = tail.reference(t, motion_end_s)
        else:
            b = sample_reference(tail, t)  # type: ignore[arg-type]
        a = sample_reference(self.head, t)
        u = np.clip(t / max(self.blend_s, 1e-9), 0.0, 1.0)
        w = 1.0 - (3 * u**2 - 2 * u**3)
        yaw_b = np.asarray(b.yaw_rad) + 2 * math.pi * np.round((np.asarray(a.yaw_rad) - np.asarray(b.yaw_rad))
                                                               / (2 * math.pi))

        def mix(x: np.ndarray, y: np.ndarray) -> np.ndarray:
            x, y = np.asarray(x, float), np.asarray(y, float)
            return w.reshape((-1,) + (1,) * (x.ndim - 1)) * x + (1 - w).reshape((-1,) + (1,) * (x.ndim - 1)) * y

        # roll and pitch stay the tail's: a planned body's sway is its own freedom, not a reference
        return BodyReference(time_s=t, xy_m=mix(a.xy_m, b.xy_m), yaw_rad=mix(a.yaw_rad, yaw_b),
                             pitch_rad=np.asarray(b.pitch_rad), roll_rad=np.asarray(b.roll_rad),
                             com_height_m=mix(a.com_height_m, b.com_height_m))
