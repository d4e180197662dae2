"""Verification of a stage-2 plan, with torque repair.

The model's torque limits use each leg's nominal Jacobian. When the verifier's
exact torques J(q)ᵀf at the plan's IK configurations exceed a limit (and
nothing else fails), stage 2 runs again with the same integers and each stance
knot's Jacobian at the last plan's IK configuration, linearized about the last
plan's motion; after two such rounds the joints still over their limit get a
smaller share of it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .. import deadline
from ..body_reference import rotation_zyx
from ..model.context import Fixed
from ..model.gait import Schedule
from ..plan import LEGS, Plan
from ..problem import Problem
from ..verify import Verification, verify
from . import conic
from .extract import extract_plan, values

TORQUE_REPAIR_ROUNDS = 4  # stage-2 re-solves with tightened joint torque limits after a torque failure
TORQUE_REPAIR_TARGET = 0.97  # a repaired joint aims at this fraction of its URDF torque limit


@dataclass(frozen=True)
class Verified:
    """A plan, its verification report and the stage-2 solve it came from."""

    plan: Plan
    report: Verification
    stage: conic.ConicStage
    repairs: int


def verify_with_repair(problem: Problem, plan: Plan, stage: conic.ConicStage, schedule: Schedule,
                       fixed: Fixed, stats: dict[str, Any], whole: Callable[[Plan], Plan] | None = None) -> Verified:
    """Verify ``plan``; on a torque-only failure re-solve stage 2 with exact Jacobians.

    ``whole``: the plan that is verified (and returned), made from each stage-2 plan (default:
    that plan itself); a window that rejoins another plan is verified stitched to it
    (:mod:`planner.rejoin`), and repaired on its own knots.
    ``stats`` gains ``verify_s`` (all verifications) and the stage-2 seconds of the repairs.
    No repair round starts once the plan's total time limit is reached (:mod:`planner.deadline`).
    """
    def assemble(piece: Plan) -> Plan:
        return piece if whole is None else whole(piece)

    t0 = time.perf_counter()
    checked = assemble(plan)
    report = verify(checked, problem.terrain, problem.robot)
    stats["verify_s"] = time.perf_counter() - t0
    repairs = 0
    scale = np.ones((4, 3))
    while (not report.passed and {c.name for c in report.failed()} == {"joint_torque"}
           and repairs < TORQUE_REPAIR_ROUNDS and not deadline.reached()):
        repairs += 1
        ratios, jacobians = exact_torques(problem, plan)
        if repairs > 2:  # the Jacobians alone did not do it: shrink the joints still over
            scale = scale * np.minimum(1.0, TORQUE_REPAIR_TARGET / np.maximum(ratios, 1e-9))
        fixed = replace(_linearized_at(stage, schedule, fixed), torque_scale=scale, torque_jacobians=jacobians)
        again = conic.solve_conic_stage(problem, schedule, fixed)
        conic.add_stats(stats, again)
        if not again.ok:
            break
        stage = again
        plan = extract_plan(problem, stage.model.ctx, plan.status, plan.message, stats, stage.scp.polished)
        t0 = time.perf_counter()
        checked = assemble(plan)
        report = verify(checked, problem.terrain, problem.robot)
        stats["verify_s"] += time.perf_counter() - t0
    return Verified(plan=checked, report=report, stage=stage, repairs=repairs)


def _linearized_at(stage: conic.ConicStage, schedule: Schedule, fixed: Fixed) -> Fixed:
    """``fixed`` with the motion of the stage-2 solve ``stage`` as the linearization point.

    A repair changes the torque rows only, so its SCP starts where the last one ended (its CoM,
    footholds and forces, the polished ones when the polish ran) instead of at the MILP's motion:
    its first linearization is then nearly exact (measured on 20 cm stairs down, 40 footsteps:
    one SCP step instead of two, 3 s less per repair round).
    """
    v = values(stage.model.ctx)
    forces = stage.scp.polished["forces"] if stage.scp.polished is not None else v["forces"]
    return replace(fixed, com=v["com"], time=np.asarray(schedule.time, float), forces=np.asarray(forces, float),
                   footholds=v["footholds"][4:], yaw=v["yaw_deviation_nodes"])


def exact_torques(problem: Problem, plan_: Plan, first_knot: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Exact joint torques of a plan: ratios and per-knot torque maps.

    Returns ((4, 3) largest |J(q)ᵀ f| / τ_max per leg and joint over the stance knots,
    (4, K, 3, 3) world-frame maps M_k = R_k J(q_k) with τ_k = M_kᵀ f_k), q_k from URDF IK
    of the plan's foot position relative to the CoM in the body's frame R_k (roll, pitch, yaw);
    at swing knots M_k = R_k J* (the nominal Jacobian). ``first_knot``: only the knots from
    there on are computed (the maps before it are left zero, the ratios leave them out).
    """
    rob = problem.robot
    tr = plan_.trajectory
    assert tr is not None
    k_total = len(tr.time)
    ratios = np.zeros((4, 3))
    maps = np.zeros((4, k_total, 3, 3))
    rpy = tr.orientation_rpy()
    rots = rotation_zyx(rpy[:, 2], rpy[:, 1], rpy[:, 0])
    com = np.asarray(tr.com)
    knots = np.arange(first_knot, k_total)
    for leg, name in enumerate(LEGS):
        tau_max = np.asarray(rob.torque_limits_nm[leg], float)
        contact = np.asarray(tr.contact[name], bool)[knots]
        feet = np.asarray(tr.feet[name])
        forces = np.asarray(tr.forces[name])
        swing, stance = knots[~contact], knots[contact]
        maps[leg, swing] = rots[swing] @ np.asarray(rob.foot_jacobians[leg])
        if not len(stance):
            continue
        rz = rots[stance]
        local = np.einsum("kji,kj->ki", rz, feet[stance] - com[stance])  # R_kᵀ (p − r)
        q, _ = rob.leg_ik_batch(name, local)
        jac = rob.leg_jacobians(name, q)
        maps[leg, stance] = rz @ jac
        tau = np.einsum("kji,kj->ki", jac, np.einsum("kji,kj->ki", rz, forces[stance]))  # Jᵀ R_kᵀ f
        ratios[leg] = np.max(np.abs(tau) / tau_max, axis=0)
    return ratios, maps
