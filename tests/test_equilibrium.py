"""Tests of planner.equilibrium: analytic cases, LP vs double description, inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull

from planner import equilibrium as eq
from planner.errors import InvalidInputError

G = 9.81
MASS = 80.0
UP = np.array([0.0, 0.0, 1.0])

# A 0.8 m × 0.6 m support rectangle on flat ground, CoM 0.5 m above it.
FEET = np.array([[0.4, 0.3, 0.0], [0.4, -0.3, 0.0], [-0.4, 0.3, 0.0], [-0.4, -0.3, 0.0]])
FLAT = np.tile(UP, (4, 1))


def _check_newton_euler(res, positions, mass, com, acc=(0, 0, 0), ldot=(0, 0, 0), g=(0, 0, -G)):
    """The returned forces satisfy Σf = m(c̈ − g), Σ(p − c)×f = L̇."""
    f = res.forces
    assert f is not None and f.shape == (len(positions), 3)
    np.testing.assert_allclose(f.sum(axis=0), mass * (np.asarray(acc) - g), atol=1e-5 * mass)
    mom = np.cross(np.asarray(positions) - com, f).sum(axis=0)
    np.testing.assert_allclose(mom, ldot, atol=1e-5 * mass)


def _rotation(axis, angle):
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


# ----------------------------------------------------------------------------
# generators


@pytest.mark.parametrize("edges", [3, 4, 7, 16, 64])
def test_generators_lie_on_the_exact_cone(edges):
    rng = np.random.default_rng(edges)
    n = rng.normal(size=(5, 3))
    n /= np.linalg.norm(n, axis=1)[:, None]
    n[0] = [1.0, 0.0, 0.0]  # the branch of the tangent basis for |n_x| >= 0.9
    mu = rng.uniform(0.1, 2.0, 5)
    v = eq.friction_cone_generators(n, mu, edges)
    assert v.shape == (5, edges, 3)
    np.testing.assert_allclose(np.linalg.norm(v, axis=2), 1.0, atol=1e-12)
    fn = np.einsum("ked,kd->ke", v, n)
    ft = np.linalg.norm(v - fn[:, :, None] * n[:, None, :], axis=2)
    np.testing.assert_allclose(ft, mu[:, None] * fn, atol=1e-12)  # on the surface ‖f_t‖ = μ f_n
    assert np.all(fn > 0)


def test_flat_ground_pyramid_is_the_papers():
    v = eq.friction_cone_generators([[0, 0, 1.0]], 0.5, 4)[0] * math.sqrt(1.25)
    expected = [[0.5, 0, 1], [0, 0.5, 1], [-0.5, 0, 1], [0, -0.5, 1]]
    np.testing.assert_allclose(v, expected, atol=1e-12)
    gmat = eq.contact_wrench_generators([[1.0, 2.0, 0.0]], [[0, 0, 1.0]], 0.5, 4)
    assert gmat.shape == (6, 4)
    np.testing.assert_allclose(gmat[3:], np.cross([1.0, 2.0, 0.0], gmat[:3].T).T, atol=1e-12)


# ----------------------------------------------------------------------------
# flat ground


def test_flat_ground_com_inside_is_in_equilibrium():
    com = np.array([0.1, -0.05, 0.5])
    res = eq.static_equilibrium(FEET, FLAT, 0.7, MASS, com)
    assert res.in_equilibrium and res.status == "in_equilibrium"
    assert res.margin > 1.0
    _check_newton_euler(res, FEET, MASS, com)
    f = res.forces
    assert np.all(f[:, 2] > 0)
    assert np.all(np.linalg.norm(f[:, :2], axis=1) <= 0.7 * f[:, 2] + 1e-9)
    dd = eq.static_equilibrium_dd(FEET, FLAT, 0.7, MASS, com)
    assert dd.in_equilibrium and dd.margin > 0 and dd.forces is None


@pytest.mark.parametrize("com", [[0.45, 0.0, 0.5], [0.0, -0.32, 0.5], [1.0, 1.0, 0.3]])
def test_flat_ground_com_outside_is_not_in_equilibrium(com):
    res = eq.static_equilibrium(FEET, FLAT, 0.7, MASS, com)
    assert not res.in_equilibrium and res.margin < 0
    assert res.status == "not_in_equilibrium"
    assert not eq.static_equilibrium_dd(FEET, FLAT, 0.7, MASS, com).in_equilibrium


def test_margin_decreases_toward_the_edge():
    xs = np.linspace(0.0, 0.38, 8)
    lp = [eq.static_equilibrium(FEET, FLAT, 0.7, MASS, [x, 0, 0.5]).margin for x in xs]
    dd = [eq.static_equilibrium_dd(FEET, FLAT, 0.7, MASS, [x, 0, 0.5]).margin for x in xs]
    assert np.all(np.diff(lp) < 0) and lp[-1] > 0
    assert np.all(np.diff(dd) < 0) and dd[-1] > 0
    # and crosses zero at the edge x = 0.4
    assert eq.static_equilibrium(FEET, FLAT, 0.7, MASS, [0.42, 0, 0.5]).margin < 0


def test_com_exactly_over_the_edge_is_not_robust():
    """b0 = 0 on the boundary: forces exist (all weight on the edge) but no margin."""
    res = eq.static_equilibrium(FEET, FLAT, 0.7, MASS, [0.4, 0.0, 0.5])
    assert not res.in_equilibrium
    assert abs(res.margin) < 1e-6 * MASS * G
    _check_newton_euler(res, FEET, MASS, np.array([0.4, 0.0, 0.5]))


def test_gravity_sign_matters():
    """Feet cannot pull: with gravity pointing up nothing holds the robot."""
    for g in ((0, 0, G), (0, 0, -G)):
        res = eq.static_equilibrium(FEET, FLAT, 0.7, MASS, [0, 0, 0.5], gravity=g)
        dd = eq.static_equilibrium_dd(FEET, FLAT, 0.7, MASS, [0, 0, 0.5], gravity=g)
        assert res.in_equilibrium is (g[2] < 0)
        assert dd.in_equilibrium is (g[2] < 0)


@settings(max_examples=60, deadline=None)
@given(
    pts=st.lists(
        st.tuples(st.floats(-1, 1), st.floats(-1, 1)), min_size=3, max_size=7, unique=True
    ),
    cx=st.floats(-1.2, 1.2),
    cy=st.floats(-1.2, 1.2),
    mu=st.floats(0.05, 2.0),
)
def test_flat_ground_equilibrium_iff_com_over_support_polygon(pts, cx, cy, mu):
    """Coplanar horizontal contacts, vertical gravity: friction is irrelevant."""
    xy = np.array(pts)
    try:
        hull = ConvexHull(xy)
    except Exception:  # degenerate (collinear) point sets
        return
    if hull.volume < 1e-2:
        return
    dist = np.max(hull.equations @ [cx, cy, 1.0])  # > 0 outside, -distance inside
    if abs(dist) < 1e-3:
        return
    pos = np.c_[xy, np.zeros(len(xy))]
    nrm = np.tile(UP, (len(xy), 1))
    res = eq.static_equilibrium(pos, nrm, mu, 30.0, [cx, cy, 0.7])
    assert res.in_equilibrium is bool(dist < 0)


def test_tiny_friction_static_ok_but_no_horizontal_acceleration():
    com = [0.05, 0.0, 0.5]
    res = eq.static_equilibrium(FEET, FLAT, 1e-4, MASS, com)
    assert res.in_equilibrium
    for d in ([1, 0, 0], [0, -1, 0], [1, 1, 0]):
        a = eq.max_com_acceleration(FEET, FLAT, 1e-4, MASS, com, d)
        assert 0.0 < a < 0.05
        assert a <= 1e-4 * G * (1 + 1e-6)  # at most μ g


def test_flat_ground_vertical_acceleration_limits():
    com = [0.05, 0.02, 0.5]
    assert eq.max_com_acceleration(FEET, FLAT, 0.7, MASS, com, [0, 0, 1]) == math.inf
    down = eq.max_com_acceleration(FEET, FLAT, 0.7, MASS, com, [0, 0, -3.0])
    assert down == pytest.approx(G, abs=1e-3)  # free fall: the ground cannot pull


def test_max_acceleration_zero_when_not_static():
    assert eq.max_com_acceleration(FEET, FLAT, 0.7, MASS, [0.6, 0, 0.5], [1, 0, 0]) == 0.0
    assert eq.max_com_acceleration(FEET, FLAT, 0.7, MASS, [0.6, 0, 0.5], [-1, 0, 0]) == 0.0


# ----------------------------------------------------------------------------
# walls and slopes

# Two contacts on the wall x = -W (normal +x) at height -D, two on the wall
# x = +W (normal -x) at height +D, CoM at the origin.  By symmetry in y the
# problem reduces to the x–z plane: moment balance forces f1 - f2 along
# p2 - p1 = (2W, 2D), and f1 = W/2·ẑ·m g + s u stays in its cone only if
# μ u_x > u_z, i.e. μ > D / W (the antipodal condition).  The vertical
# direction is a generator of these wall pyramids, so the linearized cone is
# exact here.
W, D = 0.5, 0.4  # threshold μ* = 0.8


def _walls(d=D):
    pos = np.array([[-W, 0.2, -d], [-W, -0.2, -d], [W, 0.2, d], [W, -0.2, d]])
    nrm = np.array([[1.0, 0, 0], [1.0, 0, 0], [-1.0, 0, 0], [-1.0, 0, 0]])
    return pos, nrm


@pytest.mark.parametrize("mu,holds", [(0.3, False), (0.75, False), (0.85, True), (1.5, True)])
def test_two_opposing_walls(mu, holds):
    pos, nrm = _walls()
    res = eq.static_equilibrium(pos, nrm, mu, MASS, [0, 0, 0])
    dd = eq.static_equilibrium_dd(pos, nrm, mu, MASS, [0, 0, 0])
    assert res.in_equilibrium is holds
    assert dd.in_equilibrium is holds
    if holds:
        # squeezing along p2 - p1 is an internal force strictly inside both cones
        assert res.status == "margin_capped"
        _check_newton_euler(res, pos, MASS, np.zeros(3))
    else:
        assert res.margin < 0


def test_level_opposing_walls_hold_with_any_friction():
    pos, nrm = _walls(d=0.0)
    assert eq.static_equilibrium(pos, nrm, 0.1, MASS, [0, 0, 0]).in_equilibrium


def test_a_single_wall_never_holds():
    """One wall only (all normals +x): nothing balances the push, at any μ."""
    pos = np.array([[0.0, 0.2, 0.0], [0.0, -0.2, 0.0], [0.0, 0.2, 0.5], [0.0, -0.2, 0.5]])
    nrm = np.tile([1.0, 0, 0], (4, 1))
    for mu in (0.3, 1.5, 5.0):
        assert not eq.static_equilibrium(pos, nrm, mu, MASS, [0.3, 0, 0.25]).in_equilibrium


def _slope(axis, angle):
    r = _rotation(axis, angle)
    pos = FEET @ r.T
    nrm = np.tile(r @ UP, (4, 1))
    com = pos.mean(axis=0) + [0, 0, 0.1]  # vertically above the centre of the feet
    return pos, nrm, com


@pytest.mark.parametrize("axis", [[0, 1, 0], [1, 0, 0], [0, -1, 0]])
@pytest.mark.parametrize("mu", [0.3, 0.7, 1.0])
def test_tilted_plane_threshold_is_atan_mu(axis, mu):
    crit = math.atan(mu)
    for angle, holds in ((crit - 0.02, True), (crit + 0.02, False)):
        pos, nrm, com = _slope(axis, angle)
        assert eq.static_equilibrium(pos, nrm, mu, MASS, com).in_equilibrium is holds
        assert eq.static_equilibrium_dd(pos, nrm, mu, MASS, com).in_equilibrium is holds


# ----------------------------------------------------------------------------
# exact cone approximation


@pytest.mark.parametrize("edges", [4, 8, 16])
def test_inscribed_cone_horizontal_limit(edges):
    """Low CoM on flat ground: horizontal α* is μ g cos(φ) for φ the angle to
    the nearest generator, in [μ g cos(π/E), μ g]: never beyond the exact cone."""
    mu, com = 0.5, [0.0, 0.0, 0.05]
    vertex = eq.max_com_acceleration(FEET, FLAT, mu, MASS, com, [1, 0, 0], edges=edges)
    assert vertex == pytest.approx(mu * G, rel=1e-6)
    mid = math.pi / edges
    half = eq.max_com_acceleration(
        FEET, FLAT, mu, MASS, com, [math.cos(mid), math.sin(mid), 0], edges=edges
    )
    assert half == pytest.approx(mu * G * math.cos(mid), rel=1e-6)
    for phi in np.linspace(0, 2 * math.pi, 13):
        a = eq.max_com_acceleration(
            FEET, FLAT, mu, MASS, com, [math.cos(phi), math.sin(phi), 0], edges=edges
        )
        assert mu * G * math.cos(mid) * (1 - 1e-6) <= a <= mu * G * (1 + 1e-6)


def test_sixteen_edges_approach_the_exact_cone_on_any_slope():
    """A plane tilted about an arbitrary axis needs the force on (nearly) the
    exact cone boundary: with 16 edges it holds just inside μ cos(π/16), and
    it never holds beyond the exact limit μ.  Four edges are much more
    conservative along the diagonal."""
    mu = 0.6
    rng = np.random.default_rng(7)
    for _ in range(5):
        ax = np.r_[rng.normal(size=2), 0.0]
        inside = math.atan(mu * math.cos(math.pi / 16) * 0.995)
        outside = math.atan(mu * 1.005)
        pos, nrm, com = _slope(ax, inside)
        assert eq.static_equilibrium(pos, nrm, mu, MASS, com, edges=16).in_equilibrium
        pos, nrm, com = _slope(ax, outside)
        assert not eq.static_equilibrium(pos, nrm, mu, MASS, com, edges=16).in_equilibrium
        assert not eq.static_equilibrium(pos, nrm, mu, MASS, com, edges=64).in_equilibrium
    pos, nrm, com = _slope([1, 1, 0], math.atan(mu * 0.95))
    assert eq.static_equilibrium(pos, nrm, mu, MASS, com, edges=16).in_equilibrium
    assert not eq.static_equilibrium(pos, nrm, mu, MASS, com, edges=4).in_equilibrium


# ----------------------------------------------------------------------------
# LP vs double description


def _random_contact_set(rng):
    k = int(rng.integers(3, 7))
    pos = np.c_[rng.uniform(-0.5, 0.5, (k, 2)), rng.uniform(-0.2, 0.2, k)]
    nrm = rng.normal(size=(k, 3))
    nrm[:, 2] = np.abs(nrm[:, 2]) + 0.3
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    mu = rng.uniform(0.2, 1.2, k)
    com = np.r_[rng.uniform(-0.5, 0.5, 2), rng.uniform(0.2, 0.8)]
    return pos, nrm, mu, com, int(rng.integers(3, 6))


def test_lp_and_double_description_agree_on_random_contact_sets():
    rng = np.random.default_rng(20180101)
    mass, compared, counts = 50.0, 0, {True: 0, False: 0}
    eps = 1e-3 * mass * G
    for _ in range(200):
        pos, nrm, mu, com, edges = _random_contact_set(rng)
        lp = eq.static_equilibrium(pos, nrm, mu, mass, com, edges=edges)
        dd = eq.static_equilibrium_dd(pos, nrm, mu, mass, com, edges=edges)
        if abs(lp.margin) < eps or abs(dd.margin) < eps:
            continue  # too close to the boundary to compare two solvers
        assert lp.in_equilibrium == dd.in_equilibrium
        assert np.sign(lp.margin) == np.sign(dd.margin)
        compared += 1
        counts[lp.in_equilibrium] += 1
        if lp.in_equilibrium:
            _check_newton_euler(lp, pos, mass, com)
    assert compared >= 180
    assert counts[True] >= 20 and counts[False] >= 20


def test_dd_cache_hits_and_matches_uncached():
    eq.dd_cache_clear()
    com = [0.1, 0.0, 0.5]
    first = eq.static_equilibrium_dd(FEET, FLAT, 0.7, MASS, com)
    info = eq.dd_cache_info()
    assert info.misses == 1 and info.currsize == 1
    # a moving CoM and a perturbation far below the rounding reuse the cone
    again = eq.static_equilibrium_dd(FEET + 1e-12, FLAT, 0.7, MASS, [0.2, 0.1, 0.4])
    assert eq.dd_cache_info().hits == 1 and again.in_equilibrium
    uncached = eq.static_equilibrium_dd(FEET, FLAT, 0.7, MASS, com, use_cache=False)
    assert uncached.margin == pytest.approx(first.margin, rel=1e-9)
    assert eq.dd_cache_info().currsize == 1
    eq.static_equilibrium_dd(FEET, FLAT, 0.5, MASS, com)  # other friction: another cone
    assert eq.dd_cache_info().currsize == 2


def test_margins_do_not_depend_on_where_the_world_origin_is():
    com = np.array([0.1, -0.1, 0.5])
    shift = np.array([100.0, -50.0, 3.0])
    for f in (eq.static_equilibrium, eq.static_equilibrium_dd):
        a = f(FEET, FLAT, 0.7, MASS, com).margin
        b = f(FEET + shift, FLAT, 0.7, MASS, com + shift).margin
        assert b == pytest.approx(a, rel=1e-6)


def test_one_and_two_contacts():
    # one contact: only a CoM right above it balances
    one = FEET[:1]
    n1 = FLAT[:1]
    res = eq.static_equilibrium(one, n1, 0.7, MASS, one[0] + [0, 0, 0.5])
    assert res.in_equilibrium
    res = eq.static_equilibrium(one, n1, 0.7, MASS, one[0] + [0.05, 0, 0.5])
    assert not res.in_equilibrium and res.status == "infeasible" and res.margin == -math.inf
    assert not eq.static_equilibrium_dd(one, n1, 0.7, MASS, one[0] + [0.05, 0, 0.5]).in_equilibrium
    # a trot diagonal: the CoM must be over the segment
    two, n2 = FEET[[0, 3]], FLAT[:2]
    for com, holds in (([0, 0, 0.5], True), ([0, 0.02, 0.5], False)):
        assert eq.static_equilibrium(two, n2, 0.7, MASS, com).in_equilibrium is holds
        assert eq.static_equilibrium_dd(two, n2, 0.7, MASS, com).in_equilibrium is holds


# ----------------------------------------------------------------------------
# dynamics


def test_dynamic_with_zero_acceleration_is_static():
    com = [0.1, 0.1, 0.5]
    s = eq.static_equilibrium(FEET, FLAT, 0.7, MASS, com)
    d = eq.dynamic_equilibrium(FEET, FLAT, 0.7, MASS, com, [0, 0, 0])
    assert d.margin == pytest.approx(s.margin, rel=1e-9)


def test_dynamic_forces_satisfy_newton_euler():
    com, acc, ldot = np.array([0.05, 0.0, 0.5]), [1.0, -0.5, 0.8], [2.0, -3.0, 1.0]
    res = eq.dynamic_equilibrium(FEET, FLAT, 0.7, MASS, com, acc, angular_momentum_rate=ldot)
    assert res.in_equilibrium
    _check_newton_euler(res, FEET, MASS, com, acc, ldot)


def test_angular_momentum_rate_equals_shifting_the_com():
    """Σ(p − c)×f = L̇ with Σf = m g ẑ is Σ(p − c')×f = 0 for L̇ = (c' − c)×(m g ẑ)."""
    com = np.array([0.0, 0.0, 0.5])
    for dx in (0.2, 0.39, 0.45):
        ldot = np.cross([dx, 0, 0], [0, 0, MASS * G])
        d = eq.dynamic_equilibrium(
            FEET, FLAT, 0.7, MASS, com, [0, 0, 0], angular_momentum_rate=ldot
        )
        s = eq.static_equilibrium(FEET, FLAT, 0.7, MASS, com + [dx, 0, 0])
        assert d.in_equilibrium is s.in_equilibrium
        assert d.margin == pytest.approx(s.margin, rel=1e-6, abs=1e-6)


def _mixed_terrain():
    r = _rotation([0, 1, 0], 0.3)
    pos = FEET.copy()
    nrm = FLAT.copy()
    nrm[0] = r @ UP  # one foot on a slope
    pos[1, 2] = 0.15  # one foot on a step
    return pos, nrm


@pytest.mark.parametrize(
    "direction", [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [1, 1, 0.5], [0, 0, -1], [-0.3, 0.2, -1]]
)
@pytest.mark.parametrize("terrain", ["flat", "mixed"])
def test_max_acceleration_consistent_with_dynamic_equilibrium(direction, terrain):
    pos, nrm = (FEET, FLAT) if terrain == "flat" else _mixed_terrain()
    com = np.array([0.05, -0.03, 0.45])
    a_star = eq.max_com_acceleration(pos, nrm, 0.6, MASS, com, direction)
    assert 0 < a_star < math.inf
    unit = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    inside = eq.dynamic_equilibrium(pos, nrm, 0.6, MASS, com, 0.99 * a_star * unit)
    outside = eq.dynamic_equilibrium(pos, nrm, 0.6, MASS, com, 1.01 * a_star * unit)
    assert inside.in_equilibrium
    assert not outside.in_equilibrium
    _check_newton_euler(inside, pos, MASS, com, 0.99 * a_star * unit)


def test_max_acceleration_with_angular_momentum_rate():
    com = [0.0, 0.0, 0.45]
    free = eq.max_com_acceleration(FEET, FLAT, 0.6, MASS, com, [1, 0, 0])
    ldot = [0.0, 0.2 * MASS * G, 0.0]  # equivalent to a CoM shifted by -0.2 m in x
    shifted = eq.max_com_acceleration(FEET, FLAT, 0.6, MASS, [-0.2, 0, 0.45], [1, 0, 0])
    with_ldot = eq.max_com_acceleration(
        FEET, FLAT, 0.6, MASS, com, [1, 0, 0], angular_momentum_rate=ldot
    )
    assert with_ldot == pytest.approx(shifted, rel=1e-6)
    assert with_ldot != pytest.approx(free, rel=1e-3)


# ----------------------------------------------------------------------------
# input validation

GOOD = {
    "positions": FEET,
    "normals": FLAT,
    "friction": 0.7,
    "mass": MASS,
    "com": [0.0, 0.0, 0.5],
}

BAD_CASES = [
    ("positions", np.zeros((0, 3)), "K = 0"),
    ("positions", np.zeros((4, 2)), "shape"),
    ("positions", [[0, 0, 0], [1, 1, np.nan], [0, 1, 0], [1, 0, 0]], "finite"),
    ("positions", [[0, 0, 0], [1, 1, np.inf], [0, 1, 0], [1, 0, 0]], "finite"),
    ("positions", "abc", "numbers"),
    ("normals", np.tile(UP, (3, 1)), "shape"),
    ("normals", [[0, 0, 1], [0, 0, 1], [0, 0, 2], [0, 0, 1]], "normals[2] has norm 2"),
    ("normals", [[0, 0, 1], [0, 0, 0], [0, 0, 1], [0, 0, 1]], "zero"),
    ("normals", [[0, 0, 1], [0, 0, 1], [0, 0, 1], [0, 0, np.nan]], "finite"),
    ("friction", 0.0, "> 0"),
    ("friction", -0.5, "> 0"),
    ("friction", np.nan, "nan"),
    ("friction", np.inf, "finite"),
    ("friction", [0.5, 0.5], "shape"),
    ("friction", [0.5, 0.5, 0.0, 0.5], "friction[2]"),
    ("mass", 0.0, "> 0"),
    ("mass", -3.0, "> 0"),
    ("mass", np.nan, "finite"),
    ("mass", "heavy", "number"),
    ("com", [0.0, 0.0], "shape"),
    ("com", [0.0, np.nan, 0.5], "finite"),
    ("edges", 2, ">= 3"),
    ("edges", 4.5, "integer"),
    ("edges", True, "integer"),
    ("gravity", [0.0, 0.0, np.inf], "finite"),
]


@pytest.mark.parametrize(
    "func", [eq.static_equilibrium, eq.static_equilibrium_dd, "dynamic", "max_acc"]
)
@pytest.mark.parametrize("field,value,fragment", BAD_CASES)
def test_bad_input_names_the_argument(func, field, value, fragment):
    kwargs = dict(GOOD)
    kwargs[field] = value
    if func == "dynamic":
        call = lambda: eq.dynamic_equilibrium(**kwargs, com_acceleration=[0, 0, 0])  # noqa: E731
    elif func == "max_acc":
        call = lambda: eq.max_com_acceleration(**kwargs, direction=[1, 0, 0])  # noqa: E731
    else:
        call = lambda: func(**kwargs)  # noqa: E731
    with pytest.raises(InvalidInputError) as info:
        call()
    assert info.value.source == "equilibrium"
    assert info.value.field == field
    assert fragment in info.value.reason
    assert str(info.value).startswith(f"equilibrium: {field}: ")


@pytest.mark.parametrize(
    "field,value",
    [
        ("com_acceleration", [0.0, np.nan, 0.0]),
        ("com_acceleration", [0.0, 0.0]),
        ("angular_momentum_rate", [np.inf, 0.0, 0.0]),
        ("angular_momentum_rate", [[0.0, 0.0, 0.0]]),
    ],
)
def test_bad_dynamic_input(field, value):
    kwargs = dict(GOOD, com_acceleration=[0.0, 0.0, 0.0])
    kwargs[field] = value
    with pytest.raises(InvalidInputError) as info:
        eq.dynamic_equilibrium(**kwargs)
    assert info.value.field == field


@pytest.mark.parametrize(
    "field,value",
    [
        ("direction", [0.0, 0.0, 0.0]),
        ("direction", [1.0, np.nan, 0.0]),
        ("direction", [1.0, 0.0]),
        ("acceleration_cap", 0.0),
        ("angular_momentum_rate", [0.0, np.nan, 0.0]),
    ],
)
def test_bad_max_acceleration_input(field, value):
    kwargs = dict(GOOD, direction=[1.0, 0.0, 0.0])
    kwargs[field] = value
    with pytest.raises(InvalidInputError) as info:
        eq.max_com_acceleration(**kwargs)
    assert info.value.field == field
    if field == "direction" and value == [0.0, 0.0, 0.0]:
        assert "zero" in info.value.reason


def test_slightly_off_unit_normals_are_accepted():
    nrm = FLAT * (1 + 5e-7)
    assert eq.static_equilibrium(FEET, nrm, 0.7, MASS, [0, 0, 0.5]).in_equilibrium


def test_two_contacts_tolerate_a_wrench_off_their_span_by_rounding_only():
    # two feet on flat ground, the CoM above the line between them: the moment about that line
    # must vanish exactly; a residue of the plan file's rounding (1e-4 N·m here, under 1 ppm of
    # m·g times the lever arm) must not turn that into "not even in the span" (margin -inf),
    # while a real moment about the line still does
    feet = np.array([[0.3, 0.2, 0.0], [-0.3, -0.2, 0.0]])
    normals = np.tile([0.0, 0.0, 1.0], (2, 1))
    axis = (feet[0] - feet[1]) / np.linalg.norm(feet[0] - feet[1])
    com = np.array([0.0, 0.0, 0.5])
    ok = eq.dynamic_equilibrium(feet, normals, [0.7, 0.7], 80.0, com, np.zeros(3),
                             angular_momentum_rate=1e-4 * axis)
    assert ok.in_equilibrium and np.isfinite(ok.margin) and ok.margin > 0
    off = eq.dynamic_equilibrium(feet, normals, [0.7, 0.7], 80.0, com, np.zeros(3),
                              angular_momentum_rate=5.0 * axis)
    assert not off.in_equilibrium and off.margin == -np.inf
