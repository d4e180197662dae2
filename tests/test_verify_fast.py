"""The verifier's fast paths give the results of the straightforward computations.

* :meth:`Robot.leg_ik_batch`, :meth:`Robot.foot_positions`, :meth:`Robot.leg_jacobians`
  against :meth:`Robot.leg_ik`, :meth:`Robot.foot_position`, :meth:`Robot.leg_jacobian`
  point by point;
* :func:`planner.equilibrium.dynamic_equilibrium_margins` against
  :func:`planner.equilibrium.dynamic_equilibrium` row by row;
* inside :func:`planner.verify.verify`: the kinematics arrays against a per-knot IK
  (warm-started from the previous knot, solved as tightly), the equilibrium margins
  against one LP per knot, the swing path against the segment-by-segment loop, and the
  check values of the whole verification against those references.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

import planner.verify as V
from planner.equilibrium import (
    dynamic_equilibrium,
    dynamic_equilibrium_margins,
    static_equilibrium,
)
from planner.plan import LEGS
from planner.robot import load_robot
from planner.terrain import load_terrain
from planner.verify import verify
from tests.test_verify import bounce_plan, one_step_plan, trot_plan, walk_plan


@pytest.fixture(scope="module", params=["hyq", "go1"])
def robot(request):
    return load_robot(request.param)


@pytest.fixture(scope="module")
def hyq():
    return load_robot("hyq")


@pytest.fixture(scope="module")
def go1():
    return load_robot("go1")


@pytest.fixture(scope="module")
def flat():
    return load_terrain("flat")


# ---- batched kinematics ---------------------------------------------------------------
def random_targets(robot, li, n, rng):
    """Feet around the nominal one (some out of reach), (n, 3)."""
    tg = robot.nominal_feet_m[li] + rng.normal(scale=0.06, size=(n, 3))
    tg[: n // 10] += rng.normal(scale=0.5, size=(n // 10, 3))  # far away: unreachable
    return tg


def test_batch_fk_and_jacobians_equal_pinocchio(robot):
    rng = np.random.default_rng(7)
    for leg in LEGS:
        lo, hi = robot._kin.lower_rad[leg], robot._kin.upper_rad[leg]
        q = lo + rng.random((40, 3)) * (hi - lo)
        pos = robot.foot_positions(leg, q)
        jac = robot.leg_jacobians(leg, q)
        assert pos.shape == (40, 3) and jac.shape == (40, 3, 3)
        for i in range(40):
            np.testing.assert_allclose(pos[i], robot.foot_position(leg, q[i]), rtol=0, atol=1e-12)
            np.testing.assert_allclose(jac[i], robot.leg_jacobian(leg, q[i]), rtol=0, atol=1e-12)


@pytest.mark.parametrize("tol", [1e-4, 1e-10])
@pytest.mark.parametrize("init", ["none", "one", "per_row"])
def test_batch_ik_equals_leg_ik(robot, tol, init):
    rng = np.random.default_rng(11)
    for li, leg in enumerate(LEGS):
        tg = random_targets(robot, li, 30, rng)
        lo, hi = robot._kin.lower_rad[leg], robot._kin.upper_rad[leg]
        q0 = {"none": None, "one": 0.5 * (lo + hi),
              "per_row": lo + rng.random((30, 3)) * (hi - lo)}[init]
        q, err = robot.leg_ik_batch(leg, tg, q_leg_init=q0, tol_m=tol)
        assert q.shape == (30, 3) and err.shape == (30,)
        assert np.all(q >= lo) and np.all(q <= hi)
        for i in range(30):
            qi0 = None if q0 is None else (q0 if q0.ndim == 1 else q0[i])
            q_ref, e_ref = robot.leg_ik(leg, tg[i], q_leg_init=qi0, tol_m=tol)
            # same steps from the same starts: equal up to rounding (unreachable targets
            # end in bounded least squares, whose optimum is flat along the limit)
            assert abs(err[i] - e_ref) <= 1e-9, (leg, i, err[i], e_ref)
            if e_ref < tol:
                np.testing.assert_allclose(q[i], q_ref, rtol=0, atol=1e-7)
            np.testing.assert_allclose(np.linalg.norm(robot.foot_position(leg, q[i]) - tg[i]),
                                       err[i], rtol=0, atol=1e-12)


def test_batch_ik_of_no_target(hyq):
    q, err = hyq.leg_ik_batch("LF", np.zeros((0, 3)))
    assert q.shape == (0, 3) and err.shape == (0,)


def test_batch_kinematics_unknown_leg(hyq):
    with pytest.raises(ValueError):
        hyq.leg_ik_batch("XX", np.zeros((2, 3)))


# ---- equilibrium margins of many knots ------------------------------------------------
def flat_feet(robot):
    feet = robot.nominal_feet_m + np.array([0.0, 0.0, robot.com_height_m])
    feet[:, 2] = 0.0
    return feet


def contact_sets(robot):
    feet = flat_feet(robot)
    up = np.tile([0.0, 0.0, 1.0], (4, 1))
    tilt = np.array([[0.1, 0.0, 1.0], [0.0, -0.15, 1.0], [-0.05, 0.1, 1.0], [0.2, 0.1, 1.0]])
    tilt /= np.linalg.norm(tilt, axis=1)[:, None]
    stepped = feet.copy()
    stepped[[0, 1], 2] += 0.12
    return [
        (feet, up, 0.7),  # four feet, flat
        (feet[[0, 1, 3]], up[[0, 1, 3]], 0.7),  # three feet
        (stepped, tilt, np.array([0.5, 0.8, 0.6, 0.7])),  # tilted, on a step
        (feet[[1, 2]], up[[1, 2]], 0.7),  # a trot diagonal: not full-dimensional
    ]


@pytest.mark.parametrize("which", range(4))
def test_margins_equal_one_lp_per_row(hyq, which):
    pos, nrm, mu = contact_sets(hyq)[which]
    rng = np.random.default_rng(3 + which)
    m = hyq.mass_kg
    n = 60
    centre = pos[:, :2].mean(axis=0)
    # a CoM path across (and out of) the support, with accelerations and L̇
    s = np.linspace(-1.0, 1.0, n)[:, None]
    com = np.column_stack([centre + s * np.array([0.35, 0.12]), np.full(n, hyq.com_height_m)])
    acc = rng.normal(scale=2.0, size=(n, 3))
    ldot = rng.normal(scale=5.0, size=(n, 3))
    if which == 3:  # on the diagonal's segment half of the time: margins finite
        d = pos[1, :2] - pos[0, :2]
        com[:, :2] = pos[0, :2] + (0.5 + 0.6 * s) * d
        acc[::2] = 0.0
        ldot[::2] = 0.0
    got = dynamic_equilibrium_margins(pos, nrm, mu, m, com, acc, edges=16,
                                      angular_momentum_rates=ldot)
    ref = np.array([dynamic_equilibrium(pos, nrm, mu, m, com[i], acc[i], edges=16,
                                        angular_momentum_rate=ldot[i]).margin
                    for i in range(n)])
    assert got.shape == (n,)
    assert np.array_equal(np.isinf(got), np.isinf(ref))
    fin = np.isfinite(ref)
    assert fin.any()
    np.testing.assert_allclose(got[fin], ref[fin], rtol=0, atol=1e-9 * m * 9.81)
    # static: accelerations and rates left out
    got_s = dynamic_equilibrium_margins(pos, nrm, mu, m, com, np.zeros((n, 3)), edges=16)
    ref_s = np.array([static_equilibrium(pos, nrm, mu, m, com[i], edges=16).margin
                      for i in range(n)])
    assert np.array_equal(np.isinf(got_s), np.isinf(ref_s))
    fin = np.isfinite(ref_s)
    np.testing.assert_allclose(got_s[fin], ref_s[fin], rtol=0, atol=1e-9 * m * 9.81)


def test_margins_of_no_row_and_bad_input(hyq):
    pos, nrm, mu = contact_sets(hyq)[0]
    assert dynamic_equilibrium_margins(pos, nrm, mu, 80.0, np.zeros((0, 3)),
                                       np.zeros((0, 3))).shape == (0,)
    from planner.errors import InvalidInputError

    with pytest.raises(InvalidInputError):
        dynamic_equilibrium_margins(pos, nrm, mu, 80.0, np.zeros((3, 3)), np.zeros((2, 3)))
    with pytest.raises(InvalidInputError):
        dynamic_equilibrium_margins(pos, nrm, mu, 80.0, np.full((2, 3), np.nan), np.zeros((2, 3)))


# ---- inside verify: the straightforward references -----------------------------------
def kinematics_reference(ctx):
    """Per knot: leg_ik warm-started from the previous knot, solved as tightly."""
    robot = ctx.robot
    rel = V._to_base(ctx, ctx.P - ctx.com[None])
    f_base = V._to_base(ctx, ctx.F)
    lower = np.asarray(robot.joint_lower_rad, dtype=float)
    upper = np.asarray(robot.joint_upper_rad, dtype=float)
    tau_max = np.asarray(robot.torque_limits_nm, dtype=float)
    limit = np.where(tau_max > 0, tau_max, np.inf)
    err = np.zeros(ctx.C.shape)
    lim = np.zeros(ctx.C.shape)
    ratio = np.zeros(ctx.C.shape)
    for li, leg in enumerate(LEGS):
        q_prev = None
        for k in range(ctx.K):
            q, _ = robot.leg_ik(leg, rel[li, k], q_leg_init=q_prev, tol_m=V.IK_SOLVE_TOL_M)
            q = np.asarray(q, dtype=float)
            q_prev = q
            err[li, k] = float(np.linalg.norm(robot.foot_position(leg, q) - rel[li, k]))
            lim[li, k] = max(0.0, float(np.max(lower[li] - q)), float(np.max(q - upper[li])))
            f = f_base[li, k]
            if np.any(f != 0.0):
                tau = robot.leg_jacobian(leg, q).T @ f
                ratio[li, k] = float(np.max(np.abs(tau) / limit[li]))
    return err, lim, ratio


def equilibrium_reference(ctx):
    N, mu = V._stance_normals(ctx)
    margins = np.full(ctx.K, np.inf)
    smargins = np.full(ctx.K, np.inf)
    still = ((np.linalg.norm(ctx.vel, axis=1) < V.STILL_VEL_MPS)
             & (np.linalg.norm(ctx.acc, axis=1) < V.STILL_ACC_MPS2))
    for k in range(ctx.K):
        legs = np.nonzero(ctx.C[:, k])[0]
        if legs.size == 0:
            continue
        args = (ctx.P[legs, k], N[legs, k], mu[legs, k], ctx.m)
        margins[k] = dynamic_equilibrium(*args, ctx.com[k], ctx.acc[k], edges=16,
                                         angular_momentum_rate=ctx.Ldot[k]).margin
        if still[k]:
            smargins[k] = static_equilibrium(*args, ctx.com[k], edges=16).margin
    return margins, smargins


def swing_path_reference(ctx):
    """The segment-by-segment loop (worst depth, its leg and knot)."""
    worst, where = 0.0, None
    for li in range(4):
        for k in range(ctx.K - 1):
            if ctx.C[li, k] and ctx.C[li, k + 1]:
                continue
            a, b = ctx.P[li, k], ctx.P[li, k + 1]
            n = max(2, int(math.ceil(float(np.linalg.norm(b - a)) / V.SWING_PATH_STEP_M)) + 1)
            s = np.linspace(0.0, 1.0, n)
            pts = a[None, :] + s[:, None] * (b - a)[None, :]
            depth = V._top_height(ctx, pts[:, :2]) - pts[:, 2]
            i = int(np.argmax(depth))
            if depth[i] > worst:
                worst, where = float(depth[i]), (li, k, pts[i, 0], pts[i, 1])
    return worst, where


def assert_fast_equals_reference(plan, terrain, robot):
    ctx = V._build_ctx(plan, terrain, robot)
    _, err, lim, ratio, _ = V._kinematics_arrays(ctx)
    r_err, r_lim, r_ratio = kinematics_reference(ctx)
    np.testing.assert_allclose(err, r_err, rtol=0, atol=1e-9)
    np.testing.assert_allclose(lim, r_lim, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ratio, r_ratio, rtol=0, atol=1e-9)
    margins, _, still, smargins = V._equilibrium_margins(ctx)
    r_m, r_s = equilibrium_reference(ctx)
    stance = ctx.C.any(axis=0)
    for got, ref in ((margins[stance], r_m[stance]), (smargins[still], r_s[still])):
        assert np.array_equal(np.isinf(got), np.isinf(ref))
        fin = np.isfinite(ref)
        np.testing.assert_allclose(got[fin], ref[fin], rtol=0, atol=1e-9 * ctx.mg)
    worst, where = swing_path_reference(ctx)
    c = V._check_swing_path(ctx)
    assert c.worst == worst
    assert (worst > 0.02) == (plan.message == "low swing")
    if where is not None and worst > V.SWING_PATH_EPS_M:
        li, k, x, y = where
        assert f"{ctx.at(k, li)}:" in c.detail and f"({x:.3f}, {y:.3f})" in c.detail
    # the checks built on them: the same worst values (to 1e-9) and the same verdicts
    v = verify(plan, terrain, robot)
    by = {c.name: c for c in v.checks}
    expect = {
        "kinematics_ik": float(r_err.max()),
        "joint_limits": float(r_lim.max()),
        "joint_torque": float(r_ratio.max()),
        "dynamic_equilibrium": float(np.min(np.where(np.isnan(r_m), -np.inf, r_m))),
        "swing_path": worst,
    }
    for name, value in expect.items():
        assert by[name].worst == pytest.approx(value, rel=1e-9, abs=1e-9), name
    if still.any():
        assert by["static_margin"].worst == pytest.approx(float(r_s.min()), rel=1e-9, abs=1e-9)


def low_swing_plan(robot, terrain):
    """The walk with one swing knot of each leg 3 cm below the floor (swing_path fails)."""
    plan = walk_plan(robot, terrain)
    for leg in LEGS:
        c = np.asarray(plan.trajectory.contact[leg])
        k = int(np.flatnonzero(~c)[2])
        plan.trajectory.feet[leg][k, 2] = -0.03 - 0.001 * LEGS.index(leg)
    return replace(plan, message="low swing")


@pytest.mark.parametrize("which", ["walk", "walk_yaw_go1", "one_step", "trot", "bounce",
                                   "low_swing"])
def test_verify_fast_paths_equal_the_straightforward_ones(which, hyq, go1, flat):
    robot = go1 if which == "walk_yaw_go1" else hyq
    plan = {
        "low_swing": lambda: low_swing_plan(hyq, flat),
        "walk": lambda: walk_plan(hyq, flat),
        "walk_yaw_go1": lambda: walk_plan(go1, flat, yaw=0.3, xy=(0.2, 0.05)),
        "one_step": lambda: one_step_plan(hyq, flat),
        "trot": lambda: trot_plan(hyq, flat),
        "bounce": lambda: bounce_plan(hyq, flat, alpha=0.625 * 9.81),
    }[which]()
    assert_fast_equals_reference(plan, flat, robot)


@pytest.mark.slow
@pytest.mark.parametrize("terrain", ["exp1_step_up", "exp3_stones"])
def test_verify_fast_paths_on_paper_plans(terrain):
    from planner.problem import make_problem
    from planner.solve import plan as make_plan

    problem = make_problem(terrain)
    p = make_plan(problem)
    assert p.trajectory is not None
    assert_fast_equals_reference(p, problem.terrain, problem.robot)
