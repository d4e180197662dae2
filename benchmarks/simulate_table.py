"""Roll out every plan of one or more `gaitplan batch` folders; print the README's simulation table.

    gaitplan batch terrains/ -o out/sim/hyq_walk --robot hyq --gait walk -q
    gaitplan batch terrains/ -o out/sim/hyq_trot --robot hyq --gait trot -q
    gaitplan batch terrains/ -o out/sim/go1_walk --robot go1 --gait walk -q
    gaitplan batch terrains/ -o out/sim/go1_trot --robot go1 --gait trot -q
    python benchmarks/simulate_table.py out/sim/*/ --jobs 2 --json out/sim/table.json

Every plan with a motion (status optimal or feasible) is simulated with
``planner.simulate.simulate`` on the bundled terrain it names; a plan without one is
listed with its status. ``--figures DIR`` also writes each rollout's figure there.
One worker process per job; each rollout runs on one core. The real-time factors are
in the JSON, not the table: rollouts run side by side do not measure speed
(``simulate_speed.py`` does).
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any


def _one(path: str, figures: str | None) -> dict[str, Any]:
    from planner.plan import load_plan
    from planner.robot import load_robot
    from planner.simulate import simulate
    from planner.terrain import load_terrain

    plan = load_plan(path)
    row: dict[str, Any] = {"plan": path, "terrain": plan.terrain, "robot": plan.robot_name, "gait": plan.gait,
                           "status": plan.status, "duration_s": plan.duration_s}
    if plan.trajectory is None or plan.status not in ("optimal", "feasible"):
        return row
    report = simulate(plan, load_terrain(plan.terrain), load_robot(plan.robot_name))
    data = report.to_dict()
    data.pop("series")
    row.update(data)
    if figures:
        from planner.plot import save_simulation_plot

        out = Path(figures) / f"{Path(path).stem}.png"
        save_simulation_plot(report.to_dict(), out, dpi=70)
        row["figure"] = str(out)
    return row


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", help="gaitplan batch output folders (plan JSON files inside)")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--json", help="write every row (the reports without their series) here")
    parser.add_argument("--figures", help="write each rollout's figure into this folder")
    args = parser.parse_args(argv)
    paths = sorted(str(p) for folder in args.folders for p in Path(folder).glob("*.json")
                   if not p.name.startswith("summary") and not p.name.endswith(".sim.json"))
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        rows = list(pool.map(_one, paths, [args.figures] * len(paths)))
    rows.sort(key=lambda r: (r["robot"], r["gait"], r["terrain"]))
    print("| robot | gait | terrain | plan s | fell | CoM err max m | CoM err rms m | orient. err max rad | "
          "slip max m | contact mismatch s | touchdown err max s | force err rms / weight | goal dist m | "
          "torque/limit |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        if "fell" not in r:
            print(f"| {r['robot']} | {r['gait']} | {r['terrain']} | – | no plan ({r['status']}) | | | | | | | | | |")
            continue
        fell = f"**fell** {r['fall_time_s']:.2f} s ({r['fall_reason']})" if r["fell"] else "no"
        print(f"| {r['robot']} | {r['gait']} | {r['terrain']} | {r['duration_s']:.2f} | {fell} | "
              f"{_fmt(r['com_error_max_m'])} | {_fmt(r['com_error_rms_m'])} | {_fmt(r['orientation_error_max_rad'])} | "
              f"{_fmt(r['foot_slip_max_m'])} | {_fmt(r['contact_mismatch_s'], 2)} | "
              f"{_fmt(r['touchdown_error_max_s'])} | {_fmt(r['force_error_rms_weight'], 2)} | "
              f"{_fmt(r['goal_distance_m'])} | "
              f"{_fmt(r['torque_max_ratio'], 2)} |")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
