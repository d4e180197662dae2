"""The rollout: MuJoCo physics at 1 kHz, the whole-body controller at every step, the report.

Nothing but gravity, the contacts and the joint torques act on the robot: the base
is a free joint, the controller's torques go through the motors (clipped to the
URDF's effort limits), and the controller only reads the state (q, v), as a robot
with perfect state estimation would. The rollout runs the plan's duration plus
``SETTLE_S`` holding the plan's last state, and stops early when the robot falls.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from planner.errors import InvalidInputError, PlanFileError
from planner.plan import LEGS, Plan
from planner.robot import Robot
from planner.simulate.model import TIMESTEP_S, SimModel, build_model
from planner.simulate.reference import Reference, build_reference, initial_state, rpy_matrix
from planner.terrain import Terrain
from planner.wbc import Gains, WholeBodyController

REPORT_SCHEMA_VERSION = "1"
SETTLE_S = 0.5
"""Seconds simulated after the plan's end, holding its last state."""
FALL_HEIGHT_FRACTION = 0.3
"""Fallen when the CoM is this fraction of the robot's nominal CoM height below the plan's CoM."""
FALL_TILT_RAD = 0.5
"""Fallen when the base's z axis is this far (rad) from the plan's base z axis."""
SERIES_PERIOD_S = 0.01
"""Sampling period of the time series in the report (for the figure)."""
TOUCHDOWN_DEBOUNCE_S = 0.005
"""A touchdown in simulation is a contact that lasts at least this long."""
RENDER_FPS = 30
FOOT_ZONE_RADII = 3.0
"""A contact of the foot's own link (the shank) within this many foot radii of the foot centre is the foot's:
the shank's collision shape ends at the foot sphere, and its rim touches an inclined surface or an edge."""
SEARCH_SPEED_MPS = 0.3
"""A foot planned in stance that has not touched yet keeps moving down its surface normal at this speed."""


@dataclass
class Report:
    """What a rollout measured (see the README section "Simulating a plan" for every field)."""

    robot: str
    terrain: str
    gait: str
    plan_status: str
    fell: bool
    fall_reason: str
    fall_time_s: float | None
    duration_s: float
    simulated_s: float
    com_error_max_m: float
    com_error_rms_m: float
    orientation_error_max_rad: float
    foot_slip_max_m: float
    foothold_error_max_m: float
    contact_mismatch_s: float
    force_error_rms_n: float
    force_error_rms_weight: float
    goal_distance_m: float | None
    final_com_error_m: float
    torque_max_ratio: float
    qp_failures: int
    realtime_factor: float
    wall_s: float
    setup_s: float
    touchdown_error_s: dict[str, list[float | None]]
    touchdown_error_max_s: float | None
    touchdowns_missed: int
    thresholds: dict[str, float]
    settings: dict[str, Any]
    series: dict[str, Any] = field(repr=False)
    frames_qpos: list[np.ndarray] = field(default_factory=list, repr=False)
    frames_fps: float = RENDER_FPS
    model: Any = field(default=None, repr=False)  # the mujoco.MjModel, for rendering the frames

    def write(self, path: str | Path) -> Path:
        """Write the report JSON atomically (temp file then rename); returns the path."""
        out = Path(path)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(out.name + ".tmp")
        tmp.write_text(json.dumps(self.to_dict(), allow_nan=False))
        tmp.replace(out)
        return out

    @property
    def tracked(self) -> bool:
        return not self.fell

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"schema_version": REPORT_SCHEMA_VERSION}
        for key in ("robot", "terrain", "gait", "plan_status", "fell", "fall_reason", "fall_time_s", "duration_s",
                    "simulated_s",
                    "com_error_max_m", "com_error_rms_m", "orientation_error_max_rad", "foot_slip_max_m",
                    "foothold_error_max_m", "contact_mismatch_s", "force_error_rms_n", "force_error_rms_weight",
                    "goal_distance_m", "final_com_error_m",
                    "torque_max_ratio", "qp_failures", "realtime_factor", "wall_s", "setup_s",
                    "touchdown_error_s", "touchdown_error_max_s", "touchdowns_missed", "thresholds", "settings",
                    "series"):
            out[key] = _clean(getattr(self, key))
        return out

    def summary(self) -> str:
        """One line for the terminal."""
        verdict = f"FELL at {self.fall_time_s:.2f} s ({self.fall_reason})" if self.fell else "tracked, no fall"
        td = "n/a" if self.touchdown_error_max_s is None else f"{self.touchdown_error_max_s * 1000:.0f} ms"
        if self.touchdowns_missed:
            td += f" ({self.touchdowns_missed} missed)"
        goal = "n/a" if self.goal_distance_m is None else f"{self.goal_distance_m:.3f} m"
        return (f"{verdict}: {self.robot} {self.gait} on '{self.terrain}', {self.simulated_s:.2f} s simulated; "
                f"CoM error max {self.com_error_max_m:.3f} m (rms {self.com_error_rms_m:.3f}), "
                f"orientation {self.orientation_error_max_rad:.3f} rad, slip {self.foot_slip_max_m:.3f} m, "
                f"contact mismatch {self.contact_mismatch_s:.2f} s, touchdown error max {td}, "
                f"force error rms {self.force_error_rms_n:.0f} N, goal {goal}, "
                f"torque {self.torque_max_ratio:.2f} of limit, {self.realtime_factor:.2f}x real time")


def _clean(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return _clean(value.tolist())
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return round(v, 6) if math.isfinite(v) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def _check_inputs(plan: Plan, robot: Robot) -> None:
    if plan.trajectory is None:
        raise PlanFileError("plan", "trajectory", f"the plan has no motion to simulate (status {plan.status!r})")
    if plan.robot_name != robot.name:
        raise InvalidInputError("plan", "robot", f"the plan is for {plan.robot_name!r}, the robot given is "
                                f"{robot.name!r}")
    if plan.payload_kg > 0:
        raise InvalidInputError("plan", "robot.payload_kg", "plans with a payload cannot be simulated yet "
                                "(the simulated robot carries none)")


def _goal_xy(plan: Plan) -> np.ndarray | None:
    xy = plan.goal.get("xy") if isinstance(plan.goal, dict) else None
    if isinstance(xy, (list, tuple)) and len(xy) == 2:
        return np.asarray(xy, dtype=float)
    return None


def simulate(plan: Plan, terrain: Terrain, robot: Robot, *, gains: Gains | None = None,
             record_frames: bool = False, frames_fps: float = RENDER_FPS) -> Report:
    """Roll ``plan`` out in MuJoCo on ``terrain`` with ``robot`` under the whole-body controller.

    Raises :class:`~planner.errors.InvalidInputError` for a plan without motion, for
    another robot, or with a payload.
    """
    _check_inputs(plan, robot)
    t_setup = time.perf_counter()
    sim = build_model(robot, terrain)
    dt = TIMESTEP_S
    ref = build_reference(plan, terrain, robot, dt)
    ctrl = WholeBodyController(robot, gains)
    mj, d = sim.model, mujoco.MjData(sim.model)
    base_given = getattr(plan.trajectory, "base_position", None)
    base0, qj0 = initial_state(robot, ref.com[0], ref.rpy[0], {leg: ref.feet[leg][0] for leg in LEGS},
                               None if base_given is None else np.asarray(base_given, dtype=float)[0])
    rot0 = rpy_matrix(*ref.rpy[0])
    d.qpos[0:3] = base0
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rot0.ravel())
    d.qpos[3:7] = quat
    d.qpos[sim.qpos_of_pin] = qj0
    d.qvel[0:3] = ref.com_vel[0]
    mujoco.mj_forward(mj, d)
    setup_s = time.perf_counter() - t_setup
    return _run(plan, robot, sim, ref, ctrl, d, setup_s, record_frames, frames_fps, terrain.name)


def _state(sim: SimModel, d: mujoco.MjData, q: np.ndarray, v: np.ndarray) -> None:
    """MuJoCo state -> pinocchio (q, v) in place."""
    q[0:3] = d.qpos[0:3]
    w, x, y, z = d.qpos[3:7]
    q[3:7] = (x, y, z, w)
    q[7:] = d.qpos[sim.qpos_of_pin]
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, d.qpos[3:7])
    v[0:3] = rot.reshape(3, 3).T @ d.qvel[0:3]
    v[3:6] = d.qvel[3:6]
    v[6:] = d.qvel[sim.dof_of_pin]


def _ref_index(ref: Reference, i: int) -> int:
    return min(i, ref.n - 1)


def _run(plan: Plan, robot: Robot, sim: SimModel, ref: Reference, ctrl: WholeBodyController,
         d: mujoco.MjData, setup_s: float, record_frames: bool, frames_fps: float = RENDER_FPS,
         terrain_name: str = "") -> Report:
    mj = sim.model
    dt = TIMESTEP_S
    n_plan = ref.n
    n_total = n_plan + int(round(SETTLE_S / dt))
    nq, nv = robot.model.nq, robot.model.nv
    q, v = np.zeros(nq), np.zeros(nv)
    foot_geom_leg = {g: li for li, g in enumerate(sim.foot_geoms[leg] for leg in LEGS)}
    foot_body_leg = {int(mj.geom_bodyid[sim.foot_geoms[leg]]): li for li, leg in enumerate(LEGS)}
    foot_zone = {li: FOOT_ZONE_RADII * sim.foot_radius_m[leg] for li, leg in enumerate(LEGS)}
    terrain_geoms = set(sim.terrain_geoms)
    h_nom = float(robot.com_height_m)
    fall_dz = FALL_HEIGHT_FRACTION * h_nom
    tau_max = sim.torque_limit_nm
    act = sim.actuator_of_pin
    series_stride = int(round(SERIES_PERIOD_S / dt))
    frame_stride = max(1, int(round(1.0 / (frames_fps * dt))))

    sq_err_sum = 0.0
    com_err_max = 0.0
    rot_err_max = 0.0
    torque_ratio_max = 0.0
    mismatch = 0.0
    qp_failures = 0
    in_contact_prev = np.ones(4, dtype=bool)
    touched = np.ones(4, dtype=bool)
    contact_run = np.zeros(4)  # seconds of the current uninterrupted contact
    onset_pos = np.stack([ref.feet[leg][0] for leg in LEGS])
    slip_max = 0.0
    onsets: list[list[tuple[float, np.ndarray]]] = [[] for _ in LEGS]
    fell, reason, fall_time = False, "", None
    ser: dict[str, list[Any]] = {"t": [], "com_plan": [], "com_sim": [], "orientation_error": [],
                                 "forces_plan": [], "forces_sim": [], "contact_plan": [], "contact_sim": [],
                                 "feet_plan": [], "feet_sim": []}
    frames: list[np.ndarray] = []
    force6 = np.zeros(6)
    zeros43 = np.zeros((4, 3))
    feet_all = np.stack([ref.feet[leg] for leg in LEGS], axis=1)
    feet_v_all = np.stack([ref.feet_vel[leg] for leg in LEGS], axis=1)
    feet_a_all = np.stack([ref.feet_acc[leg] for leg in LEGS], axis=1)
    rots_d = np.stack([rpy_matrix(*ref.rpy[j]) for j in range(ref.n)])
    steps = 0
    wall0 = time.perf_counter()
    for i in range(n_total):
        r = _ref_index(ref, i)
        t = i * dt
        _state(sim, d, q, v)
        rot_d = rots_d[r]
        planned = ref.stance[r]
        feet_d = feet_all[r].copy()
        feet_vd = feet_v_all[r].copy() if i < n_plan else zeros43.copy()
        feet_ad = feet_a_all[r].copy() if i < n_plan else zeros43.copy()
        # the controller's stance: planned stance once the foot has touched in this stance phase;
        # before that (late touchdown) the foot keeps searching down its surface normal
        touched &= planned
        touched |= planned & in_contact_prev
        stance = touched.copy()
        for lj in np.flatnonzero(planned & ~touched):
            since = t - ref.stance_start[r, lj]
            n_l = ref.normals[r, lj]
            feet_d[lj] = feet_d[lj] - n_l * SEARCH_SPEED_MPS * since
            feet_vd[lj] = -n_l * SEARCH_SPEED_MPS
            feet_ad[lj] = 0.0
        moving = i < n_plan
        out = ctrl.control(
            q, v, com_d=ref.com[r], vcom_d=ref.com_vel[r] if moving else np.zeros(3),
            acom_d=ref.com_acc[r] if moving else np.zeros(3), rot_d=rot_d,
            omega_d=ref.omega[r] if moving else np.zeros(3), omegadot_d=ref.omega_dot[r] if moving else np.zeros(3),
            feet_d=feet_d, feet_vd=feet_vd, feet_ad=feet_ad, stance=stance,
            forces_d=ref.forces[r], normals=ref.normals[r], friction=ref.friction[r],
            q_jd=ref.q_joints[r], v_jd=ref.v_joints[r] if moving else np.zeros(ctrl.nj),
            searching=planned & ~touched)
        kin_com = out.com
        rot = out.rotation
        qp_failures += 0 if out.qp_ok else 1
        # --- measures at this state
        err = float(np.linalg.norm(kin_com - ref.com[r]))
        sq_err_sum += err * err
        com_err_max = max(com_err_max, err)
        rot_err = out.orientation_error_rad
        rot_err_max = max(rot_err_max, rot_err)
        torque_ratio_max = max(torque_ratio_max, float(np.max(np.abs(out.tau_command) / tau_max)))
        in_contact = np.zeros(4, dtype=bool)
        other_contact = ""
        for c in range(d.ncon):
            g1, g2 = int(d.contact.geom1[c]), int(d.contact.geom2[c])
            if g1 in terrain_geoms:
                other = g2
            elif g2 in terrain_geoms:
                other = g1
            else:
                continue
            li = foot_geom_leg.get(other)
            if li is None:  # the tip of the shank, next to the foot sphere, counts as the foot
                lf = foot_body_leg.get(int(mj.geom_bodyid[other]))
                if lf is not None and np.linalg.norm(d.contact.pos[c] - out.feet[lf]) <= foot_zone[lf]:
                    in_contact[lf] = True
                    continue
                body = mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_BODY, int(mj.geom_bodyid[other])) or "?"
                pos = d.contact.pos[c]
                surface = sim.terrain_geoms[g1 if g1 in terrain_geoms else g2]
                other_contact = (f"the {body} body touched surface {surface!r} at ({pos[0]:.2f}, {pos[1]:.2f}, "
                                 f"{pos[2]:.2f}) m")
            else:
                in_contact[li] = True
        feet_pos = out.feet
        if i < n_plan:
            mismatch += dt * float(np.count_nonzero(in_contact != planned))
        for li in range(4):
            if in_contact[li]:
                if not in_contact_prev[li]:
                    contact_run[li] = 0.0
                    onset_pos[li] = feet_pos[li]
                contact_run[li] += dt
                if contact_run[li] >= TOUCHDOWN_DEBOUNCE_S - 1e-12:
                    if abs(contact_run[li] - TOUCHDOWN_DEBOUNCE_S) < dt / 2:
                        onsets[li].append((t - contact_run[li] + dt, onset_pos[li].copy()))
                    slip_max = max(slip_max, float(np.linalg.norm(feet_pos[li] - onset_pos[li])))
        in_contact_prev = in_contact
        # --- fall
        z_up = rot[:, 2]
        tilt = math.acos(max(-1.0, min(1.0, float(z_up @ rot_d[:, 2]))))
        if other_contact:
            fell, reason = True, other_contact
        elif kin_com[2] < ref.com[r][2] - fall_dz:
            fell, reason = True, f"CoM {ref.com[r][2] - kin_com[2]:.3f} m below the plan (threshold {fall_dz:.3f} m)"
        elif tilt > FALL_TILT_RAD:
            fell, reason = True, f"base tilted {tilt:.2f} rad from the plan (threshold {FALL_TILT_RAD} rad)"
        if i % series_stride == 0 or fell:
            ser["t"].append(t)
            ser["com_plan"].append(ref.com[r].copy())
            ser["com_sim"].append(kin_com.copy())
            ser["orientation_error"].append(rot_err)
            ser["forces_plan"].append(ref.forces[r].copy())
            fs = np.zeros((4, 3))
            for c in range(d.ncon):
                g1, g2 = int(d.contact.geom1[c]), int(d.contact.geom2[c])
                li = foot_geom_leg.get(g2 if g1 in terrain_geoms else g1)
                if li is None or (g1 not in terrain_geoms and g2 not in terrain_geoms):
                    continue
                mujoco.mj_contactForce(mj, d, c, force6)
                frame = d.contact.frame[c].reshape(3, 3)
                f_world = frame.T @ force6[:3]  # force of geom1 on geom2
                fs[li] += f_world if g2 not in terrain_geoms else -f_world
            ser["forces_sim"].append(fs)
            ser["contact_plan"].append(planned.copy())
            ser["contact_sim"].append(in_contact.copy())
            ser["feet_plan"].append(feet_d.copy())
            ser["feet_sim"].append(feet_pos.copy())
        if record_frames and i % frame_stride == 0:
            frames.append(d.qpos.copy())
        if fell:
            fall_time = t
            break
        d.ctrl[act] = out.tau
        mujoco.mj_step(mj, d)
        steps += 1
    wall = time.perf_counter() - wall0
    simulated = steps * dt
    n_meas = max(1, min(steps + 1, n_total))
    # touchdown errors: each planned touchdown (index >= 1) to the nearest sim onset in its leg's window
    td_err: dict[str, list[float | None]] = {}
    foothold_err = 0.0
    all_td: list[float] = []
    end_t = simulated
    for li, leg in enumerate(LEGS):
        errs: list[float | None] = []
        steps_leg = plan.footsteps_of(leg)
        for j, fs_ in enumerate(steps_leg):
            if fs_.index == 0 or fs_.touchdown > end_t:
                continue
            prev_liftoff = steps_leg[j - 1].liftoff if j > 0 else None
            prev_lo = 0.0 if prev_liftoff is None else float(prev_liftoff)
            nxt = fs_.liftoff if fs_.liftoff is not None else end_t
            cands = [(abs(ts - fs_.touchdown), ts, p) for ts, p in onsets[li] if prev_lo < ts <= nxt]
            if not cands:
                errs.append(None)
                continue
            _, ts, p = min(cands, key=lambda c: c[0])
            errs.append(ts - fs_.touchdown)
            all_td.append(abs(ts - fs_.touchdown))
            foothold_err = max(foothold_err, float(np.linalg.norm(p - np.asarray(fs_.position))))
        td_err[leg] = errs
    missed = sum(1 for errs in td_err.values() for e in errs if e is None)
    final_com = np.asarray(ser["com_sim"][-1]) if ser["com_sim"] else ref.com[0]
    goal = _goal_xy(plan)
    goal_dist = None if goal is None else float(np.linalg.norm(final_com[:2] - goal))
    final_err = float(np.linalg.norm(final_com - ref.com[-1]))
    # planned against simulated contact forces, over the samples where both have the foot in contact
    f_plan, f_sim = np.asarray(ser["forces_plan"]), np.asarray(ser["forces_sim"])
    both = np.asarray(ser["contact_plan"], dtype=bool) & np.asarray(ser["contact_sim"], dtype=bool)
    f_err = np.linalg.norm(f_sim - f_plan, axis=2)[both] if f_plan.size else np.zeros(0)
    force_rms = float(np.sqrt(np.mean(f_err**2))) if f_err.size else 0.0
    weight = float(robot.mass_kg) * 9.81
    series = {k: np.asarray(vals).tolist() for k, vals in ser.items()}
    series["legs"] = list(LEGS)
    return Report(
        robot=robot.name, terrain=terrain_name, gait=plan.gait, plan_status=plan.status,
        fell=fell, fall_reason=reason, fall_time_s=fall_time,
        duration_s=plan.duration_s, simulated_s=simulated, com_error_max_m=com_err_max,
        com_error_rms_m=math.sqrt(sq_err_sum / n_meas), orientation_error_max_rad=rot_err_max,
        foot_slip_max_m=slip_max, foothold_error_max_m=foothold_err, contact_mismatch_s=mismatch,
        force_error_rms_n=force_rms, force_error_rms_weight=force_rms / weight,
        goal_distance_m=goal_dist, final_com_error_m=final_err, torque_max_ratio=torque_ratio_max,
        qp_failures=qp_failures, realtime_factor=simulated / wall if wall > 0 else float("inf"), wall_s=wall,
        setup_s=setup_s, touchdown_error_s=td_err,
        touchdown_error_max_s=max(all_td) if all_td else None, touchdowns_missed=missed,
        thresholds={"fall_com_drop_m": fall_dz, "fall_tilt_rad": FALL_TILT_RAD,
                    "touchdown_debounce_s": TOUCHDOWN_DEBOUNCE_S},
        settings={"timestep_s": dt, "control_rate_hz": 1.0 / dt, "settle_s": SETTLE_S,
                  "series_period_s": SERIES_PERIOD_S, "mujoco": mujoco.__version__},
        series=series, frames_qpos=frames, frames_fps=1.0 / (frame_stride * dt), model=mj)
