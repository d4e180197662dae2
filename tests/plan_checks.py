"""Plan checks for the tests, written without the planner's model or verifier.

Only the terrain file's raw polygons, the plan's arrays and the robot's mass
are used: stance feet inside their surface polygon and on its plane, zero
swing forces, stance forces in the exact Coulomb cone of the surface under
the foot, Newton's law at every knot, each leg's footsteps in time order,
the gait's swing pattern, and the goal reached.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

LEGS = ("LF", "RF", "LH", "RH")
GRAVITY = np.array([0.0, 0.0, -9.81])
TERRAIN_DIR = Path(__file__).resolve().parent.parent / "terrains"


def raw_surfaces(terrain: str | dict) -> dict[str, dict]:  # type: ignore[type-arg]
    """id -> {"vertices": (n,3), "normal": (3,), "friction": μ} straight from the bundled JSON file
    named ``terrain``, or from a terrain given as its JSON dict (a generated terrain)."""
    data = terrain if isinstance(terrain, dict) else json.loads((TERRAIN_DIR / f"{terrain}.json").read_text())
    out = {}
    for s in data["surfaces"]:
        v = np.asarray(s["vertices"], float)
        n = np.cross(v[1] - v[0], v[2] - v[0])
        n /= np.linalg.norm(n)
        out[s["id"]] = {"vertices": v, "normal": n, "friction": float(s["friction"])}
    return out


def _inside(poly: np.ndarray, normal: np.ndarray, p: np.ndarray, tol: float) -> bool:
    if abs(float(normal @ (p - poly[0]))) > tol:
        return False
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        outward = np.cross(b - a, normal)  # counter-clockwise about the normal: outward edge normal
        outward /= np.linalg.norm(outward)
        if float(outward @ (p - a)) > tol:
            return False
    return True


def check_plan(plan, terrain: str | dict, goal_tolerance_m: float = 0.03) -> list[str]:  # type: ignore[no-untyped-def, type-arg]
    """Problems found in ``plan`` (an empty list when it is sound); ``terrain``: a bundled name or a JSON dict."""
    problems: list[str] = []
    surfaces = raw_surfaces(terrain)
    tr = plan.trajectory
    m = plan.robot_mass_kg + plan.payload_kg
    mg = m * 9.81
    t = np.asarray(tr.time)
    # Newton at every knot
    total = sum(np.asarray(tr.forces[leg]) for leg in LEGS)
    newton = np.linalg.norm(m * (np.asarray(tr.com_acceleration) - GRAVITY) - total, axis=1)
    if newton.max() > 1e-3 * mg:
        problems.append(f"Newton residual {newton.max():.3g} N at t={t[newton.argmax()]:.2f} s")
    for leg in LEGS:
        contact = np.asarray(tr.contact[leg], bool)
        forces = np.asarray(tr.forces[leg])
        feet = np.asarray(tr.feet[leg])
        if np.any(np.linalg.norm(forces[~contact], axis=1) > 1e-6):
            problems.append(f"{leg}: force in swing")
        steps = sorted(plan.footsteps_of(leg), key=lambda s: s.index)
        if [s.touchdown for s in steps] != sorted(s.touchdown for s in steps):
            problems.append(f"{leg}: footsteps out of time order")
        for s in steps:
            surf = surfaces.get(s.surface)
            if surf is None:
                problems.append(f"{leg} step {s.index}: unknown surface {s.surface!r}")
                continue
            end = s.liftoff if s.liftoff is not None else t[-1] + 1.0
            on = contact & (t >= s.touchdown - 1e-9) & (t < end - 1e-9)
            for k in np.nonzero(on)[0]:
                if not _inside(surf["vertices"], surf["normal"], feet[k], 1e-3):
                    problems.append(f"{leg} step {s.index} at t={t[k]:.2f} s: foot off surface {s.surface!r}")
                    break
                f = forces[k]
                fn = float(f @ surf["normal"])
                ft = float(np.linalg.norm(f - fn * surf["normal"]))
                if ft > surf["friction"] * fn + 1e-3 * mg:
                    problems.append(f"{leg} at t={t[k]:.2f} s: force outside the friction cone")
                    break
    swing = np.column_stack([~np.asarray(tr.contact[leg], bool) for leg in LEGS])
    if plan.gait == "walk" and swing.sum(axis=1).max() > 1:
        problems.append("walk with more than one leg in the air")
    if plan.gait == "trot":
        pairs = {(True, False, False, True), (False, True, True, False), (False, False, False, False)}
        if any(tuple(row) not in pairs for row in swing):
            problems.append("trot moving legs other than the diagonal pairs together")
    final = np.asarray(tr.com)[-1, :2]
    if np.linalg.norm(final - np.asarray(plan.goal["xy"])) > goal_tolerance_m + 1e-6:
        problems.append(f"goal missed by {np.linalg.norm(final - np.asarray(plan.goal['xy'])):.3f} m")
    return problems
