"""Speed of a rollout: a HyQ walk of at least 10 s on the flat terrain, simulated and controlled at 1 kHz.

    python benchmarks/simulate_speed.py --repeats 3 --json out/simulate_speed.json

Prints a Markdown table: the plan's duration, the wall time of the physics-and-control
loop, the set-up (MuJoCo model, 1 kHz reference with its IK, controller), the real-time
factor of the loop (simulated seconds per wall second) and of the whole call, and the
mean time per 1 ms step. One process, one core busy.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--min-duration", type=float, default=10.0, help="shortest plan, seconds (default 10)")
    parser.add_argument("--json", help="write the measurements here")
    args = parser.parse_args(argv)

    from planner.problem import make_problem
    from planner.robot import load_robot
    from planner.simulate import simulate
    from planner.solve import plan
    from planner.terrain import load_terrain

    footsteps = 12
    while True:
        result = plan(make_problem("flat", "hyq", gait="walk", footsteps=footsteps, goal=(0.06 * footsteps, 0.0)))
        if result.status in ("optimal", "feasible") and result.duration_s >= args.min_duration:
            break
        footsteps += 4
    terrain, robot = load_terrain("flat"), load_robot("hyq")
    runs = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        report = simulate(result, terrain, robot)
        total = time.perf_counter() - t0
        runs.append({"simulated_s": report.simulated_s, "loop_s": report.wall_s, "setup_s": report.setup_s,
                     "total_s": total, "realtime_factor": report.realtime_factor,
                     "realtime_factor_total": report.simulated_s / total, "fell": report.fell,
                     "com_error_max_m": report.com_error_max_m})
    med = {k: statistics.median(r[k] for r in runs) for k in ("loop_s", "setup_s", "total_s", "realtime_factor",
                                                              "realtime_factor_total")}
    sim_s = runs[0]["simulated_s"]
    print(f"HyQ walk on flat, {footsteps} footsteps, plan {result.duration_s:.2f} s (+ settle) = {sim_s:.2f} s "
          f"simulated, {args.repeats} runs, median:")
    print()
    print("| plan s | simulated s | loop wall s | set-up s | real-time factor (loop) | real-time factor (with set-up) "
          "| ms per 1 ms step | fell | CoM error max m |")
    print("|---|---|---|---|---|---|---|---|---|")
    print(f"| {result.duration_s:.2f} | {sim_s:.2f} | {med['loop_s']:.2f} | {med['setup_s']:.2f} | "
          f"{med['realtime_factor']:.2f} | {med['realtime_factor_total']:.2f} | "
          f"{1000 * med['loop_s'] / (sim_s / 0.001):.3f} | {'yes' if runs[0]['fell'] else 'no'} | "
          f"{runs[0]['com_error_max_m']:.3f} |")
    if args.json:
        import mujoco

        out = {"machine": {"platform": platform.platform(), "python": sys.version.split()[0],
                           "cpus": os.cpu_count(), "processor": platform.processor(), "mujoco": mujoco.__version__,
                           "load_average": os.getloadavg() if hasattr(os, "getloadavg") else None},
               "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "footsteps": footsteps,
               "plan_duration_s": result.duration_s, "runs": runs, "median": med}
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
