"""Time the planner on the bundled terrains and print a Markdown table (a wrapper of ``gaitplan bench``).

    .venv/bin/python benchmarks/timing_table.py [--robot hyq] [--gaits walk,trot] [--repeats 1] [TERRAIN ...]

The fixed suites (paper, scaling, replan, robots) are ``gaitplan bench``; this script
runs the same harness (:mod:`planner.bench`) on any terrains, one row per
(terrain, gait), with the same columns and per-stage profile.
"""

from __future__ import annotations

import argparse
import sys
import warnings

from planner import bench
from planner.terrain import bundled_terrains


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("terrains", nargs="*")
    ap.add_argument("--robot", default="hyq")
    ap.add_argument("--gaits", default="walk")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--warmup", type=int, default=0)
    ap.add_argument("--json", metavar="OUT.json", help="also write the report with every run's raw stats")
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    scenarios = bench.terrain_scenarios(args.terrains or bundled_terrains(), args.robot, args.gaits.split(","))
    rows = bench.run_rows(scenarios, repeats=args.repeats, warmup=args.warmup,
                          progress=lambda line: print(line, file=sys.stderr, flush=True))
    report = bench.new_report(["terrains"], repeats=args.repeats, warmup=args.warmup)
    report["command"] = " ".join(["python benchmarks/timing_table.py", *sys.argv[1:]])
    report["suites"]["terrains"] = {"rows": rows}
    print(bench.format_report(report))
    if args.json:
        bench.write_json(report, args.json)


if __name__ == "__main__":
    main()
