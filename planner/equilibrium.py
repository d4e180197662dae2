r"""Static and dynamic equilibrium tests for a set of point contacts.

These are the feasibility checks the planner runs at every knot of a plan:
given contact points, their surface normals and friction coefficients, the
robot mass and its centre of mass (CoM), can the contacts produce forces that
(a) stay in their friction cones and (b) balance gravity and inertia?

Everything is in SI units, world frame: positions in m, accelerations in
m/s², masses in kg, forces in N, moments in N·m.  Forces are those the ground
applies on the robot.

Friction cones and the generator convention
-------------------------------------------
Contact ``k`` (position :math:`p_k`, unit normal :math:`n_k` pointing from the
surface into the robot, friction :math:`\mu_k`) gets a linearized cone of
``E = edges`` (≥ 3) unit generators

.. math::
    v_{k,e} = \frac{n_k + \mu_k (\cos\theta_e\, t_{k,1} + \sin\theta_e\, t_{k,2})}
                   {\sqrt{1 + \mu_k^2}},
    \qquad \theta_e = \frac{2\pi e}{E} + \varphi_0, \quad e = 0..E-1,
    \quad \varphi_0 = 0,

and the contact force is :math:`f_k = \sum_e \beta_{k,e} v_{k,e}`,
:math:`\beta \ge 0` (the β are in newtons because the generators are unit
vectors).  The tangent basis is built deterministically from the normal:
:math:`t_{k,1}` is the world x axis projected on the tangent plane and
normalized (the world y axis when :math:`|n_{k,x}| \ge 0.9`), and
:math:`t_{k,2} = n_k \times t_{k,1}`.  On flat ground (:math:`n = z`) this
gives :math:`t_1 = x, t_2 = y`, and with ``edges=4`` the generators are
:math:`n \pm \mu x, n \pm \mu y` (normalized): the pyramid of the seed papers.
On a plane tilted about the x or the y axis one generator points straight up
or down the slope.

Every generator lies on the surface of the exact Coulomb cone
:math:`\|f_t\| \le \mu f_n`, so the linearized cone is *inscribed*: it is a
subset of the exact cone (conservative).  Its cross-section is the regular
E-gon inscribed in the circle of radius μ, so a tangential direction halfway
between two generators gets only :math:`\mu\cos(\pi/E)` instead of μ
(0.707 μ for E = 4, 0.981 μ for E = 16, 0.999 μ for E = 64).

Newton–Euler equations
----------------------
With :math:`\hat a` the cross-product matrix of :math:`a`, the contact
wrench about the world origin must equal

.. math::
    \underbrace{\begin{bmatrix} v_{k,e} \\ p_k \times v_{k,e}\end{bmatrix}_{k,e}}_{G}
    \beta
    = \underbrace{m\begin{bmatrix} I_3 \\ \hat c \end{bmatrix}}_{H}\ddot c
    + \underbrace{m\begin{bmatrix} -g \\ c \times (-g) \end{bmatrix}}_{h}
    + \begin{bmatrix} 0 \\ \dot L \end{bmatrix},

i.e. :math:`\sum_k f_k = m(\ddot c - g)` and
:math:`\sum_k p_k \times f_k = m\, c \times (\ddot c - g) + \dot L`
(:math:`\dot L` the rate of the angular momentum about the CoM).  With
:math:`\ddot c = 0, \dot L = 0` this is the static case
:math:`G\beta = Dc + d`, :math:`D = [0;\, m\hat g]`, :math:`d = [-mg;\, 0]`
(Tonneau et al. 2018).  Equivalently the contact wrench must be minus the
gravito-inertial wrench :math:`w = [m(g - \ddot c);\; c \times m(g - \ddot c)]`.
Internally the moments are taken about the CoM (the LPs) or about the
centroid of the contact points (the double description), which is the same
condition in better-conditioned coordinates.

Robust LP (:func:`static_equilibrium`, :func:`dynamic_equilibrium`)
--------------------------------------------------------------------
.. math::
    \max_{\beta, b_0} b_0 \quad\text{s.t.}\quad G\beta = H\ddot c + h
    + [0; \dot L],\quad \beta \ge b_0 \mathbf 1,\quad b_0 \le b_{max},

solved with ``β = γ + b0·1, γ ≥ 0`` so the LP has only 6 rows.
:math:`b_0` (the ``margin``, N) is the smallest generator weight of the best
force distribution: positive when the required wrench is strictly inside the
contact wrench cone, negative when it is outside (``-inf`` when it is not
even in the linear span of the contact wrenches, e.g. one contact and the
CoM not above it).  It shrinks as edges grow, since the load spreads over
more generators.  The cap :math:`b_{max} = m\max(\|g\|, \|g - \ddot c\|, 1)`
keeps the LP bounded when the contacts can squeeze (opposing walls); the
status is then ``"margin_capped"``.  The robot is in equilibrium when
:math:`b_0 > 10^{-6} b_{max}` (``MARGIN_TOLERANCE``).

:math:`\dot L` defaults to 0, as in Fernbach et al. 2017; the planner allows
a small angular-momentum rate :math:`\dot k`, pass it as
``angular_momentum_rate`` (N·m) to test the exact equations it uses.

Many knots on one contact set (:func:`dynamic_equilibrium_margins`)
-------------------------------------------------------------------
With the moments taken about a fixed point (the contacts' centroid) and
:math:`b_0 = b_{max} - b_0'`, the robust LPs of one contact set differ only in
the right-hand side: an optimal basis of one stays dual feasible for all.
The first is solved by HiGHS, the next ones by dual simplex from the last
optimal basis until it is primal feasible, its optimality checked with a
fresh inverse (primal ≥ −1e-10·b_max, reduced costs ≤ 1e-9); where that fails,
HiGHS again. The margins are those of :func:`dynamic_equilibrium` up to
rounding (HiGHS's own tolerances: ≈ 1e-7 N for HyQ).

CoM acceleration bound (:func:`max_com_acceleration`, Fernbach et al. 2017)
---------------------------------------------------------------------------
.. math::
    \alpha^* = \max \alpha \quad\text{s.t.}\quad
    G\beta = H a\,\alpha + h + [0; \dot L],\ \beta \ge 0,\ 0 \le \alpha \le \alpha_{cap},

for a unit direction :math:`a`.  The admissible α form an interval; when
the robot is in (robust) static equilibrium it contains 0 and every
:math:`\alpha \in [0, \alpha^*)` is admissible.

Double description (:func:`static_equilibrium_dd`, seed 001)
-------------------------------------------------------------
The contact wrench cone :math:`\mathcal C = \operatorname{cone}(G)` is turned
from its V-representation (the 6 × K·E generators, moments about the
centroid :math:`\bar p` of the contact points) into an H-representation
:math:`\mathcal C = \{x : A x \ge 0\}` with cddlib (rows of A are the
generators of the dual cone, with a sign flip), cached per contact set.
Membership of the required contact wrench
:math:`x = [m(\ddot c - g);\ (c - \bar p) \times m(\ddot c - g)]` is then a
matrix-vector product; the margin is :math:`\min_i A_i x / \|A_i\|`, the
Euclidean distance (N and N·m mixed, moments about :math:`\bar p`) from x to
the nearest facet hyperplane, i.e. to the cone's boundary when x is inside
(> 0 inside, < 0 outside).  cddlib's cost grows fast with the number of
generators: for K = 4 about 0.5 ms at E = 4, 2 ms at E = 8, 13 ms at E = 16
and 0.1 s at E = 32 per new contact set (the LPs stay below a millisecond).

One or two contacts
-------------------
Their wrench cones are not full-dimensional (rank 3 and 5 instead of 6).
"In equilibrium" then means strictly inside the cone *relative to its span*:
the CoM must be exactly above the single contact, or above the segment of a
trot diagonal; the smallest offset makes the wrench leave the span (LP status
``"infeasible"``, margin ``-inf``; the double description reports minus the
residual of the violated cone equality).
"""

from __future__ import annotations

import functools
import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from planner.errors import InvalidInputError

__all__ = [
    "DEFAULT_GRAVITY",
    "MARGIN_TOLERANCE",
    "EquilibriumResult",
    "contact_wrench_generators",
    "dd_cache_clear",
    "dd_cache_info",
    "dynamic_equilibrium",
    "dynamic_equilibrium_margins",
    "friction_cone_generators",
    "max_com_acceleration",
    "static_equilibrium",
    "static_equilibrium_dd",
]

DEFAULT_GRAVITY: tuple[float, float, float] = (0.0, 0.0, -9.81)
"""Gravity acceleration used when none is given (m/s²)."""

MARGIN_TOLERANCE: float = 1e-6
SPAN_TOLERANCE: float = 1e-6
"""With one or two contacts the required wrench may miss the contact wrenches' span by this
fraction of m·max(‖g‖, ‖g − c̈‖, 1) (forces) and of that times the lever arm (moments)."""
"""In equilibrium when margin > MARGIN_TOLERANCE · m · max(‖g‖, ‖g − c̈‖, 1 m/s²)."""

_SOURCE = "equilibrium"
_NORMAL_TOL = 1e-6
_DEFAULT_ACCELERATION_CAP = 1e3
_DD_CACHE_SIZE = 512
_DD_DECIMALS = 9

Vec3 = Sequence[float] | np.ndarray
ArrayLike = Any


@dataclass(frozen=True)
class EquilibriumResult:
    """Outcome of an equilibrium test.

    Attributes:
        in_equilibrium: True when the required wrench is strictly inside the
            contact wrench cone (margin above the tolerance).
        margin: LP tests: the robust margin b0 in newtons (smallest generator
            weight; capped, see ``status``; ``-inf`` when no forces at all,
            even pulling ones, can produce the wrench).  Double description:
            the signed distance to the cone boundary in wrench space.
        forces: (K, 3) contact forces in N (world frame, applied by the
            ground on the robot) of one admissible solution, when one exists
            (LP tests only); None otherwise.
        status: ``"in_equilibrium"``, ``"margin_capped"`` (in equilibrium, the
            margin reached its cap because the contacts can squeeze: the true
            margin is larger), ``"not_in_equilibrium"``, ``"infeasible"``
            (wrench outside the span of the contact wrenches) or
            ``"solver_error: ..."``.
    """

    in_equilibrium: bool
    margin: float
    forces: np.ndarray | None
    status: str


# ----------------------------------------------------------------------------
# input validation


def _fail(field: str, reason: str) -> InvalidInputError:
    return InvalidInputError(_SOURCE, field, reason)


def _as_float_array(value: ArrayLike, field: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise _fail(field, f"not an array of numbers ({exc})") from None
    return arr


def _check_finite(arr: np.ndarray, field: str) -> None:
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        where = f"{field}[{', '.join(str(int(i)) for i in bad)}]" if arr.ndim else field
        raise _fail(field, f"{where} is {arr[tuple(bad)]}; pass finite numbers")


def _vec3(value: ArrayLike, field: str) -> np.ndarray:
    arr = _as_float_array(value, field)
    if arr.shape != (3,):
        raise _fail(field, f"expected shape (3,), got {arr.shape}")
    _check_finite(arr, field)
    return arr


def _angular_momentum_rate(value: Vec3 | None) -> np.ndarray:
    return np.zeros(3) if value is None else _vec3(value, "angular_momentum_rate")


def _positive_scalar(value: Any, field: str) -> float:
    if isinstance(value, bool):
        raise _fail(field, "expected a number, got a bool")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise _fail(field, f"expected a number, got {value!r}") from None
    if not math.isfinite(x):
        raise _fail(field, f"is {x}; pass a finite number")
    if x <= 0.0:
        raise _fail(field, f"must be > 0, got {x}")
    return x


def _edges(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise _fail("edges", f"expected an integer >= 3, got {value!r}")
    if value < 3:
        raise _fail("edges", f"must be >= 3 (a cone needs at least 3 generators), got {value}")
    return int(value)


def _contacts(
    positions: ArrayLike, normals: ArrayLike, friction: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    pos = _as_float_array(positions, "positions")
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise _fail("positions", f"expected shape (K, 3), got {pos.shape}")
    k = pos.shape[0]
    if k == 0:
        raise _fail("positions", "no contacts (K = 0); pass at least one contact point")
    _check_finite(pos, "positions")

    nrm = _as_float_array(normals, "normals")
    if nrm.shape != (k, 3):
        raise _fail("normals", f"expected shape ({k}, 3) like positions, got {nrm.shape}")
    _check_finite(nrm, "normals")
    norms = np.sqrt(np.einsum("ij,ij->i", nrm, nrm))
    bad = np.flatnonzero(np.abs(norms - 1.0) > _NORMAL_TOL)
    if bad.size:
        i = int(bad[0])
        if norms[i] == 0.0:
            raise _fail("normals", f"normals[{i}] is the zero vector; pass unit vectors")
        raise _fail("normals", f"normals[{i}] has norm {norms[i]:.9g}; pass unit vectors")
    nrm = nrm / norms[:, None]

    mu = _as_float_array(friction, "friction")
    if mu.ndim == 0:
        mu = np.full(k, float(mu))
    elif mu.shape != (k,):
        raise _fail("friction", f"expected a scalar or shape ({k},), got {mu.shape}")
    if np.any(np.isnan(mu)):
        raise _fail("friction", f"friction[{int(np.flatnonzero(np.isnan(mu))[0])}] is nan")
    _check_finite(mu, "friction")
    if np.any(mu <= 0.0):
        i = int(np.flatnonzero(mu <= 0.0)[0])
        raise _fail("friction", f"friction[{i}] is {mu[i]}; must be > 0")
    return pos, nrm, mu


# ----------------------------------------------------------------------------
# generators


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b over the last axis (broadcasting); much cheaper than np.cross on tiny arrays."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _tangent_basis(nrm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic orthonormal tangents (t1, t2), t2 = n × t1, for (K,3) unit normals."""
    ref = np.zeros_like(nrm)
    use_y = np.abs(nrm[:, 0]) >= 0.9
    ref[~use_y, 0] = 1.0
    ref[use_y, 1] = 1.0
    t1 = ref - np.einsum("ij,ij->i", ref, nrm)[:, None] * nrm
    t1 /= np.linalg.norm(t1, axis=1)[:, None]
    t2 = _cross(nrm, t1)
    return t1, t2


def _generators(nrm: np.ndarray, mu: np.ndarray, edges: int) -> np.ndarray:
    """(K, E, 3) unit generators on the exact cone surface (see module docstring)."""
    theta = 2.0 * np.pi * np.arange(edges) / edges
    cos, sin = np.cos(theta), np.sin(theta)
    # exact zeros/ones at multiples of pi/2 keep the LP matrices sparse and clean
    cos[np.abs(cos) < 1e-15] = 0.0
    sin[np.abs(sin) < 1e-15] = 0.0
    t1, t2 = _tangent_basis(nrm)
    tang = cos[None, :, None] * t1[:, None, :] + sin[None, :, None] * t2[:, None, :]
    v = nrm[:, None, :] + mu[:, None, None] * tang
    v /= np.sqrt(1.0 + mu * mu)[:, None, None]
    return v


def friction_cone_generators(normals: ArrayLike, friction: ArrayLike, edges: int = 4) -> np.ndarray:
    """Unit generators of the inscribed linearized friction cones.

    Args:
        normals: (K, 3) unit surface normals (pointing into the robot).
        friction: scalar or (K,) friction coefficients μ > 0.
        edges: generators per contact, E ≥ 3.

    Returns:
        (K, E, 3) array; generator e of contact k is
        ``(n + μ(cos(2πe/E) t1 + sin(2πe/E) t2)) / sqrt(1 + μ²)``.
    """
    nrm = _as_float_array(normals, "normals")
    if nrm.ndim != 2 or nrm.shape[1] != 3:
        raise _fail("normals", f"expected shape (K, 3), got {nrm.shape}")
    _, nrm, mu = _contacts(np.zeros_like(nrm), nrm, friction)
    return _generators(nrm, mu, _edges(edges))


def contact_wrench_generators(
    positions: ArrayLike,
    normals: ArrayLike,
    friction: ArrayLike,
    edges: int = 4,
    reference: Vec3 | None = None,
) -> np.ndarray:
    """The 6 × (K·E) matrix G of contact wrench generators ``[v; (p − r) × v]``.

    Columns are ordered contact-major (column ``k·E + e`` is generator e of
    contact k).  Moments are taken about ``reference`` (default: the world
    origin, as in the seed papers).
    """
    pos, nrm, mu = _contacts(positions, normals, friction)
    e = _edges(edges)
    ref = np.zeros(3) if reference is None else _vec3(reference, "reference")
    return _wrench_generators(pos - ref, _generators(nrm, mu, e)).T.copy()


def _wrench_generators(rel: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(K·E, 6) rows [v; r × v] for positions rel (K,3) relative to the moment point."""
    k, e, _ = v.shape
    mom = _cross(rel[:, None, :], v)
    return np.concatenate([v, mom], axis=2).reshape(k * e, 6)


# ----------------------------------------------------------------------------
# LP back end (HiGHS through highspy, one solver object per thread)

_tls = threading.local()


def _highs() -> Any:
    h = getattr(_tls, "highs", None)
    if h is None:
        try:  # the bare pybind class: no callback machinery and no banner on stdout
            from highspy._core import _Highs as h_cls  # type: ignore[attr-defined]
        except ImportError:  # pragma: no cover - other highspy layouts
            from highspy import Highs as h_cls
        h = h_cls()
        h.setOptionValue("output_flag", False)
        h.setOptionValue("presolve", "off")  # 6-row LPs: presolve only costs time
        _tls.highs = h
    return h


def _solve_lp(
    cols: np.ndarray,
    rhs: np.ndarray,
    cost: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    slack: np.ndarray | None = None,
) -> tuple[str, float, np.ndarray | None]:
    """Maximize cost·x s.t. cols.T x = rhs (within ± ``slack`` per row when given), lower ≤ x ≤ upper.

    ``cols`` is (n, m): one row per variable (column of the constraint
    matrix).  Returns ("optimal" | "infeasible" | "error: ...", objective, x).
    """
    h = _pass_lp(cols, rhs, cost, lower, upper)
    if slack is not None:
        m = len(rhs)
        h.changeRowsBounds(m, np.arange(m, dtype=np.int32), rhs - slack, rhs + slack)
    h.run()
    return _lp_result(h)


def _pass_lp(
    cols: np.ndarray,
    rhs: np.ndarray,
    cost: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
) -> Any:
    """Load the LP of :func:`_solve_lp` into this thread's HiGHS object (not solved)."""
    import highspy

    n, m = cols.shape
    mask = cols != 0.0
    counts = mask.sum(axis=1)
    start = np.zeros(n + 1, dtype=np.int32)
    np.cumsum(counts, out=start[1:])
    index = np.nonzero(mask)[1].astype(np.int32)
    value = cols[mask]
    h = _highs()
    inf = highspy.kHighsInf
    lo = np.where(np.isfinite(lower), lower, -inf)
    up = np.where(np.isfinite(upper), upper, inf)
    h.passModel(
        n, m, int(value.size), int(highspy.MatrixFormat.kColwise),
        int(highspy.ObjSense.kMaximize), 0.0,
        cost, lo, up, rhs, rhs, start, index, value, np.zeros(n, dtype=np.int32),
    )  # fmt: skip
    return h


def _lp_result(h: Any) -> tuple[str, float, np.ndarray | None]:
    """(status, objective, x) of the LP HiGHS object ``h`` has just solved."""
    import highspy

    status = h.getModelStatus()
    if status == highspy.HighsModelStatus.kOptimal:
        x = np.asarray(h.getSolution().col_value, dtype=float)
        return "optimal", float(h.getInfo().objective_function_value), x
    if status in (
        highspy.HighsModelStatus.kInfeasible,
        highspy.HighsModelStatus.kUnboundedOrInfeasible,
    ):
        return "infeasible", -math.inf, None
    return f"error: {h.modelStatusToString(status)}", math.nan, None


def _robust_lp(
    rel: np.ndarray,
    v: np.ndarray,
    mass: float,
    force: np.ndarray,
    moment: np.ndarray,
    cap: float,
) -> EquilibriumResult:
    """max b0 s.t. Σ f = force, Σ rel × f = moment, β ≥ b0 (all per unit mass inside)."""
    k, e, _ = v.shape
    gen = _wrench_generators(rel, v)  # (n, 6)
    n = k * e
    cols = np.empty((n + 1, 6))
    cols[:n] = gen
    cols[n] = gen.sum(axis=0)  # b0 column: G·1
    rhs = np.concatenate([force, moment]) / mass
    cost = np.zeros(n + 1)
    cost[n] = 1.0
    lower = np.zeros(n + 1)
    lower[n] = -math.inf
    upper = np.full(n + 1, math.inf)
    cap_s = cap / mass
    upper[n] = cap_s
    status, obj, x = _solve_lp(cols, rhs, cost, lower, upper)
    if status == "infeasible" and k <= 2:
        # two or fewer contacts span no wrench about the line through them: a required wrench
        # off that span by the rounding of a plan file (1e-9 m, 1e-9 N) is within the
        # tolerance, not outside the cone (relative SPAN_TOLERANCE of the cap and lever arm)
        arm = max(float(np.max(np.linalg.norm(rel, axis=1))), 1e-3)
        slack = SPAN_TOLERANCE * cap_s * np.array([1.0, 1.0, 1.0, arm, arm, arm])
        status, obj, x = _solve_lp(cols, rhs, cost, lower, upper, slack)
    if status == "infeasible":
        return EquilibriumResult(False, -math.inf, None, "infeasible")
    if x is None:
        return EquilibriumResult(False, math.nan, None, f"solver_{status}")
    b0 = x[n]
    margin = b0 * mass
    tol = MARGIN_TOLERANCE * cap_s
    forces = None
    if b0 >= -tol:
        beta = np.maximum(x[:n] + b0, 0.0) * mass
        forces = np.einsum("ke,ked->kd", beta.reshape(k, e), v)
    if b0 > tol:
        label = "margin_capped" if b0 >= cap_s * (1.0 - 1e-9) else "in_equilibrium"
        return EquilibriumResult(True, float(margin), forces, label)
    return EquilibriumResult(False, float(margin), forces, "not_in_equilibrium")


def _cap(mass: float, gravity: np.ndarray, acc: np.ndarray) -> float:
    return mass * max(float(np.linalg.norm(gravity)), float(np.linalg.norm(gravity - acc)), 1.0)


# ----------------------------------------------------------------------------
# public LP tests


def static_equilibrium(
    positions: ArrayLike,
    normals: ArrayLike,
    friction: ArrayLike,
    mass: float,
    com: Vec3,
    edges: int = 4,
    gravity: Vec3 = DEFAULT_GRAVITY,
) -> EquilibriumResult:
    """Robust static-equilibrium LP (Tonneau et al. 2018).

    Finds β ≥ b0·1 with G β = D c + d maximizing b0 (≤ m·max(‖g‖, 1)).

    Args:
        positions: (K, 3) contact points (m).
        normals: (K, 3) unit surface normals, pointing into the robot.
        friction: scalar or (K,) Coulomb friction coefficients, > 0.
        mass: robot mass (kg), > 0.
        com: (3,) centre of mass (m).
        edges: generators per linearized friction cone, ≥ 3.
        gravity: (3,) gravity acceleration (m/s²).

    Returns:
        An :class:`EquilibriumResult`; ``margin`` is b0 in newtons.

    Raises:
        InvalidInputError: on malformed input (names the argument).
    """
    return dynamic_equilibrium(
        positions, normals, friction, mass, com, np.zeros(3), edges=edges, gravity=gravity
    )


def dynamic_equilibrium(
    positions: ArrayLike,
    normals: ArrayLike,
    friction: ArrayLike,
    mass: float,
    com: Vec3,
    com_acceleration: Vec3,
    edges: int = 4,
    angular_momentum_rate: Vec3 | None = None,
    gravity: Vec3 = DEFAULT_GRAVITY,
) -> EquilibriumResult:
    """Robust dynamic-equilibrium LP (Fernbach et al. 2017, with a margin).

    Finds β ≥ b0·1 with G β = H c̈ + h + [0; L̇] maximizing b0, i.e.
    Σ f = m(c̈ − g) and Σ (p − c) × f = L̇.

    Args:
        positions, normals, friction, mass, com, edges, gravity: as in
            :func:`static_equilibrium`.
        com_acceleration: (3,) CoM acceleration c̈ (m/s²).
        angular_momentum_rate: (3,) rate L̇ of the angular momentum about the
            CoM (N·m); None means 0 (the classical assumption).  The planner
            allows a small k̇: pass it here to test the equations it uses.

    Returns:
        An :class:`EquilibriumResult`; ``margin`` is b0 in newtons.
    """
    pos, nrm, mu = _contacts(positions, normals, friction)
    e = _edges(edges)
    m = _positive_scalar(mass, "mass")
    c = _vec3(com, "com")
    acc = _vec3(com_acceleration, "com_acceleration")
    g = _vec3(gravity, "gravity")
    ldot = _angular_momentum_rate(angular_momentum_rate)
    v = _generators(nrm, mu, e)
    return _robust_lp(pos - c, v, m, m * (acc - g), ldot, _cap(m, g, acc))


def max_com_acceleration(
    positions: ArrayLike,
    normals: ArrayLike,
    friction: ArrayLike,
    mass: float,
    com: Vec3,
    direction: Vec3,
    edges: int = 4,
    angular_momentum_rate: Vec3 | None = None,
    gravity: Vec3 = DEFAULT_GRAVITY,
    acceleration_cap: float = _DEFAULT_ACCELERATION_CAP,
) -> float:
    """Largest α* ≥ 0 (m/s²) such that c̈ = α*·direction is admissible (Fernbach 2017).

    Solves max α s.t. G β = H a α + h + [0; L̇], β ≥ 0, 0 ≤ α ≤ cap with a the
    normalized ``direction``.

    Returns:
        α* in m/s²; ``0.0`` when the robot is not in static equilibrium
        (``static_equilibrium(...).in_equilibrium`` is False, with the same
        L̇); ``math.inf`` when α reaches ``acceleration_cap`` (unbounded, e.g.
        pushing upward off flat ground).

    Raises:
        InvalidInputError: on malformed input, including a zero direction.
    """
    pos, nrm, mu = _contacts(positions, normals, friction)
    e = _edges(edges)
    m = _positive_scalar(mass, "mass")
    c = _vec3(com, "com")
    d = _vec3(direction, "direction")
    dn = float(np.linalg.norm(d))
    if dn < 1e-12:
        raise _fail("direction", "is the zero vector; pass a nonzero direction")
    a = d / dn
    g = _vec3(gravity, "gravity")
    ldot = _angular_momentum_rate(angular_momentum_rate)
    cap = _positive_scalar(acceleration_cap, "acceleration_cap")

    v = _generators(nrm, mu, e)
    rel = pos - c
    static = _robust_lp(rel, v, m, -m * g, ldot, _cap(m, g, np.zeros(3)))
    if not static.in_equilibrium:
        return 0.0
    gen = _wrench_generators(rel, v)
    n = gen.shape[0]
    cols = np.zeros((n + 1, 6))
    cols[:n] = gen
    cols[n, :3] = -a  # Σ f − α a = −g   (per unit mass; moments about the CoM)
    rhs = np.concatenate([-g, ldot / m])
    cost = np.zeros(n + 1)
    cost[n] = 1.0
    lower = np.zeros(n + 1)
    upper = np.full(n + 1, math.inf)
    upper[n] = cap
    status, _, x = _solve_lp(cols, rhs, cost, lower, upper)
    if x is None:  # cannot happen when α = 0 is feasible, but stay safe
        return 0.0
    alpha = float(x[n])
    if alpha >= cap * (1.0 - 1e-9):
        return math.inf
    return max(alpha, 0.0)


# ----------------------------------------------------------------------------
# double description


@functools.lru_cache(maxsize=_DD_CACHE_SIZE)
def _dd_hrep(
    key: tuple[int, int, bytes, bytes, bytes],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """H-rep of the contact wrench cone for a (rounded) contact set.

    Returns (A_ineq, A_eq, reference) with unit rows: the cone is
    {x : A_ineq x ≥ 0, A_eq x = 0}, moments about ``reference``.
    """
    import cdd

    k, e, pb, nb, mb = key
    pos = np.frombuffer(pb).reshape(k, 3)
    nrm = np.frombuffer(nb).reshape(k, 3)
    nrm = nrm / np.linalg.norm(nrm, axis=1)[:, None]
    mu = np.frombuffer(mb)
    ref = pos.mean(axis=0)
    gen = _wrench_generators(pos - ref, _generators(nrm, mu, e))  # (n, 6)
    vrep = np.hstack([np.zeros((gen.shape[0], 1)), gen])
    mat = cdd.matrix_from_array(vrep.tolist(), rep_type=cdd.RepType.GENERATOR)
    poly = cdd.polyhedron_from_matrix(mat)
    hmat = cdd.copy_inequalities(poly)
    arr = np.asarray(hmat.array, dtype=float).reshape(-1, 7)
    lin = np.zeros(arr.shape[0], dtype=bool)
    lin[list(hmat.lin_set)] = True
    rows = arr[:, 1:]  # b (column 0) is 0 for a cone, or the trivial row 1 ≥ 0
    norms = np.linalg.norm(rows, axis=1)
    keep = norms > 1e-12
    rows = rows[keep] / norms[keep, None]
    lin = lin[keep]
    a_ineq, a_eq = rows[~lin].copy(), rows[lin].copy()
    for arr_ in (a_ineq, a_eq, ref):
        arr_.setflags(write=False)
    return a_ineq, a_eq, ref


def _dd_key(
    pos: np.ndarray, nrm: np.ndarray, mu: np.ndarray, edges: int
) -> tuple[int, int, bytes, bytes, bytes]:
    def rb(x: np.ndarray) -> bytes:
        return (np.round(x, _DD_DECIMALS) + 0.0).tobytes()  # + 0.0 folds -0.0 into 0.0

    return (pos.shape[0], edges, rb(pos), rb(nrm), rb(mu))


def dd_cache_clear() -> None:
    """Empty the cache of contact-wrench-cone H-representations."""
    _dd_hrep.cache_clear()


def dd_cache_info() -> Any:
    """``functools.lru_cache`` statistics of the H-representation cache."""
    return _dd_hrep.cache_info()


def static_equilibrium_dd(
    positions: ArrayLike,
    normals: ArrayLike,
    friction: ArrayLike,
    mass: float,
    com: Vec3,
    edges: int = 4,
    gravity: Vec3 = DEFAULT_GRAVITY,
    use_cache: bool = True,
) -> EquilibriumResult:
    """Static equilibrium by the double description of the contact wrench cone.

    Same decision as :func:`static_equilibrium` (away from the boundary),
    computed as membership of the required contact wrench
    ``x = [−m g; (c − p̄) × (−m g)]`` (minus the gravity wrench, moments about
    the contact centroid p̄) in the cone {A x ≥ 0} obtained from cddlib.  The
    H-representation is cached per contact set (inputs rounded to 1e-9; up to
    512 sets, least recently used evicted), so repeated calls with the same
    feet and a moving CoM cost a matrix-vector product.

    Returns:
        An :class:`EquilibriumResult` with ``margin = min_i A_i x / ‖A_i‖``
        (distance to the cone boundary in wrench space, > 0 inside; ``inf``
        when the cone is the whole wrench space) and ``forces = None``.  When
        the cone is not full-dimensional (e.g. two contacts) x must satisfy its
        equalities within the tolerance, else the margin is minus the largest
        equality residual.
    """
    pos, nrm, mu = _contacts(positions, normals, friction)
    e = _edges(edges)
    m = _positive_scalar(mass, "mass")
    c = _vec3(com, "com")
    g = _vec3(gravity, "gravity")
    key = _dd_key(pos, nrm, mu, e)
    a_ineq, a_eq, ref = _dd_hrep(key) if use_cache else _dd_hrep.__wrapped__(key)
    force = -m * g
    x = np.concatenate([force, _cross(c - ref, force)])
    tol = MARGIN_TOLERANCE * _cap(m, g, np.zeros(3))
    if a_eq.shape[0]:
        resid = float(np.max(np.abs(a_eq @ x)))
        if resid > tol:
            return EquilibriumResult(False, -resid, None, "not_in_equilibrium")
    margin = float(np.min(a_ineq @ x)) if a_ineq.shape[0] else math.inf
    if margin > tol:
        return EquilibriumResult(True, margin, None, "in_equilibrium")
    return EquilibriumResult(False, margin, None, "not_in_equilibrium")


# ----------------------------------------------------------------------------
# many knots on one contact set


_BASIS_FEAS_TOL = 1e-10  # × cap (per unit mass): primal feasibility of a reused basis
_BASIS_DUAL_TOL = 1e-9  # reduced costs (objective per unit b0): dual feasibility
_DUAL_SIMPLEX_MAX_PIVOTS = 30
_PIVOT_TOL = 1e-9  # entering columns: |alpha_j| at least this × max |alpha|


def _lp_basis(n: int) -> tuple[np.ndarray, bool] | None:
    """The optimal basis HiGHS just found for a robust LP with ``n`` generator columns.

    Returns (indices of the 6 basic columns, True when b0 is nonbasic at its cap), or
    None when the basis cannot be reused (invalid, a basic row, or a column nonbasic
    anywhere but at the bound a reuse assumes).
    """
    import highspy

    basis = _highs().getBasis()
    if not basis.valid:
        return None
    basic_s = highspy.HighsBasisStatus.kBasic
    if basic_s in basis.row_status:
        return None
    status = np.array([int(x) for x in basis.col_status])
    if status.size != n + 1:
        return None
    basic = np.flatnonzero(status == int(basic_s))
    if basic.size != 6:
        return None
    nonbasic = status != int(basic_s)
    if np.any(status[:n][nonbasic[:n]] != int(highspy.HighsBasisStatus.kLower)):
        return None
    b0_at_cap = bool(nonbasic[n])
    if b0_at_cap and status[n] != int(highspy.HighsBasisStatus.kUpper):
        return None
    return basic, b0_at_cap


def _reduced_costs(a: np.ndarray, cost: np.ndarray, basis: np.ndarray,
                   binv: np.ndarray) -> np.ndarray:
    d = cost - (cost[basis] @ binv) @ a  # ≤ 0 on every column when dual feasible
    d[basis] = 0.0
    return d  # type: ignore[no-any-return]


def _dual_simplex(
    a: np.ndarray, cost: np.ndarray, b: np.ndarray, basis: np.ndarray, tol_p: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """max cost·x s.t. a x = b, x ≥ 0 by dual simplex from a dual-feasible ``basis``.

    Returns (basis, B⁻¹) once x_B = B⁻¹ b ≥ −tol_p, with the dual feasibility of that
    basis checked afresh (reduced costs ≤ 1e-9), i.e. an optimal basis; None when a
    basis is singular, not dual feasible, or the pivots run out (the caller then asks
    HiGHS).
    """
    try:
        binv = np.linalg.inv(a[:, basis])
    except np.linalg.LinAlgError:
        return None
    basis = basis.copy()
    for _ in range(_DUAL_SIMPLEX_MAX_PIVOTS):
        xb = binv @ b
        low = float(xb.min())
        if not math.isfinite(low):
            return None
        if low >= -tol_p:
            # certify with a fresh inverse (the pivots below update it in product form)
            try:
                binv = np.linalg.inv(a[:, basis])
            except np.linalg.LinAlgError:
                return None
            if ((binv @ b).min() < -tol_p
                    or _reduced_costs(a, cost, basis, binv).max() > _BASIS_DUAL_TOL):
                return None
            return basis, binv
        d = _reduced_costs(a, cost, basis, binv)
        # leaving row: the largest infeasibility relative to its row of B⁻¹ (dual
        # steepest edge with the reference weights ‖B⁻¹_r‖²)
        r = int((np.minimum(xb, 0.0) ** 2 / (binv * binv).sum(axis=1)).argmax())
        alpha = binv[r] @ a  # 1 on the leaving column, 0 on the other basic ones
        idx = np.flatnonzero(alpha < -_PIVOT_TOL * float(np.abs(alpha).max()))
        if idx.size == 0:
            return None  # primal infeasible (or only tiny pivots): let HiGHS decide
        j = int(idx[(d[idx] / alpha[idx]).argmin()])
        col = binv @ a[:, j]  # col[r] == alpha[j]
        if not col[r] < 0.0:
            return None
        pivot_row = binv[r] / col[r]
        binv = binv - col[:, None] * pivot_row[None, :]
        binv[r] = pivot_row
        basis[r] = j
    return None


def dynamic_equilibrium_margins(
    positions: ArrayLike,
    normals: ArrayLike,
    friction: ArrayLike,
    mass: float,
    coms: ArrayLike,
    com_accelerations: ArrayLike,
    edges: int = 4,
    angular_momentum_rates: ArrayLike | None = None,
    gravity: Vec3 = DEFAULT_GRAVITY,
) -> np.ndarray:
    """The margins of :func:`dynamic_equilibrium` for many CoM states on one contact set.

    Row i of ``coms``, ``com_accelerations`` and ``angular_momentum_rates`` ((n, 3)
    each; the rates default to 0) is one robust LP, and entry i of the result (N) is
    the ``margin`` that ``dynamic_equilibrium(positions, normals, friction, mass,
    coms[i], com_accelerations[i], edges, angular_momentum_rates[i], gravity)``
    returns, up to rounding.

    With the moments taken about a fixed point (the centroid of the contacts) instead
    of the CoM, and ``b0 = cap − b0'``, the LPs differ only in their right-hand side:
    an optimal basis of one is dual feasible for all (reduced costs do not depend on
    the right-hand side). The first row is solved by HiGHS (the very LP of
    :func:`dynamic_equilibrium`); each next row starts from the last optimal basis and
    pivots by dual simplex until the basis is primal feasible too (generator weights
    ≥ −1e-10·cap), its dual feasibility checked again (reduced costs ≤ 1e-9): that is
    the LP optimum, read from a 6 × 6 solve. A row where this fails (no usable basis,
    singular, too many pivots) gets its own HiGHS LP. Cones that are not
    full-dimensional (one or two contacts, where equalities decide) are solved by
    HiGHS row by row.
    """
    pos, nrm, mu = _contacts(positions, normals, friction)
    e = _edges(edges)
    m = _positive_scalar(mass, "mass")
    g = _vec3(gravity, "gravity")
    c = _as_float_array(coms, "coms")
    if c.ndim != 2 or c.shape[1] != 3:
        raise _fail("coms", f"expected shape (n, 3), got {c.shape}")
    n_rows = c.shape[0]
    acc = _as_float_array(com_accelerations, "com_accelerations")
    if acc.shape != (n_rows, 3):
        raise _fail("com_accelerations", f"expected shape ({n_rows}, 3), got {acc.shape}")
    ldot = (np.zeros((n_rows, 3)) if angular_momentum_rates is None
            else _as_float_array(angular_momentum_rates, "angular_momentum_rates"))
    if ldot.shape != (n_rows, 3):
        raise _fail("angular_momentum_rates", f"expected shape ({n_rows}, 3), got {ldot.shape}")
    for arr, field in ((c, "coms"), (acc, "com_accelerations"), (ldot, "angular_momentum_rates")):
        _check_finite(arr, field)
    v = _generators(nrm, mu, e)
    n = pos.shape[0] * e
    margins = np.full(n_rows, np.nan)
    if n_rows == 0:
        return margins
    ref = pos.mean(axis=0)
    gen = _wrench_generators(pos - ref, v)  # (n, 6), moments about ref
    full = n_rows > 1 and pos.shape[0] >= 3 and np.linalg.matrix_rank(gen) == 6
    # standard form: columns [G | −G·1] for (γ, b0' = cap − b0) ≥ 0, maximize −b0'
    a = np.empty((6, n + 1))
    a[:, :n] = gen.T
    a[:, n] = -gen.sum(axis=0)
    cost = np.zeros(n + 1)
    cost[n] = -1.0
    force = m * (acc - g)  # (n_rows, 3)
    rhs = np.concatenate([force, ldot + _cross(c - ref, force)], axis=1) / m  # about ref
    cap_s = np.maximum(np.maximum(float(np.linalg.norm(g)), np.linalg.norm(g - acc, axis=1)),
                       1.0)  # _cap / m, per row
    b_std = rhs + cap_s[:, None] * a[:, n][None, :]  # rhs − cap·(G·1)
    tol_p = _BASIS_FEAS_TOL * cap_s
    todo = np.arange(n_rows)  # rows without a margin yet, in order
    basis: np.ndarray | None = None
    binv: np.ndarray | None = None
    while todo.size:
        if basis is not None and binv is not None:
            # every open row for which the current optimal basis is primal feasible
            xb = binv @ b_std[todo].T  # (6, t)
            ok = np.all(xb >= -tol_p[todo][None, :], axis=0)
            where = np.flatnonzero(basis == n)
            b0p = np.maximum(xb[where[0]], 0.0) if where.size else np.zeros(todo.size)
            margins[todo[ok]] = (cap_s[todo[ok]] - b0p[ok]) * m
            todo = todo[~ok]
            if not todo.size:
                break
            sol = _dual_simplex(a, cost, b_std[todo[0]], basis, float(tol_p[todo[0]]))
            if sol is not None:
                basis, binv = sol
                continue
        i = int(todo[0])
        todo = todo[1:]
        r = _robust_lp(pos - c[i], v, m, force[i], ldot[i], _cap(m, g, acc[i]))
        margins[i] = r.margin
        basis = binv = None
        if full and todo.size and math.isfinite(r.margin):
            got = _lp_basis(n)
            if got is not None:
                # b0 basic ⇔ b0' basic; b0 at its cap ⇔ b0' = 0, nonbasic: the same columns
                try:
                    inv = np.linalg.inv(a[:, got[0]])
                except np.linalg.LinAlgError:
                    continue
                if _reduced_costs(a, cost, got[0], inv).max() <= _BASIS_DUAL_TOL:
                    basis, binv = got[0], inv
    return margins
