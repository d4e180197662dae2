"""Whole-body controller for a quadruped tracking a plan (the paper's eq. 4-8).

The controller has its own model of the robot: pinocchio, from the URDF (nothing of
the simulator's model is read). Each control step, given the measured state ``(q, v)``
(pinocchio convention: free flyer first, base velocity in the base frame) and the
reference at that instant:

1. **Virtual model** (eq. 4): desired CoM acceleration
   ``r̈ʳ = r̈ᵈ + K_r (rᵈ − r) + D_r (ṙᵈ − ṙ)`` and base angular acceleration
   ``ω̇ʳ = ω̇ᵈ + K_θ e(Rᵈ Rᵀ) + D_θ (ωᵈ − ω)`` (``e`` = the rotation vector, world frame).
2. **QP** (eq. 5-6) over ``x = [q̈ (nv), λ (3 per foot)]``:
   ``min ‖J_com q̈ + J̇_com v − r̈ʳ‖²_{W_r} + ‖ω̇_b − ω̇ʳ‖²_{W_θ} + Σ_swing ‖J_f q̈ + J̇_f v − p̈ʳ_f‖²_{W_s}
   + ‖λ − λᵖˡᵃⁿ‖²_{W_λ} + Σ_stance ‖J_f q̈ + J̇_f v + k_c J_f v‖²_{W_c} + ε‖x‖²`` (the last
   term is the stance condition, a task of high weight ``w_stance``, so that the QP stays
   feasible when the torque limits bind; ``w_stance = 0`` makes it an equality as in the
   paper) subject to (``A x = b``) the floating-base rows of ``M q̈ + h = Jᵀ λ`` (dynamic
   consistency) and ``λ_f = 0`` for feet in swing; (``d ≤ C x ≤ d̄``) an inner friction
   pyramid (``μ/√2``) on the normal of each stance foot's surface with a minimum normal
   force, the joint torques of ``M q̈ + h − Jᵀ λ`` within the URDF effort limits, and joint
   accelerations that keep the joints inside their URDF range over ``LIMIT_HORIZON_S``.
   Swing-foot reference accelerations ``p̈ʳ = p̈ᵈ + K_s (pᵈ − p) + D_s (ṗᵈ − ṗ)``.
   Solved with ProxQP (proxsuite, dense backend, warm-started from the previous step):
   the problem is small and dense (30 variables, 18 equalities, 44 inequalities) and
   keeps its shape every step, which is the case ProxQP's dense solver is built for.
3. **Torques** (eq. 7-8): ``τ* = M_j q̈* + h_j − J_jᵀ λ*`` plus joint PD toward the
   reference joint angles, ``τ = τ* + K_p (qᵈ − q) + K_d (q̇ᵈ − q̇)``, clipped to the
   effort limits. Joint PD gains are per joint ``M_jj ω²`` and ``2 M_jj ω`` (``M_jj`` the
   diagonal of the joint-space inertia at the current configuration), with a stiffer
   ``ω`` for swing legs than for stance legs: the same closed-loop bandwidth on any robot.

All gains are accelerations per unit error (the robot's mass and inertia are applied
by the model), so they hold for HyQ (87 kg) and Go1 (13 kg) alike.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import proxsuite

from planner.robot import LEGS, Robot

LIMIT_HORIZON_S = 0.05
"""Joint accelerations keep ``q + v·T + ½q̈·T²`` inside the URDF range for this ``T``."""


@dataclass(frozen=True)
class Gains:
    """Controller gains (all per unit error, mass-free; see the module docstring).

    Attributes:
        com_kp, com_kd: virtual model of the CoM, 1/s², 1/s.
        rot_kp, rot_kd: virtual model of the base orientation, 1/s², 1/s.
        swing_kp, swing_kd: swing-foot tracking, 1/s², 1/s.
        stance_damping: k_c of the stance condition, 1/s.
        w_com, w_rot, w_swing: task weights.
        w_stance: weight of the stance condition (zero foot acceleration); 0 makes it an equality.
        w_force: weight of the planned-force tracking, per (force / (m·g))².
        w_reg: regularization of q̈ and λ.
        joint_omega_swing, joint_omega_stance: joint PD bandwidth, rad/s.
        min_normal_fraction: smallest normal force of a stance foot, fraction of m·g.
        torque_fraction: share of the URDF effort limit the QP may plan with (the rest is PD headroom).
    """

    com_kp: float = 150.0
    com_kd: float = 25.0
    rot_kp: float = 150.0
    rot_kd: float = 25.0
    swing_kp: float = 900.0
    swing_kd: float = 60.0
    stance_damping: float = 20.0
    w_com: float = 10.0
    w_rot: float = 5.0
    w_swing: float = 1.0
    w_stance: float = 1000.0
    w_force: float = 0.5
    w_reg: float = 1e-4
    joint_omega_swing: float = 40.0
    joint_omega_stance: float = 10.0
    min_normal_fraction: float = 0.01
    torque_fraction: float = 0.95


_EYE3 = np.eye(3)
_INF = 1e20  # ProxQP's infinity


@functools.lru_cache(maxsize=256)
def _pyramid(normal: tuple[float, ...], mu: float) -> np.ndarray:
    """(5, 3) rows of the inner friction pyramid: n·f, then ±t·f − μ/√2 n·f for two tangents."""
    n = np.asarray(normal, dtype=float)
    n = n / np.linalg.norm(n)
    t1 = np.cross(n, [0.0, 1.0, 0.0])
    if np.linalg.norm(t1) < 1e-6:
        t1 = np.cross(n, [1.0, 0.0, 0.0])
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    m = mu / math.sqrt(2.0)
    return np.array([n, t1 - m * n, -t1 - m * n, t2 - m * n, -t2 - m * n])


def rotation_error(r_des: np.ndarray, r_act: np.ndarray) -> np.ndarray:
    """Rotation vector (world frame) taking ``r_act`` to ``r_des``: log(R_d R_aᵀ)."""
    return np.asarray(pin.log3(r_des @ r_act.T))


@dataclass
class ControlOutput:
    tau: np.ndarray  # (nj,) applied torques (clipped), pinocchio joint order
    tau_command: np.ndarray  # (nj,) before clipping
    forces: np.ndarray  # (4, 3) λ* world frame, N
    qp_ok: bool
    com: np.ndarray  # (3,) measured CoM (the controller's model), m
    rotation: np.ndarray  # (3, 3) measured base orientation
    feet: np.ndarray  # (4, 3) measured foot positions, m
    orientation_error_rad: float  # angle of R_d Rᵀ


class WholeBodyController:
    """Eq. 4-8 of the paper on a pinocchio model of ``robot`` (see the module docstring)."""

    def __init__(self, robot: Robot, gains: Gains | None = None) -> None:
        self.robot = robot
        self.gains = gains or Gains()
        self.model = robot.model
        self.data = self.model.createData()
        self.nv = self.model.nv
        self.nj = self.nv - 6
        self.foot_ids = [self.model.getFrameId(robot.foot_frames[leg]) for leg in LEGS]
        self.mass = float(pin.computeTotalMass(self.model))
        self.force_scale = self.mass * 9.81
        self.tau_max = np.asarray(self.model.effortLimit[6:], dtype=float)
        self.q_lower = np.asarray(self.model.lowerPositionLimit[7:], dtype=float)
        self.q_upper = np.asarray(self.model.upperPositionLimit[7:], dtype=float)
        self.leg_of_joint = np.zeros(self.nj, dtype=int)
        for li, leg in enumerate(LEGS):
            self.leg_of_joint[np.asarray(robot.leg_v_index[leg]) - 6] = li
        self.n_x = self.nv + 12
        self.n_eq = 6 + 12
        self.n_in = 20 + self.nj + self.nj
        self.qp = proxsuite.proxqp.dense.QP(self.n_x, self.n_eq, self.n_in)
        self.qp.settings.eps_abs = 1e-5
        self.qp.settings.eps_rel = 0.0
        self.qp.settings.max_iter = 100
        self.qp.settings.verbose = False
        self.qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        self._initialized = False
        self._zero_v = np.zeros(self.nv)
        self._lower = np.tril_indices(self.nv, -1)
        self.last_forces = np.zeros((4, 3))

    # ------------------------------------------------------------------ kinematics
    def kinematics(self, q: np.ndarray, v: np.ndarray) -> dict[str, np.ndarray]:
        """Everything the QP needs at ``(q, v)``: M, h, CoM, foot Jacobians and drifts."""
        model, data = self.model, self.data
        pin.computeAllTerms(model, data, q, v)
        m = data.M.copy()  # pinocchio fills the upper triangle
        m[self._lower] = m.T[self._lower]
        h = data.nle.copy()
        jcom = data.Jcom.copy()
        com = data.com[0].copy()
        vcom = data.vcom[0].copy()
        pin.centerOfMass(model, data, q, v, self._zero_v)  # 2nd-order kinematics with q̈ = 0
        acom_drift = data.acom[0].copy()
        pin.updateFramePlacements(model, data)
        feet_j = np.zeros((12, self.nv))
        feet_drift = np.zeros(12)
        feet_pos = np.zeros((4, 3))
        feet_vel = np.zeros((4, 3))
        lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        for li, fid in enumerate(self.foot_ids):
            jac = pin.getFrameJacobian(model, data, fid, lwa)[:3]
            feet_j[3 * li:3 * li + 3] = jac
            feet_drift[3 * li:3 * li + 3] = pin.getFrameClassicalAcceleration(model, data, fid, lwa).linear
            feet_pos[li] = data.oMf[fid].translation
            feet_vel[li] = jac @ v
        rot = pin.Quaternion(q[6], q[3], q[4], q[5]).toRotationMatrix()
        return {"M": m, "h": h, "Jcom": jcom, "com": com, "vcom": vcom, "acom_drift": acom_drift,
                "Jf": feet_j, "feet_drift": feet_drift, "feet_pos": feet_pos, "feet_vel": feet_vel,
                "R": rot, "omega": rot @ v[3:6]}

    # ------------------------------------------------------------------ control
    def control(self, q: np.ndarray, v: np.ndarray, *, com_d: np.ndarray, vcom_d: np.ndarray,
                acom_d: np.ndarray, rot_d: np.ndarray, omega_d: np.ndarray, omegadot_d: np.ndarray,
                feet_d: np.ndarray, feet_vd: np.ndarray, feet_ad: np.ndarray, stance: np.ndarray,
                forces_d: np.ndarray, normals: np.ndarray, friction: np.ndarray,
                q_jd: np.ndarray, v_jd: np.ndarray, searching: np.ndarray | None = None) -> ControlOutput:
        """One control step; arrays per foot are (4, 3) in LEGS order, ``stance`` (4,) bool.

        ``searching`` (4,) bool marks swing feet past their planned touchdown that have not
        touched yet: their reference goes on below the foothold, so their joint PD is off (its
        reference is the IK of the foothold itself) and the QP's swing task moves them.
        """
        g = self.gains
        kin = self.kinematics(q, v)
        nv, s = self.nv, self.force_scale
        M, h, Jf = kin["M"], kin["h"], kin["Jf"]
        H = np.zeros((self.n_x, self.n_x))
        c = np.zeros(self.n_x)
        # virtual model (eq. 4)
        acc_com = acom_d + g.com_kp * (com_d - kin["com"]) + g.com_kd * (vcom_d - kin["vcom"])
        jcom = kin["Jcom"]
        H[:nv, :nv] += g.w_com * (jcom.T @ jcom)
        c[:nv] -= g.w_com * (jcom.T @ (acc_com - kin["acom_drift"]))
        rot = kin["R"]
        rot_err = rotation_error(rot_d, rot)
        acc_rot = omegadot_d + g.rot_kp * rot_err + g.rot_kd * (omega_d - kin["omega"])
        # the base's angular acceleration in the world is R·q̈[3:6], and RᵀR = I
        H[3:6, 3:6] += g.w_rot * np.eye(3)
        c[3:6] -= g.w_rot * (rot.T @ acc_rot)
        diag = np.arange(nv, self.n_x)
        for li in range(4):
            rows = slice(3 * li, 3 * li + 3)
            if stance[li]:
                H[diag[3 * li:3 * li + 3], diag[3 * li:3 * li + 3]] += g.w_force
                c[nv + 3 * li:nv + 3 * li + 3] -= g.w_force * forces_d[li] / s
            else:
                acc = (feet_ad[li] + g.swing_kp * (feet_d[li] - kin["feet_pos"][li])
                       + g.swing_kd * (feet_vd[li] - kin["feet_vel"][li]))
                jl = Jf[rows]
                H[:nv, :nv] += g.w_swing * (jl.T @ jl)
                c[:nv] -= g.w_swing * (jl.T @ (acc - kin["feet_drift"][rows]))
        H[np.diag_indices(self.n_x)] += g.w_reg

        # equalities: floating base dynamics, stance condition / zero swing force
        A = np.zeros((self.n_eq, self.n_x))
        b = np.zeros(self.n_eq)
        A[:6, :nv] = M[:6]
        A[:6, nv:] = -s * Jf[:, :6].T
        b[:6] = -h[:6]
        for li in range(4):
            rows = slice(6 + 3 * li, 9 + 3 * li)
            frows = slice(3 * li, 3 * li + 3)
            if stance[li]:
                if g.w_stance <= 0:  # hard stance condition
                    A[rows, :nv] = Jf[frows]
                    b[rows] = -kin["feet_drift"][frows] - g.stance_damping * kin["feet_vel"][li]
                else:  # a task of high weight: the QP stays feasible when the torque limits bind
                    jl = Jf[frows]
                    target = -kin["feet_drift"][frows] - g.stance_damping * kin["feet_vel"][li]
                    H[:nv, :nv] += g.w_stance * (jl.T @ jl)
                    c[:nv] -= g.w_stance * (jl.T @ target)
            else:
                A[rows, nv + 3 * li:nv + 3 * li + 3] = _EYE3

        # inequalities: friction pyramids, torque limits, joint range
        C = np.zeros((self.n_in, self.n_x))
        lo = np.full(self.n_in, -_INF)
        up = np.full(self.n_in, _INF)
        fmin = g.min_normal_fraction
        for li in range(4):
            if not stance[li]:
                continue
            r0 = 5 * li
            C[r0:r0 + 5, nv + 3 * li:nv + 3 * li + 3] = _pyramid(tuple(normals[li]), float(friction[li]))
            lo[r0] = fmin
            up[r0 + 1:r0 + 5] = 0.0
        r0 = 20
        nj = self.nj
        C[r0:r0 + nj, :nv] = M[6:]
        C[r0:r0 + nj, nv:] = -s * Jf[:, 6:].T
        tmax = g.torque_fraction * self.tau_max
        lo[r0:r0 + nj] = -tmax - h[6:]
        up[r0:r0 + nj] = tmax - h[6:]
        r1 = r0 + nj
        C[r1:r1 + nj, 6:nv] = np.eye(nj)
        qj, vj = q[7:], v[6:]
        T = LIMIT_HORIZON_S
        a_lo = 2.0 * (self.q_lower - qj - vj * T) / T**2
        a_hi = 2.0 * (self.q_upper - qj - vj * T) / T**2
        lo[r1:r1 + nj] = np.minimum(a_lo, 0.0)
        up[r1:r1 + nj] = np.maximum(a_hi, 0.0)

        if not self._initialized:
            self.qp.init(H, c, A, b, C, lo, up)
            self._initialized = True
        else:
            self.qp.update(H, c, A, b, C, lo, up, update_preconditioner=False)
        self.qp.solve()
        status = self.qp.results.info.status
        ok = status == proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
        x = np.asarray(self.qp.results.x)
        if ok and np.all(np.isfinite(x)):
            qdd = x[:nv]
            lam = s * x[nv:]
            self.last_forces = lam.reshape(4, 3).copy()
        else:  # no QP solution this step: gravity compensation with the last forces of the stance feet
            ok = False
            qdd = np.zeros(nv)
            lam = (self.last_forces * stance[:, None]).ravel()
        tau_ff = M[6:] @ qdd + h[6:] - Jf[:, 6:].T @ lam
        diag = np.diag(M)[6:]
        omega = np.where(stance[self.leg_of_joint], g.joint_omega_stance, g.joint_omega_swing)
        kp, kd = diag * omega**2, 2.0 * diag * omega
        if searching is not None and np.any(searching):
            off = searching[self.leg_of_joint]
            kp, kd = np.where(off, 0.0, kp), np.where(off, 0.0, kd)
        tau_cmd = tau_ff + kp * (q_jd - qj) + kd * (v_jd - vj)
        tau = np.clip(tau_cmd, -self.tau_max, self.tau_max)
        return ControlOutput(tau=tau, tau_command=tau_cmd, forces=lam.reshape(4, 3), qp_ok=ok, com=kin["com"],
                             rotation=rot, feet=kin["feet_pos"], orientation_error_rad=float(np.linalg.norm(rot_err)))
