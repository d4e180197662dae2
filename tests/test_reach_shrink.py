"""The per-face deviation shrink of eq. 12 (kinematics.face_shrinks_m) holds for sampled deviations.

For every point y of the shrunk constraint polytope ``{A y ≤ b − A c − s}`` and every yaw
deviation |δψ| ≤ D, roll and pitch deviations |δφ|, |δθ| ≤ D_t and chord error e (horizontal,
|e| ≤ √2 ε |c_xy|), the true base-frame foot ``q = Tᵀ Rzᵀ (y + Rz c + e + d × c)`` (the model's
``y = R_refᵀ(p − r) − Rz~ c − d × c`` solved for the foot) lies in the raw reach polytope.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.spatial import HalfspaceIntersection

from planner.body_reference import rotation_zyx
from planner.model.kinematics import face_shrinks_m, polytope_shrinks_m, shrink_excess_m
from planner.robot import LEGS, load_robot

CHORD_ERROR = 0.002
BOUNDS = [(0.02, 0.02), (0.1, 0.05), (0.2, 0.0), (0.0, 0.1)]


def _samples(d: float, dt: float, rng: np.random.Generator) -> np.ndarray:
    """(n,3) (δψ, δθ, δφ): every corner, edge and face centre of the box, and random ones."""
    grid = np.array(list(itertools.product((-1, 0, 1), repeat=3)), float)
    rand = rng.uniform(-1, 1, (60, 3))
    return np.vstack([grid, rand]) * np.array([d, dt, dt])


SETS = ["reach_polytopes", "stride_polytopes"]  # the standard and the long-stride polytopes


def _worst_violation(robot, i: int, d: float, dt: float, factor: float = 1.0,  # type: ignore[no-untyped-def]
                     which: str = "reach_polytopes") -> float:
    poly, c = getattr(robot, which)[i], np.asarray(robot.nominal_feet_m[i], float)
    a, b = np.asarray(poly.A), np.asarray(poly.b)
    s = factor * polytope_shrinks_m(a, b, poly.vertices, c, d, dt, CHORD_ERROR)
    b_rel = b - a @ c - s
    assert np.all(b_rel > 0)
    verts = HalfspaceIntersection(np.column_stack([a, -b_rel]), np.zeros(3)).intersections
    rng = np.random.default_rng(7 + i)
    ys = np.vstack([verts, rng.dirichlet(np.full(len(verts), 0.3), 40) @ verts])
    e_len = math.sqrt(2) * CHORD_ERROR * float(np.linalg.norm(c[:2]))
    angles = np.linspace(0, 2 * math.pi, 8, endpoint=False)
    errs = np.vstack([np.zeros(2), e_len * np.column_stack([np.cos(angles), np.sin(angles)])])
    worst = -math.inf
    for psi, theta, phi in _samples(d, dt, rng):
        rz = rotation_zyx(np.array([psi]), np.zeros(1), np.zeros(1))[0]
        t = rotation_zyx(np.zeros(1), np.array([theta]), np.array([phi]))[0]
        dxc = np.cross(np.array([phi, theta, 0.0]), c)
        for e in errs:
            w = ys + rz @ c + np.array([e[0], e[1], 0.0]) + dxc  # (n,3) R_refᵀ(p − r)
            q = w @ rz @ t  # rows: Tᵀ Rzᵀ w
            worst = max(worst, float(np.max(q @ a.T - b)))
    return worst


@pytest.mark.parametrize("name", ["hyq", "go1"])
@pytest.mark.parametrize(("d", "dt"), BOUNDS)
@pytest.mark.parametrize("which", SETS)
def test_shrunk_polytope_stays_inside_under_deviations(name: str, d: float, dt: float, which: str) -> None:
    robot = load_robot(name)
    for i, leg in enumerate(LEGS):
        assert _worst_violation(robot, i, d, dt, which=which) <= 1e-12, (name, leg, d, dt, which)


@pytest.mark.parametrize("name", ["hyq", "go1"])
def test_sampling_discriminates(name: str) -> None:
    """Without the shrink, or with 60 % of it, some sampled deviation takes a foot outside."""
    robot = load_robot(name)
    for d, dt in [(0.1, 0.05), (0.02, 0.02)]:
        assert _worst_violation(robot, 0, d, dt, factor=0.0) > 1e-3
        assert _worst_violation(robot, 0, d, dt, factor=0.6) > 0.0


@pytest.mark.parametrize("name", ["hyq", "go1"])
@pytest.mark.parametrize("which", SETS)
def test_tightened_shrink_is_its_own_certificate(name: str, which: str) -> None:
    """The tightened shrink passes its own check (no face's excess above 0) and is no larger
    than the bound over the raw polytope's vertices (the always-exact start)."""
    robot = load_robot(name)
    for i in range(4):
        poly, c = getattr(robot, which)[i], np.asarray(robot.nominal_feet_m[i], float)
        a, b = np.asarray(poly.A), np.asarray(poly.b)
        for d, dt in BOUNDS:
            s = polytope_shrinks_m(a, b, poly.vertices, c, d, dt, CHORD_ERROR)
            raw = face_shrinks_m(a, poly.vertices, c, d, dt, CHORD_ERROR)
            assert np.all(s <= raw + 1e-15)
            excess = shrink_excess_m(a, b, c, s, d, dt, CHORD_ERROR)
            assert excess is not None and np.all(excess <= 0.0)
            assert np.all(shrink_excess_m(a, b, c, raw, d, dt, CHORD_ERROR) <= 0.0)


def _x_chord(a: np.ndarray, rel: np.ndarray) -> float:
    """Length of the chord along x through y = 0 of {a y <= rel}."""
    r = a[:, 0]
    return float(np.min(rel[r > 1e-9] / r[r > 1e-9]) + np.min(rel[r < -1e-9] / -r[r < -1e-9]))


@pytest.mark.parametrize(("name", "need"), [("hyq", 0.60), ("go1", 0.36)])
def test_model_stride_covers_the_gap(name: str, need: float) -> None:
    """With 0.02 rad deviation bounds the long-stride constraint polytope (what the MILP sees) spans
    a 50 cm (HyQ) / 30 cm (Go1) gap plus the 3 cm insets along x through the nominal foot, and
    the per-face shrink keeps at least as much of it as the uniform radius 2ρ sin(D/2) + D_t ρ3
    (ρ, ρ3 the polytope's largest horizontal and 3-D distances from the nominal foot)."""
    robot = load_robot(name)
    d, dt = 0.02, 0.02
    for i, leg in enumerate(LEGS):
        poly, c = robot.stride_polytopes[i], np.asarray(robot.nominal_feet_m[i], float)
        a, b = np.asarray(poly.A), np.asarray(poly.b)
        base = b - a @ c
        s = polytope_shrinks_m(a, b, poly.vertices, c, d, dt, CHORD_ERROR)
        rho = float(np.max(np.linalg.norm(poly.vertices[:, :2] - c[:2], axis=1)))
        rho3 = float(np.max(np.linalg.norm(poly.vertices - c, axis=1)))
        uniform = (np.linalg.norm(a[:, :2], axis=1) * (2 * rho * math.sin(d / 2)
                   + math.sqrt(2) * CHORD_ERROR * float(np.linalg.norm(c[:2]))) + dt * rho3)
        assert _x_chord(a, base - s) >= need, (name, leg, _x_chord(a, base - s))
        assert _x_chord(a, base - s) >= _x_chord(a, base - uniform), (name, leg)
