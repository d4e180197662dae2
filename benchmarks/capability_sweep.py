"""Plan generated stairs, ramps, gaps and turns for both robots and gaits; print one line per case.

    python benchmarks/capability_sweep.py            # every case (5-10 minutes on 2 cores)
    python benchmarks/capability_sweep.py gap_       # the cases whose name contains "gap_"
    python benchmarks/capability_sweep.py --variants # 68 other risers, treads, angles, gaps, turns
    python benchmarks/capability_sweep.py --turned   # 20 down stairs and ramps, courses turned in the plane

The terrains come from :mod:`planner.courses` with each terrain's own task (the planner
estimates the footsteps); a case counts as planned only when the plan is optimal or
feasible and passes the verifier. The README's "what the robots climb" table is read
off this output.
"""

from __future__ import annotations

import sys
import time
from typing import Any

from planner import courses
from planner.problem import make_problem
from planner.solve import plan
from planner.terrain import terrain_from_dict


def cases() -> list[tuple[str, dict[str, Any], str, str]]:
    """(name, terrain dict, robot, gait) of every case."""
    out: list[tuple[str, dict[str, Any], str, str]] = []
    for g in ("walk", "trot"):
        for riser, tread in ((0.15, 0.35), (0.18, 0.40), (0.20, 0.40), (0.20, 0.45)):
            out.append((f"stairs_{riser}_{tread}_hyq_{g}", courses.stairs(riser, tread, 3, robot="hyq", gait=g),
                        "hyq", g))
        for riser, tread in ((0.06, 0.25), (0.08, 0.25), (0.08, 0.30), (0.10, 0.30)):
            out.append((f"stairs_{riser}_{tread}_go1_{g}", courses.stairs(riser, tread, 3, robot="go1", gait=g),
                        "go1", g))
        for r in ("hyq", "go1"):
            for angle in (10, 15, 20):
                out.append((f"ramp_{angle}_{r}_{g}", courses.ramp(angle, 1.0, robot=r, gait=g), r, g))
            for turn, dist in ((90, 0.0), (180, 0.0), (90, 1.0), (-135, 0.6)):
                out.append((f"turn_{turn}_{dist}_{r}_{g}", courses.turn(turn, dist, robot=r, gait=g), r, g))
        for w in (0.2, 0.35, 0.45, 0.5, 0.55, 0.7):
            out.append((f"gap_{w}_hyq_{g}", courses.gap(w, "hyq", g), "hyq", g))
        for w in (0.25, 0.3):
            out.append((f"gap_{w}_go1_{g}", courses.gap(w, "go1", g), "go1", g))
    return out


def variant_cases() -> list[tuple[str, dict[str, Any], str, str]]:
    """(name, terrain dict, robot, gait) of values :func:`cases` does not use: other risers and
    treads (two to four steps), ramp angles and runs, gap widths and turns, for a check beyond the
    figures the README's table was read from."""
    out: list[tuple[str, dict[str, Any], str, str]] = []
    for g in ("walk", "trot"):
        for riser, tread, n in ((0.12, 0.30, 3), (0.17, 0.35, 3), (0.20, 0.35, 2), (0.20, 0.50, 3), (0.16, 0.60, 2)):
            out.append((f"stairs_{riser}_{tread}x{n}_hyq_{g}", courses.stairs(riser, tread, n, robot="hyq", gait=g),
                        "hyq", g))
        for riser, tread, n in ((0.05, 0.20, 3), (0.07, 0.22, 3), (0.08, 0.28, 4), (0.09, 0.30, 2)):
            out.append((f"stairs_{riser}_{tread}x{n}_go1_{g}", courses.stairs(riser, tread, n, robot="go1", gait=g),
                        "go1", g))
        for r in ("hyq", "go1"):
            for angle in (5, 12, 18, 20):
                out.append((f"ramp_{angle}_{r}_{g}", courses.ramp(angle, 1.2, robot=r, gait=g), r, g))
            for turn, dist in ((120, 0.0), (-180, 0.0), (45, 0.5), (90, 1.1), (-60, 0.8), (23, 0.5)):
                out.append((f"turn_{turn}_{dist}_{r}_{g}", courses.turn(turn, dist, robot=r, gait=g), r, g))
        for w in (0.3, 0.4, 0.5):
            out.append((f"gap_{w}_hyq_{g}", courses.gap(w, "hyq", g), "hyq", g))
        for w in (0.15, 0.2):
            out.append((f"gap_{w}_go1_{g}", courses.gap(w, "go1", g), "go1", g))
    return out


def turned_cases() -> list[tuple[str, dict[str, Any], str, str]]:
    """(name, terrain dict, robot, gait): stairs and ramps down, and courses that do not run along +x."""
    out: list[tuple[str, dict[str, Any], str, str]] = []
    for g in ("walk", "trot"):
        out += [(f"down_0.2_0.4_hyq_{g}", courses.stairs(0.20, 0.40, 3, "hyq", g, down=True), "hyq", g),
                (f"down_0.08_0.25_go1_{g}", courses.stairs(0.08, 0.25, 3, "go1", g, down=True), "go1", g),
                (f"ramp_down_20_hyq_{g}", courses.ramp(-20, 1.0, "hyq", g), "hyq", g),
                (f"ramp_down_15_go1_{g}", courses.ramp(-15, 1.0, "go1", g), "go1", g),
                (f"stairs_0.2_0.4_turned_90_hyq_{g}",
                 courses.turned(courses.stairs(0.20, 0.40, 3, "hyq", g), 90), "hyq", g),
                (f"stairs_0.08_0.25_turned_135_go1_{g}",
                 courses.turned(courses.stairs(0.08, 0.25, 3, "go1", g), 135), "go1", g),
                (f"gap_0.5_turned_-60_hyq_{g}", courses.turned(courses.gap(0.5, "hyq", g), -60), "hyq", g),
                (f"ramp_20_turned_45_hyq_{g}", courses.turned(courses.ramp(20, 1.0, "hyq", g), 45), "hyq", g),
                (f"turn_150_0.0_go1_{g}", courses.turn(150, 0.0, "go1", g), "go1", g),
                (f"turn_-100_1.0_hyq_{g}", courses.turn(-100, 1.0, "hyq", g), "hyq", g)]
    return out


def main(argv: list[str]) -> int:
    sets = {"--variants": variant_cases, "--turned": turned_cases}
    chosen = [sets[a] for a in argv if a in sets]
    argv = [a for a in argv if a not in sets]
    pick = argv[0] if argv else ""
    for name, terrain, robot, gait in (chosen[0]() if chosen else cases()):
        if pick not in name:
            continue
        t0 = time.perf_counter()
        p = plan(make_problem(terrain_from_dict(terrain), robot, gait=gait))
        ok = p.status in ("optimal", "feasible") and p.verification is not None and p.verification.passed
        why = "" if ok else p.message[:160]
        print(f"{name:30s} {'planned' if ok else 'no plan':8s} {p.status:10s} {time.perf_counter() - t0:6.1f} s "
              f"footsteps {p.stats.get('footsteps')} {why}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
