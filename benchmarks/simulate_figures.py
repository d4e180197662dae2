"""The README's rollout figures: planned against simulated CoM and forces, and a strip of rendered frames.

    gaitplan plan gap_30cm --robot hyq --gait trot -o out/gap_trot.json
    python benchmarks/simulate_figures.py out/gap_trot.json docs/simulate_gap_30cm_hyq_trot

writes ``<prefix>.png`` (the ``gaitplan plot --simulation`` figure) and, where offscreen
rendering works, ``<prefix>_frames.png`` (six frames of the rollout, evenly spaced).
"""

from __future__ import annotations

import sys
from pathlib import Path


def main(argv: list[str]) -> int:
    plan_path, prefix = argv[0], argv[1]
    from planner.plan import load_plan
    from planner.plot import _figure, save_simulation_plot
    from planner.robot import load_robot
    from planner.simulate import simulate
    from planner.simulate.render import render_frames
    from planner.terrain import load_terrain

    plan = load_plan(plan_path)
    report = simulate(plan, load_terrain(plan.terrain), load_robot(plan.robot_name), record_frames=True,
                      frames_fps=10)
    print(report.summary())
    Path(prefix).parent.mkdir(parents=True, exist_ok=True)
    save_simulation_plot(report.to_dict(), f"{prefix}.png", dpi=80)
    picks = [round(i * (len(report.frames_qpos) - 1) / 5) for i in range(6)]
    images = render_frames(report.model, [report.frames_qpos[i] for i in picks])
    fig = _figure((15.0, 2.6))
    for k, (i, img) in enumerate(zip(picks, images, strict=True)):
        ax = fig.add_subplot(1, 6, k + 1)
        ax.imshow(img)
        ax.set_axis_off()
        ax.set_title(f"t = {i / report.frames_fps:.1f} s", fontsize=10)
    fig.suptitle(f"MuJoCo rollout: {plan.robot_name} {plan.gait} on {plan.terrain} (whole-body controller, 1 kHz)")
    fig.savefig(f"{prefix}_frames.png", dpi=70)
    print(f"figures written to {prefix}.png and {prefix}_frames.png")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
