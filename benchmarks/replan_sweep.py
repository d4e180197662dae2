"""Replan generated stairs, ramps, gaps and turns from the middle of a walk; print one line per replan.

    python benchmarks/replan_sweep.py            # 16 terrains x 2 cut times (about 5 minutes on 2 cores)
    python benchmarks/replan_sweep.py gap_       # the cases whose name contains "gap_"
    python benchmarks/replan_sweep.py --cuts 0.1 0.3 0.7 0.85   # cut at these fractions of each plan
    python benchmarks/replan_sweep.py --cuts 0.4 --goal-shift 0.25 0 --goal-shift 0 0.15 --goal-shift -0.3 0
    python benchmarks/replan_sweep.py --cuts 0.3 0.5 --measured 0.02 0 0 0 --measured 0 0.02 0.1 0 \
        --measured 0 0 -0.1 0.05   # plan from a measured state off the plan instead
    python benchmarks/replan_sweep.py --cuts 0.3 0.5 --measured ... --measured-via replan   # the same states,
                                   # replanned on the plan's contacts (replan(..., start_state=...))
    python benchmarks/replan_sweep.py ... --total-time-limit 1.0   # each replan limited to 1 s in all
    python benchmarks/replan_sweep.py ... --replan-window 0   # replan the whole rest of the plan, never rejoin it

Each terrain (from :mod:`planner.courses`, with its own task) is planned once, then replanned with
:func:`planner.solve.replan` from that plan's state at t = 1 s and at half its duration, with the
goal moved 5 cm along x (``--cuts`` and ``--goal-shift`` for other cuts and moves; the ``replan``
suite of ``gaitplan bench`` does the same on bundled terrains). A replan counts as done only
when it is optimal or feasible and passes the verifier; the line gives its wall time
(verification included), the path it took, the reference its orientation was planned about and
its torque repairs. With ``--measured DX DY DVX DVY`` each cut is planned instead from a state
off the plan: the plan's state there with the CoM moved by (DX, DY) m and its velocity changed
by (DVX, DVY) m/s, as a robot's estimator would measure it, through
``plan(make_problem(..., start_state=...))`` to the same goal, or with ``--measured-via replan``
through ``replan(first, at, start_state=...)``, which tries the plan's own contacts first.
"""

from __future__ import annotations

import sys
import time
from typing import Any

from planner import courses
from planner.problem import make_problem
from planner.solve import plan, replan
from planner.state import state_at
from planner.terrain import terrain_from_dict

GOAL_SHIFT_M = 0.05


def cases() -> list[tuple[str, dict[str, Any], str, str]]:
    """(name, terrain dict, robot, gait) of every case."""
    out: list[tuple[str, dict[str, Any], str, str]] = []
    for g in ("walk", "trot"):
        out += [(f"stairs_0.17_0.35_hyq_{g}", courses.stairs(0.17, 0.35, 3, robot="hyq", gait=g), "hyq", g),
                (f"stairs_0.07_0.25_go1_{g}", courses.stairs(0.07, 0.25, 3, robot="go1", gait=g), "go1", g),
                (f"ramp_15_hyq_{g}", courses.ramp(15, 1.2, robot="hyq", gait=g), "hyq", g),
                (f"ramp_12_go1_{g}", courses.ramp(12, 1.0, robot="go1", gait=g), "go1", g),
                (f"gap_0.45_hyq_{g}", courses.gap(0.45, "hyq", g), "hyq", g),
                (f"gap_0.2_go1_{g}", courses.gap(0.2, "go1", g), "go1", g),
                (f"turn_90_1.0_hyq_{g}", courses.turn(90, 1.0, robot="hyq", gait=g), "hyq", g),
                (f"turn_180_0_go1_{g}", courses.turn(180, 0.0, robot="go1", gait=g), "go1", g)]
    return out


def main(argv: list[str]) -> int:
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("pick", nargs="?", default="", help="only the cases whose name contains this")
    parser.add_argument("--cuts", type=float, nargs="+", default=None,
                        help="cut times as fractions of each plan's duration (default: t = 1 s and 0.5)")
    parser.add_argument("--goal-shift", type=float, nargs=2, action="append", metavar=("DX_M", "DY_M"),
                        help=f"move the goal by this much (m; repeatable; default: {GOAL_SHIFT_M} 0)")
    parser.add_argument("--measured", type=float, nargs=4, action="append",
                        metavar=("DX_M", "DY_M", "DVX_M_S", "DVY_M_S"),
                        help="plan from the plan's state moved by this much instead of replanning (repeatable)")
    parser.add_argument("--measured-via", choices=("plan", "replan"), default="plan",
                        help="plan a --measured state from scratch (plan(make_problem(start_state=...)), the "
                        "default) or replan it on the plan's contacts (replan(..., start_state=...))")
    parser.add_argument("--total-time-limit", type=float, metavar="S", default=None,
                        help="each replan's (or measured state's plan's) total_time_limit_s, seconds (default none)")
    parser.add_argument("--replan-window", type=int, metavar="N", default=None,
                        help="each replan's replan_window_footsteps (0: none, the whole rest of the plan; "
                        "default: the planner's)")
    args = parser.parse_args(argv)
    limit: dict[str, Any] = {} if args.total_time_limit is None else {"total_time_limit_s": args.total_time_limit}
    if args.replan_window is not None:
        limit["replan_window_footsteps"] = args.replan_window or None
    if args.measured and args.goal_shift:
        parser.error("--measured plans to the plan's own goal: give it without --goal-shift")
    shifts = args.goal_shift or [(GOAL_SHIFT_M, 0.0)]
    pick = args.pick
    for name, tdict, robot, gait in cases():
        if pick not in name:
            continue
        terrain = terrain_from_dict(tdict)
        first = plan(make_problem(terrain, robot, gait=gait))
        if first.status not in ("optimal", "feasible") or not first.verification.passed:
            print(f"{name:28s} first plan: {first.status} {first.message[:120]}", flush=True)
            continue
        duration = float(first.trajectory.time[-1])
        goal = tdict["task"]["goal"]
        cuts = ([1.0, round(0.5 * duration, 2)] if args.cuts is None
                else [round(f * duration, 2) for f in args.cuts])
        if args.measured:
            for at, off in ((at, off) for at in cuts for off in args.measured):
                _plan_measured(name, first, terrain, robot, gait, at, duration, off, args.measured_via, limit)
            continue
        for at, (dx, dy) in ((at, shift) for at in cuts for shift in shifts):
            new_goal = (goal["xy"][0] + dx, goal["xy"][1] + dy, goal.get("yaw", 0.0))
            t0 = time.perf_counter()
            again = replan(first, at, goal=new_goal, terrain=terrain, **limit)
            ok = (again.status in ("optimal", "feasible") and again.verification is not None
                  and again.verification.passed)
            moved = "" if args.goal_shift is None else f" goal {dx:+.2f} {dy:+.2f} m"
            window = again.stats.get("replan_window")
            print(f"{name:28s} at {at:5.2f} of {duration:5.2f} s{moved} {'replanned' if ok else 'NO PLAN':9s} "
                  f"{time.perf_counter() - t0:5.2f} s path {again.stats.get('replan_path')}"
                  f"{' rejoined after ' + str(window['footsteps']) if window else ''} "
                  f"reference {again.stats.get('replan_reference')} "
                  f"repairs {again.stats.get('torque_repairs', 0)} (first plan {first.stats.get('torque_repairs', 0)})"
                  f"{'' if ok else ' ' + again.message[:160]}", flush=True)
    return 0


def _plan_measured(name: str, first: Any, terrain: Any, robot: str, gait: str, at: float, duration: float,
                   off: list[float], via: str = "plan", options: dict[str, Any] | None = None) -> None:
    """Plan from ``first``'s state at ``at`` s with the CoM moved by off[:2] m and sped up by off[2:] m/s
    (``via`` "plan": from scratch; "replan": on ``first``'s contacts first)."""
    import dataclasses

    import numpy as np

    state, t_cut = state_at(first, at)
    measured = dataclasses.replace(state, com_m=tuple(np.add(state.com_m, (off[0], off[1], 0.0))),
                                   com_velocity_m_s=tuple(np.add(state.com_velocity_m_s, (off[2], off[3], 0.0))))
    goal = first.goal
    t0 = time.perf_counter()
    if via == "replan":
        new = replan(first, at, terrain=terrain, start_state=measured, **(options or {}))
    else:
        new = plan(make_problem(terrain, robot, gait=gait, start_state=measured,
                                goal=(goal["xy"][0], goal["xy"][1], goal.get("yaw", 0.0)), **(options or {})))
    ok = new.status in ("optimal", "feasible") and new.verification is not None and new.verification.passed
    window = new.stats.get("replan_window")
    path = (f" path {new.stats.get('replan_path')}{' rejoined after ' + str(window['footsteps']) if window else ''}"
            f" reference {new.stats.get('replan_reference')}" if via == "replan" else "")
    if via == "replan" and new.stats.get("replan_window_failed"):
        path += f" (window: {new.stats['replan_window_failed'][:80]})"
    print(f"{name:28s} at {t_cut:5.2f} of {duration:5.2f} s CoM {off[0]:+.2f} {off[1]:+.2f} m "
          f"{off[2]:+.2f} {off[3]:+.2f} m/s {'planned' if ok else 'NO PLAN':9s} {time.perf_counter() - t0:5.2f} s "
          f"footsteps {new.stats.get('footsteps')}{path}{'' if ok else ' ' + new.message[:160]}", flush=True)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
