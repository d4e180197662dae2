"""Fast feasibility pre-checks that explain *why* there is no plan.

They run in milliseconds before any solver: a gap wider than the robot's reach
comes back ``infeasible`` with a reason a user can act on, instead of a long
branch-and-bound that ends in a timeout. Each check returns a message or None.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
from shapely.geometry import Point, Polygon

from .model.context import ModelContext
from .plan import LEGS


def _poly(s) -> Polygon:  # type: ignore[no-untyped-def]
    v = s.inset_vertices if s.inset_vertices is not None else s.vertices
    return Polygon(np.asarray(v)[:, :2])


STATE_FOOT_TOLERANCE_M = 0.02  # a stance foot of a start state is this close to a surface's plane


def start_stance(problem) -> str | None:  # type: ignore[no-untyped-def]
    from .model.kinematics import rot2

    if problem.start_state is not None:
        return _state_support(problem)

    rob = problem.robot
    nom = np.asarray(rob.nominal_feet_m)[:, :2]
    feet = np.asarray(problem.start.xy)[None, :] + nom @ rot2(problem.start.yaw).T
    for leg, (x, y) in zip(LEGS, feet, strict=True):
        if not problem.terrain.surfaces_under(float(x), float(y)):
            return (f"start stance not on any surface: in its nominal stance at start "
                    f"{tuple(round(v, 3) for v in problem.start.xy)} the {leg} foot would be at "
                    f"({x:.2f}, {y:.2f}), over no surface; move the start")
    return None


def _state_support(problem) -> str | None:  # type: ignore[no-untyped-def]
    """Stance feet of a start state on a surface, swing targets over one."""
    state = problem.start_state
    feet = state.feet
    targets = feet if state.swing_targets_m is None else np.asarray(state.swing_targets_m, float)
    for leg, name in enumerate(LEGS):
        p = feet[leg] if state.in_stance[leg] else targets[leg]
        what = "stance foot" if state.in_stance[leg] else "swing target"
        under = problem.terrain.surfaces_under(float(p[0]), float(p[1]))
        if not under:
            return (f"start state: the {name} {what} at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) is over no surface")
        gap = min(abs(float(s.height_at(float(p[0]), float(p[1]))) - float(p[2])) for s in under)
        if gap > STATE_FOOT_TOLERANCE_M:
            return (f"start state: the {name} {what} at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) is {100 * gap:.1f} cm "
                    f"from the surface under it (at most {100 * STATE_FOOT_TOLERANCE_M:.0f} cm)")
    return None


def riser_reach_m(robot) -> float:  # type: ignore[no-untyped-def]
    """Largest riser one step can climb, m: the smallest vertical chord of the reach polytopes
    through the nominal feet (the foot above the riser and its neighbour below it)."""
    up = np.array([0.0, 0.0, 1.0])
    chords = [poly.chord(np.asarray(robot.nominal_feet_m[i], float), up) for i, poly in
              enumerate(robot.reach_polytopes)]
    return float(min(hi - lo for lo, hi in chords))


@dataclass(frozen=True)
class _Surfaces:
    """The usable surfaces (inset not empty) as the pre-checks see them."""

    usable: list[Any]
    polys: list[Polygon]  # inset polygons, horizontal
    z_lo: np.ndarray  # (n,) lowest vertex height, m
    z_hi: np.ndarray  # (n,) highest vertex height, m
    z_reach: float  # largest riser one step climbs (less the swing's clearance), m
    box_r: float  # half the reach box's horizontal diagonal, m

    def riser_m(self, i: int, j: int) -> float:
        """Height (m) a step from surface i to surface j (or back) must climb at least."""
        return float(max(0.0, max(self.z_lo[i], self.z_lo[j]) - min(self.z_hi[i], self.z_hi[j])))


def _surfaces(ctx: ModelContext) -> _Surfaces:
    from .model.swing import EDGE_CLEARANCE_M

    rob = ctx.problem.robot
    usable = [s for s in ctx.surfaces if s.inset_vertices is not None]
    lo, hi = np.asarray(rob.reach_lower_m), np.asarray(rob.reach_upper_m)
    return _Surfaces(usable=usable, polys=[_poly(s) for s in usable],
                     z_lo=np.array([np.min(np.asarray(s.vertices)[:, 2]) for s in usable]),
                     z_hi=np.array([np.max(np.asarray(s.vertices)[:, 2]) for s in usable]),
                     z_reach=riser_reach_m(rob) - EDGE_CLEARANCE_M,
                     box_r=float(np.max(np.linalg.norm((hi - lo)[:, :2], axis=1)) / 2))


def reach_checks(ctx: ModelContext, footsteps: int, step_reach_m: float, stance_radius_m: float) -> str | None:
    """Goal distance against the reach of the footsteps, goal stance, and surface connectivity."""
    p = ctx.problem
    sf = _surfaces(ctx)
    usable, polys, box_r, z_reach = sf.usable, sf.polys, sf.box_r, sf.z_reach
    if not usable:
        return "no surface is large enough for a foot once shrunk by the safety margin"
    assert ctx.goal_feet is not None and ctx.initial_feet is not None
    # goal stance: every goal foot needs a surface within its kinematic box
    rob = p.robot
    for leg in range(4):
        pt = Point(*ctx.goal_feet[leg, :2])
        dmin = min(_poly(s).distance(pt) for s in usable)
        if dmin > box_r:
            gx, gy = p.goal.xy
            return (f"goal ({gx:.2f}, {gy:.2f}) is not over a usable surface: the {LEGS[leg]} foot of a "
                    f"stance there would be {dmin:.2f} m from the nearest surface (reach {box_r:.2f} m)")
    # distance
    per_leg = math.ceil(footsteps / 4)
    dist = float(np.linalg.norm(np.asarray(p.goal.xy) - np.asarray(p.start.xy)))
    reach = per_leg * step_reach_m + box_r
    if dist > reach:
        return (f"goal {dist:.2f} m away but at most {reach:.2f} m reachable with {footsteps} footsteps "
                f"({per_leg} per leg, {step_reach_m:.2f} m per step); plan more footsteps")
    # connectivity of surfaces within one step of each other: a riser between two surfaces is
    # climbed with one foot above it and its neighbour (same x in the body) below it (the vertical
    # chord of the reach polytope through the nominal foot; the body's pitch takes the front-hind
    # height difference of a whole flight), less the clearance a swing keeps above the higher one
    from .model.swing import EDGE_CLEARANCE_M

    n = len(usable)
    adj = [[] for _ in range(n)]  # type: list[list[int]]
    for i in range(n):
        for j in range(i + 1, n):
            gap = polys[i].distance(polys[j])
            if gap <= step_reach_m and sf.riser_m(i, j) <= z_reach + 1e-9:
                adj[i].append(j)
                adj[j].append(i)
    start_ids, goal_ids = _route_ends(ctx, polys, box_r)
    seen = set(start_ids)
    queue = deque(start_ids)
    while queue:
        i = queue.popleft()
        for j in adj[i]:
            if j not in seen:
                seen.add(j)
                queue.append(j)
    if not seen & goal_ids:
        # explain with the reached surface nearest to the goal
        goal_pt = Point(*p.goal.xy)
        last = min(seen, key=lambda i: polys[i].distance(goal_pt))
        others = [j for j in range(n) if j not in seen]
        if others:
            nxt = min(others, key=lambda j: polys[last].distance(polys[j]))
            gap = polys[last].distance(polys[nxt])
            dz = sf.riser_m(last, nxt)
            why = (f"{gap:.2f} m away (one step reaches {step_reach_m:.2f} m)" if gap > step_reach_m
                   else f"{dz:.2f} m higher or lower: a {dz * 100:.1f} cm riser is more than the "
                   f"{z_reach * 100:.1f} cm {rob.name} climbs (its legs' vertical reach less the swing's "
                   f"{EDGE_CLEARANCE_M * 100:.0f} cm clearance, with the body pitched or level)")
            return (f"no surface within reach after surface {usable[last].id!r}: the nearest next surface "
                    f"{usable[nxt].id!r} is {why}")
        return "the goal cannot be reached from the start over the terrain's surfaces"
    return None


def _route_ends(ctx: ModelContext, polys: list[Polygon], box_r: float) -> tuple[set[int], set[int]]:
    """(indices of the surfaces under the start feet, of those within reach of the goal feet)."""
    assert ctx.initial_feet is not None and ctx.goal_feet is not None
    start_ids = {i for i in range(len(polys)) for leg in range(4)
                 if polys[i].distance(Point(*ctx.initial_feet[leg, :2])) <= 1e-6}
    if not start_ids:
        start_ids = {int(np.argmin([pl.distance(Point(*ctx.initial_feet[0, :2])) for pl in polys]))}
    goal_ids = {i for i in range(len(polys)) if any(polys[i].distance(Point(*ctx.goal_feet[leg, :2])) <= box_r
                                                  for leg in range(4))}
    return start_ids, goal_ids


def widest_step_m(ctx: ModelContext) -> tuple[float, str, str] | None:
    """(m, from, to): the widest gap between surfaces that any route from the start to the goal crosses.

    Over chains of usable surfaces (inset polygons) whose risers the robot climbs (as in
    :func:`reach_checks`), the chain whose widest gap between consecutive surfaces is smallest
    (a minimax path), and that gap with the ids of the surfaces on either side; None when the
    start's surfaces reach the goal's without a gap (or no chain joins them).
    """
    sf = _surfaces(ctx)
    usable, polys = sf.usable, sf.polys
    if not usable:
        return None
    start_ids, goal_ids = _route_ends(ctx, polys, sf.box_r)
    n = len(usable)
    best = np.full(n, math.inf)  # smallest widest gap of a chain from the start to each surface
    via: dict[int, tuple[int, float]] = {}
    for i in start_ids:
        best[i] = 0.0
    todo = set(range(n))
    while todo:
        i = min(todo, key=lambda k: best[k])
        if not math.isfinite(best[i]):
            break
        todo.discard(i)
        for j in todo:
            if sf.riser_m(i, j) > sf.z_reach + 1e-9:
                continue
            gap = float(polys[i].distance(polys[j]))
            if max(best[i], gap) < best[j]:
                best[j] = max(best[i], gap)
                via[j] = (i, gap)
    ends = [g for g in goal_ids if math.isfinite(best[g])]
    if not ends:
        return None
    end = min(ends, key=lambda g: best[g])
    if best[end] <= 1e-9:
        return None
    # walk back to the edge that sets the bottleneck
    j = end
    while j in via:
        i, gap = via[j]
        if gap >= best[end] - 1e-12:
            return float(gap), usable[i].id, usable[j].id
        j = i
    return None


def stride_m(ctx: ModelContext) -> float:
    """Smallest x-extent (m) over the legs of the model's reach polytope through the nominal foot.

    The span along the body's forward axis, at the nominal foot's height and lateral offset,
    of the polytope the model constrains a stance foot to (:func:`planner.model.kinematics.
    constraint_polytopes`: the fitted polytope less the shrink for the yaw and tilt deviation
    bounds): how far a foot can move relative to the body between lift-off and touch-down.
    """
    from .model.kinematics import constraint_polytopes

    spans = []
    for a, b, _c in constraint_polytopes(ctx):
        ax = a[:, 0]
        fwd = float(np.min(b[ax > 1e-12] / ax[ax > 1e-12]))
        back = float(np.min(b[ax < -1e-12] / -ax[ax < -1e-12]))
        spans.append(fwd + back)
    return float(min(spans))


def _max_vertical_load_n(jac: np.ndarray, tau_max: np.ndarray, mu: float) -> tuple[float, int]:
    """(largest vertical force N one leg can push with, index of the joint that limits it).

    LP over the foot force f (N, base axes): maximize f_z subject to |J*ᵀ f| ≤ τ_max and
    |f_x|, |f_y| ≤ μ f_z (a square pyramid that contains the friction cone, so the bound
    is optimistic and the check never rejects a feasible problem).
    """
    from scipy.optimize import linprog

    a_tau = np.vstack([jac.T, -jac.T])
    b_tau = np.concatenate([tau_max, tau_max])
    a_fric = np.array([[1, 0, -mu], [-1, 0, -mu], [0, 1, -mu], [0, -1, -mu]], float)
    res = linprog(c=[0, 0, -1], A_ub=np.vstack([a_tau, a_fric]), b_ub=np.concatenate([b_tau, np.zeros(4)]),
                  bounds=[(None, None)] * 3, method="highs")
    if not res.success:
        return math.inf, -1
    f = res.x
    joint = int(np.argmax(np.abs(jac.T @ f) / np.maximum(tau_max, 1e-12)))
    return float(-res.fun), joint


def torque_capacity(problem) -> str | None:  # type: ignore[no-untyped-def]
    """Can the legs carry the robot (plus payload) in every support the gait uses?

    Quasi-static: the stance legs of the leanest support of the gait (walk and free:
    three legs, since the free gait may always step one leg at a time; trot: a diagonal
    pair) must together push at least
    the weight m·g upwards within the approximate torque limits the planner uses
    (J*ᵀ λ ≤ fraction·τ_max at the nominal configuration).
    """
    rob = problem.robot
    frac = problem.options.torque_limit_fraction
    mu = max(s.friction for s in problem.terrain.surfaces)
    loads, joints = [], []
    for leg in range(4):
        load, joint = _max_vertical_load_n(np.asarray(rob.foot_jacobians[leg]),
                                           frac * np.asarray(rob.torque_limits_nm[leg]), mu)
        loads.append(load)
        joints.append(joint)
    mass = float(rob.mass_kg + problem.options.payload_kg)
    weight = mass * 9.81
    if problem.gait in ("walk", "free"):
        supports = [[leg for leg in range(4) if leg != swing] for swing in range(4)]
    else:  # trot: a diagonal pair carries the robot
        supports = [[0, 3], [1, 2]]
    for legs in supports:
        capacity = sum(loads[leg] for leg in legs)
        if capacity < weight:
            limiting = min(legs, key=lambda leg: loads[leg])
            joint_name = rob.leg_joint_names[LEGS[limiting]][joints[limiting]] if joints[limiting] >= 0 else "?"
            names = "+".join(LEGS[leg] for leg in legs)
            payload = (f" with a {problem.options.payload_kg:g} kg payload" if problem.options.payload_kg else "")
            return (f"joint torque limits: the robot weighs {weight:.0f} N{payload}, but in {problem.gait} "
                    f"the stance legs {names} can push at most {capacity:.0f} N within "
                    f"{frac:g} x the URDF torque limits (joint {joint_name} limits first); lighten the payload")
    return None
