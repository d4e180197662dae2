"""Tests of the independent verifier (planner/verify.py).

Plans are made by hand here, with numpy only: a CoM moved by bang-bang
accelerations integrated exactly as the plan contract says, feet on the
nominal stance, swings on a parabola, and contact forces solved at every knot
(minimum-norm least squares) so that Newton's law and the moment balance hold
exactly. Such a plan must pass every hard check; then one thing at a time is
broken and exactly the check that names it must fail.
"""

from __future__ import annotations

import copy
import json
import math
import time
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from planner.errors import PlanFileError
from planner.plan import LEGS, Footstep, Plan, Trajectory, load_plan, plan_from_dict
from planner.robot import load_robot
from planner.terrain import load_terrain
from planner.verify import CHECK_NAMES, Report, format_report, verify

G = np.array([0.0, 0.0, -9.81])
DT = 0.05


# ---- hand-made plans ---------------------------------------------------------------------
def rz(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def solve_forces(mass, com, acc, ldot, feet, contact, fixed=None):
    """(4,K,3) forces solving Σf = m(a − g), Σ(p − r)×f = Ldot exactly at every knot.

    Weighted minimum norm, reweighted by the normal loads so that the tangential
    forces follow the normal ones (a plain minimum norm overloads light feet).

    ``fixed`` maps (leg index, knot) to a force imposed on that foot; the
    stance feet balance the rest.
    """
    fixed = fixed or {}
    K = com.shape[0]
    F = np.zeros((4, K, 3))
    for k in range(K):
        legs = [i for i in range(4) if contact[i, k]]
        force = mass * (acc[k] - G)
        moment = ldot[k].copy()
        for (i, kk), f in fixed.items():
            if kk == k:
                F[i, k] = f
                force = force - f
                moment = moment - np.cross(feet[i, k] - com[k], f)
        legs = [i for i in legs if (i, k) not in fixed]
        if not legs:
            continue
        A = np.zeros((6, 3 * len(legs)))
        for j, i in enumerate(legs):
            d = feet[i, k] - com[k]
            A[:3, 3 * j:3 * j + 3] = np.eye(3)
            A[3:, 3 * j:3 * j + 3] = np.array([[0, -d[2], d[1]], [d[2], 0, -d[0]],
                                               [-d[1], d[0], 0]])
        rhs = np.concatenate([force, moment])
        w = np.ones(len(legs))
        for _ in range(8):  # reweighted: each foot's share follows its normal load
            W = np.repeat(w, 3)
            x = W * (A.T @ np.linalg.lstsq((A * W) @ A.T, rhs, rcond=None)[0])
            w = np.maximum(x.reshape(-1, 3)[:, 2], 1e-3 * mass)
        F[legs, k] = x.reshape(-1, 3)
    return F


class Builder:
    """A plan made of phases: stand, CoM moves, leg swings, a vertical bounce."""

    def __init__(self, robot, terrain, yaw=0.0, xy=(0.0, 0.0), dt=DT):
        self.robot, self.terrain, self.yaw, self.dt = robot, terrain, yaw, dt
        com0 = np.array([xy[0], xy[1], robot.com_height_m])
        self.com0 = com0
        self.acc: list[np.ndarray] = []  # acceleration over interval k → k+1
        start = com0 + np.asarray(robot.nominal_feet_m) @ rz(yaw).T
        self.feet = {leg: [start[i].copy()] for i, leg in enumerate(LEGS)}
        self.contact = {leg: [True] for leg in LEGS}
        self.steps = {leg: [dict(position=start[i].copy(), touchdown=0.0, liftoff=None)]
                      for i, leg in enumerate(LEGS)}
        self.com_xy = com0[:2].copy()  # where the CoM will be once the phases so far are done

    @property
    def k(self) -> int:
        return len(self.acc)

    def _knot(self, a, moving=None):
        """Append one interval with acceleration a; moving: leg -> (position, contact)."""
        self.acc.append(np.asarray(a, dtype=float))
        moving = moving or {}
        for leg in LEGS:
            p, c = moving.get(leg, (self.feet[leg][-1], True))
            self.feet[leg].append(np.array(p, dtype=float))
            self.contact[leg].append(bool(c))

    def stand(self, n):
        for _ in range(n):
            self._knot(np.zeros(3))
        return self

    def move(self, target_xy, n=10):
        """Bang-bang CoM move to target_xy over n knots (n even)."""
        delta = np.asarray(target_xy, dtype=float) - self.com_xy
        acc = np.zeros(3)
        acc[:2] = delta / (n / 2 * self.dt) ** 2
        for i in range(n):
            self._knot(acc if i < n // 2 else -acc)
        self.com_xy = np.asarray(target_xy, dtype=float).copy()
        return self

    def swing(self, legs, step_m, n=6, height_m=None):
        """The legs lift off now, swing n knots forward (body x) and land."""
        height = 0.15 * self.robot.leg_length_m if height_m is None else height_m
        delta = rz(self.yaw) @ np.array([step_m, 0.0, 0.0])
        t_lo = self.k * self.dt
        start = {leg: self.feet[leg][-1].copy() for leg in legs}
        for leg in legs:
            self.steps[leg][-1]["liftoff"] = t_lo
        for i in range(1, n + 1):
            s = i / n
            moving = {leg: (start[leg] + s * delta + [0, 0, 4 * height * s * (1 - s)], i == n)
                      for leg in legs}
            self._knot(np.zeros(3), moving)
        for leg in legs:
            self.steps[leg].append(dict(position=start[leg] + delta,
                                        touchdown=self.k * self.dt, liftoff=None))
        return self

    def bounce(self, alpha):
        """Dip and come back: a_z = −α, −α, +4α, −α, −α (v and z return to their start)."""
        for az in (-alpha, -alpha, 4 * alpha, -alpha, -alpha):
            self._knot([0.0, 0.0, az])
        return self

    def support_centroid(self, legs):
        return np.mean([self.feet[leg][-1][:2] for leg in legs], axis=0)

    def walk_step(self, leg, step_m, frac=0.5, n_move=10, n_swing=6):
        """Move the CoM toward the centroid of the other three feet, then swing ``leg``."""
        others = [x for x in LEGS if x != leg]
        target = self.com_xy + frac * (self.support_centroid(others) - self.com_xy)
        return self.move(target, n_move).swing([leg], step_m, n_swing)

    def build(self, gait="walk", goal_xy=None) -> Plan:
        m = float(self.robot.mass_kg)
        acc = np.array(self.acc + [np.zeros(3)])
        K = acc.shape[0]
        com = np.zeros((K, 3))
        vel = np.zeros((K, 3))
        com[0] = self.com0
        for k in range(K - 1):
            com[k + 1] = com[k] + self.dt * vel[k] + 0.5 * self.dt ** 2 * acc[k]
            vel[k + 1] = vel[k] + self.dt * acc[k]
        feet = np.stack([np.array(self.feet[leg]) for leg in LEGS])
        contact = np.stack([np.array(self.contact[leg]) for leg in LEGS])
        zeros = np.zeros((K, 3))
        F = solve_forces(m, com, acc, zeros, feet, contact)
        steps = []
        for leg in LEGS:
            for i, s in enumerate(self.steps[leg]):
                p = s["position"]
                surf = self.terrain.surfaces_under(float(p[0]), float(p[1]))[0].id
                steps.append(Footstep(leg=leg, index=i, position=tuple(float(v) for v in p),
                                      yaw=self.yaw, surface=surf, touchdown=s["touchdown"],
                                      liftoff=s["liftoff"]))
        traj = Trajectory(time=self.dt * np.arange(K), com=com, com_velocity=vel,
                          com_acceleration=acc, yaw=np.full(K, self.yaw),
                          angular_momentum=zeros.copy(), angular_momentum_rate=zeros.copy(),
                          feet={leg: feet[i] for i, leg in enumerate(LEGS)},
                          contact={leg: contact[i] for i, leg in enumerate(LEGS)},
                          forces={leg: F[i] for i, leg in enumerate(LEGS)},
                          margin=np.zeros(K))
        goal = {} if goal_xy is None else {"xy": [float(v) for v in goal_xy], "yaw": self.yaw}
        return Plan(status="feasible", message="hand-made", robot_name=self.robot.name,
                    robot_mass_kg=m, gait=gait, terrain=self.terrain.name, dt=self.dt,
                    footsteps=tuple(steps), trajectory=traj, goal=goal)


def walk_plan(robot, terrain, yaw=0.0, xy=(0.0, 0.0)) -> Plan:
    """Four crawl steps (LF, RH, RF, LH) of 0.2·leg length, the CoM shifted in between."""
    b = Builder(robot, terrain, yaw=yaw, xy=xy)
    step = 0.2 * robot.leg_length_m
    offset = b.com_xy - b.support_centroid(LEGS)
    b.stand(10)
    for leg in ("LF", "RH", "RF", "LH"):
        b.walk_step(leg, step)
    b.move(b.support_centroid(LEGS) + offset, 10).stand(5)
    return b.build("walk", goal_xy=b.com_xy)


def one_step_plan(robot, terrain, com_offset_m=None) -> Plan:
    """Stand, shift the CoM, swing LF forward, stand. ``com_offset_m``: CoM placed this
    far beyond the RF–LH diagonal (towards LF, i.e. outside the support triangle)."""
    b = Builder(robot, terrain)
    b.stand(6)
    if com_offset_m is None:
        b.walk_step("LF", 0.2 * robot.leg_length_m)
    else:
        a, c = b.feet["RF"][-1][:2], b.feet["LH"][-1][:2]
        d = (c - a) / np.linalg.norm(c - a)
        n_out = np.array([-d[1], d[0]])  # normal to the diagonal
        if n_out @ (b.feet["LF"][-1][:2] - a) < 0:
            n_out = -n_out
        foot = a + ((b.com_xy - a) @ d) * d
        b.move(foot + com_offset_m * n_out, 10).swing(["LF"], 0.2 * robot.leg_length_m)
    return b.stand(6).build("walk")


def trot_plan(robot, terrain, gait="trot") -> Plan:
    """The CoM on the RF–LH diagonal, LF and RH swing together."""
    b = Builder(robot, terrain)
    mid = 0.5 * (b.feet["RF"][-1][:2] + b.feet["LH"][-1][:2])
    b.stand(4).move(mid, 6).swing(["LF", "RH"], 0.2 * robot.leg_length_m).stand(4)
    return b.build(gait)


def bounce_plan(robot, terrain, alpha) -> Plan:
    b = Builder(robot, terrain)
    return b.stand(4).bounce(alpha).stand(4).build("walk")


# ---- helpers -----------------------------------------------------------------------------
def hard_failures(v: Report) -> set[str]:
    return {c.name for c in v.checks if c.hard and not c.passed}


def check(v: Report, name: str):
    return next(c for c in v.checks if c.name == name)


def arrays(plan: Plan):
    """A deep copy of the plan and its arrays stacked (4,K,3): feet, contact, forces."""
    p = copy.deepcopy(plan)
    tr = p.trajectory
    return p, tr


def rebalanced(plan: Plan, fixed=None) -> Plan:
    """The plan with its forces re-solved for its (possibly edited) feet and contacts."""
    tr = plan.trajectory
    feet = np.stack([tr.feet[leg] for leg in LEGS])
    contact = np.stack([tr.contact[leg] for leg in LEGS])
    F = solve_forces(plan.robot_mass_kg, tr.com, tr.com_acceleration,
                     tr.angular_momentum_rate, feet, contact, fixed)
    for i, leg in enumerate(LEGS):
        tr.forces[leg][:] = F[i]
    return plan


def replace_step(plan: Plan, leg: str, index: int, **changes) -> Plan:
    steps = tuple(replace(f, **changes) if (f.leg == leg and f.index == index) else f
                  for f in plan.footsteps)
    return replace(plan, footsteps=steps)


def stance_knots(plan: Plan, leg: str, index: int) -> np.ndarray:
    f = next(s for s in plan.footsteps if s.leg == leg and s.index == index)
    t = plan.trajectory.time
    lo = np.inf if f.liftoff is None else f.liftoff
    return np.nonzero((t >= f.touchdown - 1e-9) & (t <= lo + 1e-9))[0]


def mid_swing_knot(plan: Plan, leg: str) -> int:
    c = plan.trajectory.contact[leg]
    swing = np.nonzero(~c)[0]
    return int(swing[len(swing) // 2])


# ---- fixtures ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def hyq():
    return load_robot("hyq")


@pytest.fixture(scope="module")
def go1():
    return load_robot("go1")


@pytest.fixture(scope="module")
def flat():
    return load_terrain("flat")


@pytest.fixture(scope="module")
def walk(hyq, flat):
    return walk_plan(hyq, flat)


@pytest.fixture(scope="module")
def step1(hyq, flat):
    return one_step_plan(hyq, flat)


# ---- the valid plans pass ----------------------------------------------------------------
def test_valid_walk_passes_every_check(walk, hyq, flat):
    v = verify(walk, flat, hyq)
    assert [c.name for c in v.checks] == list(CHECK_NAMES)
    assert hard_failures(v) == set(), format_report(v)
    assert v.passed
    assert all(c.passed for c in v.checks), format_report(v)  # soft ones too
    # the exact balance of the hand-made forces shows in the residuals
    assert check(v, "newton_residual").worst < 1e-9
    assert check(v, "angular_momentum_residual").worst < 1e-9
    assert check(v, "integration_consistency").worst < 1e-6
    assert check(v, "dynamic_equilibrium").worst > 0
    assert 0 < check(v, "joint_torque").worst < 1
    assert check(v, "swing_clearance").worst == pytest.approx(0.15 * hyq.leg_length_m, rel=0.05)


def test_one_step_plan_passes(step1, hyq, flat):
    v = verify(step1, flat, hyq)
    assert v.passed, format_report(v)


def test_go1_walk_with_yaw_passes(go1, flat):
    plan = walk_plan(go1, flat, yaw=0.3, xy=(0.2, 0.05))
    v = verify(plan, flat, go1)
    assert v.passed, format_report(v)
    assert check(v, "kinematics_ik").worst < 1e-3


def test_verification_is_fast(walk, hyq, flat):
    verify(walk, flat, hyq)  # warm caches (pinocchio data, HiGHS object)
    n = 5
    t0 = time.perf_counter()
    for _ in range(n):
        verify(walk, flat, hyq)
    per_plan = (time.perf_counter() - t0) / n
    assert walk.trajectory.n_knots >= 90
    assert per_plan < 0.5, f"{per_plan:.3f} s per plan of {walk.trajectory.n_knots} knots"


def test_json_round_trip_gives_the_same_verification(walk, hyq, flat, tmp_path):
    v1 = verify(walk, flat, hyq)
    data = json.loads(json.dumps(walk.to_dict()))
    v2 = verify(plan_from_dict(data), flat, hyq)
    path = walk.with_verification(v1).write(tmp_path / "plan.json")
    v3 = verify(load_plan(path), flat, hyq)
    for v in (v2, v3):
        assert v.passed == v1.passed
        for a, b in zip(v1.checks, v.checks, strict=True):
            assert (a.name, a.passed, a.hard) == (b.name, b.passed, b.hard)
            tol = a.tolerance if math.isfinite(a.tolerance) and a.tolerance > 0 else 1.0
            assert math.isclose(a.worst, b.worst, rel_tol=1e-3, abs_tol=1e-3 * tol) or (
                math.isnan(a.worst) and math.isnan(b.worst)), a.name
    loaded = load_plan(path)
    assert loaded.verification is not None
    assert [c.name for c in loaded.verification.checks] == list(CHECK_NAMES)


# ---- one violation at a time -------------------------------------------------------------
@pytest.mark.parametrize("dz", [0.01, -0.01])
def test_stance_foot_off_the_plane(walk, hyq, flat, dz):
    # RH's initial foothold and its foot, at every knot of that stance, off the floor plane
    plan, tr = arrays(walk)
    knots = stance_knots(plan, "RH", 0)
    tr.feet["RH"][knots, 2] += dz
    f = next(s for s in plan.footsteps if s.leg == "RH" and s.index == 0)
    plan = replace_step(plan, "RH", 0, position=(f.position[0], f.position[1],
                                                 f.position[2] + dz))
    v = verify(rebalanced(plan), flat, hyq)
    # below the floor, the path from the last stance knot into the swing runs under it too
    expected = {"stance_on_surface"} | ({"swing_path"} if dz < 0 else set())
    assert hard_failures(v) == expected, format_report(v)
    assert not v.passed
    c = check(v, "stance_on_surface")
    assert c.worst == pytest.approx(abs(dz), rel=1e-6)
    assert "leg RH" in c.detail


def test_stance_foot_outside_the_polygon(hyq, tmp_path):
    # a terrain whose floor ends 5 cm inside RH's foot: the foot is on the plane but outside
    b = Builder(hyq, load_terrain("flat"))
    y_edge = b.feet["RH"][0][1] + 0.05
    data = load_terrain("flat").to_dict()
    data["surfaces"][0]["vertices"] = [[-1, y_edge, 0], [2, y_edge, 0], [2, 0.6, 0],
                                       [-1, 0.6, 0]]
    data["surfaces"].append({"id": "low", "friction": 0.7,
                             "vertices": [[-1, -0.6, -0.3], [2, -0.6, -0.3],
                                          [2, y_edge, -0.3], [-1, y_edge, -0.3]]})
    data.pop("task", None)
    path = tmp_path / "cut.json"
    path.write_text(json.dumps(data))
    cut = load_terrain(path)
    plan = replace(one_step_plan(hyq, load_terrain("flat")))
    steps = tuple(replace(f, surface="floor") for f in plan.footsteps)
    v = verify(replace(plan, footsteps=steps), cut, hyq)
    assert hard_failures(v) == {"stance_on_surface"}, format_report(v)
    assert check(v, "stance_on_surface").worst == pytest.approx(0.05, abs=1e-6)


def test_stance_foot_sliding(walk, hyq, flat):
    plan, tr = arrays(walk)
    k = stance_knots(plan, "LH", 0)[5]
    tr.feet["LH"][k, 0] += 0.005
    v = verify(rebalanced(plan), flat, hyq)
    assert hard_failures(v) == {"stance_foot_fixed"}, format_report(v)
    assert check(v, "stance_foot_fixed").worst == pytest.approx(0.005, rel=1e-6)
    assert f"knot {k} " in check(v, "stance_foot_fixed").detail or \
        f"knot {k + 1} " in check(v, "stance_foot_fixed").detail


def test_foot_out_of_reach(walk, hyq, flat):
    # a swinging foot (no force on it) 1 m ahead of where it should be
    plan, tr = arrays(walk)
    k = mid_swing_knot(plan, "RF")
    tr.feet["RF"][k, 0] += 1.0
    v = verify(plan, flat, hyq)
    assert hard_failures(v) == {"kinematics_ik"}, format_report(v)
    c = check(v, "kinematics_ik")
    assert c.worst > 0.3
    assert f"knot {k} " in c.detail and "leg RF" in c.detail


def test_joint_limits_against_the_robot_limits(walk, hyq, flat):
    # IK clamps to the limits it knows, so a limit violation cannot come from a plan alone:
    # narrow the limits the verifier is told about below LF's nominal hip flexion angle.
    q, _ = hyq.leg_ik("LF", hyq.nominal_feet_m[0])
    upper = np.array(hyq.joint_upper_rad)
    upper[0, 1] = q[1] - 0.05
    narrowed = replace(hyq, joint_upper_rad=upper)
    v = verify(walk, flat, narrowed)
    assert hard_failures(v) == {"joint_limits"}, format_report(v)
    assert check(v, "joint_limits").worst > 0.04


def test_force_outside_the_friction_cone(step1, hyq, flat):
    # an internal force pair along the LF–RH line: no net force, no net moment, but LF
    # (lightly loaded just before it lifts off) slips
    plan, tr = arrays(step1)
    k = stance_knots(plan, "LF", 0)[-2]
    d = tr.feet["LF"][k] - tr.feet["RH"][k]
    d /= np.linalg.norm(d)
    fn = tr.forces["LF"][k, 2]
    push = 1.5 * 0.7 * fn
    assert 0 < fn < 0.5 * hyq.mass_kg * 9.81 / 4
    tr.forces["LF"][k] += push * d
    tr.forces["RH"][k] -= push * d
    v = verify(plan, flat, hyq)
    assert hard_failures(v) == {"friction_cone"}, format_report(v)
    c = check(v, "friction_cone")
    f = tr.forces["LF"][k]
    assert c.worst == pytest.approx(np.linalg.norm(f[:2]) - 0.7 * f[2], rel=1e-9)
    assert c.worst > 0.4 * 0.7 * fn
    assert f"knot {k} " in c.detail and "leg LF" in c.detail


def test_pulling_force_fails_the_cone(walk, hyq, flat):
    plan, tr = arrays(walk)
    k = 3
    # the vertical internal mode of four coplanar feet: no net force or moment
    xy = np.stack([tr.feet[leg][k, :2] for leg in LEGS])
    A = np.vstack([np.ones(4), xy.T])
    w = np.linalg.svd(A)[2][-1]
    i = int(np.argmax(np.abs(w)))
    scale = -(tr.forces[LEGS[i]][k, 2] + 20.0) / w[i]
    for j, leg in enumerate(LEGS):
        tr.forces[leg][k, 2] += scale * w[j]
    assert tr.forces[LEGS[i]][k, 2] == pytest.approx(-20.0)
    v = verify(plan, flat, hyq)
    assert "friction_cone" in hard_failures(v)
    assert check(v, "friction_cone").worst >= 20.0 - 1e-6
    assert check(v, "newton_residual").passed and check(v, "angular_momentum_residual").passed


def test_newton_residual(walk, hyq, flat):
    # 1 % of the weight added at one foot along the line to the CoM: no moment about the CoM
    plan, tr = arrays(walk)
    k = 40
    r = tr.com[k] - tr.feet["LF"][k]
    extra = 0.01 * hyq.mass_kg * 9.81
    assert tr.contact["LF"][k]
    tr.forces["LF"][k] += extra * r / np.linalg.norm(r)
    v = verify(plan, flat, hyq)
    assert hard_failures(v) == {"newton_residual"}, format_report(v)
    assert check(v, "newton_residual").worst == pytest.approx(extra, rel=1e-6)
    assert f"knot {k} " in check(v, "newton_residual").detail


def test_angular_momentum_residual(walk, hyq, flat):
    # a force couple on the two front feet: zero net force, a yaw moment of 10·tolerance
    plan, tr = arrays(walk)
    k = 2
    tol = 2e-3 * hyq.mass_kg * 9.81 * hyq.leg_length_m
    dy = tr.feet["LF"][k, 1] - tr.feet["RF"][k, 1]
    f = np.array([10 * tol / dy, 0.0, 0.0])
    tr.forces["LF"][k] += f
    tr.forces["RF"][k] -= f
    v = verify(plan, flat, hyq)
    assert hard_failures(v) == {"angular_momentum_residual"}, format_report(v)
    assert check(v, "angular_momentum_residual").worst == pytest.approx(10 * tol, rel=1e-6)


def test_angular_momentum_rate_produced_by_the_forces_passes(walk, hyq, flat):
    # a plan that changes its angular momentum: Ldot ≠ 0 at the knots with three or four
    # feet down, L integrated from it, forces solved for it (this pins the signs)
    plan, tr = arrays(walk)
    down = np.stack([tr.contact[leg] for leg in LEGS]).sum(axis=0) >= 3
    tr.angular_momentum_rate[:] = np.where(down[:, None], [2.0, -3.0, 4.0], 0.0)
    tr.angular_momentum[1:] = DT * np.cumsum(tr.angular_momentum_rate[:-1], axis=0)
    v = verify(rebalanced(plan), flat, hyq)
    # the residual is zero: only the body's rotation disagrees (this body does not turn, so
    # an angular momentum of several N·m·s is not its own)
    assert hard_failures(v) == {"body_rotation"}, format_report(v)
    assert check(v, "angular_momentum_residual").worst < 1e-6
    assert np.linalg.norm(tr.angular_momentum[-1]) > 1.0
    # the same forces with Ldot claimed zero: the residual is |Ldot| where it was not zero
    tr.angular_momentum_rate[:] = 0.0
    tr.angular_momentum[:] = 0.0
    v = verify(plan, flat, hyq)
    assert hard_failures(v) == {"angular_momentum_residual"}, format_report(v)
    assert check(v, "angular_momentum_residual").worst == pytest.approx(math.sqrt(29))


def test_angular_momentum_rate_claimed_but_not_produced(walk, hyq, flat):
    # the plan claims Ldot (and integrates L consistently) but its forces make no moment
    plan, tr = arrays(walk)
    k = 30
    tr.angular_momentum_rate[k] = [0.0, 0.0, 5.0]
    tr.angular_momentum[k + 1:] += DT * tr.angular_momentum_rate[k]
    v = verify(plan, flat, hyq)
    assert "angular_momentum_residual" in hard_failures(v)
    assert "integration_consistency" not in hard_failures(v)


@pytest.mark.parametrize("what", ["velocity", "position", "angular_momentum"])
def test_integration_inconsistency(walk, hyq, flat, what):
    plan, tr = arrays(walk)
    k = 20
    if what == "velocity":
        tr.com_velocity[k, 0] += 1e-3
    elif what == "position":
        tr.com[k:, 1] += 1e-4  # a jump of 0.1 mm, kept afterwards
    else:
        tr.angular_momentum[k, 2] += 0.1
    if what == "position":
        rebalanced(plan)
    v = verify(plan, flat, hyq)
    assert hard_failures(v) == {"integration_consistency"}, format_report(v)
    assert check(v, "integration_consistency").worst > 5
    assert what.replace("_", " ") in check(v, "integration_consistency").detail


def test_swing_foot_below_the_floor(walk, hyq, flat):
    plan, tr = arrays(walk)
    k = mid_swing_knot(plan, "LH")
    tr.feet["LH"][k, 2] = -0.01
    v = verify(plan, flat, hyq)
    assert hard_failures(v) == {"terrain_penetration", "swing_path"}, format_report(v)
    assert check(v, "terrain_penetration").worst == pytest.approx(0.01, rel=1e-6)
    assert check(v, "swing_path").worst == pytest.approx(0.01, rel=1e-6)  # the knot itself, on the path
    assert not check(v, "swing_clearance").passed  # soft: reported, not decisive


def test_swing_foot_carrying_force(walk, hyq, flat):
    plan, tr = arrays(walk)
    k = mid_swing_knot(plan, "RH")
    f = np.array([0.0, 0.0, 20.0])
    v = verify(rebalanced(plan, fixed={(LEGS.index("RH"), k): f}), flat, hyq)
    assert hard_failures(v) == {"swing_force_zero"}, format_report(v)
    assert check(v, "swing_force_zero").worst == pytest.approx(20.0)


def test_com_outside_the_support_triangle(hyq, flat):
    # Not isolable: a planned force distribution that balances Newton and the moment
    # exactly inside the exact cones would itself prove dynamic equilibrium. With the CoM
    # 4 cm outside the triangle, the balancing forces pull on RH.
    plan = one_step_plan(hyq, flat, com_offset_m=0.04)
    v = verify(plan, flat, hyq)
    assert hard_failures(v) == {"dynamic_equilibrium", "friction_cone"}, format_report(v)
    assert check(v, "dynamic_equilibrium").worst < 0
    assert "LH" in check(v, "friction_cone").detail or "RH" in check(v, "friction_cone").detail
    assert not check(v, "static_margin").passed  # standing still during the swing
    # and just inside the triangle it passes
    assert verify(one_step_plan(hyq, flat, com_offset_m=-0.04), flat, hyq).passed


def slope_terrain(tmp_path, friction, deg=10.0):
    """One plane rising along +y by ``deg`` degrees."""
    tan = math.tan(math.radians(deg))
    verts = [[-1.0, -1.0, -tan], [1.0, -1.0, -tan], [1.0, 1.0, tan], [-1.0, 1.0, tan]]
    path = tmp_path / f"slope_{friction}.json"
    path.write_text(json.dumps({"schema_version": "1", "name": "tilted",
                                "surfaces": [{"id": "ramp", "friction": friction,
                                              "vertices": verts}]}))
    return load_terrain(path)


@pytest.mark.parametrize("friction, fails", [(0.25, set()),
                                             (0.15, {"friction_cone", "dynamic_equilibrium"})])
def test_standing_on_a_slope(hyq, tmp_path, friction, fails):
    # vertical forces on a 10° slope: |f_t| / f_n = tan 10° = 0.176 in the slope's frame
    ramp = slope_terrain(tmp_path, friction)
    b = Builder(hyq, ramp)
    for leg in LEGS:
        p = b.feet[leg][0]
        p[2] = ramp.surfaces[0].height_at(p[0], p[1])
        b.steps[leg][0]["position"] = p.copy()
    plan = b.stand(10).build("walk")
    v = verify(plan, ramp, hyq)
    assert hard_failures(v) == fails, format_report(v)
    n = ramp.surfaces[0].normal
    assert n[1] < 0 < n[2]
    fz = np.array([plan.trajectory.forces[leg][0, 2] for leg in LEGS])
    # f = (0, 0, fz): f_n = fz n_z, |f_t| = fz |n_y|
    expected = np.max(fz * (abs(n[1]) - friction * n[2]))
    assert check(v, "friction_cone").worst == pytest.approx(expected, rel=1e-9)


def test_two_legs_swinging_in_a_walk(hyq, flat):
    trot = trot_plan(hyq, flat)
    v = verify(trot, flat, hyq)
    assert v.passed, format_report(v)
    assert verify(replace(trot, gait="free"), flat, hyq).passed
    v = verify(replace(trot, gait="walk"), flat, hyq)
    assert hard_failures(v) == {"gait_pattern"}, format_report(v)
    assert check(v, "gait_pattern").worst == 5  # the 5 knots of the swing


def test_single_leg_swing_is_not_a_trot(step1, hyq, flat):
    v = verify(replace(step1, gait="trot"), flat, hyq)
    assert hard_failures(v) == {"gait_pattern"}, format_report(v)
    assert verify(replace(step1, gait="free"), flat, hyq).passed
    v = verify(replace(step1, gait="pronk"), flat, hyq)
    assert v.passed and "no rule for gait" in check(v, "gait_pattern").detail


def test_touchdown_before_liftoff(walk, hyq, flat):
    f0 = next(s for s in walk.footsteps if s.leg == "RF" and s.index == 0)
    plan = replace_step(walk, "RF", 1, touchdown=f0.liftoff - 0.1)
    v = verify(plan, flat, hyq)
    assert hard_failures(v) == {"timing"}, format_report(v)
    assert "before the liftoff" in check(v, "timing").detail


def test_contact_flags_disagree_with_footsteps(walk, hyq, flat):
    # RF's footstep 1 lands 3 knots later than the contact flags say
    f1 = next(s for s in walk.footsteps if s.leg == "RF" and s.index == 1)
    plan = replace_step(walk, "RF", 1, touchdown=f1.touchdown + 3 * DT)
    v = verify(plan, flat, hyq)
    assert hard_failures(v) == {"timing"}, format_report(v)
    assert "outside every foothold" in check(v, "timing").detail


def test_negative_footstep_duration(walk, hyq, flat):
    f = next(s for s in walk.footsteps if s.leg == "LF" and s.index == 0)
    plan = replace_step(walk, "LF", 0, liftoff=-0.5)
    v = verify(plan, flat, hyq)
    assert "timing" in hard_failures(v)
    assert "not after touchdown" in check(v, "timing").detail
    assert f.liftoff > 0


def test_torque_above_the_limit_with_forces_inside_the_cone(hyq, flat):
    # a dip and push: at one knot the legs push 3.5 m·g straight up, inside every cone
    plan = bounce_plan(hyq, flat, alpha=0.625 * 9.81)
    v = verify(plan, flat, hyq)
    assert hard_failures(v) == {"joint_torque"}, format_report(v)
    assert check(v, "joint_torque").worst > 1.1
    assert verify(bounce_plan(hyq, flat, alpha=0.1 * 9.81), flat, hyq).passed


def test_torque_limit_from_the_robot(walk, hyq, flat):
    v0 = verify(walk, flat, hyq)
    ratio = check(v0, "joint_torque").worst
    weak = replace(hyq, torque_limits_nm=np.asarray(hyq.torque_limits_nm) * ratio * 0.9)
    v = verify(walk, flat, weak)
    assert hard_failures(v) == {"joint_torque"}, format_report(v)
    assert check(v, "joint_torque").worst == pytest.approx(1 / 0.9, rel=1e-6)


# ---- plan structure ----------------------------------------------------------------------
def test_wrong_mass_or_robot(walk, hyq, go1, flat):
    v = verify(replace(walk, robot_mass_kg=hyq.mass_kg * (1 + 1e-4)), flat, hyq)
    assert hard_failures(v) == {"plan_structure"}
    assert "mass" in check(v, "plan_structure").detail
    assert verify(replace(walk, robot_mass_kg=hyq.mass_kg * (1 + 1e-7)), flat, hyq).passed
    v = verify(walk, flat, go1)  # a HyQ plan checked on Go1: nothing else is meaningful
    assert not v.passed and "for robot 'hyq', not 'go1'" in check(v, "plan_structure").detail
    assert all("not run" in c.detail for c in v.checks[1:])


def test_unknown_surface(walk, hyq, flat):
    plan = replace_step(walk, "LH", 1, surface="lava")
    v = verify(plan, flat, hyq)
    assert hard_failures(v) == {"plan_structure"}, format_report(v)
    assert "'lava'" in check(v, "plan_structure").detail


def test_no_trajectory_is_reported_not_raised(walk, hyq, flat):
    v = verify(replace(walk, trajectory=None, status="infeasible"), flat, hyq)
    assert not v.passed
    assert [c.name for c in v.checks] == list(CHECK_NAMES)
    assert "no trajectory" in check(v, "plan_structure").detail
    assert all("not run" in c.detail for c in v.checks[1:])
    format_report(v)


def test_inconsistent_arrays_are_reported(walk, hyq, flat):
    plan, tr = arrays(walk)
    bad = replace(tr, com=tr.com[:-1])
    v = verify(replace(plan, trajectory=bad), flat, hyq)
    assert hard_failures(v) == set(CHECK_NAMES) - {"stance_in_inset", "swing_clearance",
                                                   "static_margin", "goal_reached"}
    assert "com" in check(v, "plan_structure").detail


def test_missing_leg_footsteps(walk, hyq, flat):
    plan = replace(walk, footsteps=tuple(f for f in walk.footsteps if f.leg != "LH"))
    v = verify(plan, flat, hyq)
    assert "plan_structure" in hard_failures(v)
    assert "leg LH has no footstep" in check(v, "plan_structure").detail


def test_time_grid(walk, hyq, flat):
    plan, tr = arrays(walk)
    tr.time[5] += 0.01
    v = verify(plan, flat, hyq)
    assert "plan_structure" in hard_failures(v)
    assert "time[5]" in check(v, "plan_structure").detail


@pytest.mark.parametrize("edit, field", [
    (lambda d: "not json {", ""),
    (lambda d: {**d, "schema_version": "0"}, "schema_version"),
    (lambda d: {**d, "status": "great"}, "status"),
    (lambda d: {**d, "dt": -1}, "dt"),
    (lambda d: {**d, "trajectory": {**d["trajectory"], "com": d["trajectory"]["com"][:-1]}},
     "trajectory.com"),
    # plan.py names a per-leg array "trajectory.<leg>" (without the group)
    (lambda d: {**d, "trajectory": {**d["trajectory"], "forces": {"LF": []}}},
     "trajectory."),
    (lambda d: {**d, "footsteps": [{"leg": "XX", "index": 0}]}, "footsteps[0].leg"),
    (lambda d: {**d, "trajectory": {**d["trajectory"],
                                    "margin": [float("nan")] * len(d["trajectory"]["time"])}},
     "trajectory.margin"),
    (lambda d: {**d, "trajectory": {**d["trajectory"], "reference_rpy": [[0.0, 0.0]] * len(d["trajectory"]["time"])}},
     "trajectory.reference_rpy"),
])
def test_bad_plan_files_raise(walk, tmp_path, edit, field):
    data = edit(walk.to_dict())
    path = tmp_path / "bad.json"
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    with pytest.raises(PlanFileError) as info:
        load_plan(path)
    assert str(path) in str(info.value)
    assert info.value.field.startswith(field)


def test_missing_plan_file(tmp_path):
    with pytest.raises(PlanFileError):
        load_plan(tmp_path / "nope.json")


# ---- soft checks and the report ----------------------------------------------------------
def test_soft_checks_do_not_decide(walk, hyq, flat):
    plan = replace(walk, goal={"xy": [1.0, 0.0]})
    v = verify(plan, flat, hyq)
    assert v.passed
    assert not check(v, "goal_reached").passed
    assert check(v, "goal_reached").worst == pytest.approx(
        float(np.linalg.norm(walk.trajectory.com[-1, :2] - [1.0, 0.0])))
    text = format_report(v)
    assert "warn" in text and "PASSED" in text


def test_report_table(walk, hyq, flat):
    plan, tr = arrays(walk)
    tr.forces["LF"][40] += [0, 0, 50.0]
    v = verify(plan, flat, hyq)
    text = format_report(v)
    lines = text.splitlines()
    for name in CHECK_NAMES:
        assert any(line.startswith(name) for line in lines)
    assert "FAIL" in text and "newton_residual" in lines[-1]
    # aligned: the result column starts at the same offset on every check line
    cols = {line.index(" pass ") if " pass " in line else line.index(" FAIL ")
            for line in lines[2:-1] if " pass " in line or " FAIL " in line}
    assert len(cols) == 1


def test_yaw_is_used(walk, hyq, flat):
    # the walk turned a quarter turn about the start, but the body yaw left at 0: the feet
    # end up beside the wrong hips
    turned = transformed(walk, math.pi / 2, 0.3, 0.0)
    assert verify(turned, flat, hyq).passed
    tr = turned.trajectory
    bad = replace(turned, trajectory=replace(tr, yaw=np.zeros_like(tr.yaw)))
    assert "kinematics_ik" in hard_failures(verify(bad, flat, hyq))


# ---- invariance under a rigid motion of the whole plan -------------------------------------
def transformed(plan: Plan, theta: float, dx: float, dy: float) -> Plan:
    R = rz(theta)
    shift = np.array([dx, dy, 0.0])
    tr = plan.trajectory

    def point(p):
        return np.asarray(p) @ R.T + shift

    def vec(v):
        return np.asarray(v) @ R.T

    new = replace(tr, com=point(tr.com), com_velocity=vec(tr.com_velocity),
                  com_acceleration=vec(tr.com_acceleration), yaw=tr.yaw + theta,
                  angular_momentum=vec(tr.angular_momentum),
                  angular_momentum_rate=vec(tr.angular_momentum_rate),
                  feet={leg: point(tr.feet[leg]) for leg in LEGS},
                  forces={leg: vec(tr.forces[leg]) for leg in LEGS},
                  contact={leg: tr.contact[leg].copy() for leg in LEGS})
    steps = tuple(replace(f, position=tuple(float(v) for v in point(f.position)),
                          yaw=f.yaw + theta) for f in plan.footsteps)
    goal = dict(plan.goal)
    if "xy" in goal:
        goal["xy"] = [float(v) for v in point([*goal["xy"], 0.0])[:2]]
    return replace(plan, trajectory=new, footsteps=steps, goal=goal)


@settings(max_examples=8, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(theta=st.floats(-math.pi, math.pi), dx=st.floats(-0.3, 0.9), dy=st.floats(-0.04, 0.04))
def test_rigid_motion_keeps_a_valid_plan_valid(walk, hyq, flat, theta, dx, dy):
    plan = transformed(walk, theta, dx, dy)
    feet = np.concatenate([plan.trajectory.feet[leg] for leg in LEGS])
    floor = flat.surfaces[0]
    assume(all(floor.contains_xy(float(x), float(y), inset=True) for x, y, _ in feet))
    v = verify(plan, flat, hyq)
    assert v.passed, format_report(v)
    v0 = verify(walk, flat, hyq)
    for a, b in zip(v0.checks, v.checks, strict=True):
        assert a.passed == b.passed, a.name
    assert check(v, "kinematics_ik").worst < 1e-3
    # torques are computed in base axes, the cone on the floor's normal: both invariant
    for name in ("joint_torque", "friction_cone"):
        assert check(v, name).worst == pytest.approx(check(v0, name).worst, rel=1e-3), name
