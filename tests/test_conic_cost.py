"""The conic cost is written once (planner.model.costs.conic_cost_terms) and means the same everywhere.

The conic model's objective, the force polish's objective and the plan's evaluation
(planner.reference.conic_cost / conic_objective) all take their terms from one function that
accepts cvxpy expressions or numbers. These tests evaluate that function numerically on a
solved model, on the polish's result and on the plan, and compare with the solver's values.
"""

from __future__ import annotations

from typing import Any

import cvxpy as cp
import numpy as np
import pytest

from planner.model import dynamics
from planner.model.costs import conic_cost_terms
from planner.problem import Weights, make_problem
from planner.reference import conic_cost, conic_objective
from planner.solve import plan
from planner.stages import conic

REL = 1e-6


def _close(a: float, b: float, scale: float) -> bool:
    return abs(a - b) <= REL * max(abs(scale), 1.0)


@pytest.fixture(scope="module")
def solved() -> dict[str, Any]:
    """A small trot and the conic stage's model and SCP outcome behind it."""
    captured: dict[str, Any] = {}
    run_scp = conic.run_scp

    def capture(model, fixed, problem):  # type: ignore[no-untyped-def]
        result = run_scp(model, fixed, problem)
        captured.update(model=model, scp=result)
        return result

    problem = make_problem("flat", "hyq", gait="trot", footsteps=2, goal=(0.08, 0.0), dt=0.1)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(conic, "run_scp", capture)
        p = plan(problem)
    assert p.status == "optimal", p.message
    return {"problem": problem, "plan": p, **captured}


def _model_numbers(solved: dict[str, Any]):  # type: ignore[no-untyped-def]
    """The shared cost evaluated on the numbers of the model's last solve."""
    ctx = solved["model"].ctx
    tilt = None if ctx.tilt_deviation is None else np.asarray(ctx.tilt_deviation.value)
    body = dynamics.body_angular_momentum(ctx, np.asarray(ctx.yaw_deviation_nodes.value), tilt)
    slack = ctx.extra.get("angular_slack")
    return conic_cost_terms(
        solved["problem"].options.weights, ctx.mass, acc=np.asarray(ctx.acc.value),
        forces=np.stack([np.asarray(f.value) for f in ctx.forces]),
        angular_error=np.asarray(ctx.ang_mom.value) - body, margin=np.asarray(ctx.margin.value),
        com_final_xy=np.asarray(ctx.com.value)[-1, :2], goal_xy=solved["problem"].goal.xy,
        yaw_final=float(np.asarray(ctx.yaw_nodes.value)[-1]), goal_yaw=float(ctx.extra["goal_yaw"]),
        angular_slack=None if slack is None else np.asarray(slack.value),
        com_height_m=solved["problem"].robot.com_height_m)


def test_expressions_and_numbers_give_the_same_terms() -> None:
    rng = np.random.default_rng(3)
    k = 7
    w = Weights(min_margin=0.3)
    data = {"acc": rng.normal(size=(k, 3)), "forces": rng.normal(scale=200.0, size=(4, k, 3)),
            "angular_error": rng.normal(size=(k, 3)), "margin": rng.uniform(0.0, 300.0, size=k),
            "com_final_xy": rng.normal(size=2), "yaw_final": 0.4, "angular_slack": rng.normal(size=(k, 3))}
    variables: dict[str, Any] = {}
    for name, value in data.items():
        if name == "forces":
            variables[name] = [cp.Variable((k, 3), value=value[leg]) for leg in range(4)]
        else:
            variables[name] = cp.Variable(np.shape(value), value=value)
    fixed = {"goal_xy": (0.3, -0.1), "goal_yaw": 0.1, "com_height_m": 0.5}
    numbers = conic_cost_terms(w, 80.0, **data, **fixed)  # type: ignore[arg-type]
    exprs = conic_cost_terms(w, 80.0, **variables, **fixed)
    assert set(numbers.values()) and numbers.values().keys() == exprs.values().keys()
    assert len(numbers.values()) == 8
    for name, value in numbers.values().items():
        assert _close(exprs.values()[name], value, value), name
    assert isinstance(exprs.total(), cp.Expression)
    assert _close(float(exprs.total().value), numbers.total(), numbers.total())
    # by hand, so both paths cannot be wrong the same way
    mg = 80.0 * 9.81
    hand = (w.com_acceleration * np.sum(data["acc"] ** 2) + w.force / mg * np.sum(data["forces"] ** 2)
            + w.angular_momentum * np.sum(data["angular_error"] ** 2) - w.margin * np.sum(data["margin"])
            - w.min_margin * np.min(data["margin"]) + w.goal * np.sum((data["com_final_xy"] - (0.3, -0.1)) ** 2)
            + w.goal_yaw * (0.4 - 0.1) ** 2 + 1e4 / (mg * 0.5) * np.sum(np.abs(data["angular_slack"])))
    assert _close(numbers.total(), float(hand), float(hand))
    # a piece left out leaves its term out; a zero min-margin weight drops that term
    part = conic_cost_terms(Weights(min_margin=0.0), 80.0, forces=data["forces"], margin=data["margin"])
    assert part.values().keys() == {"force", "margin"}


def test_model_objective_is_the_shared_cost_of_its_solution(solved: dict[str, Any]) -> None:
    model = solved["model"]
    value = float(model.problem.value)
    numbers = _model_numbers(solved)
    assert _close(numbers.total(), value, value), (numbers.values(), value)
    terms = model.ctx.extra["conic_cost"].values()
    assert terms.keys() == numbers.values().keys()
    for name, v in numbers.values().items():
        assert _close(terms[name], v, value), (name, terms[name], v)
    assert solved["plan"].stats["objective_conic"] == pytest.approx(value, rel=1e-12)


def test_polish_objective_is_the_shared_cost_restricted_to_its_variables(solved: dict[str, Any]) -> None:
    pol = solved["scp"].polished
    assert pol is not None, "a trot always polishes (two stance feet)"
    ctx = solved["model"].ctx
    tilt = pol.get("tilt", None if ctx.tilt_deviation is None else np.asarray(ctx.tilt_deviation.value))
    body = dynamics.body_angular_momentum(ctx, np.asarray(ctx.yaw_deviation_nodes.value), tilt)
    numbers = conic_cost_terms(solved["problem"].options.weights, ctx.mass, forces=pol["forces"],
                               angular_error=pol["ang"] - body, margin=pol["margin"])
    assert pol["cost"].keys() == {"force", "angular_momentum", "margin", "min_margin"}
    scale = abs(sum(pol["cost"].values()))
    for name, v in numbers.values().items():
        assert _close(pol["cost"][name], v, scale), (name, pol["cost"][name], v)


def test_conic_objective_of_the_plan(solved: dict[str, Any]) -> None:
    """The plan's cost: the model's motion terms, the polish's force, momentum and margin terms.

    stats["objective_conic"] is the model's value at the last SCP iterate; the plan carries the
    polished forces, so conic_objective(plan) = objective_conic − the model's (force, angular
    momentum, margin, slack) terms + the polish's.
    """
    problem, p = solved["problem"], solved["plan"]
    ctx = solved["model"].ctx
    pol = solved["scp"].polished
    model_terms = ctx.extra["conic_cost"].values()
    # with the model's (linearized) I ω of the plan's orientation, the plan's terms are the polish's
    body = dynamics.body_angular_momentum(ctx, np.asarray(ctx.yaw_deviation_nodes.value), pol["tilt"])
    plan_terms = conic_cost(p, problem, body_momentum=body).values()
    total = p.stats["objective_conic"]
    assert plan_terms.keys() == model_terms.keys() - {"angular_slack"}
    for name in ("acceleration", "goal", "goal_yaw"):
        assert _close(plan_terms[name], model_terms[name], total), name
    for name in ("force", "angular_momentum", "margin", "min_margin"):
        assert _close(plan_terms[name], pol["cost"][name], total), name
    replaced = ("force", "angular_momentum", "margin", "min_margin", "angular_slack")
    expected = total - sum(model_terms[n] for n in replaced if n in model_terms) + sum(pol["cost"].values())
    assert _close(sum(plan_terms.values()), expected, total)
    # conic_objective uses the exact I ω of the plan's rotations: second order in the sway from the above
    ours = conic_objective(p, problem)
    assert ours == pytest.approx(conic_cost(p, problem).total(), rel=1e-12)
    assert abs(ours - expected) < 0.05 * abs(plan_terms["angular_momentum"]) + 1e-3
