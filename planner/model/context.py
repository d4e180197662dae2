"""The shared model under construction: variables, constraints and cost terms.

Each constraint family (``gait``, ``regions``, ``yaw``, ``kinematics``,
``swing``, ``dynamics``, ``friction``, ``torque``, ``costs``) is a function that
takes a :class:`ModelContext`, adds its variables and constraints to it and
stores the handles the later families need.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from ..problem import Problem
from .gait import Schedule

GRAVITY = np.array([0.0, 0.0, -9.81])


def block_map(mats: np.ndarray) -> sp.csr_matrix:
    """Sparse (n·m, 3n) matrix applying ``mats[k]ᵀ`` (mats (n,3,m)) to row k of a C-order flattened (n,3) array.

    ``(block_map(M) @ vec(X))[k·m + j] = Σ_i M[k, i, j] X[k, i]``: one linear operator for
    every knot instead of per-coordinate products (cvxpy canonicalizes it in one step).
    """
    n, three, m = mats.shape
    rows = (np.arange(n)[:, None, None] * m + np.arange(m)[None, None, :]).repeat(three, axis=1)
    cols = (np.arange(n)[:, None, None] * three + np.arange(three)[None, :, None]).repeat(m, axis=2)
    return sp.csr_matrix((mats.ravel(), (rows.ravel(), cols.ravel())), shape=(n * m, n * three))


def flat(rows: Any) -> Any:
    """A (n,3) expression flattened row by row (C order)."""
    n, w = rows.shape
    return cp.reshape(rows, (n * w,), order="C")


def in_frames(rows: Any, rotations: np.ndarray) -> Any:
    """(K,3) components R_kᵀ v_k of the rows v_k of a (K,3) expression, for constant R_k (K,3,3)."""
    k = rows.shape[0]
    return cp.reshape(block_map(rotations) @ flat(rows), (k, 3), order="C")


def abs_le(x: Any, bound: Any) -> list[Any]:
    """|x| ≤ bound as two linear inequalities.

    Written out instead of ``cp.abs(x) <= bound``: cvxpy 1.9 propagates bounds
    onto the auxiliary variable of ``abs`` and, for a product of a constant
    matrix with zeros and an unbounded variable, computes 0·∞ = NaN bounds,
    which HiGHS then reads as a fixed column and declares the model infeasible.
    """
    return [x <= bound, -x <= bound]


@dataclass
class Fixed:
    """Integer decisions of the MILP handed to the conic stage.

    Attributes:
        swing: (N_t, 4) gait matrix.
        surfaces: surface index (into ModelContext.surfaces) of every variable foothold.
        yaw_segments: segment index of every yaw node (None: one segment).
        footholds: (n_var, 3) MILP footholds (linearization point of the conic stage).
    """

    swing: np.ndarray
    surfaces: np.ndarray
    yaw_segments: np.ndarray | None
    footholds: np.ndarray
    com: np.ndarray
    time: np.ndarray
    forces: np.ndarray  # (4, K_milp, 3)
    yaw: np.ndarray  # (n_slots + 1,) yaw deviation from the reference at the slot boundaries, rad
    torque_scale: np.ndarray | None = None  # (4, 3) extra factor on each joint's torque limit (torque repair)
    torque_jacobians: np.ndarray | None = None  # (4, K, 3, 3) per-knot world-frame R·J(q) (torque repair)


@dataclass
class ModelContext:
    problem: Problem
    schedule: Schedule
    stage: str  # "milp" or "conic"
    fixed: Fixed | None = None
    constraints: list[Any] = field(default_factory=list)
    costs: list[Any] = field(default_factory=list)
    binaries: int = 0
    # filled by the families
    surfaces: list[Any] = field(default_factory=list)  # usable Surface objects (inset not empty)
    initial_feet: np.ndarray | None = None  # (4,3)
    initial_surface: np.ndarray | None = None  # (4,) index into surfaces
    goal_com: np.ndarray | None = None  # (3,) z unknown -> only xy used
    goal_feet: np.ndarray | None = None  # (4,3) nominal stance at the goal
    ref: Any = None  # BodyReference at the knots of this stage
    ref_nodes: Any = None  # BodyReference at the slot boundaries (yaw nodes)
    # (3,) (δφ, δθ, δψ) rad, the body's deviation from ``ref`` at knot 0: 0 but for a plan that
    # continues another's reference from its state (see planner.model.assemble.stage_reference)
    start_deviation: np.ndarray = field(default_factory=lambda: np.zeros(3))
    swing: Any = None  # (N_t,4) ndarray or Variable
    contact: Any = None  # (K,4) ndarray or Expression
    foothold_var: Any = None  # (n_var,3) Variable
    footholds: Any = None  # (n_footholds,3) Expression incl. initial constants
    foothold_class: Any = None  # (n_footholds, C) ndarray or Expression
    cone_classes: list[Any] = field(default_factory=list)  # (normal, friction) per class
    region_choice: Any = None  # Variable (n_var, R) or None
    yaw_nodes: Any = None  # (N_t+1,) expression: reference yaw + deviation at the slot boundaries
    yaw_deviation_nodes: Any = None  # (N_t+1,) expression, δψ (start_deviation[2] at the start)
    tilt_deviation: Any = None  # (K,2) Variable (δφ, δθ) roll and pitch deviation, conic stage; None: 0
    cos_nodes: Any = None
    sin_nodes: Any = None
    yaw_segment_choice: Any = None
    com: Any = None  # (K,3)
    vel: Any = None
    acc: Any = None
    forces: list[Any] = field(default_factory=list)  # 4 × (K,3)
    margin: Any = None  # (K,)
    ang_mom: Any = None  # (K,3)
    ang_rate: Any = None  # (K,3)
    params: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def mass(self) -> float:
        return float(self.problem.robot.mass_kg + self.problem.options.payload_kg)

    @property
    def n_knots(self) -> int:
        return self.schedule.n_knots

    def feet(self, leg: int) -> Any:
        """(K,3) expression: the foothold leg ``leg`` stands on (or lifts off from) at each knot."""
        idx = self.schedule.foothold_at[leg]
        sel = np.zeros((self.n_knots, self.schedule.n_footholds))
        sel[np.arange(self.n_knots), idx] = 1.0
        return sel @ self.footholds

    def ref_rotations(self) -> np.ndarray:
        """(K,3,3) reference base orientation R_ref of every knot (base axes to world)."""
        cached = self.extra.get("ref_rotations")
        if cached is None:
            cached = self.extra["ref_rotations"] = self.ref.rotations
        return cached  # type: ignore[no-any-return]

    def heading_rotations(self) -> np.ndarray:
        """(K,3,3) Rz(ψ_ref) of every knot: the heading frame, gravity stays vertical."""
        cached = self.extra.get("heading_rotations")
        if cached is None:
            cached = self.extra["heading_rotations"] = self.ref.yaw_rotations
        return cached  # type: ignore[no-any-return]

    def is_free(self) -> bool:
        return not isinstance(self.swing, np.ndarray)
