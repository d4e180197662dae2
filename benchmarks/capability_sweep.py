"""Plan generated stairs, ramps, gaps and turns for both robots and gaits; print one line per case.

    python benchmarks/capability_sweep.py            # every case (about 10 minutes on 2 cores)
    python benchmarks/capability_sweep.py gap_       # the cases whose name contains "gap_"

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


def main(argv: list[str]) -> int:
    pick = argv[0] if argv else ""
    for name, terrain, robot, gait in cases():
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
