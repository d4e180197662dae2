"""Time the planner on the bundled terrains and print a Markdown table.

    .venv/bin/python benchmarks/timing_table.py [--robot hyq] [--gaits walk,trot] [TERRAIN ...]

One plan per (terrain, gait), in one process, verification included but timed
separately. Columns: status, footsteps, binaries, build / MILP / conic /
verify / total seconds, minimum friction margin, verification result.
"""

from __future__ import annotations

import argparse
import platform
import warnings

from planner.problem import make_problem
from planner.solve import plan
from planner.terrain import bundled_terrains


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("terrains", nargs="*")
    ap.add_argument("--robot", default="hyq")
    ap.add_argument("--gaits", default="walk")
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    names = args.terrains or bundled_terrains()
    print(f"machine: {platform.machine()}, {platform.processor() or platform.system()}, python {platform.python_version()}")
    print("| terrain | robot | gait | status | footsteps | binaries | build s | MILP s | conic s | verify s | total s | min margin N | verified |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name in names:
        for gait in args.gaits.split(","):
            p = plan(make_problem(name, args.robot, gait=gait))
            s = p.stats
            ver = "-" if p.verification is None else ("pass" if p.verification.passed else "FAIL")
            margin = f"{p.min_margin:.0f}" if p.trajectory is not None else "-"
            print(f"| {name} | {args.robot} | {gait} | {p.status} | {s.get('footsteps', '-')} | {s.get('binaries', '-')} "
                  f"| {s.get('build_s', 0) + s.get('conic_build_s', 0):.2f} | {s.get('milp_s', 0):.2f} | {s.get('conic_s', 0):.2f} "
                  f"| {s.get('verify_s', 0):.2f} | {s.get('total_s', 0):.2f} | {margin} | {ver} |", flush=True)


if __name__ == "__main__":
    main()
