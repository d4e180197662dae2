"""Gait discovery as in the paper: walk, trot and free on the roof and Exp. 4 scenes.

    .venv/bin/python benchmarks/gait_discovery.py [--out out/gait_discovery] [--improve S]

Prints a Markdown table (status, discovered pattern, mean and minimum friction
margin α normalized by m·g, seconds) and writes ``alpha.png``: α per knot for
each gait, the paper's figure "α margin at each time-step". The free gait gets
``--improve`` seconds of MILP search after its first plan (default 25 s).
"""

from __future__ import annotations

import argparse
import os
import warnings
from pathlib import Path

import numpy as np

from planner.problem import make_problem
from planner.solve import plan


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="out/gait_discovery")
    ap.add_argument("--improve", type=float, default=25.0, help="free gait: MILP seconds after its first plan")
    ap.add_argument("terrains", nargs="*", default=["roof", "exp4_uneven"])
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    curves: dict[str, dict[str, np.ndarray]] = {}
    print("| terrain | gait | status | footsteps | pattern (first 8 slots) | mean α/mg | min α/mg | plan s "
          "| verified |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in args.terrains:
        walk_steps = None
        for gait in ("walk", "trot", "free"):
            kw = {"milp_improve_s": args.improve} if gait == "free" else {}
            if gait == "free" and walk_steps is not None:
                kw["footsteps"] = walk_steps  # same horizon as the walk, which is a special case
            p = plan(make_problem(name, "hyq", gait=gait, **kw))
            if gait == "walk":
                walk_steps = p.stats.get("footsteps")
            mg = p.robot_mass_kg * 9.81
            if p.trajectory is not None:
                a = np.asarray(p.trajectory.margin) / mg
                curves.setdefault(name, {})[gait] = a
                mean, low = f"{a.mean():.3f}", f"{a.min():.3f}"
            else:
                mean = low = "-"
            pattern = " | ".join((p.gait_pattern or "-").split(" | ")[:8])
            ver = "-" if p.verification is None else ("pass" if p.verification.passed else "FAIL")
            print(f"| {name} | {gait} | {p.status} | {p.stats.get('footsteps')} | {pattern} | {mean} | {low} "
                  f"| {p.stats.get('plan_s', p.stats.get('total_s', 0)):.1f} | {ver} |", flush=True)
            rows.append((name, gait, p))
            p.write(out / f"{name}_{gait}.json")
    os.environ.setdefault("MPLBACKEND", "Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 2.2 * len(curves)), layout="constrained")
    axes = fig.subplots(len(curves), 1, squeeze=False)[:, 0]
    for ax, (name, by_gait) in zip(axes, curves.items(), strict=True):
        for gait, a in by_gait.items():
            ax.plot(np.arange(len(a)), a, label=f"{gait} (mean {a.mean():.2f})")
        ax.set_title(f"{name}: friction margin α at each knot")
        ax.set_xlabel("knot")
        ax.set_ylabel("α / (m g)")
        ax.legend(loc="upper right", fontsize=8)
    fig.savefig(out / "alpha.png", dpi=110)
    print(f"\nplans and alpha.png written to {out}")


if __name__ == "__main__":
    main()
