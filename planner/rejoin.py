"""Replans that rejoin the previous plan: plan a few footsteps, then walk on as planned.

A replan from a state in the middle of a long plan solves the whole rest of that plan, and
its conic stage grows with it (370 knots on a 20-footstep walk). When the goal has not moved,
the rest of the previous plan is still a verified way there; what the state changes is the
next few footsteps. A *rejoining* replan (:func:`planner.solve.replan`,
``Options.replan_window_footsteps``) therefore plans only the next footsteps, about the previous
plan's contacts and reference, to end exactly in the previous plan's state at a knot of a
four-leg support phase (:class:`JoinState`: CoM position and velocity, angular momentum, the
body's deviation from the reference, every foot where the previous plan has it), and keeps the
previous plan from there on (:func:`plan_after`). The stitched plan is verified as a whole.

Where the two meet: knot ``k_touchdown`` of the previous plan is the last window footstep's
touch-down (a slot boundary, the yaw deviation's node there) and ``k_touchdown + 1`` the join,
still in four-leg support. The window's schedule ends with a final phase of one knot, so its
last two knots are those two; the stitched plan takes the window up to the touch-down and the
previous plan from the join on. The window's last footstep of every leg is the previous plan's
foothold (the foot stands there across the join), its earlier ones are planned.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .body_reference import deviation_from
from .plan import LEGS, Footstep, Plan, Trajectory


@dataclass(frozen=True)
class JoinState:
    """The state a plan must end in to join another plan at one of its knots (world frame, SI).

    Attributes:
        com_m: (3,) CoM position at the join knot, m.
        com_velocity_m_s: (3,) CoM velocity there, m/s.
        angular_momentum_nms: (3,) centroidal angular momentum there, N·m·s.
        yaw_deviation_rad: (the body's yaw deviation from its reference at the last slot boundary,
            the touch-down knot before the join; at the join), rad.
        tilt_deviation_rad: ((roll, pitch) at the touch-down knot, (roll, pitch) at the join), rad.
        feet_m: (4, 3) foot positions at the join (every foot in stance), m.
    """

    com_m: tuple[float, float, float]
    com_velocity_m_s: tuple[float, float, float]
    angular_momentum_nms: tuple[float, float, float]
    yaw_deviation_rad: tuple[float, float]
    tilt_deviation_rad: tuple[tuple[float, float], tuple[float, float]]
    feet_m: tuple[tuple[float, float, float], ...]

    @property
    def feet(self) -> np.ndarray:
        return np.asarray(self.feet_m, float)


def join_state(previous: Plan, k_touchdown: int) -> JoinState:
    """The state of ``previous`` to join at knot ``k_touchdown + 1`` (deviations from its
    recorded reference, ``trajectory.reference_rpy``)."""
    tr = previous.trajectory
    assert tr is not None and tr.reference_rpy is not None
    k = k_touchdown + 1
    rpy = tr.orientation_rpy()
    ref = np.asarray(tr.reference_rpy, float)
    dev_td = deviation_from(ref[k_touchdown], rpy[k_touchdown])
    dev_join = deviation_from(ref[k], rpy[k])

    def vec(a: Any) -> tuple[float, float, float]:
        return tuple(map(float, np.asarray(a, float)[k]))  # type: ignore[return-value]

    return JoinState(
        com_m=vec(tr.com), com_velocity_m_s=vec(tr.com_velocity), angular_momentum_nms=vec(tr.angular_momentum),
        yaw_deviation_rad=(float(dev_td[2]), float(dev_join[2])),
        tilt_deviation_rad=((float(dev_td[0]), float(dev_td[1])), (float(dev_join[0]), float(dev_join[1]))),
        feet_m=tuple(vec(tr.feet[leg]) for leg in LEGS))


def join_knot(previous: Plan, k_cut: int, remaining: list[Footstep], window: int) -> tuple[int | None, str]:
    """(the previous plan's touch-down knot a window of ``window`` of the ``remaining`` footsteps
    (gait order) ends at, or None; why not).

    A window needs every leg to step in it (a foot that does not could not reach the previous
    plan's foothold of a measured state), its last touch-down followed by at least two knots of
    four-leg support and more of the plan after the join.
    """
    tr = previous.trajectory
    assert tr is not None
    if window < 4 or len(remaining) <= window:
        return None, f"{len(remaining)} footsteps left, no more than the window's {window}"
    steps = remaining[:window]
    if {s.leg for s in steps} != set(LEGS):
        return None, "not every leg steps in the window"
    t = np.asarray(tr.time, float)
    touchdown = max(s.touchdown for s in steps)
    k_td = int(np.argmin(np.abs(t - touchdown)))
    if abs(t[k_td] - touchdown) > 1e-6 or k_td <= k_cut or k_td + 2 >= len(t):
        return None, f"the window's last touch-down at {touchdown:.3f} s is not a knot inside the plan"
    if not all(bool(np.asarray(tr.contact[leg])[kk]) for leg in LEGS for kk in (k_td, k_td + 1)):
        return None, f"the feet are not all down one knot after the touch-down at {touchdown:.3f} s"
    return k_td, ""


def plan_after(previous: Plan, k: int) -> Plan:
    """The part of ``previous`` from knot ``k`` on, as a plan with time from 0: its footsteps after
    that knot, and a foot standing there as a footstep touching down at 0 (so that
    :func:`planner.long_course.stitch` joins it to the footstep it stands on)."""
    tr = previous.trajectory
    assert tr is not None
    t = np.asarray(tr.time, float)
    t0 = float(t[k])
    sl = slice(k, None)

    def cut(a: Any) -> Any:
        return None if a is None else np.asarray(a)[sl]

    traj = Trajectory(
        time=np.round(t[sl] - t0, 9), com=cut(tr.com), com_velocity=cut(tr.com_velocity),
        com_acceleration=cut(tr.com_acceleration), yaw=cut(tr.yaw), roll=cut(tr.roll), pitch=cut(tr.pitch),
        base_position=cut(tr.base_position), angular_momentum=cut(tr.angular_momentum),
        angular_momentum_rate=cut(tr.angular_momentum_rate), feet={leg: cut(tr.feet[leg]) for leg in LEGS},
        contact={leg: cut(tr.contact[leg]) for leg in LEGS}, forces={leg: cut(tr.forces[leg]) for leg in LEGS},
        margin=cut(tr.margin), reference_rpy=cut(tr.reference_rpy))
    steps = []
    for s in previous.footsteps:
        if s.liftoff is not None and s.liftoff <= t0 + 1e-9:
            continue  # lifted before the join
        touchdown = s.touchdown - t0 if s.touchdown > t0 + 1e-9 else 0.0  # standing at the join: from 0
        steps.append(replace(s, touchdown=touchdown, liftoff=None if s.liftoff is None else s.liftoff - t0))
    return replace(previous, footsteps=tuple(steps), trajectory=traj, stats={})
