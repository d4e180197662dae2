"""Independent verifier: checks a :class:`~planner.plan.Plan` against exact physics.

The verifier shares no code with the planner's model (``planner/model``,
``planner/solve.py``): it reads the plan in its JSON form, the terrain
polygons, and the robot from its URDF (pinocchio IK, Jacobians and torque
limits), and it recomputes every physical quantity from scratch. The
conventions it checks are those of :mod:`planner.plan` (time grid
``time[k] = k·dt``; constant acceleration between knots; ``L[k+1] = L[k] +
dt·Ldot[k]``; forces are those the ground applies on the robot, world frame).
Body pose at knot k: CoM ``r = com[k]``, orientation
``R = Rz(yaw[k]) Ry(pitch[k]) Rx(roll[k])`` (roll = pitch = 0 for plans without
them); a foot relative to the CoM in base axes is ``Rᵀ (p − r)``.

Checks, one :class:`~planner.plan.Check` each, in this order. ``m`` is the
robot mass from the URDF plus the plan's ``payload_kg``, ``g = 9.81 m/s²``, ``ℓ`` the robot's leg length
(``Robot.leg_length_m``, its nominal CoM height). "Hard" checks decide
:attr:`Verification.passed`; soft ones are reported only.

=========================== ==== ============================================ ==========
check                       hard passes when                                  unit
=========================== ==== ============================================ ==========
plan_structure              yes  0 problems: trajectory present, array shapes problems
                                 consistent and finite, ``time[k] = k·dt``
                                 (1e-6 s), robot name equal, mass within 1e-6
                                 relative, every leg has footsteps, every
                                 footstep's surface exists. Without a
                                 trajectory, with inconsistent arrays or for
                                 another robot the other checks are not run
start_state                 yes  the first knot equals ``start["state"]`` when m, m/s, rad,
                                 the plan starts from a state (CoM, velocity, N·m·s
                                 orientation, angular momentum, feet within
                                 1e-5; contact flags equal); passes otherwise
stance_on_surface           yes  stance foot inside the polygon of its        m
                                 footstep's surface (``A p ≤ b + 1e-3``) and
                                 on its plane (``|n·p − d| ≤ 1e-3``)
stance_in_inset             no   same against the inset polygon (1e-3)        m
stance_foot_fixed           yes  stance foot moves ≤ 1e-4 between consecutive m
                                 knots of one footstep, and equals the
                                 footstep position within 1e-4
kinematics_ik               yes  URDF IK reaches every foot within 5e-3       m
joint_limits                yes  IK solution within joint limits (1e-6)       rad
joint_torque                yes  ``max |Jᵀ f_base| / τ_max ≤ 1``               ratio
newton_residual             yes  ``‖m(a − g) − Σ f‖ ≤ 1e-3·m·g``               N
angular_momentum_residual   yes  ``‖Ldot − Σ (p − r) × f‖ ≤ 2e-3·m·g·ℓ``       N·m
integration_consistency     yes  position 1e-5 m, velocity 1e-5 m/s, angular  ratio
                                 momentum 1e-3 N·m·s; worst error / tolerance
                                 ≤ 1
friction_cone               yes  ``‖f_t‖ − μ f_n ≤ 1e-3·m·g`` and             N
                                 ``f_n ≥ −1e-3·m·g`` (exact Coulomb cone of the
                                 foot's surface)
swing_force_zero            yes  ``‖f‖ ≤ 1e-3·m·g`` on feet not in contact     N
terrain_penetration         yes  no foot more than 2e-3 below a surface it is m
                                 over (the stance surface itself excepted)
swing_clearance             no   mid-swing foot ≥ 0.02 above the highest      m
                                 surface under it (worst = min clearance)
swing_path                  yes  the straight path between consecutive knots  m
                                 of a swinging foot, sampled every 5 mm, never
                                 more than 2e-3 below the top surface under it
                                 (a foot that cuts through a step's edge or
                                 riser fails; worst = deepest point)
body_rotation               yes  ``max |L − I ω| ≤ 0.075 rad/s × λ_max(I)``   N·m·s
                                 per component: the plan's angular momentum
                                 about the CoM against the composite rigid
                                 body (URDF inertia at the nominal
                                 configuration, rotated to each knot) turning
                                 with the orientation trajectory, ω by central
                                 differences of the rotations (at knot 0 of a
                                 plan from a state that gives its angular
                                 velocity: that velocity)
dynamic_equilibrium         yes  equilibrium LP margin ≥ −1e-6·m·g at every   N
                                 knot (worst = min); a knot without stance
                                 needs free flight, ``m‖a − g‖ ≤ 1e-3·m·g``
                                 and ``‖Ldot‖ ≤ 2e-3·m·g·ℓ``
static_margin               no   static-equilibrium LP margin ≥ −1e-6·m·g at  N
                                 knots standing still (‖v‖, ‖a‖ < 1e-3)
timing                      yes  0 violations: footstep indices 0, 1, ...,    violations
                                 first touchdown 0 (after 0 for a foot in
                                 swing at the start), liftoff > touchdown,
                                 touchdown ≥ previous liftoff, contact flags
                                 true on footholds and false in swing (less
                                 than one knot of slack at each transition)
gait_pattern                yes  0 offending knots: walk ≤ 1 leg in swing;    knots
                                 trot none or a diagonal pair (LF+RH, RF+LH);
                                 free ≤ 2 in swing and ≥ 2 in stance; other
                                 gaits: no rule, passes
goal_reached                no   final CoM xy within 0.05 of ``goal["xy"]``   m
=========================== ==== ============================================ ==========

For checks whose ``worst`` is a minimum (``swing_clearance``,
``dynamic_equilibrium``, ``static_margin``) the ``tolerance`` is the lowest
value allowed; for all others it is the largest. ``detail`` names the worst
knot, leg or footstep, e.g. ``knot 37 (t=1.85 s) leg LH``.

Which footstep a stance foot stands on: among the footsteps of its leg, one
whose ``[touchdown, liftoff]`` contains the knot time and whose position is
within 1e-3 m of the foot; else one whose time window contains the knot; else
one within 1e-3 m; else the nearest (the nearest in position breaks ties).
``timing`` and ``stance_foot_fixed`` report the inconsistencies. If a
footstep names an unknown surface (``plan_structure`` fails) the stance
checks fall back to the surface whose plane is nearest the foot among those
under it.

The equilibrium LPs use 16-edge pyramids inscribed in the exact cones (at
least 0.981 μ in every tangent direction, and containing the 4-edge pyramid of
the same orientation): with 4 edges a plan whose forces use the exact cone of
the conic stage could be refused for lack of 30 % of the friction. An LP pass
therefore proves equilibrium with the exact cones. Their margin (N) is the
robust LP's smallest generator weight of the best force distribution (see
:mod:`planner.equilibrium`), not a force a foot could lose; identical LPs
(a still body on the same feet) are solved once.

``kinematics_ik`` solves the IK of every knot (from the nominal angles, then
the seeds of :meth:`~planner.robot.Robot.leg_ik`) to ``IK_SOLVE_TOL_M`` =
1e-10 m, so its worst value is the true residual of the URDF IK (≈ 0 for a
reachable foot) and does not depend on where the solver started.

Cost: the IK, forward kinematics and Jacobians are batched over the knots of a
leg (:meth:`~planner.robot.Robot.leg_ik_batch`, numpy instead of one pinocchio
call per knot); the LPs of the knots on one contact set are solved together
(:func:`~planner.equilibrium.dynamic_equilibrium_margins`: HiGHS for the first,
then dual simplex from the last optimal basis, each optimum checked); the
swing paths are sampled in one array. About 0.06-0.08 s of CPU for a
310-370-knot HyQ paper plan (0.26-0.34 s knot by knot). Unreachable feet make
the IK fall back to bounded least squares, several milliseconds each.

Torques ignore the legs' own weight and inertia (the centroidal model of the
plan): ``τ = J(q)ᵀ Rᵀ f`` at the IK configuration, magnitudes compared
with the URDF effort limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .equilibrium import dynamic_equilibrium_margins
from .errors import InvalidInputError
from .plan import LEGS, Check, Footstep, Plan, Verification
from .robot import Robot
from .terrain import Surface, Terrain

__all__ = ["verify", "format_report", "Report", "CHECK_NAMES"]

Report = Verification

# ---- tolerances (units in the names) -------------------------------------------------
GRAVITY_MPS2 = 9.81
TIME_GRID_TOL_S = 1e-6  # |time[k] − k·dt|
MASS_REL_TOL = 1e-6  # |plan mass − URDF mass| / URDF mass
START_STATE_TOL = 1e-5  # first knot against the start state: m, m/s, rad, N·m·s
SURFACE_TOL_M = 1e-3  # stance foot: polygon and plane
INSET_TOL_M = 1e-3  # stance foot: inset polygon (soft)
FOOT_MATCH_TOL_M = 1e-3  # a foot "is on" a footstep within this distance (matching)
FOOT_FIXED_TOL_M = 1e-4  # stance foot drift and distance to its footstep
IK_TOL_M = 5e-3  # inverse-kinematics position error
IK_SOLVE_TOL_M = 1e-10  # the IK is solved this tightly (its error is then the true residual)
JOINT_LIMIT_TOL_RAD = 1e-6
TORQUE_RATIO_TOL = 1.0  # |τ| / τ_max
NEWTON_TOL_REL = 1e-3  # × m·g  (N)
ANGULAR_TOL_REL = 2e-3  # × m·g·leg_length  (N·m)
INTEGRATION_TOL_POS_M = 1e-5
INTEGRATION_TOL_VEL_MPS = 1e-5
INTEGRATION_TOL_L_NMS = 1e-3
FRICTION_TOL_REL = 1e-3  # × m·g  (N)
SWING_FORCE_TOL_REL = 1e-3  # × m·g  (N)
PENETRATION_TOL_M = 2e-3
OVER_SURFACE_INSET_M = 1e-6  # a foot is "over" a surface when inside it by more than this
SWING_CLEARANCE_M = 0.02
SWING_PATH_STEP_M = 0.005  # sampling of a swing foot's path between knots
SWING_PATH_EPS_M = 1e-9  # rounding: a path this close to the surface is on it
BODY_ROTATION_TOL_RAD_S = 0.075  # |L − I ω| ≤ this × λ_max(I)  (N·m·s)
EQUILIBRIUM_TOL_REL = 1e-6  # × m·g  (N), lowest LP margin allowed
FREE_FLIGHT_TOL_REL = 1e-3  # × m·g  (N), |m(a − g)| with no stance foot
EQUILIBRIUM_CONE_EDGES = 16  # edges of the inscribed friction pyramids of the LPs
STILL_VEL_MPS = 1e-3  # "standing still" for static_margin
STILL_ACC_MPS2 = 1e-3
GOAL_TOL_M = 0.05

_TIME_EPS_S = 1e-9

CHECK_NAMES: tuple[str, ...] = (
    "plan_structure", "start_state", "stance_on_surface", "stance_in_inset", "stance_foot_fixed",
    "kinematics_ik", "joint_limits", "joint_torque", "newton_residual",
    "angular_momentum_residual", "integration_consistency", "friction_cone",
    "swing_force_zero", "terrain_penetration", "swing_clearance", "swing_path", "body_rotation",
    "dynamic_equilibrium",
    "static_margin", "timing", "gait_pattern", "goal_reached",
)
_SOFT = frozenset({"stance_in_inset", "swing_clearance", "static_margin", "goal_reached"})


# ---- context: the plan as arrays -------------------------------------------------------
@dataclass
class _Ctx:
    plan: Plan
    terrain: Terrain
    robot: Robot
    m: float  # kg (URDF)
    mg: float  # N
    dt: float
    t: np.ndarray  # (K,)
    com: np.ndarray  # (K,3)
    vel: np.ndarray
    acc: np.ndarray
    yaw: np.ndarray  # (K,)
    L: np.ndarray  # (K,3)
    Ldot: np.ndarray  # (K,3)
    P: np.ndarray  # (4,K,3) feet
    C: np.ndarray  # (4,K) contact
    F: np.ndarray  # (4,K,3) forces
    R: np.ndarray  # (K,3,3) Rz(yaw) Ry(pitch) Rx(roll)
    steps: list[list[Footstep]]  # per leg, sorted by index
    match: np.ndarray  # (4,K) index into steps[leg] of the stance footstep, -1 if none
    surf: np.ndarray  # (4,K) index into terrain.surfaces of the stance surface, -1 if none
    surfaces: tuple[Surface, ...]

    @property
    def K(self) -> int:
        return int(self.t.shape[0])

    def at(self, k: int, leg: int | None = None) -> str:
        s = f"knot {k} (t={self.t[k]:.2f} s)"
        return s if leg is None else f"{s} leg {LEGS[leg]}"


def _orientation(rpy: np.ndarray) -> np.ndarray:
    """(K,3,3) base orientations from (K,3) roll, pitch, yaw (ZYX), via scipy's rotations."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("ZYX", np.asarray(rpy, float)[:, ::-1]).as_matrix()  # type: ignore[no-any-return]


def _to_base(ctx: _Ctx, v: np.ndarray) -> np.ndarray:
    """World vectors (4,K,3) to base axes: R_kᵀ v."""
    return np.einsum("kji,lkj->lki", ctx.R, v)


def _fmt(x: float) -> str:
    return f"{x:.3g}"


def _structure(plan: Plan, terrain: Terrain, robot: Robot) -> tuple[list[str], str | None]:
    """Problems found (non-fatal and fatal) and the fatal reason if the rest cannot run."""
    problems: list[str] = []
    wrong_robot = None
    if plan.robot_name.strip().lower() != str(robot.name).strip().lower():
        wrong_robot = f"the plan is for robot {plan.robot_name!r}, not {robot.name!r}"
        problems.append(wrong_robot)
    m = float(robot.mass_kg)
    if not (math.isfinite(plan.robot_mass_kg)
            and abs(plan.robot_mass_kg - m) <= MASS_REL_TOL * m):
        problems.append(f"robot mass {plan.robot_mass_kg} kg, URDF {m:.6g} kg")
    ids = {s.id for s in terrain.surfaces}
    for i, f in enumerate(plan.footsteps):
        if f.leg not in LEGS:
            problems.append(f"footstep {i} has leg {f.leg!r}")
        if f.surface not in ids:
            problems.append(f"footstep {f.leg}#{f.index} on unknown surface {f.surface!r}")
    for leg in LEGS:
        if not any(f.leg == leg for f in plan.footsteps):
            problems.append(f"leg {leg} has no footstep")
    tr = plan.trajectory
    if tr is None:
        problems.append(f"no trajectory (status {plan.status})")
        return problems, problems[-1]
    if not (math.isfinite(plan.dt) and plan.dt > 0):
        problems.append(f"dt = {plan.dt}")
        return problems, problems[-1]
    t = np.asarray(tr.time, dtype=float)
    if t.ndim != 1 or t.shape[0] < 1:
        problems.append(f"time has shape {t.shape}")
        return problems, problems[-1]
    k = t.shape[0]
    arrays: dict[str, tuple[Any, tuple[int, ...]]] = {
        "com": (tr.com, (k, 3)), "com_velocity": (tr.com_velocity, (k, 3)),
        "com_acceleration": (tr.com_acceleration, (k, 3)), "yaw": (tr.yaw, (k,)),
        "roll": (tr.roll if tr.roll is not None else np.zeros(k), (k,)),
        "pitch": (tr.pitch if tr.pitch is not None else np.zeros(k), (k,)),
        "angular_momentum": (tr.angular_momentum, (k, 3)),
        "angular_momentum_rate": (tr.angular_momentum_rate, (k, 3)),
    }
    for leg in LEGS:
        groups: tuple[tuple[str, tuple[int, ...]], ...] = (
            ("feet", (k, 3)), ("forces", (k, 3)), ("contact", (k,)))
        for group, shape in groups:
            store = getattr(tr, group)
            if leg not in store:
                problems.append(f"trajectory.{group} has no leg {leg}")
                return problems, problems[-1]
            arrays[f"{group}.{leg}"] = (store[leg], shape)
    for name, (arr, shape) in arrays.items():
        a = np.asarray(arr)
        if a.shape != shape:
            problems.append(f"trajectory.{name} has shape {a.shape}, expected {shape}")
            return problems, problems[-1]
        if not name.startswith("contact") and not np.all(np.isfinite(a.astype(float))):
            problems.append(f"trajectory.{name} is not finite")
            return problems, problems[-1]
    if not np.all(np.isfinite(t)):
        problems.append("trajectory.time is not finite")
        return problems, problems[-1]
    grid = np.abs(t - plan.dt * np.arange(k))
    if grid.max() > TIME_GRID_TOL_S:
        j = int(grid.argmax())
        problems.append(f"time[{j}] = {t[j]:.6g} s, expected {j}·dt = {j * plan.dt:.6g} s")
    return problems, wrong_robot


def _build_ctx(plan: Plan, terrain: Terrain, robot: Robot) -> _Ctx:
    tr = plan.trajectory
    assert tr is not None
    t = np.asarray(tr.time, dtype=float)
    K = t.shape[0]
    P = np.stack([np.asarray(tr.feet[leg], dtype=float) for leg in LEGS])
    C = np.stack([np.asarray(tr.contact[leg], dtype=bool) for leg in LEGS])
    F = np.stack([np.asarray(tr.forces[leg], dtype=float) for leg in LEGS])
    yaw = np.asarray(tr.yaw, dtype=float)
    rpy = tr.orientation_rpy()
    surfaces = tuple(terrain.surfaces)
    sid = {s.id: i for i, s in enumerate(surfaces)}
    steps = [plan.footsteps_of(leg) for leg in LEGS]
    match = np.full((4, K), -1, dtype=int)
    surf = np.full((4, K), -1, dtype=int)
    for li, fs in enumerate(steps):
        if not fs:
            continue
        td = np.array([f.touchdown for f in fs])
        lo = np.array([np.inf if f.liftoff is None else f.liftoff for f in fs])
        pos = np.array([f.position for f in fs], dtype=float)
        out = np.maximum.reduce([td[None] - t[:, None], t[:, None] - lo[None],
                                 np.zeros((K, len(fs)))])
        dist = np.linalg.norm(P[li][:, None, :] - pos[None], axis=2)
        # both time and position agree < time only < position only < neither; then distance
        score = ((out > _TIME_EPS_S) * 2e6 + (dist > FOOT_MATCH_TOL_M) * 1e6 + dist)
        best = np.argmin(score, axis=1)
        match[li] = np.where(C[li], best, -1)
        fs_surf = np.array([sid.get(f.surface, -1) for f in fs])
        surf[li] = np.where(C[li], fs_surf[best], -1)
    mass = float(robot.mass_kg) + float(plan.payload_kg)  # the URDF's mass plus the plan's payload
    ctx = _Ctx(plan=plan, terrain=terrain, robot=robot, m=mass,
               mg=mass * GRAVITY_MPS2, dt=float(plan.dt), t=t,
               com=np.asarray(tr.com, dtype=float), vel=np.asarray(tr.com_velocity, dtype=float),
               acc=np.asarray(tr.com_acceleration, dtype=float), yaw=yaw,
               L=np.asarray(tr.angular_momentum, dtype=float),
               Ldot=np.asarray(tr.angular_momentum_rate, dtype=float),
               P=P, C=C, F=F, R=_orientation(rpy), steps=steps, match=match, surf=surf,
               surfaces=surfaces)
    # Stance entries without a known surface: the surface whose plane is nearest the foot.
    for li, k in zip(*np.nonzero(C & (surf < 0)), strict=True):
        ctx.surf[li, k] = _nearest_surface(ctx, ctx.P[li, k])
    return ctx


def _nearest_surface(ctx: _Ctx, p: np.ndarray) -> int:
    best, best_d = -1, np.inf
    for i, s in enumerate(ctx.surfaces):
        if s.contains_xy(float(p[0]), float(p[1])):
            d = abs(float(s.signed_distance_to_plane(p)))
            if d < best_d:
                best, best_d = i, d
    return best


# ---- checks ----------------------------------------------------------------------------
def _argmax2(a: np.ndarray) -> tuple[int, int]:
    i, j = np.unravel_index(int(np.argmax(a)), a.shape)
    return int(i), int(j)


def _polygon_violation(ctx: _Ctx, inset: bool) -> tuple[np.ndarray, np.ndarray]:
    """(4,K) in-polygon violation (m, max over edges, ≤ 0 inside) and plane distance."""
    poly = np.full(ctx.C.shape, -np.inf)
    plane = np.zeros(ctx.C.shape)
    stance = ctx.C
    poly[stance & (ctx.surf < 0)] = np.inf
    plane[stance & (ctx.surf < 0)] = np.inf
    for i, s in enumerate(ctx.surfaces):
        mask = stance & (ctx.surf == i)
        if not mask.any():
            continue
        p = ctx.P[mask]
        A, b = (s.inset_A, s.inset_b) if inset else (s.A, s.b)
        if A is None or b is None:
            poly[mask] = np.inf
        else:
            A = np.asarray(A, dtype=float)
            scale = np.linalg.norm(A, axis=1)
            poly[mask] = np.max((p @ A.T - np.asarray(b, dtype=float)) / scale, axis=1)
        n = np.asarray(s.normal, dtype=float)
        plane[mask] = np.abs(p @ n - float(s.offset))
    return poly, plane


def _check_stance_surface(ctx: _Ctx) -> list[Check]:
    out = []
    poly, plane = _polygon_violation(ctx, inset=False)
    viol = np.where(ctx.C, np.maximum(np.maximum(poly, 0.0), plane), -np.inf)
    out.append(_stance_check(ctx, "stance_on_surface", viol, poly, plane, SURFACE_TOL_M))
    ipoly, _ = _polygon_violation(ctx, inset=True)
    iviol = np.where(ctx.C, np.maximum(np.maximum(ipoly, 0.0), plane), -np.inf)
    out.append(_stance_check(ctx, "stance_in_inset", iviol, ipoly, plane, INSET_TOL_M))
    return out


def _stance_check(ctx: _Ctx, name: str, viol: np.ndarray, poly: np.ndarray,
                  plane: np.ndarray, tol: float) -> Check:
    if not ctx.C.any():
        return Check(name, True, 0.0, tol, "m", name not in _SOFT, "no stance knot")
    li, k = _argmax2(viol)
    worst = float(viol[li, k])
    fi = int(ctx.match[li, k])
    step = ctx.steps[li][fi] if fi >= 0 else None
    sname = ctx.surfaces[ctx.surf[li, k]].id if ctx.surf[li, k] >= 0 else "none"
    what = "outside the inset" if name == "stance_in_inset" else "outside the polygon"
    detail = (f"{ctx.at(k, li)} footstep {step.index if step else '?'} on {sname!r}: "
              f"{what} by {_fmt(max(float(poly[li, k]), 0.0))} m, "
              f"{_fmt(float(plane[li, k]))} m from the plane")
    return Check(name, bool(worst <= tol), worst, tol, "m", name not in _SOFT, detail)


def _check_foot_fixed(ctx: _Ctx) -> Check:
    tol = FOOT_FIXED_TOL_M
    if not ctx.C.any():
        return Check("stance_foot_fixed", True, 0.0, tol, "m", True, "no stance knot")
    pos = np.zeros_like(ctx.P)
    for li, fs in enumerate(ctx.steps):
        if fs:
            allpos = np.array([f.position for f in fs], dtype=float)
            pos[li] = allpos[np.maximum(ctx.match[li], 0)]
    off = np.where(ctx.C & (ctx.match >= 0), np.linalg.norm(ctx.P - pos, axis=2), -np.inf)
    off = np.where(ctx.C & (ctx.match < 0), np.inf, off)
    same = ctx.C[:, 1:] & ctx.C[:, :-1] & (ctx.match[:, 1:] == ctx.match[:, :-1])
    move = np.where(same, np.linalg.norm(ctx.P[:, 1:] - ctx.P[:, :-1], axis=2), -np.inf)
    lo, ko = _argmax2(off)
    if move.size and move.max() > off.max():
        lm, km = _argmax2(move)
        worst = float(move[lm, km])
        step = ctx.steps[lm][ctx.match[lm, km]]
        detail = (f"{ctx.at(km + 1, lm)} moved {_fmt(worst)} m since the previous knot "
                  f"on footstep {step.index}")
    else:
        worst = float(off[lo, ko])
        fi = int(ctx.match[lo, ko])
        detail = (f"{ctx.at(ko, lo)} is {_fmt(worst)} m from footstep "
                  f"{ctx.steps[lo][fi].index if fi >= 0 else '(none)'}")
    worst = max(worst, 0.0)
    return Check("stance_foot_fixed", bool(worst <= tol), worst, tol, "m", True, detail)


def _kinematics_arrays(ctx: _Ctx) -> tuple[np.ndarray, ...]:
    """(4,K,3) feet rel. CoM (base axes); (4,K) IK error, limit excess, torque ratio; (4,K,3) τ.

    One batched IK per leg (:meth:`Robot.leg_ik_batch`, the same damped least squares
    as :meth:`Robot.leg_ik` on every knot at once, from the nominal angles, solved to
    ``IK_SOLVE_TOL_M`` so that the result does not depend on the starting point), then
    forward kinematics and Jacobians at the solutions, batched too.
    """
    robot = ctx.robot
    rel = _to_base(ctx, ctx.P - ctx.com[None])  # (4,K,3) foot rel. CoM, base axes
    f_base = _to_base(ctx, ctx.F)
    lower = np.asarray(robot.joint_lower_rad, dtype=float)
    upper = np.asarray(robot.joint_upper_rad, dtype=float)
    tau_max = np.asarray(robot.torque_limits_nm, dtype=float)
    limit = np.where(tau_max > 0, tau_max, np.inf)  # an effort limit of 0 means none
    err = np.zeros(ctx.C.shape)
    lim = np.zeros(ctx.C.shape)
    ratio = np.zeros(ctx.C.shape)
    tau_at = np.zeros(ctx.C.shape + (3,))
    for li, leg in enumerate(LEGS):
        # leg_ik_batch falls back to the nominal angles, a seed grid and bounded least squares
        q, _ = robot.leg_ik_batch(leg, rel[li], tol_m=IK_SOLVE_TOL_M)
        # the error is recomputed by forward kinematics, not taken from the IK
        err[li] = np.linalg.norm(robot.foot_positions(leg, q) - rel[li], axis=1)
        lim[li] = np.maximum(0.0, np.maximum(np.max(lower[li] - q, axis=1),
                                             np.max(q - upper[li], axis=1)))
        f = f_base[li]
        loaded = np.any(f != 0.0, axis=1)
        if loaded.any():
            jac = robot.leg_jacobians(leg, q[loaded])
            tau = np.einsum("kij,ki->kj", jac, f[loaded])  # Jᵀ f
            tau_at[li, loaded] = tau
            ratio[li, loaded] = np.max(np.abs(tau) / limit[li], axis=1)
    return rel, err, lim, ratio, tau_at


def _check_kinematics(ctx: _Ctx) -> list[Check]:
    tau_max = np.asarray(ctx.robot.torque_limits_nm, dtype=float)
    limit = np.where(tau_max > 0, tau_max, np.inf)
    rel, err, lim, ratio, tau_at = _kinematics_arrays(ctx)
    out = []
    li, k = _argmax2(err)
    out.append(Check("kinematics_ik", bool(err[li, k] <= IK_TOL_M), float(err[li, k]), IK_TOL_M,
                     "m", True, f"{ctx.at(k, li)}: foot at {_vec(rel[li, k])} m from the CoM "
                     f"(base axes), IK error {_fmt(float(err[li, k]))} m"))
    li, k = _argmax2(lim)
    out.append(Check("joint_limits", bool(lim[li, k] <= JOINT_LIMIT_TOL_RAD), float(lim[li, k]),
                     JOINT_LIMIT_TOL_RAD, "rad", True, ctx.at(k, li)))
    li, k = _argmax2(ratio)
    j = int(np.argmax(np.abs(tau_at[li, k]) / limit[li]))
    out.append(Check("joint_torque", bool(ratio[li, k] <= TORQUE_RATIO_TOL), float(ratio[li, k]),
                     TORQUE_RATIO_TOL, "ratio", True,
                     f"{ctx.at(k, li)} joint {j}: |τ| = {abs(tau_at[li, k, j]):.4g} N·m, "
                     f"limit {tau_max[li, j]:.4g} N·m"))
    return out


def _vec(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:.3f}" for x in v) + ")"


def _check_dynamics(ctx: _Ctx) -> list[Check]:
    g = np.array([0.0, 0.0, -GRAVITY_MPS2])
    total = ctx.F.sum(axis=0)
    res = np.linalg.norm(ctx.m * (ctx.acc - g) - total, axis=1)
    k = int(np.argmax(res))
    tol = NEWTON_TOL_REL * ctx.mg
    out = [Check("newton_residual", bool(res[k] <= tol), float(res[k]), tol, "N", True,
                 f"{ctx.at(k)}: m(a − g) = {_vec(ctx.m * (ctx.acc[k] - g))} N, "
                 f"Σf = {_vec(total[k])} N")]
    moment = np.cross(ctx.P - ctx.com[None], ctx.F).sum(axis=0)
    ares = np.linalg.norm(ctx.Ldot - moment, axis=1)
    k = int(np.argmax(ares))
    atol = ANGULAR_TOL_REL * ctx.mg * float(ctx.robot.leg_length_m)
    out.append(Check("angular_momentum_residual", bool(ares[k] <= atol), float(ares[k]), atol,
                     "N·m", True, f"{ctx.at(k)}: Ldot = {_vec(ctx.Ldot[k])} N·m, "
                     f"Σ(p − r)×f = {_vec(moment[k])} N·m"))
    if ctx.K < 2:
        out.append(Check("integration_consistency", True, 0.0, 1.0, "ratio", True, "one knot"))
        return out
    dt = ctx.dt
    ep = np.linalg.norm(ctx.com[1:] - ctx.com[:-1] - dt * ctx.vel[:-1]
                        - 0.5 * dt * dt * ctx.acc[:-1], axis=1)
    ev = np.linalg.norm(ctx.vel[1:] - ctx.vel[:-1] - dt * ctx.acc[:-1], axis=1)
    eL = np.linalg.norm(ctx.L[1:] - ctx.L[:-1] - dt * ctx.Ldot[:-1], axis=1)
    norm = np.stack([ep / INTEGRATION_TOL_POS_M, ev / INTEGRATION_TOL_VEL_MPS,
                     eL / INTEGRATION_TOL_L_NMS])
    which, k = _argmax2(norm)
    worst = float(norm[which, k])
    label = ("position", "velocity", "angular momentum")[which]
    out.append(Check("integration_consistency", bool(worst <= 1.0), worst, 1.0, "ratio", True,
                     f"worst {label} between knots {k} and {k + 1} (t={ctx.t[k]:.2f} s); "
                     f"max errors {ep.max():.3g} m, {ev.max():.3g} m/s, {eL.max():.3g} N·m·s "
                     f"(tolerances {INTEGRATION_TOL_POS_M:g}, {INTEGRATION_TOL_VEL_MPS:g}, "
                     f"{INTEGRATION_TOL_L_NMS:g})"))
    return out


def _stance_normals(ctx: _Ctx) -> tuple[np.ndarray, np.ndarray]:
    """(4,K,3) normals and (4,K) friction of the stance surfaces (nan where none)."""
    N = np.full(ctx.P.shape, np.nan)
    mu = np.full(ctx.C.shape, np.nan)
    for i, s in enumerate(ctx.surfaces):
        mask = ctx.C & (ctx.surf == i)
        N[mask] = np.asarray(s.normal, dtype=float)
        mu[mask] = float(s.friction)
    return N, mu


def _check_forces(ctx: _Ctx) -> list[Check]:
    N, mu = _stance_normals(ctx)
    tol = FRICTION_TOL_REL * ctx.mg
    if ctx.C.any():
        fn = np.einsum("lki,lki->lk", ctx.F, N)
        ft = np.linalg.norm(ctx.F - fn[..., None] * N, axis=2)
        viol = np.maximum(ft - mu * fn, -fn)
        viol = np.where(np.isnan(viol), np.inf, viol)
        viol = np.where(ctx.C, viol, -np.inf)
        margin = np.where(ctx.C, (mu * fn - ft) / np.sqrt(1.0 + mu * mu), np.inf)
        margin = np.where(np.isnan(margin), -np.inf, margin)
        li, k = _argmax2(viol)
        lm, km = _argmax2(-margin)
        worst = float(viol[li, k])
        cone = Check("friction_cone", bool(worst <= tol), worst, tol, "N", True,
                     f"{ctx.at(k, li)}: f_n = {_fmt(float(fn[li, k]))} N, |f_t| = "
                     f"{_fmt(float(ft[li, k]))} N, μ = {_fmt(float(mu[li, k]))}; min margin "
                     f"(μf_n − |f_t|)/√(1+μ²) = {_fmt(float(margin[lm, km]))} N at "
                     f"{ctx.at(km, lm)}")
    else:
        cone = Check("friction_cone", True, 0.0, tol, "N", True, "no stance knot")
    swing = np.where(~ctx.C, np.linalg.norm(ctx.F, axis=2), 0.0)
    li, k = _argmax2(swing)
    stol = SWING_FORCE_TOL_REL * ctx.mg
    sw = Check("swing_force_zero", bool(swing[li, k] <= stol), float(swing[li, k]), stol, "N",
               True, f"{ctx.at(k, li)}: |f| = {_fmt(float(swing[li, k]))} N"
               if (~ctx.C).any() else "no swing knot")
    return [cone, sw]


def _plane_height(s: Surface, xy: np.ndarray) -> np.ndarray:
    n = np.asarray(s.normal, dtype=float)
    return (float(s.offset) - xy[..., 0] * n[0] - xy[..., 1] * n[1]) / n[2]


def _over(s: Surface, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mask of points (…,2) strictly inside the surface seen from above, and plane heights."""
    h = _plane_height(s, xy)
    q = np.concatenate([xy, h[..., None]], axis=-1)
    A = np.asarray(s.A, dtype=float)
    A = A / np.linalg.norm(A, axis=1, keepdims=True)
    b = np.asarray(s.b, dtype=float) / np.linalg.norm(np.asarray(s.A, dtype=float), axis=1)
    inside = np.all(q @ A.T - b < -OVER_SURFACE_INSET_M, axis=-1)
    return inside, h


def _check_terrain(ctx: _Ctx) -> list[Check]:
    xy = ctx.P[..., :2]
    pen = np.full(ctx.C.shape, -np.inf)
    who = np.full(ctx.C.shape, -1, dtype=int)
    for i, s in enumerate(ctx.surfaces):
        inside, h = _over(s, xy)
        inside &= ~(ctx.C & (ctx.surf == i))
        d = np.where(inside, h - ctx.P[..., 2], -np.inf)
        better = d > pen
        pen = np.where(better, d, pen)
        who = np.where(better, i, who)
    li, k = _argmax2(pen)
    worst = max(float(pen[li, k]), 0.0)
    if worst > 0:
        detail = (f"{ctx.at(k, li)}: {_fmt(worst)} m below surface "
                  f"{ctx.surfaces[who[li, k]].id!r}")
    else:
        detail = "no foot below a surface"
    out = [Check("terrain_penetration", bool(worst <= PENETRATION_TOL_M), worst,
                 PENETRATION_TOL_M, "m", True, detail)]
    # swing clearance at the middle knot of every swing
    worst_c, detail_c, n_sw = np.inf, "no swing", 0
    for li in range(4):
        swing = ~ctx.C[li]
        k = 0
        while k < ctx.K:
            if not swing[k]:
                k += 1
                continue
            start = k
            while k < ctx.K and swing[k]:
                k += 1
            mid = start + (k - start) // 2
            n_sw += 1
            p = ctx.P[li, mid]
            ground = ctx.terrain.height_at(float(p[0]), float(p[1]))
            if ground is None:
                continue
            c = float(p[2]) - float(ground)
            if c < worst_c:
                worst_c = c
                detail_c = (f"{ctx.at(mid, li)} (middle of the swing of knots {start}–"
                            f"{k - 1}): {_fmt(c)} m above the terrain")
    if n_sw and not math.isfinite(worst_c):
        detail_c = f"{n_sw} swings, none over a surface at mid-swing"
    out.append(Check("swing_clearance", bool(worst_c >= SWING_CLEARANCE_M), float(worst_c),
                     SWING_CLEARANCE_M, "m", False, detail_c))
    return out


def _top_height(ctx: _Ctx, xy: np.ndarray) -> np.ndarray:
    """(n,) height of the highest surface strictly over each point (n,2), −inf where none."""
    top = np.full(xy.shape[0], -np.inf)
    for s in ctx.surfaces:
        inside, h = _over(s, xy)
        top = np.where(inside, np.maximum(top, h), top)
    return top


def _check_swing_path(ctx: _Ctx) -> Check:
    """The straight path between consecutive knots of a swinging foot stays above the terrain.

    All segments' sample points are stacked (leg-major, then knot, then along the
    segment) and tested against the surfaces at once; the worst is the first deepest point
    in that order, as a loop over legs, knots and samples would find it.
    """
    worst, detail = 0.0, "no swing"
    if ctx.K < 2:
        return Check("swing_path", True, worst, PENETRATION_TOL_M, "m", True, detail)
    seg = ~(ctx.C[:, :-1] & ctx.C[:, 1:])  # (4, K-1): a swinging foot at either end
    legs, knots = np.nonzero(seg)
    n_seg = int(legs.size)
    if n_seg:
        a = ctx.P[legs, knots]
        b = ctx.P[legs, knots + 1]
        length = np.linalg.norm(b - a, axis=1)
        counts = np.array([max(2, int(math.ceil(float(x) / SWING_PATH_STEP_M)) + 1)
                           for x in length])
        lin = {int(c): np.linspace(0.0, 1.0, int(c)) for c in np.unique(counts)}
        sv = np.concatenate([lin[int(c)] for c in counts])
        owner = np.repeat(np.arange(n_seg), counts)
        pts = a[owner] + sv[:, None] * (b - a)[owner]
        depth = _top_height(ctx, pts[:, :2]) - pts[:, 2]
        i = int(np.argmax(depth))
        if depth[i] > worst:
            worst = float(depth[i])
            li, k = int(legs[owner[i]]), int(knots[owner[i]])
            detail = (f"{ctx.at(k, li)}: the path to knot {k + 1} passes {_fmt(worst)} m below the "
                      f"terrain at ({pts[i, 0]:.3f}, {pts[i, 1]:.3f}) m")
    if n_seg and worst <= SWING_PATH_EPS_M:
        detail = f"{n_seg} swing segments, none below the terrain"
    return Check("swing_path", bool(worst <= PENETRATION_TOL_M), worst, PENETRATION_TOL_M, "m", True, detail)


def _check_body_rotation(ctx: _Ctx) -> Check:
    """The plan's angular momentum against the composite rigid body turning with its orientation."""
    from scipy.spatial.transform import Rotation

    inertia_b = np.asarray(ctx.robot.inertia_kgm2, dtype=float)
    tol = BODY_ROTATION_TOL_RAD_S * float(np.max(np.linalg.eigvalsh(inertia_b)))
    if ctx.K < 2:
        return Check("body_rotation", True, 0.0, tol, "N·m·s", True, "one knot")
    idx = np.arange(ctx.K)
    nxt, prv = np.minimum(idx + 1, ctx.K - 1), np.maximum(idx - 1, 0)
    rel = Rotation.from_matrix(ctx.R[nxt]) * Rotation.from_matrix(ctx.R[prv]).inv()
    omega = rel.as_rotvec() / (ctx.t[nxt] - ctx.t[prv])[:, None]
    state = ctx.plan.start.get("state") if isinstance(ctx.plan.start, dict) else None
    measured = state.get("angular_velocity_rad_s") if isinstance(state, dict) else None
    if isinstance(measured, list) and len(measured) == 3 and all(isinstance(v, (int, float)) for v in measured):
        # knot 0 of a plan from a state is the state: its rate is the state's angular velocity, not
        # the one-sided difference to knot 1 (a state cut where the sway's rate reverses has the
        # average of the rates on both sides, which no first step continues)
        omega[0] = np.asarray(measured, float)
    body = np.einsum("kij,jl,kml,km->ki", ctx.R, inertia_b, ctx.R, omega)  # R I Rᵀ ω
    err = np.abs(ctx.L - body)
    k, j = _argmax2(err)
    worst = float(err[k, j])
    return Check("body_rotation", bool(worst <= tol), worst, tol, "N·m·s", True,
                 f"{ctx.at(k)}: L = {_vec(ctx.L[k])} N·m·s, I ω = {_vec(body[k])} N·m·s "
                 f"(ω = {_vec(omega[k])} rad/s)")


def _equilibrium_margins(ctx: _Ctx) -> tuple[np.ndarray, list[str], np.ndarray, np.ndarray]:
    """(K,) dynamic LP margins (N), their notes, the (K,) standing-still mask and static margins.

    Knots on the same contact set (same feet, normals and friction) are solved together
    by :func:`~planner.equilibrium.dynamic_equilibrium_margins`: the robust LPs of
    :func:`~planner.equilibrium.dynamic_equilibrium`, knot by knot, the later ones by
    dual simplex from an earlier optimal basis (an optimum checked as such, else HiGHS).
    Identical LPs (a still body on the same feet) are solved once.
    """
    N, mu = _stance_normals(ctx)
    g = np.array([0.0, 0.0, -GRAVITY_MPS2])
    ftol = FREE_FLIGHT_TOL_REL * ctx.mg
    atol = ANGULAR_TOL_REL * ctx.mg * float(ctx.robot.leg_length_m)  # Ldot in free flight
    margins = np.full(ctx.K, np.inf)
    notes: list[str] = [""] * ctx.K
    still = ((np.linalg.norm(ctx.vel, axis=1) < STILL_VEL_MPS)
             & (np.linalg.norm(ctx.acc, axis=1) < STILL_ACC_MPS2))
    smargins = np.full(ctx.K, np.inf)
    stance = ctx.C.T  # (K,4)
    # per knot: the stance feet's positions, normals and friction (zeros elsewhere) and
    # which feet they are: equal rows <=> the same contact set
    cset_rows = np.concatenate([
        np.where(stance[..., None], ctx.P.transpose(1, 0, 2), 0.0).reshape(ctx.K, 12),
        np.where(stance[..., None], N.transpose(1, 0, 2), 0.0).reshape(ctx.K, 12),
        np.where(stance, mu.T, 0.0), stance.astype(float)], axis=1)
    surfaced = np.all(~stance | (np.all(np.isfinite(N), axis=2).T & np.isfinite(mu.T)), axis=1)
    lp_rows = np.concatenate([ctx.com, ctx.acc, ctx.Ldot], axis=1)
    free_res = ctx.m * np.linalg.norm(ctx.acc - g, axis=1)
    free_ok = (free_res <= ftol) & (np.linalg.norm(ctx.Ldot, axis=1) <= atol)
    # contact set -> (its arrays, {LP key: knots}, {static LP key: knots})
    groups: dict[bytes, tuple[tuple[np.ndarray, ...], dict[bytes, list[int]],
                              dict[bytes, list[int]]]] = {}
    n_stance = stance.sum(axis=1)
    for k in range(ctx.K):
        if n_stance[k] == 0:
            margins[k] = 0.0 if free_ok[k] else -np.inf
            notes[k] = ("no stance foot, free flight" if free_ok[k] else
                        f"no stance foot but m|a − g| = {free_res[k]:.3g} N")
            continue
        if not surfaced[k]:
            margins[k] = -np.inf
            notes[k] = "a stance foot has no surface"
            continue
        cset = cset_rows[k].tobytes()
        if cset not in groups:
            legs = np.nonzero(stance[k])[0]
            groups[cset] = ((ctx.P[legs, k], N[legs, k], mu[legs, k]), {}, {})
        _, dyn, sta = groups[cset]
        dyn.setdefault(lp_rows[k].tobytes(), []).append(k)
        if still[k]:
            sta.setdefault(ctx.com[k].tobytes(), []).append(k)
    for (pos, nrm, fr), dyn, sta in groups.values():
        for lps, static, out in ((dyn, False, margins), (sta, True, smargins)):
            if not lps:
                continue
            first = np.array([knots[0] for knots in lps.values()])
            try:
                z = np.zeros((first.size, 3))
                m = dynamic_equilibrium_margins(
                    pos, nrm, fr, ctx.m, ctx.com[first], z if static else ctx.acc[first],
                    edges=EQUILIBRIUM_CONE_EDGES,
                    angular_momentum_rates=z if static else ctx.Ldot[first])
                for knots, mk in zip(lps.values(), m, strict=True):
                    out[knots] = float(mk)
            except InvalidInputError as exc:
                for knots in lps.values():
                    out[knots] = -np.inf
                    if not static:
                        for k in knots:
                            notes[k] = f"LP refused the input: {exc}"
    return margins, notes, still, smargins


def _check_equilibrium(ctx: _Ctx) -> list[Check]:
    tol = -EQUILIBRIUM_TOL_REL * ctx.mg
    margins, notes, still, smargins = _equilibrium_margins(ctx)
    margins = np.where(np.isnan(margins), -np.inf, margins)
    k = int(np.argmin(margins))
    legs_txt = "+".join(LEGS[i] for i in np.nonzero(ctx.C[:, k])[0]) or "none"
    out = [Check("dynamic_equilibrium", bool(margins[k] >= tol), float(margins[k]), tol, "N",
                 True, f"{ctx.at(k)} stance {legs_txt}: margin {_fmt(float(margins[k]))} N"
                 + (f" ({notes[k]})" if notes[k] else ""))]
    if still.any():
        smargins = np.where(np.isnan(smargins), -np.inf, smargins)
        ks = int(np.argmin(smargins))
        out.append(Check("static_margin", bool(smargins[ks] >= tol), float(smargins[ks]), tol,
                         "N", False, f"{ctx.at(ks)} (standing still, {int(still.sum())} knots)"))
    else:
        out.append(Check("static_margin", True, float("nan"), tol, "N", False,
                         "never standing still"))
    return out


def _check_timing(ctx: _Ctx) -> Check:
    problems: list[str] = []
    slack = ctx.dt * (1.0 - 1e-6)
    t = ctx.t
    eps = _TIME_EPS_S
    for li, leg in enumerate(LEGS):
        fs = ctx.steps[li]
        idx = [f.index for f in fs]
        if idx != list(range(len(fs))):
            problems.append(f"leg {leg} footstep indices {idx}, expected 0..{len(fs) - 1}")
        airborne = not _start_stance(ctx.plan)[li]  # a plan from a state with this foot in swing
        if fs and airborne and fs[0].touchdown <= eps:
            problems.append(f"leg {leg} footstep {fs[0].index} touchdown {fs[0].touchdown:g} s: the foot is in "
                            "swing at the start, it lands later")
        if fs and not airborne and abs(fs[0].touchdown) > eps:
            problems.append(f"leg {leg} footstep {fs[0].index} (initial stance) touchdown "
                            f"{fs[0].touchdown:g} s, expected 0")
        core = np.zeros(ctx.K, dtype=bool)
        wide = np.zeros(ctx.K, dtype=bool)
        for i, f in enumerate(fs):
            lo = np.inf if f.liftoff is None else f.liftoff
            if lo <= f.touchdown + eps:
                problems.append(f"leg {leg} footstep {f.index}: liftoff {lo:g} s not after "
                                f"touchdown {f.touchdown:g} s")
            if i > 0:
                prev = fs[i - 1]
                if prev.liftoff is None:
                    problems.append(f"leg {leg} footstep {f.index} follows footstep "
                                    f"{prev.index} that never lifts off")
                elif f.touchdown < prev.liftoff - eps:
                    problems.append(f"leg {leg} footstep {f.index}: touchdown {f.touchdown:g} s "
                                    f"before the liftoff {prev.liftoff:g} s of footstep "
                                    f"{prev.index}")
            core |= (t >= f.touchdown + slack) & (t <= lo - slack)
            wide |= (t >= f.touchdown - slack) & (t <= lo + slack)
        c = ctx.C[li]
        for k in np.nonzero(core & ~c)[0][:1]:
            n = int((core & ~c).sum())
            problems.append(f"{ctx.at(int(k), li)} on a foothold but not in contact "
                            f"({n} knots)")
        for k in np.nonzero(~wide & c)[0][:1]:
            n = int((~wide & c).sum())
            problems.append(f"{ctx.at(int(k), li)} in contact outside every foothold "
                            f"({n} knots)")
    return Check("timing", not problems, float(len(problems)), 0.0, "violations", True,
                 "; ".join(problems[:3]) + (f"; … {len(problems) - 3} more"
                                            if len(problems) > 3 else ""))


def _start_stance(plan: Plan) -> list[bool]:
    """Per leg: in stance at the start (every leg, unless the plan starts from a state)."""
    state = plan.start.get("state") if isinstance(plan.start, dict) else None
    if isinstance(state, dict) and isinstance(state.get("in_stance"), list) and len(state["in_stance"]) == 4:
        return [bool(b) for b in state["in_stance"]]
    return [True] * 4


def _check_start_state(ctx: _Ctx) -> Check:
    """The first knot equals the state the plan starts from (``start["state"]``)."""
    state = ctx.plan.start.get("state") if isinstance(ctx.plan.start, dict) else None
    if state is None:
        return Check("start_state", True, 0.0, START_STATE_TOL, "m, m/s, rad, N·m·s", True,
                     "no start state: the plan starts at rest")
    try:
        want = {
            "CoM": np.asarray(state["com_m"], float), "CoM velocity": np.asarray(state["com_velocity_m_s"], float),
            "orientation": np.asarray(state["rpy_rad"], float),
            "angular momentum": np.asarray(state["angular_momentum_nms"], float),
            "feet": np.asarray(state["feet_m"], float).reshape(4, 3),
        }
        stance = [bool(b) for b in state["in_stance"]]
    except (KeyError, TypeError, ValueError):
        return Check("start_state", False, float("nan"), START_STATE_TOL, "m, m/s, rad, N·m·s", True,
                     "start.state is malformed")
    rpy0 = ctx.plan.trajectory.orientation_rpy()[0] if ctx.plan.trajectory is not None else np.zeros(3)
    d_rpy = np.asarray(rpy0, float) - want["orientation"]
    d_rpy[2] = (d_rpy[2] + math.pi) % (2 * math.pi) - math.pi
    got = {"CoM": ctx.com[0] - want["CoM"], "CoM velocity": ctx.vel[0] - want["CoM velocity"],
           "orientation": d_rpy, "angular momentum": ctx.L[0] - want["angular momentum"],
           "feet": ctx.P[:, 0, :] - want["feet"]}
    errs = {name: float(np.max(np.abs(v))) for name, v in got.items()}
    worst_name = max(errs, key=lambda n: errs[n])
    bad_contact = [LEGS[i] for i in range(4) if bool(ctx.C[i, 0]) != stance[i]]
    ok = errs[worst_name] <= START_STATE_TOL and not bad_contact
    detail = f"worst: {worst_name} off by {errs[worst_name]:.3g}"
    if bad_contact:
        detail += f"; contact at knot 0 differs from the state for {'+'.join(bad_contact)}"
    return Check("start_state", ok, errs[worst_name], START_STATE_TOL, "m, m/s, rad, N·m·s", True, detail)


def _check_gait(ctx: _Ctx) -> Check:
    gait = ctx.plan.gait.strip().lower()
    swing = ~ctx.C  # (4,K)
    n_sw = swing.sum(axis=0)
    if gait == "walk":
        bad = n_sw > 1
        rule = "at most one leg in swing"
    elif gait == "trot":
        diag1 = swing[0] & swing[3] & ~swing[1] & ~swing[2]
        diag2 = swing[1] & swing[2] & ~swing[0] & ~swing[3]
        bad = ~((n_sw == 0) | diag1 | diag2)
        rule = "no leg or a diagonal pair (LF+RH, RF+LH) in swing"
    elif gait == "free":
        bad = (n_sw > 2) | ((4 - n_sw) < 2)
        rule = "at most two legs in swing, at least two in stance"
    else:
        return Check("gait_pattern", True, 0.0, 0.0, "knots", True,
                     f"no rule for gait {ctx.plan.gait!r}")
    if bad.any():
        k = int(np.nonzero(bad)[0][0])
        legs = "+".join(LEGS[i] for i in np.nonzero(swing[:, k])[0]) or "none"
        detail = f"{gait}: {rule}; first at {ctx.at(k)} swing {legs}"
    else:
        detail = f"{gait}: {rule}"
    return Check("gait_pattern", not bad.any(), float(bad.sum()), 0.0, "knots", True, detail)


def _check_goal(ctx: _Ctx) -> Check:
    goal = ctx.plan.goal or {}
    xy = goal.get("xy") if isinstance(goal, dict) else None
    try:
        gxy = np.asarray(xy, dtype=float).reshape(2)
    except (TypeError, ValueError):
        return Check("goal_reached", True, float("nan"), GOAL_TOL_M, "m", False, "no goal xy")
    d = float(np.linalg.norm(ctx.com[-1, :2] - gxy))
    return Check("goal_reached", bool(d <= GOAL_TOL_M), d, GOAL_TOL_M, "m", False,
                 f"final CoM xy {_vec(ctx.com[-1, :2])} m, goal {_vec(gxy)} m")


# ---- entry points ----------------------------------------------------------------------
def verify(plan: Plan, terrain: Terrain, robot: Robot) -> Verification:
    """Check ``plan`` against exact physics on ``terrain`` with the URDF ``robot``.

    Returns a :class:`~planner.plan.Verification` with one check per name in
    :data:`CHECK_NAMES` (see the module docstring for each rule and tolerance);
    ``passed`` is True when every hard check passes. Never raises on a bad plan:
    a plan whose structure prevents checking fails ``plan_structure`` and the
    other checks are reported as not run.
    """
    problems, fatal = _structure(plan, terrain, robot)
    structure = Check("plan_structure", not problems, float(len(problems)), 0.0, "problems",
                      True, "; ".join(problems[:4]) + (f"; … {len(problems) - 4} more"
                                                       if len(problems) > 4 else ""))
    if fatal is not None:
        rest = tuple(Check(n, False, float("nan"), float("nan"), "", n not in _SOFT,
                           f"not run: {fatal}") for n in CHECK_NAMES[1:])
        return Verification(passed=False, checks=(structure, *rest))
    ctx = _build_ctx(plan, terrain, robot)
    checks: list[Check] = [structure, _check_start_state(ctx)]
    checks += _check_stance_surface(ctx)
    checks.append(_check_foot_fixed(ctx))
    checks += _check_kinematics(ctx)
    checks += _check_dynamics(ctx)
    checks += _check_forces(ctx)
    checks += _check_terrain(ctx)
    checks.append(_check_swing_path(ctx))
    checks.append(_check_body_rotation(ctx))
    checks += _check_equilibrium(ctx)
    checks.append(_check_timing(ctx))
    checks.append(_check_gait(ctx))
    checks.append(_check_goal(ctx))
    order = {n: i for i, n in enumerate(CHECK_NAMES)}
    checks.sort(key=lambda c: order[c.name])
    assert [c.name for c in checks] == list(CHECK_NAMES)
    passed = all(c.passed for c in checks if c.hard)
    return Verification(passed=passed, checks=tuple(checks))


def format_report(v: Verification) -> str:
    """An aligned text table of a verification: check, hard/soft, PASS/FAIL, worst, ..."""
    rows = [("check", "kind", "result", "worst", "tolerance", "unit", "detail")]
    for c in v.checks:
        rows.append((c.name, "hard" if c.hard else "soft",
                     "pass" if c.passed else ("FAIL" if c.hard else "warn"),
                     _num(c.worst), _num(c.tolerance), c.unit, c.detail))
    widths = [max(len(r[i]) for r in rows) for i in range(6)]
    lines = []
    for r in rows:
        cells = [r[0].ljust(widths[0]), r[1].ljust(widths[1]), r[2].ljust(widths[2]),
                 r[3].rjust(widths[3]), r[4].rjust(widths[4]), r[5].ljust(widths[5]), r[6]]
        lines.append("  ".join(cells).rstrip())
    lines.insert(1, "-" * max(len(line) for line in lines))
    failed = [c.name for c in v.failed()]
    lines.append("verification: " + ("PASSED" if v.passed else
                                      "FAILED (" + ", ".join(failed) + ")"))
    return "\n".join(lines)


def _num(x: float) -> str:
    if isinstance(x, float) and math.isnan(x):
        return "-"
    return f"{x:.4g}"

