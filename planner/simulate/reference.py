"""The plan resampled at the control rate: what the whole-body controller tracks.

Conventions of the plan (see :mod:`planner.plan`): between knots the CoM follows
constant acceleration and the forces are held (so ``m·(a − g) = Σ f`` holds on the
whole interval); the feet are sampled at the knots and are interpolated here with
monotone cubic (PCHIP) splines, which do not overshoot, so a swing foot lands with
zero velocity and never dips below its foothold. The body orientation is the
plan's ``roll``, ``pitch`` and ``yaw`` where the plan has them (``roll`` and ``pitch``
are 0 otherwise), interpolated linearly; the reference angular velocity is the
derivative of those angles. A leg is in stance from a footstep's ``touchdown`` to its
``liftoff``.

The base position is the plan's ``base_position`` where it has one, otherwise the
CoM minus the rotated CoM offset of the robot at the joint angles of the reference
(pinocchio, from the URDF). The joint reference comes from the robot's leg IK of
the reference feet relative to the reference base, solved every ``IK_PERIOD_S``
and interpolated linearly in between.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.interpolate import PchipInterpolator

from planner.plan import Plan
from planner.robot import LEGS, Robot
from planner.terrain import Terrain

IK_PERIOD_S = 0.01
"""Period of the joint-reference IK (interpolated linearly at the control rate)."""
_BASE_FIXED_POINT_ITERS = 3


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Rotation matrix R = Rz(yaw)·Ry(pitch)·Rx(roll) (base axes to world)."""
    return np.asarray(pin.rpy.rpyToMatrix(float(roll), float(pitch), float(yaw)))


def _euler_rates_to_omega(rpy: np.ndarray, rates: np.ndarray) -> np.ndarray:
    """World-frame angular velocity of ZYX Euler angles (roll, pitch, yaw) and their rates, row-wise."""
    r, p, y = rpy[:, 0], rpy[:, 1], rpy[:, 2]
    dr, dp, dy = rates[:, 0], rates[:, 1], rates[:, 2]
    wx = np.cos(y) * np.cos(p) * dr - np.sin(y) * dp
    wy = np.sin(y) * np.cos(p) * dr + np.cos(y) * dp
    wz = -np.sin(p) * dr + dy
    del r
    return np.stack([wx, wy, wz], axis=1)


@dataclass
class Reference:
    """The plan at the control rate; N samples, ``t[i] = i·dt``.

    Attributes:
        dt: sample period (s).
        t: (N,) s.
        com, com_vel, com_acc: (N, 3) m, m/s, m/s².
        rpy: (N, 3) rad, roll, pitch, yaw.
        omega, omega_dot: (N, 3) rad/s, rad/s², world frame.
        base_pos: (N, 3) m, base frame origin.
        feet, feet_vel, feet_acc: leg -> (N, 3).
        stance: (N, 4) bool, planned stance per leg (LEGS order).
        foothold: (N, 4) int, index into ``plan.footsteps`` of the foothold in use, -1 in swing.
        stance_start: (N, 4) s, planned touchdown time of the foothold in use (0 in swing).
        forces: (N, 4, 3) N, planned ground-on-robot forces, world frame.
        normals: (N, 4, 3) unit normal of the surface of the foothold in use (0 in swing).
        friction: (N, 4) friction coefficient of that surface (0 in swing).
        q_joints, v_joints: (N, nj) joint reference, pinocchio joint order.
    """

    dt: float
    t: np.ndarray
    com: np.ndarray
    com_vel: np.ndarray
    com_acc: np.ndarray
    rpy: np.ndarray
    omega: np.ndarray
    omega_dot: np.ndarray
    base_pos: np.ndarray
    feet: dict[str, np.ndarray]
    feet_vel: dict[str, np.ndarray]
    feet_acc: dict[str, np.ndarray]
    stance: np.ndarray
    foothold: np.ndarray
    stance_start: np.ndarray
    forces: np.ndarray
    normals: np.ndarray
    friction: np.ndarray
    q_joints: np.ndarray
    v_joints: np.ndarray

    @property
    def n(self) -> int:
        return int(self.t.shape[0])

    def rotation(self, i: int) -> np.ndarray:
        return rpy_matrix(*self.rpy[i])


def _orientation(plan: Plan) -> np.ndarray:
    traj = plan.trajectory
    assert traj is not None
    k = traj.n_knots
    roll = getattr(traj, "roll", None)
    pitch = getattr(traj, "pitch", None)
    return np.stack([np.zeros(k) if roll is None else np.asarray(roll, dtype=float),
                     np.zeros(k) if pitch is None else np.asarray(pitch, dtype=float),
                     np.asarray(traj.yaw, dtype=float)], axis=1)


def _com_offset(robot: Robot, q_joints: np.ndarray, data: pin.Data) -> np.ndarray:
    """CoM in the base frame at the given joint angles (pinocchio)."""
    q = pin.neutral(robot.model)
    q[7:] = q_joints
    return np.asarray(pin.centerOfMass(robot.model, data, q)).copy()


def _leg_ik(robot: Robot, base_pos: np.ndarray, rot: np.ndarray, feet: dict[str, np.ndarray],
            q_init: np.ndarray) -> np.ndarray:
    """Joint angles (pinocchio order, nj) putting each foot on its target for this base pose."""
    q = q_init.copy()
    for leg in LEGS:
        idx = robot.leg_q_index[leg] - 7
        rel = rot.T @ (feet[leg] - base_pos) - robot.com_offset_m
        q_leg, _err = robot.leg_ik(leg, rel, q_leg_init=q[idx])
        q[idx] = q_leg
    return q


def initial_state(robot: Robot, com: np.ndarray, rpy: np.ndarray, feet: dict[str, np.ndarray],
                  base_pos: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Base position and joint angles (pinocchio order) of the pose with this CoM, orientation and feet.

    Without ``base_pos`` the base is placed so that the whole-body CoM (pinocchio, at the
    IK's joint angles) is at ``com``: a fixed-point iteration of base = com − R·c(q).
    """
    data = robot.model.createData()
    rot = rpy_matrix(*rpy)
    q_j = robot.q_nominal[7:].copy()
    fixed = base_pos is not None
    base = np.asarray(base_pos, dtype=float) if fixed else com - rot @ robot.com_offset_m
    for _ in range(1 if fixed else _BASE_FIXED_POINT_ITERS):
        q_j = _leg_ik(robot, base, rot, feet, q_j)
        if not fixed:
            base = com - rot @ _com_offset(robot, q_j, data)
    return base, q_j


def build_reference(plan: Plan, terrain: Terrain, robot: Robot, dt: float) -> Reference:
    """Resample ``plan`` at period ``dt`` (see the module docstring)."""
    traj = plan.trajectory
    assert traj is not None
    t_knots = np.asarray(traj.time, dtype=float)
    n = int(round(t_knots[-1] / dt)) + 1
    t = np.arange(n) * dt
    k = np.clip(np.searchsorted(t_knots, t + 1e-9, side="right") - 1, 0, len(t_knots) - 1)
    tau = (t - t_knots[k])[:, None]
    com_acc = traj.com_acceleration[k].copy()
    last = t >= t_knots[-1] - 1e-9
    com_acc[last] = 0.0
    com_vel = traj.com_velocity[k] + tau * com_acc
    com = traj.com[k] + tau * traj.com_velocity[k] + 0.5 * tau**2 * com_acc

    rpy_knots = _orientation(plan)
    rpy_knots[:, 2] = np.unwrap(rpy_knots[:, 2])
    rpy = np.stack([np.interp(t, t_knots, rpy_knots[:, j]) for j in range(3)], axis=1)
    rates_knots = np.diff(rpy_knots, axis=0) / np.diff(t_knots)[:, None]
    rates_knots = np.vstack([rates_knots, np.zeros((1, 3))])
    rates = rates_knots[k]
    rates[last] = 0.0
    omega = _euler_rates_to_omega(rpy, rates)
    omega_dot = np.zeros_like(omega)

    feet, feet_vel, feet_acc = {}, {}, {}
    for leg in LEGS:
        spline = PchipInterpolator(t_knots, traj.feet[leg], axis=0)
        feet[leg] = spline(t)
        feet_vel[leg] = spline(t, 1)
        feet_acc[leg] = spline(t, 2)

    stance = np.zeros((n, 4), dtype=bool)
    foothold = np.full((n, 4), -1, dtype=int)
    stance_start = np.zeros((n, 4))
    normals = np.zeros((n, 4, 3))
    friction = np.zeros((n, 4))
    surfaces = {s.id: s for s in terrain.surfaces}
    for i_step, step in enumerate(plan.footsteps):
        li = LEGS.index(step.leg)
        end = np.inf if step.liftoff is None else step.liftoff
        mask = (t >= step.touchdown - 1e-9) & (t < end - 1e-9)
        stance[mask, li] = True
        foothold[mask, li] = i_step
        stance_start[mask, li] = step.touchdown
        surf = surfaces.get(step.surface)
        if surf is not None:
            normals[mask, li] = surf.normal
            friction[mask, li] = surf.friction
        else:  # a plan on another terrain: the nearest vertical normal, the default friction
            normals[mask, li] = (0.0, 0.0, 1.0)
            friction[mask, li] = 0.5
    forces = np.stack([traj.forces[leg][k] for leg in LEGS], axis=1)
    forces[~stance] = 0.0

    # base position and joint reference, every IK_PERIOD_S
    base_given = getattr(traj, "base_position", None)
    stride = max(1, int(round(IK_PERIOD_S / dt)))
    ik_idx = np.unique(np.append(np.arange(0, n, stride), n - 1))
    data = robot.model.createData()
    q_prev = robot.q_nominal[7:].copy()
    q_ik = np.zeros((len(ik_idx), q_prev.shape[0]))
    base_ik = np.zeros((len(ik_idx), 3))
    offset = robot.com_offset_m.copy()
    for j, i in enumerate(ik_idx):
        rot = rpy_matrix(*rpy[i])
        if base_given is not None:
            kk = min(int(k[i]), len(t_knots) - 1)
            base_i = np.asarray(base_given[kk], dtype=float) + (com[i] - traj.com[kk])
        else:
            base_i = com[i] - rot @ offset
        q_prev = _leg_ik(robot, base_i, rot, {leg: feet[leg][i] for leg in LEGS}, q_prev)
        if base_given is None:
            offset = _com_offset(robot, q_prev, data)
            base_i = com[i] - rot @ offset
        q_ik[j] = q_prev
        base_ik[j] = base_i
    t_ik = t[ik_idx]
    q_joints = np.stack([np.interp(t, t_ik, q_ik[:, c]) for c in range(q_ik.shape[1])], axis=1)
    v_ik: np.ndarray = np.asarray(np.gradient(q_ik, t_ik, axis=0)) if len(t_ik) > 1 else np.zeros_like(q_ik)
    v_joints = np.stack([np.interp(t, t_ik, v_ik[:, c]) for c in range(q_ik.shape[1])], axis=1)
    base_pos = np.stack([np.interp(t, t_ik, base_ik[:, c]) for c in range(3)], axis=1)
    return Reference(dt=dt, t=t, com=com, com_vel=com_vel, com_acc=com_acc, rpy=rpy, omega=omega,
                     omega_dot=omega_dot, base_pos=base_pos, feet=feet, feet_vel=feet_vel, feet_acc=feet_acc,
                     stance=stance, foothold=foothold, stance_start=stance_start, forces=forces, normals=normals,
                     friction=friction,
                     q_joints=q_joints, v_joints=v_joints)
