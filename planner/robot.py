"""Quadruped robot models: everything the planner needs, computed from the URDF.

A robot is described by a small TOML file (bundled ones live in
``planner/robots/``) that only names the URDF, the four foot frames and the
nominal standing configuration::

    name = "hyq"
    description = "IIT HyQ hydraulic quadruped"
    urdf = "example-robot-data:hyq_description/robots/hyq_no_sensors.urdf"
    [feet]
    LF = "lf_foot"
    RF = "rf_foot"
    LH = "lh_foot"
    RH = "rh_foot"
    [nominal]
    srdf = "example-robot-data:hyq_description/srdf/hyq.srdf"
    state = "standing"
    # or, instead of srdf + state:   [nominal.joints]  lf_haa_joint = -0.2 ...

``urdf`` and ``srdf`` are either ``"example-robot-data:<path>"`` (a file of the
``example-robot-data`` package, found at run time under
``<site-packages>/cmeel.prefix/share/example-robot-data/robots/``), a path
relative to the TOML file, or an absolute path.

Everything else (masses, inertia, hip positions, joint and effort limits, foot
Jacobians, reach boxes and polytopes) is computed from the URDF with pinocchio; nothing is
typed by hand. Legs are always named ``LF RF LH RH`` (left-front, right-front,
left-hind, right-hind), and arrays with one row per leg follow that order.

Conventions: the model has a free-flyer root joint. ``q_nominal`` puts the base
at ``(0, 0, h)`` with identity orientation, ``h`` chosen so that the lowest foot
is at ``z = 0``. Positions "relative to the CoM" are ``p - com`` at the
nominal configuration, in base axes (world axes at identity orientation).
Units are in the names: ``_m``, ``_kg``, ``_kgm2``, ``_nm``, ``_rad``.

Reach box (``reach_lower_m``, ``reach_upper_m``). The planner constrains every
foothold with ``|foot - (com + R(yaw) c_l)| <= w_l`` where ``c_l`` and ``w_l``
are the centre and half-width of leg ``l``'s box, so the box must be an *inner*
approximation of what the leg reaches within its joint limits. It is built as
follows (``h`` = nominal CoM height):

1. joint limits shrunk by 2 % of each joint's range on both sides (margin);
2. an outer box: the bounding box of the foot positions of a 10 x 10 x 10 grid
   of joint angles within those limits;
3. intersected with a working box around the nominal foot: x within
   +-0.4 h, y within +-0.25 h, z from nominal - 0.2 h (body higher) to
   nominal + 0.25 h (body lower);
4. intersected with separation constraints: a foot stays on its own side of
   the body's sagittal plane with ``|y_base| >= 0.3 |y_nominal,base|``, and the
   front and hind boxes stay ``0.05 h`` away from the mid-point between the
   front and hind nominal feet, so they never overlap in x;
5. shrunk toward the nominal foot until every point of a 3 x 3 x 3 grid on the
   box (corners, edge mid-points, face centres, centre) and then of a denser
   5 x 5 x 5 grid passes IK within the margin limits with an error below
   ``1e-4`` m: each failing point moves the faces it lies on 10 % closer to
   the nominal foot.

The grid check is a numerical certificate, not a proof: the reachable set is
not convex in general, but with the margin on the joint limits and the dense
final grid the box corners, faces and interior pass IK (tests check corners,
centres and random points).

Reach polytope (``reach_polytopes``, one :class:`ReachPolytope` per leg). A
tighter inner model of the same set, in the same frame (foot relative to the
nominal CoM, base axes): ``{p : A p <= b}`` with the 26 face normals of the
axes, the edge diagonals and the corner diagonals (unit rows), as SL1M uses
reachable-set polytopes. Built as follows:

1. the same joint-limit margin (2 %) and FK grid as the box;
2. a larger working region around the nominal foot: x within +-0.6 h, y within
   +-0.35 h, z from nominal - 0.35 h to nominal + 0.6 h, intersected with the
   box's separation rules (own side of the sagittal plane, front/hind split
   gap); each offset ``b_i`` starts at the smaller of the support functions of
   the FK grid and of that region along ``A_i``;
3. each face is pulled in to where the ray from the nominal foot along its
   normal leaves the IK-reachable set (7 bisections), but not inside the reach
   box (``b_i >=`` the box's support);
4. shrunk toward the nominal foot until every vertex, and then also every edge
   mid-point, face centroid, the mid-points between the nominal foot and each
   vertex and face centroid, and the vertex mean, pass IK within the margin
   limits with an error below ``1e-4`` m: a failing point moves the faces it
   lies on (all faces for the vertex mean) toward the nominal foot, by the
   factor that brings the point to the farthest passing point on its way to
   the nominal foot (at most halfway). Faces already at the box's support stay
   there while the point lies on another face that can move; only then may
   they go inside the box, first down to the box's axis chords through the
   nominal foot (so the polytope is at least as large as the box along each
   axis through the nominal foot), then to ``0.01 h`` from the nominal foot;
5. faces that are not facets (fewer than three vertices) are dropped; vertices
   come from ``scipy.spatial.HalfspaceIntersection`` around the nominal foot.

Long-stride polytope (``stride_polytopes``): the same construction with the 4
steep x-z directions ``(+-1, 0, +-2)/sqrt(5)`` added to the normals, x within
+-0.9 h in step 2, and a second floor in steps 3 and 4: every face keeps the
segment along base x through the nominal foot out to 95 % of where the rays
along -x and +x leave the IK-reachable set (the reach along x at the nominal
height, what a step across a gap needs, is not cut by the diagonal faces; the
steep faces taper the polytope around the segment's ends). Along x at the
nominal height HyQ's reaches 0.72 m (the standard one 0.50 m), Go1's 0.38 m
(0.28 m). It has little vertical room at the stride's ends, so a foot there
cannot lift straight up over a riser: the planner uses it only for routes
with a gap wider than a standard stride (``Options.long_stride``).

A leg whose nominal foot and FK grid are the mirror image (about the base's
x = 0 and/or y = 0 plane) of a leg already built gets that leg's polytope
mirrored, once its vertices pass IK; HyQ is built once, Go1 twice (its knees
all bend the same way). The same caveat as for the box applies: a numerical
certificate on the checked points, not a proof (tests check vertices, edge
mid-points, face centroids and random interior points with IK on the URDF
limits). :meth:`Robot.reach_figures` turns the polytopes into step length and
riser figures.
"""

from __future__ import annotations

import difflib
import functools
import importlib.metadata
import math
import os
import sys
import sysconfig
import threading
import tomllib
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from itertools import product
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from scipy.optimize import least_squares
from scipy.spatial import HalfspaceIntersection, cKDTree

from planner.errors import RobotError

__all__ = [
    "LEGS",
    "MAX_BODY_PITCH_RAD",
    "ReachFigures",
    "ReachPolytope",
    "Robot",
    "bundled_robots",
    "load_robot",
]

LEGS: tuple[str, ...] = ("LF", "RF", "LH", "RH")
"""Leg names, always in this order: left-front, right-front, left-hind, right-hind."""

MAX_BODY_PITCH_RAD: float = math.radians(25.0)
"""Largest body pitch the planner allows; :meth:`Robot.reach_figures` reports the riser at it."""

_LEG_SIGNS: dict[str, tuple[int, int]] = {
    "LF": (1, 1),
    "RF": (1, -1),
    "LH": (-1, 1),
    "RH": (-1, -1),
}
_LEG_WORDS: dict[str, str] = {
    "LF": "front-left (x > 0, y > 0)",
    "RF": "front-right (x > 0, y < 0)",
    "LH": "hind-left (x < 0, y > 0)",
    "RH": "hind-right (x < 0, y < 0)",
}

_ROBOTS_DIR = Path(__file__).resolve().with_name("robots")
_ERD_PREFIX = "example-robot-data:"
_ERD_SUBDIR = Path("cmeel.prefix", "share", "example-robot-data", "robots")

# Reach-box construction parameters (fractions of the nominal CoM height h).
_LIMIT_MARGIN_FRAC = 0.02  # of each joint range, kept free at both ends
_FK_GRID_PER_JOINT = 10  # outer box and IK seeds: a 10 x 10 x 10 grid of joint angles
_WORK_HALF_X_FRAC = 0.40
_WORK_HALF_Y_FRAC = 0.25
_WORK_DOWN_FRAC = 0.20  # foot lower than nominal (body higher)
_WORK_UP_FRAC = 0.25  # foot higher than nominal (body lower)
_SAGITTAL_FRAC = 0.3  # |y_base| >= this * |nominal y_base|
_FRONT_HIND_GAP_FRAC = 0.05
_SHRINK_FACTOR = 0.9
_REACH_IK_TOL_M = 1e-4
_MIN_BOX_WIDTH_FRAC = 0.01
# Reach-polytope construction (fractions of h): a larger working region than the box's.
_POLY_WORK_HALF_X_FRAC = 0.60
_STRIDE_WORK_HALF_X_FRAC = 0.90  # the long-stride polytopes' working region along x
_POLY_WORK_HALF_Y_FRAC = 0.35
_POLY_WORK_DOWN_FRAC = 0.35
_POLY_WORK_UP_FRAC = 0.60
_POLY_MIN_SHRINK = 0.5  # a failing point moves its faces at most halfway to the nominal foot
_POLY_MAX_ITER = 200
_POLY_RAY_BISECTIONS = 7
_POLY_SHRINK_STEPS = (0.97, 0.93, 0.87, 0.8, 0.7, 0.6)
_POLY_STRIDE_FRAC = 0.95  # of the IK ray along +-x through the nominal foot: kept by every face

_REVOLUTE_SHORTNAMES = {
    "JointModelRX",
    "JointModelRY",
    "JointModelRZ",
    "JointModelRevoluteUnaligned",
}
_TOP_KEYS = {"name", "description", "urdf", "feet", "nominal"}
_NOMINAL_KEYS = {"srdf", "state", "joints"}


# --------------------------------------------------------------------------- files


@functools.lru_cache(maxsize=1)
def _example_robot_data_dir() -> Path | None:
    """The ``robots/`` folder of the example-robot-data package, or None."""
    candidates: list[Path] = []
    try:
        dist = importlib.metadata.distribution("example-robot-data")
        candidates.append(Path(str(dist.locate_file(_ERD_SUBDIR))))
    except importlib.metadata.PackageNotFoundError:
        pass
    for key in ("purelib", "platlib"):
        path = sysconfig.get_paths().get(key)
        if path:
            candidates.append(Path(path) / _ERD_SUBDIR)
    candidates.extend(Path(entry) / _ERD_SUBDIR for entry in sys.path if entry)
    for cand in candidates:
        if cand.is_dir():
            return cand.resolve()
    return None


def _resolve_data_path(value: str, toml_path: Path, field_name: str) -> Path:
    """Turn a ``urdf``/``srdf`` entry of a robot TOML into an existing file path."""
    source = str(toml_path)
    if value.startswith(_ERD_PREFIX):
        rel = value[len(_ERD_PREFIX) :].lstrip("/")
        root = _example_robot_data_dir()
        if root is None:
            raise RobotError(
                source,
                field_name,
                f"{value!r} needs the example-robot-data package, which is not installed "
                "(pip install example-robot-data)",
            )
        path = root / rel
    else:
        path = Path(value).expanduser()
        if not path.is_absolute():
            path = toml_path.parent / path
    if not path.is_file():
        raise RobotError(source, field_name, f"file not found: {path}")
    return path.resolve()


def bundled_robots() -> list[str]:
    """Names of the robots shipped with gaitplan (TOML files in ``planner/robots/``)."""
    return sorted(p.stem for p in _ROBOTS_DIR.glob("*.toml"))


# ---------------------------------------------------------------------- kinematics


class _LegKinematics:
    """Per-leg FK, Jacobian and bounded IK on the pinocchio model.

    The base is fixed at the origin with identity orientation and the other
    joints at their nominal angles; positions are returned relative to the
    nominal CoM (``com_offset_m`` in the base frame). One ``pin.Data`` per
    thread, so a shared (cached) robot can be used from several threads.
    """

    def __init__(
        self,
        model: pin.Model,
        frame_ids: dict[str, int],
        q_index: dict[str, np.ndarray],
        v_index: dict[str, np.ndarray],
        q_base_origin: np.ndarray,
        com_offset_m: np.ndarray,
        lower_rad: dict[str, np.ndarray],
        upper_rad: dict[str, np.ndarray],
        q_leg_nominal: dict[str, np.ndarray],
    ) -> None:
        self.model = model
        self.frame_ids = frame_ids
        self.q_index = q_index
        self.v_index = v_index
        self.q_base_origin = q_base_origin
        self.com_offset_m = com_offset_m
        self.lower_rad = lower_rad
        self.upper_rad = upper_rad
        self.q_leg_nominal = q_leg_nominal
        self.seed_q: dict[str, np.ndarray] = {}
        self.seed_p: dict[str, np.ndarray] = {}
        self._local = threading.local()

    def _data(self) -> pin.Data:
        data = getattr(self._local, "data", None)
        if data is None:
            data = self.model.createData()
            self._local.data = data
        return data

    def _check_leg(self, leg: str) -> None:
        if leg not in self.frame_ids:
            raise ValueError(f"unknown leg {leg!r}; legs are {', '.join(LEGS)}")

    def fk(self, leg: str, q_leg: np.ndarray) -> np.ndarray:
        data = self._data()
        q = self.q_base_origin.copy()
        q[self.q_index[leg]] = q_leg
        pin.forwardKinematics(self.model, data, q)
        fid = self.frame_ids[leg]
        pin.updateFramePlacement(self.model, data, fid)
        return data.oMf[fid].translation - self.com_offset_m

    def fk_jac(self, leg: str, q_leg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        data = self._data()
        q = self.q_base_origin.copy()
        q[self.q_index[leg]] = q_leg
        fid = self.frame_ids[leg]
        jac = pin.computeFrameJacobian(self.model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
        pos = data.oMf[fid].translation - self.com_offset_m
        return pos, jac[:3, self.v_index[leg]]

    def build_seeds(self, leg: str, lower: np.ndarray, upper: np.ndarray) -> None:
        """FK over a grid of joint angles: outer reach box and IK starting points."""
        qs = _grid(lower, upper, _FK_GRID_PER_JOINT)
        ps = np.array([self.fk(leg, q) for q in qs])
        self.seed_q[leg] = qs
        self.seed_p[leg] = ps

    def _nearest_seed(self, leg: str, target: np.ndarray) -> np.ndarray | None:
        ps = self.seed_p.get(leg)
        if ps is None:
            return None
        i = int(np.argmin(np.sum((ps - target) ** 2, axis=1)))
        return self.seed_q[leg][i]

    def _dls(
        self,
        leg: str,
        target: np.ndarray,
        q0: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        tol_m: float,
        max_iter: int = 60,
    ) -> tuple[np.ndarray, float]:
        """Damped least squares with an active set on the joint limits."""
        q = np.minimum(np.maximum(q0, lower), upper)
        best_q, best_err = q.copy(), math.inf
        damping2 = np.diag([1e-4, 1e-4, 1e-4])  # (1e-2 m/rad)^2
        eps = 1e-12
        stalled = 0
        for _ in range(max_iter):
            pos, jac = self.fk_jac(leg, q)
            err_vec = target - pos
            err = math.sqrt(float(err_vec @ err_vec))
            if err < best_err * (1.0 - 1e-6):
                stalled = 0
            else:
                stalled += 1
                if stalled >= 5:  # stuck at a limit or a singularity
                    break
            if err < best_err:
                best_q, best_err = q.copy(), err
            if err < tol_m:
                break
            grad = jac.T @ err_vec  # descent direction of 0.5 |err|^2
            free = ~(((q <= lower + eps) & (grad < 0)) | ((q >= upper - eps) & (grad > 0)))
            if not free.any():
                break
            if free.all():
                step = jac.T @ np.linalg.solve(jac @ jac.T + damping2, err_vec)
            else:
                jf = jac[:, free]
                step = np.zeros(3)
                step[free] = jf.T @ np.linalg.solve(jf @ jf.T + damping2, err_vec)
            biggest = float(np.abs(step).max())
            if biggest > 0.5:
                step *= 0.5 / biggest
            q_new = np.minimum(np.maximum(q + step, lower), upper)
            if float(np.abs(q_new - q).max()) < 1e-12:
                break
            q = q_new
        return best_q, best_err

    def _bounded_lsq(
        self, leg: str, target: np.ndarray, q0: np.ndarray, lower: np.ndarray, upper: np.ndarray
    ) -> tuple[np.ndarray, float]:
        """scipy bounded least squares (trust-region reflective), the robust fallback."""
        span = upper - lower
        x0 = np.clip(q0, lower + 1e-9 * span, upper - 1e-9 * span)

        def residual(x: np.ndarray) -> np.ndarray:
            return self.fk(leg, x) - target

        def jacobian(x: np.ndarray) -> np.ndarray:
            return self.fk_jac(leg, x)[1]

        sol = least_squares(
            residual, x0, jac=jacobian, bounds=(lower, upper), method="trf",
            xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=200,
        )  # fmt: skip
        q = np.clip(sol.x, lower, upper)
        return q, float(np.linalg.norm(self.fk(leg, q) - target))

    def ik(
        self,
        leg: str,
        target: np.ndarray,
        q0: np.ndarray | None,
        tol_m: float,
        lower: np.ndarray | None = None,
        upper: np.ndarray | None = None,
        robust: bool = True,
    ) -> tuple[np.ndarray, float]:
        """Joint angles within [lower, upper] bringing the foot closest to ``target``."""
        self._check_leg(leg)
        target = np.asarray(target, dtype=float).reshape(3)
        lower = self.lower_rad[leg] if lower is None else lower
        upper = self.upper_rad[leg] if upper is None else upper
        starts: list[np.ndarray] = []
        if q0 is not None:
            starts.append(np.asarray(q0, dtype=float).reshape(3))
        starts.append(self.q_leg_nominal[leg])
        seed = self._nearest_seed(leg, target)
        if seed is not None:
            starts.append(seed)
        best_q, best_err = np.clip(starts[0], lower, upper), math.inf
        for start in starts:
            q, err = self._dls(leg, target, start, lower, upper, tol_m)
            if err < best_err:
                best_q, best_err = q, err
            if best_err < tol_m:
                return best_q, best_err
        if robust:
            q, err = self._bounded_lsq(leg, target, best_q, lower, upper)
            if err < best_err:
                best_q, best_err = q, err
        return best_q, best_err


# ------------------------------------------------------------ batched kinematics
#
# The same FK, Jacobian and IK as _LegKinematics, for many leg configurations at once
# (numpy over the points instead of one pinocchio call per point). The chain is read from
# the pinocchio model (joint placements, revolute axes, the foot frame's placement) and
# checked against pinocchio's own FK and Jacobian when it is built; a leg whose chain does
# not reproduce them within 1e-9 falls back to a loop over the per-point functions.

_BATCH_CHECK_TOL = 1e-9
_BATCH_LOCK = threading.Lock()


def _skew_batch(a: np.ndarray) -> np.ndarray:
    z = np.zeros(a.shape[:-1])
    return np.stack([
        np.stack([z, -a[..., 2], a[..., 1]], axis=-1),
        np.stack([a[..., 2], z, -a[..., 0]], axis=-1),
        np.stack([-a[..., 1], a[..., 0], z], axis=-1),
    ], axis=-2)  # fmt: skip


class _BatchLegChain:
    """Vectorized FK / Jacobian of one leg: base at the origin, other joints nominal."""

    def __init__(self, kin: _LegKinematics, leg: str) -> None:
        model = kin.model
        fid = kin.frame_ids[leg]
        chain: list[int] = []
        j = int(model.frames[fid].parentJoint)
        while j > 1:
            chain.append(j)
            j = int(model.parents[j])
        chain.reverse()
        data = model.createData()
        pin.forwardKinematics(model, data, kin.q_base_origin)
        root = data.oMi[int(model.parents[chain[0]])]
        self.root_R = np.array(root.rotation, dtype=float)
        self.root_p = np.array(root.translation, dtype=float)
        self.place_R = [np.array(model.jointPlacements[j].rotation, dtype=float) for j in chain]
        self.place_p = [np.array(model.jointPlacements[j].translation, dtype=float) for j in chain]
        axes = []
        for j in chain:
            short = model.joints[j].shortname()
            if short in ("JointModelRX", "JointModelRY", "JointModelRZ"):
                axis = np.zeros(3)
                axis["XYZ".index(short[-1])] = 1.0
            else:
                axis = np.array(model.joints[j].extract().axis, dtype=float).reshape(3)
                axis = axis / np.linalg.norm(axis)
            axes.append(axis)
        self.axes = axes
        self.skew = [_skew_batch(a) for a in axes]
        self.foot_p = np.array(model.frames[fid].placement.translation, dtype=float)
        self.com_offset = np.asarray(kin.com_offset_m, dtype=float)
        self.exact = self._matches(kin, leg)

    def fk_jac(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n,3) feet relative to the nominal CoM and (n,3,3) Jacobians (base axes)."""
        n = q.shape[0]
        # every product is (n,3,3) times a constant: one (3n,3) @ (3,3) matrix product each
        R = np.broadcast_to(self.root_R, (n, 3, 3))
        p = np.broadcast_to(self.root_p, (n, 3))
        origins, axes_w = [], []
        for i in range(3):
            p = p + (R.reshape(-1, 3) @ self.place_p[i]).reshape(n, 3)
            A = (R.reshape(-1, 3) @ self.place_R[i]).reshape(n, 3, 3)
            axes_w.append((A.reshape(-1, 3) @ self.axes[i]).reshape(n, 3))
            K = self.skew[i]
            AK = (A.reshape(-1, 3) @ K).reshape(n, 3, 3)
            AKK = (AK.reshape(-1, 3) @ K).reshape(n, 3, 3)
            th = q[:, i]
            # Rodrigues: A exp([a]θ) = A + sin θ A[a] + (1 − cos θ) A[a]²
            R = A + np.sin(th)[:, None, None] * AK + (1.0 - np.cos(th))[:, None, None] * AKK
            origins.append(p)
        foot = p + (R.reshape(-1, 3) @ self.foot_p).reshape(n, 3)
        jac = np.empty((n, 3, 3))
        for i in range(3):
            w, r = axes_w[i], foot - origins[i]
            jac[:, 0, i] = w[:, 1] * r[:, 2] - w[:, 2] * r[:, 1]
            jac[:, 1, i] = w[:, 2] * r[:, 0] - w[:, 0] * r[:, 2]
            jac[:, 2, i] = w[:, 0] * r[:, 1] - w[:, 1] * r[:, 0]
        return foot - self.com_offset, jac

    def _matches(self, kin: _LegKinematics, leg: str) -> bool:
        rng = np.random.default_rng(0)
        lo, hi = kin.lower_rad[leg], kin.upper_rad[leg]
        qs = np.vstack([kin.q_leg_nominal[leg], lo + rng.random((5, 3)) * (hi - lo)])
        pos, jac = self.fk_jac(qs)
        for i, qi in enumerate(qs):
            p_ref, j_ref = kin.fk_jac(leg, qi)
            if (np.abs(pos[i] - p_ref).max() > _BATCH_CHECK_TOL
                    or np.abs(jac[i] - j_ref).max() > _BATCH_CHECK_TOL):
                return False
        return True


def _batch_chain(kin: _LegKinematics, leg: str) -> _BatchLegChain:
    kin._check_leg(leg)
    chains: dict[str, _BatchLegChain] | None = getattr(kin, "_batch_chains", None)
    if chains is None or leg not in chains:
        with _BATCH_LOCK:
            chains = getattr(kin, "_batch_chains", None)
            if chains is None:
                chains = {}
                kin._batch_chains = chains  # type: ignore[attr-defined]
            if leg not in chains:
                chains[leg] = _BatchLegChain(kin, leg)
    return chains[leg]


def _batch_fk_jac(kin: _LegKinematics, leg: str, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    chain = _batch_chain(kin, leg)
    if chain.exact:
        return chain.fk_jac(q)
    pos = np.empty((q.shape[0], 3))
    jac = np.empty((q.shape[0], 3, 3))
    for i, qi in enumerate(q):
        pos[i], jac[i] = kin.fk_jac(leg, qi)
    return pos, jac


def _batch_dls(
    kin: _LegKinematics,
    leg: str,
    target: np.ndarray,
    q0: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    tol_m: float,
    max_iter: int = 60,
) -> tuple[np.ndarray, np.ndarray]:
    """_LegKinematics._dls on every row of ``target`` at once (same steps, same stopping)."""
    n = target.shape[0]
    q = np.minimum(np.maximum(q0, lower), upper)
    best_q, best_err = q.copy(), np.full(n, math.inf)
    damping2 = np.diag([1e-4, 1e-4, 1e-4])
    eps = 1e-12
    stalled = np.zeros(n, dtype=int)
    live = np.arange(n)
    for _ in range(max_iter):
        if live.size == 0:
            break
        ql = q[live]
        pos, jac = _batch_fk_jac(kin, leg, ql)
        err_vec = target[live] - pos
        err = np.sqrt(np.einsum("ij,ij->i", err_vec, err_vec))
        improved = err < best_err[live] * (1.0 - 1e-6)
        stalled[live] = np.where(improved, 0, stalled[live] + 1)
        stop = ~improved & (stalled[live] >= 5)
        better = (err < best_err[live]) & ~stop
        best_q[live[better]] = ql[better]
        best_err[live[better]] = err[better]
        stop |= err < tol_m
        grad = np.einsum("nij,ni->nj", jac, err_vec)
        free = ~(((ql <= lower + eps) & (grad < 0)) | ((ql >= upper - eps) & (grad > 0)))
        stop |= ~free.any(axis=1)
        jf = jac * free[:, None, :]  # locked joints: zero columns (same as dropping them)
        lhs = np.einsum("nij,nkj->nik", jf, jf) + damping2
        step = np.einsum("nij,ni->nj", jf, np.linalg.solve(lhs, err_vec[..., None])[..., 0])
        biggest = np.abs(step).max(axis=1)
        big = biggest > 0.5
        step[big] *= (0.5 / biggest[big])[:, None]
        q_new = np.minimum(np.maximum(ql + step, lower), upper)
        stop |= np.abs(q_new - ql).max(axis=1) < 1e-12
        go = ~stop
        q[live[go]] = q_new[go]
        live = live[go]
    return best_q, best_err


def _batch_ik(
    kin: _LegKinematics,
    leg: str,
    targets: np.ndarray,
    q0: np.ndarray | None,
    tol_m: float,
) -> tuple[np.ndarray, np.ndarray]:
    """_LegKinematics.ik for every row of ``targets``: the same starts in the same order."""
    kin._check_leg(leg)
    lower, upper = kin.lower_rad[leg], kin.upper_rad[leg]
    n = targets.shape[0]
    ps = kin.seed_p.get(leg)

    def nearest_seed(rows: np.ndarray) -> np.ndarray:  # _LegKinematics._nearest_seed per row
        assert ps is not None
        tg = targets[rows]
        d2 = np.sum((ps[None, :, :] - tg[:, None, :]) ** 2, axis=2)
        return kin.seed_q[leg][np.argmin(d2, axis=1)]  # type: ignore[no-any-return]

    starts: list[Any] = []
    if q0 is not None:
        starts.append(lambda rows: q0[rows])
    starts.append(lambda rows: np.broadcast_to(kin.q_leg_nominal[leg], (rows.size, 3)))
    if ps is not None:
        starts.append(nearest_seed)  # only for the rows the first starts leave
    first = np.asarray(q0, dtype=float) if q0 is not None else kin.q_leg_nominal[leg]
    best_q = np.array(np.broadcast_to(np.minimum(np.maximum(first, lower), upper), (n, 3)))
    best_err = np.full(n, math.inf)
    todo = np.arange(n)
    for start in starts:
        if todo.size == 0:
            break
        q, err = _batch_dls(kin, leg, targets[todo], start(todo), lower, upper, tol_m)
        better = err < best_err[todo]
        best_q[todo[better]] = q[better]
        best_err[todo[better]] = err[better]
        todo = todo[best_err[todo] >= tol_m]
    for i in todo:  # unreachable targets: the robust per-point fallback, as in ik()
        q_i, err_i = kin._bounded_lsq(leg, targets[i], best_q[i], lower, upper)
        if err_i < best_err[i]:
            best_q[i], best_err[i] = q_i, err_i
    return best_q, best_err


# --------------------------------------------------------------- reach polytope


def _polytope_normals() -> np.ndarray:
    """The 26 unit directions of the axes, the edge diagonals and the corner diagonals, and
    the 4 steep x-z directions ``(+-1, 0, +-2)/sqrt(5)`` (the stride's tapered ends)."""
    dirs = np.array(
        [d for d in product((-1, 0, 1), repeat=3) if any(d)]
        + [(sx, 0, 2 * sz) for sx in (-1, 1) for sz in (-1, 1)],
        dtype=float,
    )
    return dirs / np.linalg.norm(dirs, axis=1)[:, None]


_POLY_NORMALS = _polytope_normals()


@dataclass(frozen=True)
class _HRep:
    """Vertices and incidences of ``{x : A x <= b}`` (facets only)."""

    rows: np.ndarray  # indices of the kept faces in the input A
    A: np.ndarray
    b: np.ndarray
    vertices: np.ndarray
    facets: list[np.ndarray]  # per kept face: indices of its vertices
    vertex_faces: list[np.ndarray]  # per vertex: indices (into A) of its faces
    edges: list[tuple[int, int]]


def _enumerate(A: np.ndarray, b: np.ndarray, interior: np.ndarray, scale: float) -> _HRep:
    """Vertices, facets and edges of the bounded polytope ``{A x <= b}`` around ``interior``.

    Faces without three affinely independent vertices (redundant or touching the
    polytope in an edge or a vertex only) are dropped.
    """
    hs = HalfspaceIntersection(np.hstack([A, -b[:, None]]), interior)
    tol = 1e-7 * scale
    verts: list[np.ndarray] = []
    for p in hs.intersections:
        if all(float(np.abs(p - v).max()) > tol for v in verts):
            verts.append(p)
    V = np.array(verts)
    active = np.abs(V @ A.T - b[None, :]) < tol  # (v, m)
    keep = []
    for i in range(A.shape[0]):
        idx = np.flatnonzero(active[:, i])
        if len(idx) >= 3 and np.linalg.matrix_rank(V[idx] - V[idx].mean(axis=0), tol) >= 2:
            keep.append(i)
    A2, b2, act = A[keep], b[keep], active[:, keep]
    facets = [np.flatnonzero(act[:, k]) for k in range(len(keep))]
    vertex_faces = [np.flatnonzero(act[j]) for j in range(len(V))]
    edges = [
        (j, k)
        for j in range(len(V))
        for k in range(j + 1, len(V))
        if int(np.count_nonzero(act[j] & act[k])) >= 2
    ]
    return _HRep(np.array(keep, dtype=int), A2, b2, V, facets, vertex_faces, edges)


@dataclass(frozen=True, eq=False)
class ReachPolytope:
    """Inner approximation of one leg's reachable foot positions: ``{p : A p <= b}``.

    Same frame as the reach box: foot position relative to the nominal CoM, base
    axes. Rows of ``A`` have unit norm; every face is a facet (no redundant rows);
    ``vertices`` are the polytope's vertices. Read-only arrays.
    """

    A: np.ndarray
    b: np.ndarray
    vertices: np.ndarray

    def contains(self, point: np.ndarray, tol_m: float = 1e-9) -> bool:
        """True if ``point`` (3,) satisfies every face within ``tol_m`` metres."""
        p = np.asarray(point, dtype=float).reshape(3)
        return bool(np.all(self.A @ p <= self.b + tol_m))

    @property
    def lower_m(self) -> np.ndarray:
        """(3,) lower corner of the polytope's bounding box."""
        return self.vertices.min(axis=0)

    @property
    def upper_m(self) -> np.ndarray:
        """(3,) upper corner of the polytope's bounding box."""
        return self.vertices.max(axis=0)

    def chord(self, point: np.ndarray, direction: np.ndarray) -> tuple[float, float]:
        """``(t_min, t_max)``: the segment ``point + t direction`` inside the polytope.

        ``point`` must be inside; ``t_min <= 0 <= t_max``.
        """
        p = np.asarray(point, dtype=float).reshape(3)
        d = np.asarray(direction, dtype=float).reshape(3)
        slack = self.b - self.A @ p
        rate = self.A @ d
        pos, neg = rate > 1e-12, rate < -1e-12
        t_max = float(np.min(slack[pos] / rate[pos])) if pos.any() else math.inf
        t_min = float(np.max(slack[neg] / rate[neg])) if neg.any() else -math.inf
        return t_min, t_max

    def __repr__(self) -> str:
        lo, hi = self.lower_m, self.upper_m
        span = ", ".join(
            f"{ax} [{lo[k]:+.3f}, {hi[k]:+.3f}]" for k, ax in enumerate("xyz")
        )
        return f"ReachPolytope({len(self.b)} faces, {len(self.vertices)} vertices, {span} m)"



@dataclass(frozen=True, eq=False)
class ReachFigures:
    """What the reach polytopes allow, from :meth:`Robot.reach_figures`.

    Attributes:
        pitch_rad: nose-up body pitch the riser is computed for.
        step_length_m: smallest over the legs of the x-extent of the polytope's
            chord along base x through the nominal foot.
        step_lengths_m: (4,) that chord's extent per leg (:data:`LEGS` order).
        riser_m: largest height of the front feet above the hind feet (world
            vertical) with the body pitched nose-up by ``pitch_rad``.
        riser_feet_m: (4, 3) foot positions (relative to the nominal CoM, base
            axes) that give ``riser_m``: the highest front feet and the lowest
            hind feet.
    """

    pitch_rad: float
    step_length_m: float
    step_lengths_m: np.ndarray
    riser_m: float
    riser_feet_m: np.ndarray


# --------------------------------------------------------------------------- robot


def _readonly(arr: np.ndarray) -> np.ndarray:
    out = np.array(arr, dtype=float)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class Robot:
    """A quadruped loaded from its URDF; see the module docstring for conventions.

    Arrays with a leg axis have their rows in :data:`LEGS` order. All arrays are
    read-only (robots are cached and shared); do not modify ``model``.
    ``reach_lower_m``/``reach_upper_m`` (4, 3) are the reach boxes,
    ``reach_polytopes`` (one per leg, :data:`LEGS` order) the reach polytopes and
    ``stride_polytopes`` the long-stride ones (for steps across a wide gap, see the
    module docstring).
    """

    name: str
    description: str
    urdf_path: Path
    model: pin.Model
    foot_frames: dict[str, str]
    leg_joint_names: dict[str, tuple[str, str, str]]
    leg_q_index: dict[str, np.ndarray]
    leg_v_index: dict[str, np.ndarray]
    q_nominal: np.ndarray
    mass_kg: float
    inertia_kgm2: np.ndarray
    com_offset_m: np.ndarray
    com_height_m: float
    hip_positions_m: np.ndarray
    nominal_feet_m: np.ndarray
    reach_lower_m: np.ndarray
    reach_upper_m: np.ndarray
    reach_polytopes: tuple[ReachPolytope, ...]
    stride_polytopes: tuple[ReachPolytope, ...]
    foot_jacobians: np.ndarray
    torque_limits_nm: np.ndarray
    joint_lower_rad: np.ndarray
    joint_upper_rad: np.ndarray
    _kin: _LegKinematics = field(repr=False)

    def leg_ik(
        self,
        leg: str,
        foot_rel_com_m: np.ndarray,
        q_leg_init: np.ndarray | None = None,
        tol_m: float = 1e-4,
    ) -> tuple[np.ndarray, float]:
        """Position IK of one leg within its URDF joint limits.

        Args:
            leg: one of :data:`LEGS`.
            foot_rel_com_m: (3,) foot target relative to the nominal CoM, base
                axes; the base and the other legs stay at the nominal pose.
            q_leg_init: (3,) starting joint angles (default: nominal).
            tol_m: stop once the foot is this close to the target.

        Returns:
            ``(q_leg, error_m)``: joint angles (3,), always within the joint
            limits, and the remaining distance from foot to target in metres
            (large when the target is out of reach).

        Damped least squares with an active set on the joint limits, started
        from ``q_leg_init``, the nominal angles and the nearest point of a
        precomputed FK grid; if none converges, bounded least squares
        (``scipy.optimize.least_squares``, method "trf").
        """
        return self._kin.ik(leg, foot_rel_com_m, q_leg_init, tol_m)

    def foot_position(self, leg: str, q_leg: np.ndarray) -> np.ndarray:
        """(3,) foot position relative to the nominal CoM, base axes, for leg angles ``q_leg``."""
        self._kin._check_leg(leg)
        return self._kin.fk(leg, np.asarray(q_leg, dtype=float).reshape(3))

    def leg_jacobian(self, leg: str, q_leg: np.ndarray) -> np.ndarray:
        """(3, 3) d foot / d q_leg in base axes (rows x y z, columns hip to knee)."""
        self._kin._check_leg(leg)
        return self._kin.fk_jac(leg, np.asarray(q_leg, dtype=float).reshape(3))[1].copy()

    def leg_ik_batch(
        self,
        leg: str,
        feet_rel_com_m: np.ndarray,
        q_leg_init: np.ndarray | None = None,
        tol_m: float = 1e-4,
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`leg_ik` for many targets at once: (n, 3) targets, (n, 3) angles, (n,) errors.

        Row i is what ``leg_ik(leg, feet_rel_com_m[i], q_leg_init[i], tol_m)`` computes
        (the same damped least squares from the same starts, then the same bounded
        least-squares fallback for targets none of them reaches), up to rounding: the
        forward kinematics and the steps are evaluated with numpy over all rows.
        ``q_leg_init`` is None (nominal angles), (3,) for every row, or (n, 3).
        """
        targets = np.asarray(feet_rel_com_m, dtype=float).reshape(-1, 3)
        q0 = None
        if q_leg_init is not None:
            q0 = np.broadcast_to(np.asarray(q_leg_init, dtype=float), targets.shape)
        return _batch_ik(self._kin, leg, targets, q0, tol_m)

    def foot_positions(self, leg: str, q_leg: np.ndarray) -> np.ndarray:
        """(n, 3) :meth:`foot_position` for (n, 3) leg angles (numpy over the rows)."""
        q = np.asarray(q_leg, dtype=float).reshape(-1, 3)
        return _batch_fk_jac(self._kin, leg, q)[0]

    def leg_jacobians(self, leg: str, q_leg: np.ndarray) -> np.ndarray:
        """(n, 3, 3) :meth:`leg_jacobian` for (n, 3) leg angles (numpy over the rows)."""
        q = np.asarray(q_leg, dtype=float).reshape(-1, 3)
        return _batch_fk_jac(self._kin, leg, q)[1]

    def step_lengths_m(self, long_stride: bool = False) -> np.ndarray:
        """(4,) x-extent (m) of each leg's reach polytope through its nominal foot (``long_stride``:
        of the long-stride polytopes): how far a foot moves along base x between two stance
        poses at the nominal height."""
        ex = np.array([1.0, 0.0, 0.0])
        polys = self.stride_polytopes if long_stride else self.reach_polytopes
        chords = [p.chord(self.nominal_feet_m[i], ex) for i, p in enumerate(polys)]
        return np.array([hi - lo for lo, hi in chords])

    def reach_figures(self, pitch_rad: float = 0.0) -> ReachFigures:
        """Step length and largest riser that the reach polytopes allow.

        Assumptions: the base stays at the nominal pose relative to the CoM
        (the polytopes are fixed in the base), the feet stay in the vertical
        plane of their nominal foot (base y = nominal y), and only kinematics
        count (no balance, torque or collision).

        * Step length: how far a foot can move along base x between two stance
          poses at the nominal height: the extent of the polytope's chord along
          x through the nominal foot, the smallest over the four legs.
        * Riser: with the body pitched nose-up by ``pitch_rad`` (0 = level), a
          foot at ``p`` (relative to the CoM, base axes) is ``p_x sin(pitch) +
          p_z cos(pitch)`` above the CoM in the world. The riser is the highest
          the two front feet can both be, minus the lowest the two hind feet can
          both be, each foot anywhere in its polytope's section ``y = nominal y``
          (a linear program per leg); the front-hind distance of the feet thus
          counts through ``p_x``. For ``pitch_rad = 0`` it is the front feet's
          top minus the hind feet's bottom.
        """
        from scipy.optimize import linprog

        c, s = math.cos(pitch_rad), math.sin(pitch_rad)
        lengths = self.step_lengths_m()
        feet = np.zeros((4, 3))
        heights = np.zeros(4)
        for i, poly in enumerate(self.reach_polytopes):
            p0 = self.nominal_feet_m[i]
            sign = 1.0 if _LEG_SIGNS[LEGS[i]][0] > 0 else -1.0  # front: highest, hind: lowest
            res = linprog(
                -sign * np.array([s, c]),
                A_ub=poly.A[:, [0, 2]],
                b_ub=poly.b - poly.A[:, 1] * p0[1],
                bounds=[(None, None), (None, None)],
                method="highs",
            )
            if res.status != 0:  # the nominal foot is feasible: only numerical trouble
                raise RuntimeError(f"reach figures: LP failed for {LEGS[i]}: {res.message}")
            feet[i] = (res.x[0], p0[1], res.x[1])
            heights[i] = s * res.x[0] + c * res.x[1]
        riser = float(heights[:2].min() - heights[2:].max())
        return ReachFigures(
            pitch_rad=float(pitch_rad),
            step_length_m=float(lengths.min()),
            step_lengths_m=_readonly(lengths),
            riser_m=riser,
            riser_feet_m=_readonly(feet),
        )

    @property
    def leg_length_m(self) -> float:
        """The nominal CoM height, used as the robot's length scale for tolerances."""
        return self.com_height_m

    def summary(self) -> str:
        """One line: name, mass, nominal CoM height and reach box size per leg."""
        size = self.reach_upper_m - self.reach_lower_m
        boxes = ", ".join(
            f"{leg} {s[0]:.2f}x{s[1]:.2f}x{s[2]:.2f}" for leg, s in zip(LEGS, size, strict=True)
        )
        return (
            f"{self.name}: {self.description}; {self.mass_kg:.2f} kg, CoM height "
            f"{self.com_height_m:.3f} m, reach box (x*y*z m) {boxes}"
        )

    def __repr__(self) -> str:
        return (
            f"Robot(name={self.name!r}, mass_kg={self.mass_kg:.3f}, "
            f"com_height_m={self.com_height_m:.4f})"
        )


# ------------------------------------------------------------------------- loading


def _expect_str(value: Any, source: str, field_name: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise RobotError(source, field_name, f"expected a non-empty string, got {value!r}")
    return value


def _unknown_keys(keys: Iterable[str], allowed: set[str], source: str, where: str) -> None:
    extra = sorted(set(keys) - allowed)
    if extra:
        raise RobotError(
            source,
            f"{where}{extra[0]}",
            f"unknown key; allowed keys are {', '.join(sorted(allowed))}",
        )


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise RobotError(str(path), "", f"not valid TOML: {exc}") from None
    except OSError as exc:
        raise RobotError(str(path), "", f"cannot read file: {exc.strerror or exc}") from None


def _build_model(urdf_path: Path, source: str) -> pin.Model:
    try:
        model = pin.buildModelFromUrdf(str(urdf_path), pin.JointModelFreeFlyer())
    except Exception as exc:  # pinocchio raises ValueError/RuntimeError with a message
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RobotError(source, "urdf", f"cannot parse URDF {urdf_path}: {first}") from None
    if model.njoints < 2 or model.joints[1].shortname() != "JointModelFreeFlyer":
        raise RobotError(source, "urdf", f"{urdf_path}: could not attach a free-flyer base")
    return model


def _foot_frame_id(model: pin.Model, frame: str, source: str, leg: str) -> int:
    if model.existFrame(frame):
        return int(model.getFrameId(frame))
    names = [f.name for f in model.frames]
    close = difflib.get_close_matches(frame, names, n=5, cutoff=0.5)
    if not close:
        close = [n for n in names if "foot" in n.lower() or "toe" in n.lower()][:8]
    hint = f"; close candidates: {', '.join(close)}" if close else ""
    raise RobotError(source, f"feet.{leg}", f"frame {frame!r} is not in the URDF{hint}")


def _leg_chain(model: pin.Model, frame_id: int, source: str, leg: str, frame: str) -> list[int]:
    """Joint ids from the base to the foot frame (hip first), checked to be 3 revolute joints."""
    chain: list[int] = []
    j = int(model.frames[frame_id].parentJoint)
    while j > 1:  # joint 1 is the free-flyer root, 0 the universe
        chain.append(j)
        j = int(model.parents[j])
    if j != 1:
        raise RobotError(source, f"feet.{leg}", f"frame {frame!r} is not attached to the base")
    chain.reverse()
    names = [model.names[j] for j in chain]
    if len(chain) != 3:
        raise RobotError(
            source,
            f"feet.{leg}",
            f"leg of frame {frame!r} has {len(chain)} moving joints between foot and base "
            f"({', '.join(names) or 'none'}); exactly 3 revolute joints are needed",
        )
    for j, jname in zip(chain, names, strict=True):
        joint = model.joints[j]
        if joint.nq != 1 or joint.nv != 1 or joint.shortname() not in _REVOLUTE_SHORTNAMES:
            raise RobotError(
                source,
                f"feet.{leg}",
                f"joint {jname!r} of leg {leg} is {joint.shortname()}; the 3 leg joints must be "
                "revolute with position limits (not continuous, prismatic or floating)",
            )
    return chain


def _srdf_state(srdf_path: Path, state: str, source: str) -> dict[str, list[float]]:
    try:
        root = ET.parse(srdf_path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise RobotError(source, "nominal.srdf", f"cannot parse SRDF {srdf_path}: {exc}") from None
    states = root.findall("group_state")
    for gs in states:
        if gs.get("name") == state:
            values: dict[str, list[float]] = {}
            for joint in gs.findall("joint"):
                jname = joint.get("name", "")
                try:
                    values[jname] = [float(v) for v in joint.get("value", "").split()]
                except ValueError:
                    raise RobotError(
                        source, "nominal.state", f"SRDF joint {jname!r} has a non-numeric value"
                    ) from None
            return values
    known = ", ".join(sorted({gs.get("name", "") for gs in states})) or "none"
    raise RobotError(
        source,
        "nominal.state",
        f"no group_state {state!r} in SRDF {srdf_path}; available: {known}",
    )


def _nominal_joint_values(
    cfg: Any, model: pin.Model, toml_path: Path, leg_joints: Iterable[str]
) -> dict[str, float]:
    source = str(toml_path)
    if not isinstance(cfg, Mapping):
        raise RobotError(source, "nominal", "missing table [nominal] (srdf + state, or joints)")
    _unknown_keys(cfg.keys(), _NOMINAL_KEYS, source, "nominal.")
    has_joints = "joints" in cfg
    has_srdf = "srdf" in cfg or "state" in cfg
    if has_joints == has_srdf:
        raise RobotError(
            source, "nominal", "give either srdf + state, or a [nominal.joints] table (not both)"
        )
    root_name = model.names[1]
    values: dict[str, float] = {}
    if has_joints:
        joints = cfg["joints"]
        if not isinstance(joints, Mapping):
            raise RobotError(source, "nominal.joints", "expected a table of joint = angle (rad)")
        for jname, val in joints.items():
            if not isinstance(val, int | float) or isinstance(val, bool):
                raise RobotError(
                    source, f"nominal.joints.{jname}", f"expected a number, got {val!r}"
                )
            values[jname] = float(val)
        where = "nominal.joints"
    else:
        srdf_value = _expect_str(cfg.get("srdf"), source, "nominal.srdf")
        state = _expect_str(cfg.get("state"), source, "nominal.state")
        srdf_path = _resolve_data_path(srdf_value, toml_path, "nominal.srdf")
        for jname, vals in _srdf_state(srdf_path, state, source).items():
            if jname == root_name or len(vals) == 7:  # floating-base pose: recomputed
                continue
            if len(vals) != 1:
                raise RobotError(
                    source, "nominal.state", f"SRDF joint {jname!r} has {len(vals)} values, need 1"
                )
            values[jname] = vals[0]
        where = "nominal.state"
    for jname in values:
        if not model.existJointName(jname) or jname == root_name:
            close = difflib.get_close_matches(jname, list(model.names)[2:], n=3, cutoff=0.5)
            hint = f"; close: {', '.join(close)}" if close else ""
            raise RobotError(source, where, f"unknown joint {jname!r} (not in the URDF){hint}")
    missing = [j for j in leg_joints if j not in values]
    if missing:
        raise RobotError(source, where, f"no nominal angle for leg joint(s) {', '.join(missing)}")
    return values


def _grid(lower: np.ndarray, upper: np.ndarray, n: int) -> np.ndarray:
    axes = [np.linspace(lo, hi, n) for lo, hi in zip(lower, upper, strict=True)]
    return np.array(list(product(*axes)))


def _separate(lo: np.ndarray, hi: np.ndarray, leg: str, nominal_foot: np.ndarray, com_offset: np.ndarray,
              x_split: float, height: float) -> None:
    """Cut a leg's box [lo, hi] (in place) by the separation rules: the foot stays on its own side
    of the sagittal plane (``|y_base| >= _SAGITTAL_FRAC |nominal y_base|``), and front boxes stay
    ahead of, hind boxes behind, the front/hind mid-point by ``_FRONT_HIND_GAP_FRAC h``."""
    sx, sy = _LEG_SIGNS[leg]
    y_min_base = _SAGITTAL_FRAC * abs(nominal_foot[1] + com_offset[1])
    if sy > 0:
        lo[1] = max(lo[1], y_min_base - com_offset[1])
    else:
        hi[1] = min(hi[1], -y_min_base - com_offset[1])
    gap = _FRONT_HIND_GAP_FRAC * height
    if sx > 0:
        lo[0] = max(lo[0], x_split + gap)
    else:
        hi[0] = min(hi[0], x_split - gap)


def _reach_box(
    kin: _LegKinematics,
    leg: str,
    nominal_foot: np.ndarray,
    com_offset: np.ndarray,
    x_split: float,
    height: float,
    source: str,
) -> tuple[np.ndarray, np.ndarray]:
    """Inner approximation of the leg's reachable box (see the module docstring)."""
    lower_q, upper_q = kin.lower_rad[leg], kin.upper_rad[leg]
    margin = _LIMIT_MARGIN_FRAC * (upper_q - lower_q)
    lo_q, hi_q = lower_q + margin, upper_q - margin
    kin.build_seeds(leg, lo_q, hi_q)
    outer_lo = kin.seed_p[leg].min(axis=0)
    outer_hi = kin.seed_p[leg].max(axis=0)
    work_half = np.array([_WORK_HALF_X_FRAC, _WORK_HALF_Y_FRAC, 0.0]) * height
    work_lo = nominal_foot - work_half - np.array([0.0, 0.0, _WORK_DOWN_FRAC * height])
    work_hi = nominal_foot + work_half + np.array([0.0, 0.0, _WORK_UP_FRAC * height])
    lo = np.maximum(outer_lo, work_lo)
    hi = np.minimum(outer_hi, work_hi)
    _separate(lo, hi, leg, nominal_foot, com_offset, x_split, height)
    if np.any(lo > nominal_foot) or np.any(hi < nominal_foot):
        raise RobotError(
            source, "nominal", f"nominal foot of {leg} lies outside its admissible working box"
        )

    verdicts: dict[tuple[float, ...], bool] = {}  # grid points repeat between iterations

    def passes(point: np.ndarray) -> bool:
        key = tuple(point.tolist())
        if key not in verdicts:
            _, err = kin.ik(leg, point, None, _REACH_IK_TOL_M, lo_q, hi_q, robust=False)
            verdicts[key] = err < _REACH_IK_TOL_M
        return verdicts[key]

    for n in (3, 5):
        for _ in range(200):
            pts = _grid(lo, hi, n)
            shrink_lo = np.zeros(3, dtype=bool)
            shrink_hi = np.zeros(3, dtype=bool)
            failed = False
            for p in pts:
                if passes(p):
                    continue
                failed = True
                at_lo = np.isclose(p, lo)
                at_hi = np.isclose(p, hi)
                if not (at_lo.any() or at_hi.any()):  # an interior point: shrink all faces
                    at_lo[:] = True
                    at_hi[:] = True
                shrink_lo |= at_lo
                shrink_hi |= at_hi
            if not failed:
                break
            lo = np.where(shrink_lo, nominal_foot + _SHRINK_FACTOR * (lo - nominal_foot), lo)
            hi = np.where(shrink_hi, nominal_foot + _SHRINK_FACTOR * (hi - nominal_foot), hi)
            if np.any(hi - lo < _MIN_BOX_WIDTH_FRAC * height):
                raise RobotError(
                    source,
                    "nominal",
                    f"reach box of {leg} collapsed: the leg cannot move around its nominal "
                    "foot position within its joint limits",
                )
    return lo, hi


def _reach_polytope(
    kin: _LegKinematics,
    leg: str,
    nominal_foot: np.ndarray,
    com_offset: np.ndarray,
    x_split: float,
    height: float,
    box_lo: np.ndarray,
    box_hi: np.ndarray,
    source: str,
    candidates: Iterable[tuple[np.ndarray, np.ndarray]] = (),
    stride: bool = False,
) -> ReachPolytope:
    """Inner polytope of the leg's reachable set (see the module docstring).

    ``candidates`` are ``(A, b)`` of the mirror images of other legs' polytopes,
    for a leg whose kinematics mirror theirs: the first one that lies within the
    working region and whose vertices pass IK is used as is. ``stride``: the long-stride
    polytope (the steep x-z faces, a working region of ±0.9 h along x, every face holding
    the stride along x through the nominal foot) instead of the standard one.
    """
    lower_q, upper_q = kin.lower_rad[leg], kin.upper_rad[leg]
    margin = _LIMIT_MARGIN_FRAC * (upper_q - lower_q)
    lo_q, hi_q = lower_q + margin, upper_q - margin
    A = _POLY_NORMALS if stride else _POLY_NORMALS[:26]
    half_x = _STRIDE_WORK_HALF_X_FRAC if stride else _POLY_WORK_HALF_X_FRAC
    p0 = nominal_foot
    centre = A @ p0
    # Working region and separation rules, as a box.
    work_lo = p0 - height * np.array(
        [half_x, _POLY_WORK_HALF_Y_FRAC, _POLY_WORK_DOWN_FRAC]
    )
    work_hi = p0 + height * np.array(
        [half_x, _POLY_WORK_HALF_Y_FRAC, _POLY_WORK_UP_FRAC]
    )
    _separate(work_lo, work_hi, leg, p0, com_offset, x_split, height)

    def box_support(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        return np.maximum(A * lo, A * hi).sum(axis=1)

    verdicts: dict[tuple[float, ...], bool] = {}
    last_q: list[np.ndarray | None] = [None]

    def passes(point: np.ndarray, warm: bool = False) -> bool:
        """IK within the margin limits; ``warm``: a quick search from the last
        solution and the nearest FK grid point (it may miss a reachable point,
        which only makes the polytope smaller)."""
        key = tuple(np.round(point, 12).tolist())
        if key not in verdicts:
            seed = kin._nearest_seed(leg, point)
            if warm and last_q[0] is not None and seed is not None:
                ok = False
                for start in (last_q[0], seed):
                    q, err = kin._dls(leg, point, start, lo_q, hi_q, _REACH_IK_TOL_M, 25)
                    if err < _REACH_IK_TOL_M:
                        ok = True
                        break
            else:
                q, err = kin.ik(leg, point, seed, _REACH_IK_TOL_M, lo_q, hi_q, robust=False)
                ok = err < _REACH_IK_TOL_M
            verdicts[key] = ok
            if ok:
                last_q[0] = q
        return verdicts[key]

    for cand_a, cand_b in candidates:
        if np.any(cand_b - cand_a @ p0 <= 0):
            continue
        rep = _enumerate(cand_a, cand_b, p0, height)
        inside = np.all(rep.vertices >= work_lo - 1e-9) and np.all(rep.vertices <= work_hi + 1e-9)
        if inside and all(passes(v) for v in rep.vertices):
            return ReachPolytope(
                A=_readonly(rep.A), b=_readonly(rep.b), vertices=_readonly(rep.vertices)
            )

    # Outer offsets: support of the FK grid and of the working region; then each
    # face is pulled in to where the ray from the nominal foot along its normal
    # leaves the IK-reachable set (bisection).
    outer = np.minimum((kin.seed_p[leg] @ A.T).max(axis=0), box_support(work_lo, work_hi))

    def ray_extent(n: np.ndarray, t_bad: float) -> float | None:
        """How far the ray p0 + t n stays IK-reachable (bisection), None if to t_bad."""
        t_ok = 0.0
        last_q[0] = kin.q_leg_nominal[leg]
        if t_bad <= 0 or passes(p0 + t_bad * n):
            return None
        for _ in range(_POLY_RAY_BISECTIONS):
            t = 0.5 * (t_ok + t_bad)
            if passes(p0 + t * n, warm=True):
                t_ok = t
            else:
                t_bad = t
        return t_ok

    b = outer.copy()
    for i, n in enumerate(A):
        t_ray = ray_extent(n, float(outer[i] - centre[i]))
        if t_ray is not None:
            b[i] = centre[i] + t_ray
    # Floors: first the whole reach box, then (if a face must go further in) only
    # the box's axis chords through the nominal foot, then near the nominal foot.
    axis_pts = np.array(
        [np.where(np.arange(3) == k, v, p0) for k in range(3) for v in (box_lo[k], box_hi[k])]
    )
    last_floor = centre + _MIN_BOX_WIDTH_FRAC * height
    floors = np.array(
        [
            np.maximum(box_support(box_lo, box_hi), last_floor),
            np.maximum((axis_pts @ A.T).max(axis=0), last_floor),
            last_floor,
        ]
    )  # (level, face)
    # The stride: every face keeps the segment along base x through the nominal foot out to
    # a fraction of the rays' IK extent (the faces taper around its ends).
    ex = np.array([1.0, 0.0, 0.0])
    ends = []
    for sign in (1.0, -1.0):
        t_out = min(float((sign * kin.seed_p[leg][:, 0]).max() - sign * p0[0]),
                    float(sign * ((work_hi if sign > 0 else work_lo)[0] - p0[0])))
        t_ray = ray_extent(sign * ex, t_out)
        ends.append(p0 + sign * _POLY_STRIDE_FRAC * (t_out if t_ray is None else t_ray) * ex)
    stride_pts = np.array(ends)
    if stride:
        floors[:2] = np.maximum(floors[:2], (stride_pts @ A.T).max(axis=0))
    level = np.zeros(len(b), dtype=int)
    b = np.maximum(b, floors[0])

    dense = False
    for _ in range(_POLY_MAX_ITER):
        rep = _enumerate(A, b, p0, height)
        factor = np.ones(len(b))
        failed = False
        for point, faces in _check_points(rep, p0, dense):
            if passes(point):
                continue
            failed = True
            scale = _POLY_MIN_SHRINK
            for s in _POLY_SHRINK_STEPS:  # the farthest passing point toward the nominal foot
                if passes(p0 + s * (point - p0)):
                    scale = s
                    break
            # Faces at their floor move last: the free faces the point lies on,
            # else all its faces (which then go below their floor).
            rows = rep.rows[faces]
            free = rows[b[rows] > floors[level[rows], rows] + 1e-12]
            moved = free if len(free) else rows
            factor[moved] = np.minimum(factor[moved], scale)
        if not failed:
            if dense:
                break
            dense = True
            continue
        new_b = centre + factor * (b - centre)
        for k in np.flatnonzero(factor < 1.0).tolist():
            while b[k] <= floors[level[k], k] + 1e-12 and level[k] < len(floors) - 1:
                level[k] += 1  # stuck at this floor: fall back to the next one
            new_b[k] = max(new_b[k], floors[level[k], k])
        if np.allclose(new_b, b, rtol=0.0, atol=1e-12):
            raise RobotError(
                source, "nominal", f"reach polytope of {leg} cannot be certified by IK"
            )
        b = new_b
    else:
        raise RobotError(source, "nominal", f"reach polytope of {leg} did not converge")
    return ReachPolytope(A=_readonly(rep.A), b=_readonly(rep.b), vertices=_readonly(rep.vertices))


def _mirror_candidates(
    kin: _LegKinematics,
    built: list[ReachPolytope],
    feet: np.ndarray,
    com_offset: np.ndarray,
    i: int,
    height: float,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(A, b)`` of the mirror images of the polytopes already built, for leg ``i``.

    Mirrors are about the base's sagittal (y = 0) and/or frontal (x = 0) planes,
    kept only when they map the other leg's nominal foot onto leg ``i``'s and
    its whole FK grid (1000 foot positions) onto leg ``i``'s FK grid.
    """
    out = []
    sx, sy = _LEG_SIGNS[LEGS[i]]
    tol = 1e-9 * height
    tree = cKDTree(kin.seed_p[LEGS[i]])
    for j, poly in enumerate(built):
        tx, ty = _LEG_SIGNS[LEGS[j]]
        mirror = np.array([sx * tx, sy * ty, 1.0])
        image = mirror * (feet[j] + com_offset) - com_offset
        if float(np.abs(image - feet[i]).max()) > tol:
            continue
        grid = mirror * (kin.seed_p[LEGS[j]] + com_offset) - com_offset
        dist, _ = tree.query(grid, distance_upper_bound=2 * tol)
        if not np.all(dist <= tol) or len(grid) != tree.n:
            continue
        # a p <= b  <=>  (M a) p' <= b + a c - (M a) c  for p' = M (p + c) - c
        a_new = poly.A * mirror
        out.append((a_new, poly.b + poly.A @ com_offset - a_new @ com_offset))
    return out


def _check_points(
    rep: _HRep, p0: np.ndarray, dense: bool
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Points that must pass IK, each with the faces (indices into ``rep.A``) it lies on.

    Vertices; if ``dense``, also edge mid-points, face centroids, the mid-points
    between the nominal foot and each vertex and face centroid (charged to the
    same faces), and the vertex mean (charged to every face).
    """
    V = rep.vertices
    out: list[tuple[np.ndarray, np.ndarray]] = [
        (V[j], faces) for j, faces in enumerate(rep.vertex_faces)
    ]
    if not dense:
        return out
    for j, k in rep.edges:
        out.append((0.5 * (V[j] + V[k]), np.intersect1d(rep.vertex_faces[j], rep.vertex_faces[k])))
    n_vert_edge = len(out)
    for i, idx in enumerate(rep.facets):
        out.append((V[idx].mean(axis=0), np.array([i])))
    inner = out[: len(V)] + out[n_vert_edge:]
    out.extend([(0.5 * (point + p0), faces) for point, faces in inner])
    out.append((V.mean(axis=0), np.arange(len(rep.b))))
    return out


def _load(toml_path: Path) -> Robot:
    source = str(toml_path)
    cfg = _read_toml(toml_path)
    _unknown_keys(cfg.keys(), _TOP_KEYS, source, "")
    name = _expect_str(cfg.get("name", toml_path.stem), source, "name")
    description = cfg.get("description", "")
    if not isinstance(description, str):
        raise RobotError(source, "description", f"expected a string, got {description!r}")
    if "urdf" not in cfg:
        raise RobotError(source, "urdf", "missing (path of the robot's URDF file)")
    urdf_path = _resolve_data_path(_expect_str(cfg["urdf"], source, "urdf"), toml_path, "urdf")
    feet_cfg = cfg.get("feet")
    if not isinstance(feet_cfg, Mapping):
        raise RobotError(source, "feet", "missing table [feet] with LF, RF, LH, RH = foot frame")
    _unknown_keys(feet_cfg.keys(), set(LEGS), source, "feet.")
    for leg in LEGS:
        if leg not in feet_cfg:
            raise RobotError(source, f"feet.{leg}", "missing foot frame name")
    foot_frames = {leg: _expect_str(feet_cfg[leg], source, f"feet.{leg}") for leg in LEGS}

    model = _build_model(urdf_path, source)
    frame_ids = {leg: _foot_frame_id(model, foot_frames[leg], source, leg) for leg in LEGS}
    chains = {leg: _leg_chain(model, frame_ids[leg], source, leg, foot_frames[leg]) for leg in LEGS}
    seen: dict[int, str] = {}
    for leg in LEGS:
        for j in chains[leg]:
            if j in seen:
                raise RobotError(
                    source,
                    f"feet.{leg}",
                    f"joint {model.names[j]!r} is shared with leg {seen[j]}: each foot frame "
                    "must be on its own leg",
                )
            seen[j] = leg
    leg_joint_names: dict[str, tuple[str, str, str]] = {
        leg: (model.names[chains[leg][0]], model.names[chains[leg][1]], model.names[chains[leg][2]])
        for leg in LEGS
    }
    q_index = {leg: np.array([model.joints[j].idx_q for j in chains[leg]]) for leg in LEGS}
    v_index = {leg: np.array([model.joints[j].idx_v for j in chains[leg]]) for leg in LEGS}
    for idx in (*q_index.values(), *v_index.values()):
        idx.setflags(write=False)

    lower = {leg: model.lowerPositionLimit[q_index[leg]].copy() for leg in LEGS}
    upper = {leg: model.upperPositionLimit[q_index[leg]].copy() for leg in LEGS}
    effort = {leg: model.effortLimit[v_index[leg]].copy() for leg in LEGS}
    for leg in LEGS:
        for k, jname in enumerate(leg_joint_names[leg]):
            lo, hi, tau = lower[leg][k], upper[leg][k], effort[leg][k]
            if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo and hi - lo < 4 * math.pi):
                raise RobotError(
                    str(urdf_path),
                    f"joint {jname}",
                    f"needs finite position limits, got [{lo}, {hi}]",
                )
            if not (np.isfinite(tau) and tau > 0):
                raise RobotError(
                    str(urdf_path), f"joint {jname}", f"needs an effort limit > 0, got {tau}"
                )

    all_leg_joints = [jn for leg in LEGS for jn in leg_joint_names[leg]]
    nominal = _nominal_joint_values(cfg.get("nominal"), model, toml_path, all_leg_joints)
    q = pin.neutral(model)
    q[:7] = [0, 0, 0, 0, 0, 0, 1]
    for jname, val in nominal.items():
        joint = model.joints[model.getJointId(jname)]
        if joint.nq != 1:
            raise RobotError(
                source, "nominal", f"joint {jname!r} has {joint.nq} coordinates, need 1"
            )
        q[joint.idx_q] = val
    for leg in LEGS:
        q_leg = q[q_index[leg]]
        bad = (q_leg < lower[leg] - 1e-9) | (q_leg > upper[leg] + 1e-9)
        if bad.any():
            k = int(np.argmax(bad))
            raise RobotError(
                source,
                "nominal",
                f"nominal angle {q_leg[k]} of {leg_joint_names[leg][k]} is outside its URDF "
                f"limits [{lower[leg][k]}, {upper[leg][k]}]",
            )

    data = model.createData()
    # Base at the origin: foot heights give the base height that puts the lowest foot at z = 0.
    pin.framesForwardKinematics(model, data, q)
    foot_z = [data.oMf[frame_ids[leg]].translation[2] for leg in LEGS]
    base_height = -min(foot_z)
    if base_height <= 0:
        raise RobotError(source, "nominal", "the feet are not below the base at the nominal pose")
    q_base_origin = q.copy()
    q_nominal = q.copy()
    q_nominal[2] = base_height

    mass = float(pin.computeTotalMass(model))
    if not mass > 0:
        raise RobotError(str(urdf_path), "inertial", "total mass is not positive")
    pin.framesForwardKinematics(model, data, q_nominal)
    com_world = pin.centerOfMass(model, data, q_nominal).copy()
    com_offset = com_world - q_nominal[:3]
    hips = np.array([data.oMi[chains[leg][0]].translation - com_world for leg in LEGS])
    feet = np.array([data.oMf[frame_ids[leg]].translation - com_world for leg in LEGS])
    pin.ccrba(model, data, q_nominal, np.zeros(model.nv))
    inertia = np.array(data.Ig.inertia)
    jacobians = np.zeros((4, 3, 3))
    for i, leg in enumerate(LEGS):
        jac = pin.computeFrameJacobian(
            model, data, q_nominal, frame_ids[leg], pin.LOCAL_WORLD_ALIGNED
        )
        jacobians[i] = jac[:3, v_index[leg]]
    com_height = float(com_world[2])

    for i, leg in enumerate(LEGS):
        sx, sy = _LEG_SIGNS[leg]
        for what, pos in (("hip", hips[i]), ("foot", feet[i])):
            if not (sx * pos[0] > 0 and sy * pos[1] > 0):
                raise RobotError(
                    source,
                    f"feet.{leg}",
                    f"the {what} of frame {foot_frames[leg]!r} is at x={pos[0]:+.3f}, "
                    f"y={pos[1]:+.3f} m from the CoM, but {leg} must be {_LEG_WORDS[leg]}; "
                    "legs are LF RF LH RH = left-front, right-front, left-hind, right-hind",
                )

    kin = _LegKinematics(
        model=model,
        frame_ids=frame_ids,
        q_index=q_index,
        v_index=v_index,
        q_base_origin=q_base_origin,
        com_offset_m=com_offset.copy(),
        lower_rad=lower,
        upper_rad=upper,
        q_leg_nominal={leg: q[q_index[leg]].copy() for leg in LEGS},
    )
    x_split = 0.5 * (feet[[0, 1], 0].mean() + feet[[2, 3], 0].mean())
    boxes = [
        _reach_box(kin, leg, feet[i], com_offset, x_split, com_height, source)
        for i, leg in enumerate(LEGS)
    ]
    polytopes: list[ReachPolytope] = []
    stride_polytopes: list[ReachPolytope] = []
    for built, stride in ((polytopes, False), (stride_polytopes, True)):
        for i, leg in enumerate(LEGS):
            built.append(
                _reach_polytope(
                    kin, leg, feet[i], com_offset, x_split, com_height, boxes[i][0], boxes[i][1],
                    source, _mirror_candidates(kin, built, feet, com_offset, i, com_height), stride,
                )
            )  # fmt: skip
    return Robot(
        name=name,
        description=description,
        urdf_path=urdf_path,
        model=model,
        foot_frames=foot_frames,
        leg_joint_names=leg_joint_names,
        leg_q_index=q_index,
        leg_v_index=v_index,
        q_nominal=_readonly(q_nominal),
        mass_kg=mass,
        inertia_kgm2=_readonly(inertia),
        com_offset_m=_readonly(com_offset),
        com_height_m=com_height,
        hip_positions_m=_readonly(hips),
        nominal_feet_m=_readonly(feet),
        reach_lower_m=_readonly(np.array([b[0] for b in boxes])),
        reach_upper_m=_readonly(np.array([b[1] for b in boxes])),
        reach_polytopes=tuple(polytopes),
        stride_polytopes=tuple(stride_polytopes),
        foot_jacobians=_readonly(jacobians),
        torque_limits_nm=_readonly(np.array([effort[leg] for leg in LEGS])),
        joint_lower_rad=_readonly(np.array([lower[leg] for leg in LEGS])),
        joint_upper_rad=_readonly(np.array([upper[leg] for leg in LEGS])),
        _kin=kin,
    )


@functools.lru_cache(maxsize=32)
def _load_cached(toml_path: str, mtime_ns: int) -> Robot:
    del mtime_ns  # part of the cache key only: an edited file is reloaded
    return _load(Path(toml_path))


def load_robot(name_or_path: str | os.PathLike[str]) -> Robot:
    """Load a bundled robot by name (``"hyq"``, ``"go1"``) or a robot TOML file by path.

    A plain name (no path separator, no ``.toml``) is looked up among
    :func:`bundled_robots`; anything else is a path. Results are cached per
    resolved file (and its modification time), since loading samples IK.

    Raises:
        RobotError: unknown name, unreadable or invalid TOML, missing or
            unparsable URDF/SRDF, unknown foot frame or joint, a leg without
            exactly 3 revolute joints, and similar problems, with a message
            ``<file>: <field>: <reason>``.
    """
    text = os.fspath(name_or_path)
    is_name = (
        isinstance(name_or_path, str)
        and "/" not in text
        and os.sep not in text
        and not text.endswith(".toml")
    )
    if is_name:
        path = _ROBOTS_DIR / f"{text}.toml"
        if not text or not path.is_file():
            raise RobotError(
                repr(text),
                "robot",
                f"unknown robot name; bundled robots: {', '.join(bundled_robots())} "
                "(or give the path of a robot .toml file)",
            )
    else:
        path = Path(text).expanduser()
        if not path.is_file():
            raise RobotError(text, "", "robot file not found")
    path = path.resolve()
    return _load_cached(str(path), path.stat().st_mtime_ns)
