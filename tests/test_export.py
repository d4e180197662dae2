"""``gaitplan export``: the ocs2 mode schedule and the CSV of footsteps and CoM knots (planner/export.py)."""

from __future__ import annotations

import contextlib
import csv
import io
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from planner.cli import main
from planner.export import LEGS, mode_name, mode_number, mode_schedule
from planner.plan import load_plan
from planner.problem import make_problem
from planner.solve import plan as solve_plan


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def plans(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("export")
    out = {}
    for gait in ("walk", "trot"):
        result = solve_plan(make_problem("flat", robot="hyq", gait=gait, goal=(0.2, 0.0), footsteps=4))
        assert result.status == "optimal", result.message
        out[gait] = result.write(folder / f"{gait}.json")
    none = solve_plan(make_problem("flat", robot="hyq", gait="walk", goal=(5.0, 0.0), footsteps=4))
    assert none.trajectory is None
    out["infeasible"] = none.write(folder / "infeasible.json")
    return out


def parse_info(text: str) -> dict[str, list[str]]:
    """The lists of the initialModeSchedule block (comments, starting with ';', left out)."""
    body = "\n".join(line for line in text.splitlines() if not line.lstrip().startswith(";"))
    block = re.search(r"^initialModeSchedule\s*\{(.*)\}\s*$", body, re.S | re.M)
    assert block, text
    lists = {}
    for name in ("modeSequence", "eventTimes"):
        m = re.search(rf"{name}\s*\{{([^}}]*)\}}", block.group(1))
        assert m, (name, block.group(1))
        items = re.findall(r"\[(\d+)\]\s+(\S+)", m.group(1))
        assert [int(i) for i, _ in items] == list(range(len(items)))  # ocs2 reads [0], [1], ... in order
        lists[name] = [v for _, v in items]
    return lists


def flags_of(name: str) -> tuple[bool, ...]:
    if name == "STANCE":
        return (True,) * 4
    if name == "FLY":
        return (False,) * 4
    return tuple(leg in name.split("_") for leg in LEGS)


def test_mode_numbers_are_ocs2s() -> None:
    assert mode_number((True, True, True, True)) == 15 and mode_name((True,) * 4) == "STANCE"
    assert mode_number((False,) * 4) == 0 and mode_name((False,) * 4) == "FLY"
    assert mode_number((True, False, False, True)) == 9 and mode_name((True, False, False, True)) == "LF_RH"
    assert mode_number((False, True, True, False)) == 6 and mode_name((False, True, True, False)) == "RF_LH"
    assert mode_number((True, True, True, False)) == 14 and mode_name((True, True, True, False)) == "LF_RF_LH"


@pytest.mark.parametrize("gait", ["walk", "trot"])
def test_mode_schedule_matches_the_contacts_at_every_knot(plans: dict[str, Path], gait: str) -> None:
    plan = load_plan(plans[gait])
    schedule = mode_schedule(plan)
    tr = plan.trajectory
    assert tr is not None
    for k, t in enumerate(tr.time):
        knot = tuple(bool(tr.contact[leg][k]) for leg in LEGS)
        assert schedule.phase_at(float(t)).contact == knot, (k, t)
    changes = [float(tr.time[k]) for k in range(1, len(tr.time))
               if any(tr.contact[leg][k] != tr.contact[leg][k - 1] for leg in LEGS)]
    assert schedule.event_times == pytest.approx(changes, abs=1e-9)
    assert schedule.phases[0].start_s == 0 and schedule.phases[-1].end_s == pytest.approx(float(tr.time[-1]))
    swing = [p for p in schedule.phases if p.name != "STANCE"]
    assert len(swing) == (4 if gait == "walk" else 2)  # 4 footsteps: one leg at a time, or diagonal pairs
    in_contact = {p.contact.count(True) for p in swing}
    assert in_contact == ({3} if gait == "walk" else {2})
    if gait == "trot":
        assert {p.name for p in swing} <= {"LF_RH", "RF_LH"}


def test_cli_ocs2_export_is_the_mode_schedule_as_ocs2_reads_it(plans: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "walk.info"
    code, stdout, stderr = run_cli(["export", str(plans["walk"]), "--format", "ocs2", "-o", str(out)])
    assert code == 0, stderr
    schedule = mode_schedule(load_plan(plans["walk"]))
    n = len(schedule.phases)
    assert stdout.strip() == f"mode schedule ({n} phases, {n - 1} event times) written to {out}"
    lists = parse_info(out.read_text())
    assert lists["modeSequence"] == [p.name for p in schedule.phases]
    assert [float(t) for t in lists["eventTimes"]] == pytest.approx(schedule.event_times, abs=1e-6)
    assert [mode_number(flags_of(name)) for name in lists["modeSequence"]] == schedule.mode_sequence  # type: ignore[arg-type]
    table = [line for line in out.read_text().splitlines() if re.match(r";\s+\d+\s", line)]
    assert len(table) == n and table[1].split()[5:9] == [str(int(c)) for c in schedule.phases[1].contact]
    code, stdout, _ = run_cli(["export", str(plans["walk"]), "--format", "ocs2"])  # default: beside the plan
    assert code == 0 and plans["walk"].with_suffix(".info").read_text() == out.read_text()


def test_cli_csv_export_has_every_footstep_and_knot(plans: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "trot.csv"
    code, stdout, stderr = run_cli(["export", str(plans["trot"]), "--format", "csv", "-o", str(out)])
    assert code == 0, stderr
    plan = load_plan(plans["trot"])
    tr = plan.trajectory
    assert tr is not None
    assert stdout.strip() == f"{len(plan.footsteps)} footsteps and {len(tr.time)} CoM knots written to {out}"
    with open(out, newline="") as fh:
        rows: list[dict[str, Any]] = list(csv.DictReader(fh))
    steps = [r for r in rows if r["record"] == "footstep"]
    knots = [r for r in rows if r["record"] == "com"]
    assert len(steps) == len(plan.footsteps) and len(knots) == len(tr.time) and len(rows) == len(steps) + len(knots)
    by_key = {(f.leg, f.index): f for f in plan.footsteps}
    for r in steps:
        f = by_key[(r["leg"], int(r["index"]))]
        assert [float(r[c]) for c in "xyz"] == pytest.approx(list(f.position), abs=1e-6)
        assert r["surface"] == f.surface and float(r["touchdown_s"]) == pytest.approx(f.touchdown)
        assert (r["liftoff_s"] == "") == (f.liftoff is None)
    assert [float(r["time_s"]) for r in steps] == sorted(float(r["time_s"]) for r in steps)
    com = np.array([[float(r[c]) for c in ("x", "y", "z")] for r in knots])
    assert np.allclose(com, tr.com, atol=1e-6)
    assert np.allclose([[float(r[c]) for c in ("vx", "vy", "vz")] for r in knots], tr.com_velocity, atol=1e-6)
    for leg in LEGS:
        assert [int(r[f"contact_{leg}"]) for r in knots] == [int(bool(c)) for c in tr.contact[leg]]


def test_export_refuses_a_plan_without_motion_and_bad_input(plans: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "none.info"
    code, stdout, stderr = run_cli(["export", str(plans["infeasible"]), "--format", "ocs2", "-o", str(out)])
    assert code == 1 and not out.exists() and stdout == ""
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"gaitplan: error: {plans['infeasible']}: status: the plan is "
                                                   "infeasible and has no motion to export"), lines
    junk = tmp_path / "junk.json"
    junk.write_text("{not json")
    code, _, stderr = run_cli(["export", str(junk), "--format", "csv"])
    assert code == 2 and stderr.startswith(f"gaitplan: error: {junk}") and "Traceback" not in stderr
    code, _, stderr = run_cli(["export", str(plans["walk"]), "--format", "yaml"])
    assert code == 2 and "invalid choice: 'yaml'" in stderr
    code, _, stderr = run_cli(["export", str(plans["walk"]), "--format", "csv", "-o", str(junk / "x.csv")])
    assert code == 2 and "-o: cannot write the file" in stderr
