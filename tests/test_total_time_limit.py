"""The total time limit of a plan or replan (``Options.total_time_limit_s``, :mod:`planner.deadline`).

A robot replanning while it walks can wait only so long for an answer: with the limit, no
attempt starts once it is spent, every solver gets at most what is left, and the answer is
``timeout`` saying where the limit was reached. These tests assert on what ran and what the plan
says, not on how fast it ran.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from planner import deadline
from planner import solve as solve_module
from planner.errors import InvalidInputError
from planner.problem import make_problem
from planner.solve import plan, replan
from planner.stages import conic
from planner.stages.milp import MilpStage


def test_scopes_nest_to_the_earlier_end() -> None:
    assert math.isinf(deadline.seconds_left()) and not deadline.reached()
    assert deadline.clarabel_options() == {} and deadline.limited(30.0) == 30.0
    t0 = time.perf_counter()
    with deadline.within(100.0, t0):
        assert 99.0 < deadline.seconds_left() <= 100.0
        assert deadline.limited(30.0) == 30.0 and deadline.limited(500.0) <= 100.0
        with deadline.within(None, t0):  # no limit of its own: the outer one holds
            assert deadline.seconds_left() <= 100.0
        with deadline.within(1000.0, t0):  # a later end: the outer one holds, and its message
            assert deadline.seconds_left() <= 100.0
            assert "100 s (total_time_limit_s)" in deadline.message("here")
        with deadline.within(5.0, t0):
            assert deadline.seconds_left() <= 5.0 and deadline.clarabel_options()["time_limit"] <= 5.0
            assert deadline.message("in the MILP") == ("the total time limit of 5 s (total_time_limit_s) was "
                                                       "reached in the MILP")
        assert deadline.seconds_left() > 5.0
        with deadline.within(0.0, t0):
            assert deadline.reached()
            assert deadline.limited(30.0) == deadline.MIN_SOLVER_LIMIT_S  # solvers need a positive limit
    assert math.isinf(deadline.seconds_left())


@pytest.mark.parametrize("value", [0, -1.0, math.nan, math.inf, "1"])
def test_bad_limit_names_the_option(value: Any) -> None:
    with pytest.raises(InvalidInputError) as err:
        make_problem("flat", "hyq", total_time_limit_s=value)
    assert err.value.field == "total_time_limit_s" and "positive number of seconds" in err.value.reason


def test_spent_limit_starts_no_replan_path(trot, monkeypatch: pytest.MonkeyPatch) -> None:
    def no_solve(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("a stage-2 solve started after the total time limit")

    monkeypatch.setattr(conic, "solve_conic_stage", no_solve)
    monkeypatch.setattr(solve_module, "_plan_with", no_solve)
    result = replan(trot, 1.0, goal=(1.05, 0.0), total_time_limit_s=1e-6)
    assert result.status == "timeout" and result.trajectory is None
    assert result.message.startswith("the total time limit of 1e-06 s (total_time_limit_s) was reached before "
                                     "the fixed-integer replan about the continued reference")
    assert result.stats["total_time_limit_reached"] is True
    assert result.stats["replan_path"] == "fixed_integers"


def test_a_rejoining_window_stopped_by_the_limit_says_so_and_nothing_runs_after_it(trot, monkeypatch) -> None:
    real = conic.solve_conic_stage
    calls = []

    def late(*args: Any, **kwargs: Any) -> Any:  # the 1 s pass before the window's solve starts
        calls.append(1)
        time.sleep(1.1)
        return real(*args, **kwargs)

    monkeypatch.setattr(conic, "solve_conic_stage", late)
    monkeypatch.setattr(solve_module, "_plan_with", lambda *a, **k: pytest.fail("the MILP ran after the limit"))
    result = replan(trot, 1.0, total_time_limit_s=1.0)  # the goal unchanged: the window comes first
    assert result.status == "timeout" and result.trajectory is None
    assert result.message.startswith("the total time limit of 1 s (total_time_limit_s) was reached")
    assert "(planning the window that rejoins the previous plan)" in result.message
    assert result.stats["total_time_limit_reached"] is True and result.stats["replan_path"] == "fixed_integers"
    assert len(calls) == 1


def test_every_solver_gets_what_is_left_and_a_generous_limit_changes_nothing(trot, monkeypatch) -> None:
    unlimited = replan(trot, 1.0, goal=(1.05, 0.0))
    limits: list[tuple[float, dict[str, float]]] = []
    options = deadline.clarabel_options

    def recorded() -> dict[str, float]:
        out = options()
        limits.append((time.perf_counter(), out))
        return out

    monkeypatch.setattr(deadline, "clarabel_options", recorded)
    t0 = time.perf_counter()
    limited = replan(trot, 1.0, goal=(1.05, 0.0), total_time_limit_s=60.0)
    assert limited.status in ("optimal", "feasible") and limited.verification.passed
    assert limited.stats["replan_path"] == unlimited.stats["replan_path"] == "fixed_integers"
    assert limited.stats["objective"] == pytest.approx(unlimited.stats["objective"], rel=1e-9)
    assert "total_time_limit_reached" not in limited.stats
    assert limits, "no Clarabel solve was given the time left"
    for at, opts in limits:  # each solve: the seconds left of the 60 (counted from the call) when it started
        assert 60.0 - (at - t0) <= opts["time_limit"] < 60.0
    assert [o["time_limit"] for _, o in limits] == sorted((o["time_limit"] for _, o in limits), reverse=True)


def _milp_without_plan(calls: list[int], seconds: float):
    def fake(model: Any, problem: Any, *args: Any, **kwargs: Any) -> MilpStage:
        calls.append(int(problem.options.footsteps or 0))
        time.sleep(seconds)
        return MilpStage(status="infeasible", objective=math.nan, mip_gap=math.nan, seconds=seconds)
    return fake


def test_no_footstep_retry_after_the_limit(monkeypatch: pytest.MonkeyPatch) -> None:
    """The MILP proves its count has no plan (faked, taking 0.3 s): without a limit the planner tries
    more footsteps; once a 0.2 s limit is spent it tries none and says so."""
    calls: list[int] = []
    monkeypatch.setattr(solve_module, "solve_milp_stage", _milp_without_plan(calls, 0.3))
    free = plan(make_problem("flat", "hyq", gait="walk"))
    assert free.status == "infeasible" and len(calls) >= 3  # the retries ran (the test can fail)
    calls.clear()
    result = plan(make_problem("flat", "hyq", gait="walk", total_time_limit_s=0.2))
    assert len(calls) == 1
    assert result.status == "timeout" and result.stats["total_time_limit_reached"] is True
    counts = result.stats["footstep_counts_tried"]
    assert len(counts) == 2 and counts[1] > counts[0]
    assert (f"the total time limit of 0.2 s (total_time_limit_s) was reached before the MILP with {counts[1]} "
            "footsteps: no plan") == result.message


def test_no_replan_fallback_after_the_limit(trot, monkeypatch: pytest.MonkeyPatch) -> None:
    """Another footstep count skips the previous contacts; the MILP about the references finds none
    (faked): with the limit spent, neither the other reference nor the plan from the state runs."""
    calls: list[int] = []
    monkeypatch.setattr(solve_module, "solve_milp_stage", _milp_without_plan(calls, 0.3))

    def no_plan(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("the replan planned from the state after the total time limit")

    monkeypatch.setattr(solve_module, "plan", no_plan)
    result = replan(trot, 1.0, footsteps=14, total_time_limit_s=0.2)
    assert calls == [14]
    assert result.status == "timeout" and result.stats["replan_path"] == "milp"
    assert result.stats["total_time_limit_reached"] is True
    # the limit first, then what the MILP path did before it
    assert result.message.startswith("the total time limit of 0.2 s (total_time_limit_s) was reached before the "
                                     "MILP with 14 footsteps: no plan; before it, no MILP plan about the continued "
                                     "reference (14 footsteps, first stage-1 round): ")


def test_cli_total_time_limit(tmp_path: Path) -> None:
    out = tmp_path / "plan.json"
    r = subprocess.run([sys.executable, "-m", "planner.cli", "plan", "flat", "--total-time-limit", "1e-6",
                        "-o", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 1, r.stderr
    assert r.stdout.startswith("timeout: no plan") and "total_time_limit_s" in r.stdout
    written = json.loads(out.read_text())
    assert written["status"] == "timeout" and written["stats"]["total_time_limit_reached"] is True
    bad = subprocess.run([sys.executable, "-m", "planner.cli", "plan", "flat", "--total-time-limit", "-2",
                          "-o", str(out)], capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2
    assert "total_time_limit_s: must be a positive number of seconds" in bad.stderr
    assert "Traceback" not in bad.stderr


def test_long_course_stops_at_the_limit_without_window_retries() -> None:
    """A course planned window by window: the window the limit stops is not tried again (nearer
    sub-goal, other reference), and the course's answer is timeout, naming the window."""
    result = plan(make_problem("long_course", "hyq", total_time_limit_s=3.0))
    assert result.status == "timeout" and result.trajectory is None
    assert result.stats["total_time_limit_reached"] is True
    windows = result.stats["windows"]
    assert windows[-1]["status"] == "timeout"
    assert [w["window"] for w in windows].count(windows[-1]["window"]) == 1
    assert all(w["status"] in ("optimal", "feasible") for w in windows[:-1])
    assert f"window {windows[-1]['window'] + 1} " in result.message and "total_time_limit_s" in result.message


def test_no_plan_from_the_state_once_the_milp_path_spent_the_limit(trot, monkeypatch: pytest.MonkeyPatch) -> None:
    """A goal turned has one reference; its MILP finds no plan (faked) and spends the 0.2 s: the
    replan does not go on to plan from the state, and says the limit came before that."""
    calls: list[int] = []
    monkeypatch.setattr(solve_module, "solve_milp_stage", _milp_without_plan(calls, 0.3))

    def no_plan(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("the replan planned from the state after the total time limit")

    monkeypatch.setattr(solve_module, "plan", no_plan)
    result = replan(trot, 1.0, goal=(1.0, 0.0, 0.3), footsteps=14, total_time_limit_s=0.2)
    assert calls == [14]
    assert result.status == "timeout" and result.stats["replan_path"] == "milp"
    assert result.stats["total_time_limit_reached"] is True
    assert result.message.startswith("the total time limit of 0.2 s (total_time_limit_s) was reached before "
                                     "planning from the state alone: no plan; before it, no plan with 14 footsteps")
