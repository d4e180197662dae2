"""Tests of batch planning (planner/batch.py and ``gaitplan batch``).

The problems are small: copies of ``terrains/flat.json`` with the goal 0.2 m
ahead and 4 footsteps (a HyQ trot plans in about 2-3 s). One batch of seven
terrain files (two good ones, one whose goal is off the terrain, one without a
task, one invalid, two that crash their worker) runs once per module, in-process
on 2 workers; the other tests copy its output folder and rerun on the copy, so
a rerun that keeps everything costs no planning. Worker crashes come from the
test-only ``tests/batch_hooks/sitecustomize.py`` (on PYTHONPATH for the workers
only): the library has no test hook.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from planner import batch
from planner.batch import COLUMNS, BatchSummary, expand_paths, run_batch
from planner.cli import main
from planner.errors import InvalidInputError
from planner.plan import load_plan

ROOT = Path(__file__).resolve().parents[1]
FLAT = ROOT / "terrains" / "flat.json"
HOOKS = Path(__file__).resolve().parent / "batch_hooks"
GOOD = ("a", "b")
CRASH = "crash_exit:exit,crash_segv:segv"


def write_terrain(folder: Path, stem: str, goal_x: float = 0.2, name: str | None = None,
                  task: bool = True, description: str | None = None) -> Path:
    """A copy of flat.json with a short goal (and optionally another name, no task, ...)."""
    data = json.loads(FLAT.read_text())
    data["task"]["goal"]["xy"] = [goal_x, 0.0]
    if name is not None:
        data["name"] = name
    if description is not None:
        data["description"] = description
    if not task:
        del data["task"]
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{stem}.json"
    path.write_text(json.dumps(data, indent=1))
    return path


def make_inputs(folder: Path) -> dict[str, Path]:
    files = {stem: write_terrain(folder, stem) for stem in GOOD}
    files["off"] = write_terrain(folder, "off", goal_x=5.0)  # goal beyond the floor: infeasible
    files["notask"] = write_terrain(folder, "notask", task=False)  # no robot, start or goal
    bad = folder / "bad.json"
    data = json.loads(FLAT.read_text())
    data["surfaces"][0]["vertices"].reverse()  # clockwise: refused by validation
    bad.write_text(json.dumps(data))
    files["bad"] = bad
    files["crash_exit"] = write_terrain(folder, "crash_exit", name="crash_exit")
    files["crash_segv"] = write_terrain(folder, "crash_segv", name="crash_segv")
    return files


def rows_by_stem(summary: BatchSummary) -> dict[str, batch.TerrainResult]:
    return {Path(r.file).stem: r for r in summary.results}


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def first(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The batch of seven terrains on 2 workers, two of which crash their worker."""
    root = tmp_path_factory.mktemp("batch")
    files = make_inputs(root / "in")
    out = root / "out"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("PYTHONPATH", os.pathsep.join([str(HOOKS), os.environ.get("PYTHONPATH", "")]))
        mp.setenv("GAITPLAN_TEST_CRASH", CRASH)
        t0 = time.perf_counter()
        summary = run_batch([root / "in"], out, jobs=2, footsteps=4, progress="lines")
        wall = time.perf_counter() - t0
    return {"root": root, "files": files, "out": out, "summary": summary, "wall": wall}


def copy_run(first: dict[str, Any], tmp_path: Path) -> tuple[Path, Path]:
    """A copy of the first batch's inputs and outputs (modification times kept)."""
    shutil.copytree(first["root"] / "in", tmp_path / "in")
    shutil.copytree(first["out"], tmp_path / "out")
    return tmp_path / "in", tmp_path / "out"


# ---- the first batch ----------------------------------------------------------------------------
def test_statuses_and_summary_files(first: dict[str, Any]) -> None:
    summary: BatchSummary = first["summary"]
    rows = rows_by_stem(summary)
    assert sorted(rows) == sorted(first["files"])  # every terrain recorded once, none pending
    status = {stem: r.status for stem, r in rows.items()}
    assert status == {"a": "optimal", "b": "optimal", "off": "infeasible", "notask": "failed",
                      "bad": "failed", "crash_exit": "failed", "crash_segv": "failed"}
    for stem in GOOD:
        r = rows[stem]
        assert r.ok and r.verified is True and r.footsteps == 4 and not r.reused
        assert r.duration_s is not None and r.duration_s > 0 and r.min_margin_n is not None and r.min_margin_n > 0
        assert r.build_s is not None and r.solve_s is not None and r.total_s is not None
        assert r.total_s >= r.solve_s > 0
        plan = load_plan(first["out"] / r.plan)
        assert plan.status == "optimal" and plan.verification is not None and plan.verification.passed
        assert re.fullmatch(r"[0-9a-f]{64}", plan.stats["input_sha256"])
        assert r.plan == f"{stem}_hyq_trot.json"
    assert rows["off"].reason.startswith("goal (5.00, 0.00) is not over a usable surface")
    assert (first["out"] / "off_hyq_trot.json").is_file()  # a plan without motion is still written
    assert not summary.all_verified and summary.complete
    assert summary.counts == {"terrains": 7, "done": 2, "infeasible": 1, "failed": 4, "reused": 0,
                              "planned": 3 + 2, "pending": 0}

    with open(first["out"] / "summary.csv", newline="") as fh:
        table = list(csv.reader(fh))
    assert tuple(table[0]) == COLUMNS
    csv_rows = {Path(r[1]).stem: dict(zip(table[0], r, strict=True)) for r in table[1:]}
    assert len(csv_rows) == 7
    assert csv_rows["a"]["status"] == "optimal" and csv_rows["a"]["verified"] == "true"
    assert csv_rows["a"]["footsteps"] == "4" and float(csv_rows["a"]["total_s"]) > 0
    assert csv_rows["off"]["verified"] == "" and csv_rows["off"]["duration_s"] == ""
    assert csv_rows["notask"]["status"] == "failed" and "task.robot" in csv_rows["notask"]["reason"]

    data = json.loads((first["out"] / "summary.json").read_text())
    assert data["schema_version"] == "1" and data["complete"] is True and data["all_verified"] is False
    assert data["counts"] == summary.counts and data["pending"] == []
    assert [r["file"] for r in data["results"]] == [r.file for r in summary.results]
    assert set(data["results"][0]) == set(COLUMNS)
    assert not list(first["out"].glob("*.tmp")) and not list(first["out"].glob(".*.tmp"))


def test_invalid_terrains_fail_with_their_validation_message(first: dict[str, Any]) -> None:
    rows = rows_by_stem(first["summary"])
    notask, bad = rows["notask"], rows["bad"]
    assert "notask.json: task.robot: no robot given" in notask.reason
    assert "bad.json: surfaces[0]" in bad.reason and "clockwise" in bad.reason
    assert notask.wall_s is None and bad.plan == ""  # refused before any worker saw them
    assert rows["a"].ok and rows["b"].ok  # and the others went on


def test_crashed_workers_are_recorded_and_the_batch_goes_on(first: dict[str, Any]) -> None:
    rows = rows_by_stem(first["summary"])
    assert "the worker process exited with code 3 while planning" in rows["crash_exit"].reason
    assert "the worker process was killed by SIGSEGV while planning" in rows["crash_segv"].reason
    assert not (first["out"] / "crash_exit_hyq_trot.json").exists()
    log = (first["out"] / "batch.log").read_text()
    assert "Segmentation fault" in log  # faulthandler's stack of the dead worker
    assert rows["a"].ok and rows["b"].ok and rows["off"].status == "infeasible"
    assert first["wall"] < 60


# ---- resume ---------------------------------------------------------------------------------------
def test_resume_keeps_valid_plans_and_replans_a_changed_terrain(first: dict[str, Any], tmp_path: Path) -> None:
    inp, out = copy_run(first, tmp_path)
    before = {p.name: p.stat().st_mtime_ns for p in out.glob("*_hyq_trot.json")}
    old_b = load_plan(out / "b_hyq_trot.json").stats["input_sha256"]
    write_terrain(inp, "b", description="the same floor, described anew")  # new bytes: re-planned
    summary = run_batch([inp / "a.json", inp / "b.json", inp / "off.json", inp / "notask.json"], out,
                        jobs=2, footsteps=4, progress="off")
    rows = rows_by_stem(summary)
    assert rows["a"].reused and rows["a"].ok and rows["a"].wall_s is None
    assert rows["off"].reused and rows["off"].status == "infeasible"  # a final result: kept
    assert not rows["b"].reused and rows["b"].ok and rows["b"].wall_s is not None
    assert rows["notask"].status == "failed"
    assert summary.counts["reused"] == 2 and summary.counts["planned"] == 1
    after = {p.name: p.stat().st_mtime_ns for p in out.glob("*_hyq_trot.json")}
    assert after["a_hyq_trot.json"] == before["a_hyq_trot.json"]  # not rewritten
    assert after["off_hyq_trot.json"] == before["off_hyq_trot.json"]
    assert after["b_hyq_trot.json"] != before["b_hyq_trot.json"]
    assert load_plan(out / "b_hyq_trot.json").stats["input_sha256"] != old_b
    data = json.loads((out / "summary.json").read_text())
    assert [r["reused"] for r in data["results"]] == [True, False, True, False]


def test_what_counts_as_valid_for_resume(first: dict[str, Any], tmp_path: Path) -> None:
    """Other options, a timeout or a tampered plan are re-planned; --retry-infeasible retries infeasible."""
    from planner.problem import make_problem

    files = first["files"]
    out = first["out"]

    def task(stem: str, **options: Any) -> batch._Task:
        problem = make_problem(files[stem], footsteps=4, **options)
        return batch._Task(index=0, file=str(files[stem]), terrain=problem.terrain.name, robot_ref=None,
                           robot="hyq", gait="trot", options={"footsteps": 4, **options},
                           plan_path=str(out / f"{stem}_hyq_trot.json"),
                           key=batch.input_key(files[stem].read_bytes(), problem))

    assert batch._reusable(task("a"), retry_infeasible=False) is not None
    assert batch._reusable(task("a", time_limit_s=5.0), retry_infeasible=False) is None  # other options
    assert batch._reusable(task("off"), retry_infeasible=False) is not None
    assert batch._reusable(task("off"), retry_infeasible=True) is None
    data = json.loads((out / "a_hyq_trot.json").read_text())
    for change in ({"status": "timeout"}, {"gait": "walk"}, {"verification": None}):
        copy = tmp_path / "a_hyq_trot.json"
        copy.write_text(json.dumps({**data, **change}))
        t = task("a")
        t.plan_path = str(copy)
        assert batch._reusable(t, retry_infeasible=False) is None, change
    copy.write_text("{not json")
    assert batch._reusable(t, retry_infeasible=False) is None


# ---- command line ---------------------------------------------------------------------------------
def test_cli_exit_codes(first: dict[str, Any], tmp_path: Path) -> None:
    inp, out = copy_run(first, tmp_path)
    code, stdout, stderr = run_cli(["batch", str(inp / "a.json"), str(inp / "b.json"), "-o", str(out),
                                    "--footsteps", "4", "-q"])
    assert code == 0, stderr  # every terrain has a verified plan (both kept: nothing to plan)
    assert "kept from an earlier run" in stdout and "2 verified plan(s)" in stdout
    assert "a.json" in stdout and "optimal" in stdout

    code, stdout, stderr = run_cli(["batch", str(inp / "a.json"), str(inp / "off.json"), "-o", str(out),
                                    "--footsteps", "4", "-q"])
    assert code == 1, stderr
    assert "off.json (infeasible): goal (5.00, 0.00)" in stdout

    empty = tmp_path / "empty"
    empty.mkdir()
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    for argv, message in (
        (["batch", str(tmp_path / "nothing" / "*.json"), "-o", str(out)], "the pattern matches no file"),
        (["batch", str(empty), "-o", str(out)], "the folder holds no .json terrain file"),
        (["batch", str(tmp_path / "missing.json"), "-o", str(out)], "no such file, folder or bundled terrain"),
        (["batch", str(inp / "a.json"), "-o", str(a_file / "sub")], "-o: cannot write there"),
        (["batch", str(inp / "a.json"), "-o", str(out), "--jobs", "0"], "--jobs: must be a positive integer"),
        (["batch", str(inp / "a.json"), "-o", str(out), "--robot", "nosuch"], "unknown robot name"),
        (["batch", str(inp / "a.json")], "required: -o/--output"),
    ):
        code, stdout, stderr = run_cli(argv)
        assert code == 2, (argv, stderr)
        assert len(stderr.splitlines()) == 1 and message in stderr and "Traceback" not in stderr, stderr


def done_in_summary(out: Path) -> int:
    try:
        return len(json.loads((out / "summary.json").read_text())["results"])
    except (OSError, ValueError, KeyError):
        return 0


def test_ctrl_c_stops_cleanly_and_keeps_what_is_done(tmp_path: Path) -> None:
    inp = tmp_path / "in"
    stems = [f"t{i:02d}" for i in range(1, 13)]  # enough plans (about 1 s each) that some are still to do
    for stem in stems:
        write_terrain(inp, stem)
    out = tmp_path / "out"
    env = {k: v for k, v in os.environ.items() if k != "GAITPLAN_TEST_CRASH"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "planner.cli", "batch", str(inp), "-o", str(out), "--jobs", "1",
         "--footsteps", "4"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path,
        # a test runner started in the background inherits SIGINT ignored (POSIX shells do that for
        # asynchronous commands) and would pass it on: the batch must see Ctrl-C as a terminal sends it
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        deadline = time.monotonic() + 90
        while not done_in_summary(out):  # the first plan is written and reported
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no plan done in 90 s"
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr, stderr
    assert "HiGHS" not in stdout + stderr  # the solver banner stays off the terminal
    assert "batch [1/12] t01.json: optimal, verified" in stderr  # plain progress lines (stderr is a pipe)
    data = json.loads((out / "summary.json").read_text())
    assert data["interrupted"] is True and data["complete"] is False
    done = data["results"]
    assert done and done[0]["file"].endswith("t01.json") and done[0]["status"] == "optimal"
    assert data["pending"] and len(done) + len(data["pending"]) == len(stems)
    for r in done:
        assert load_plan(out / r["plan"]).status == r["status"]
    assert not list(out.glob("*.tmp")) and not list(out.glob(".*.tmp"))
    with open(out / "summary.csv", newline="") as fh:
        assert len(list(csv.reader(fh))) == 1 + len(done)
    for pid in {int(p) for p in re.findall(r"worker (\d+):", (out / "batch.log").read_text())}:
        with pytest.raises(ProcessLookupError):  # no worker left running
            os.kill(pid, 0)


# ---- inputs and display ---------------------------------------------------------------------------
def test_expand_paths(tmp_path: Path) -> None:
    a = write_terrain(tmp_path / "in", "a")
    b = write_terrain(tmp_path / "in", "b")
    c = write_terrain(tmp_path / "in" / "sub", "c")
    (tmp_path / "in" / "notes.txt").write_text("not a terrain")
    out = tmp_path / "in" / "sub"
    assert expand_paths([tmp_path / "in"]) == [a, b]  # a folder: its *.json, not recursive
    assert expand_paths([str(tmp_path / "in" / "*.json"), a]) == [a, b]  # globs expand, duplicates once
    assert expand_paths([str(tmp_path / "in" / "**" / "*.json")]) == [a, b, c]
    assert expand_paths([str(tmp_path / "in" / "**" / "*.json")], outdir=out) == [a, b]  # outputs skipped
    assert expand_paths([c], outdir=out) == [c]  # unless named one by one
    assert expand_paths(["flat"])[0].name == "flat.json"  # bundled names
    with pytest.raises(InvalidInputError, match="no such file"):
        expand_paths([tmp_path / "nope.json"])
    with pytest.raises(InvalidInputError, match="no terrain files given"):
        expand_paths([])


def test_plan_names_disambiguate_equal_stems(tmp_path: Path) -> None:
    files = [tmp_path / "x" / "flat.json", tmp_path / "y" / "flat.json", tmp_path / "roof.json"]
    names = batch._plan_names(files, ["hyq"] * 3, ["trot", "trot", "free"])
    assert names[2] == "roof_hyq_free.json"
    assert names[0] != names[1] and all(re.fullmatch(r"flat-[0-9a-f]{8}_hyq_trot\.json", n) for n in names[:2])


def test_progress_bar_and_lines(capsys: pytest.CaptureFixture[str]) -> None:
    ok = batch.TerrainResult(terrain="t", file="t.json", robot="hyq", gait="trot", status="optimal",
                             verified=True, wall_s=1.0)
    bad = batch.TerrainResult(terrain="u", file="u.json", reason="u.json: task.robot: missing")
    for mode in ("bar", "lines"):
        p = batch._Progress(mode, 3)
        p.start([bad], 1, 2, 2)
        p.advance(ok)
        p.stop()
    err = capsys.readouterr().err
    assert "t.json: optimal, verified (1.0 s)" in err and "u.json: FAILED: u.json: task.robot" in err
    assert "batch [2/3] t.json" in err and "done 1, infeasible 0, failed 1" in err


def test_total_time_limit_per_terrain(tmp_path: Path) -> None:
    """``total_time_limit_s`` limits each terrain's whole plan: spent at once, the terrain is a timeout
    with the planner's reason, the summary records the option, and a bad value names the flag."""
    out = tmp_path / "out"
    summary = run_batch(["flat"], out, jobs=1, total_time_limit_s=1e-6, progress="off")
    (row,) = summary.results
    assert row.status == "timeout" and row.verified is None
    assert row.reason.startswith("the total time limit of 1e-06 s (total_time_limit_s) was reached before the MILP")
    data = json.loads((out / "summary.json").read_text())
    assert data["options"]["total_time_limit_s"] == 1e-6
    with pytest.raises(InvalidInputError) as err:
        run_batch(["flat"], tmp_path / "bad", jobs=1, total_time_limit_s=-1.0, progress="off")
    assert err.value.field == "--total-time-limit" and "positive number of seconds" in err.value.reason
