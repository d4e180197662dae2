"""Stage 2 re-solved with only its Parameter rows compiled again gives the same problem.

:class:`planner.stages.recompile.PartialRecompile` writes the rows of the constraints that hold
the linearization (cvxpy Parameters) into the Clarabel matrices of the first compile. These
tests compare what it hands Clarabel with a fresh compile of the whole problem at the same
Parameter values (same matrices, same optimum), on a small problem and on a planner's conic
model, and check that a map that does not fit falls back to compiling everything.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
import scipy.sparse as sp

from planner.model import dynamics
from planner.problem import make_problem
from planner.stages import conic, recompile
from planner.stages.extract import values
from tests.model_capture import plan_keeping_conic_model

SETTINGS = conic.SCP_CLARABEL_SETTINGS


def _fresh(problem: cp.Problem) -> dict:
    return problem.get_problem_data(solver="CLARABEL", ignore_dpp=True, solver_opts=SETTINGS)[0]


def _assert_same_data(got: dict, want: dict) -> None:
    a, b = sp.csc_matrix(got["A"]), sp.csc_matrix(want["A"])
    a.sort_indices()
    b.sort_indices()
    assert a.shape == b.shape
    # the same sparsity pattern (so Clarabel orders and factors the same KKT system) and entries
    np.testing.assert_array_equal(a.indptr, b.indptr)
    np.testing.assert_array_equal(a.indices, b.indices)
    np.testing.assert_allclose(a.data, b.data, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got["b"], want["b"], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(got["c"], want["c"])
    assert abs(sp.csc_matrix(got["P"]) - sp.csc_matrix(want["P"])).max() == 0
    assert got["dims"].zero == want["dims"].zero and got["dims"].nonneg == want["dims"].nonneg
    assert list(got["dims"].soc) == list(want["dims"].soc)


def _small_problem():
    x = cp.Variable(3, name="x")
    y = cp.Variable(2, name="y")
    p = cp.Parameter(3, name="p", value=np.array([1.0, 2.0, -1.0]))
    q = cp.Parameter(2, name="q", value=np.array([0.5, 0.25]))
    r = cp.Parameter(nonneg=True, name="r", value=1.0)
    cons = [cp.norm(x, 2) <= 3 + y[0],  # no Parameter: its rows stay
            cp.multiply(p, x) + y[1] == 1,  # Parameters multiply variables: A changes
            y - q <= r, q - y <= r,  # Parameters in the offset only
            x >= -2]
    return cp.Problem(cp.Minimize(cp.sum_squares(x) + cp.sum(y)), cons), (p, q, r)


def test_small_problem_patched_data_equal_a_fresh_compile():
    problem, (p, q, r) = _small_problem()
    rec = recompile.PartialRecompile(problem, SETTINGS)
    rec.solve()
    assert problem.status == cp.OPTIMAL
    rng = np.random.default_rng(3)
    for _ in range(3):
        p.value = rng.uniform(0.5, 2.0, 3) * rng.choice([-1, 1], 3)
        q.value = rng.uniform(-0.5, 0.5, 2)
        r.value = float(rng.uniform(0.5, 1.5))
        _assert_same_data(rec.current_data(), _fresh(problem))
    assert rec.partial_solves == 3 and rec.full_compile_reason == ""


def test_small_problem_partial_solve_gives_the_fresh_optimum():
    problem, (p, q, r) = _small_problem()
    rec = recompile.PartialRecompile(problem, SETTINGS)
    rec.solve()
    p.value, q.value, r.value = np.array([2.0, -0.5, 1.5]), np.array([0.1, -0.3]), 0.7
    rec.solve()
    got_value, got_x = problem.value, problem.variables()[0].value.copy()
    assert rec.partial_solves == 1
    problem.solve(solver="CLARABEL", ignore_dpp=True, **SETTINGS)
    assert got_value == pytest.approx(problem.value, rel=1e-9, abs=1e-9)
    np.testing.assert_allclose(got_x, problem.variables()[0].value, atol=1e-7)


def test_parameters_in_the_objective_compile_the_whole_problem():
    x = cp.Variable(2)
    w = cp.Parameter(2, value=np.array([1.0, 2.0]))
    problem = cp.Problem(cp.Minimize(w @ x), [x >= 0, cp.sum(x) == 1])
    rec = recompile.PartialRecompile(problem, SETTINGS)
    rec.solve()
    w.value = np.array([3.0, -1.0])
    rec.solve()
    assert rec.partial_solves == 0 and rec.full_compile_reason == "the objective holds Parameters"
    np.testing.assert_allclose(x.value, [0.0, 1.0], atol=1e-7)


def test_a_row_map_that_does_not_fit_falls_back_to_full_compiles(monkeypatch):
    original = recompile._row_offsets
    problem, (p, q, r) = _small_problem()
    rec = recompile.PartialRecompile(problem, SETTINGS)

    def swapped(chain, inverse, constraints):  # the two 2-row inequalities' rows swapped, in the full compile only
        out = original(chain, inverse, constraints)
        if rec._compiled is not None and chain is rec._compiled[1]:
            out[1], out[2] = out[2], out[1]
        return out

    monkeypatch.setattr(recompile, "_row_offsets", swapped)
    rec.solve()
    p.value = np.array([1.5, 1.0, -2.0])
    rec.solve()
    assert rec.partial_solves == 0
    assert "differ from the full compile" in rec.full_compile_reason
    value = problem.value
    problem.solve(solver="CLARABEL", ignore_dpp=True, **SETTINGS)
    assert value == pytest.approx(problem.value, rel=1e-9, abs=1e-9)


def test_a_parameter_inside_a_canonicalized_atom_falls_back_to_full_compiles():
    # abs() gets an auxiliary variable of its own in each compile: those rows cannot be moved
    problem, (p, q, r) = _small_problem()
    y = next(v for v in problem.variables() if v.name() == "y")
    problem = cp.Problem(problem.objective, [*problem.constraints, cp.abs(y + q) <= r + 1])
    rec = recompile.PartialRecompile(problem, SETTINGS)
    rec.solve()
    q.value = np.array([-0.2, 0.4])
    rec.solve()
    assert rec.partial_solves == 0 and "is not in the compiled problem" in rec.full_compile_reason
    value = problem.value
    problem.solve(solver="CLARABEL", ignore_dpp=True, **SETTINGS)
    assert value == pytest.approx(problem.value, rel=1e-9, abs=1e-9)


@pytest.fixture(scope="module")
def trot_plan():
    """HyQ trotting on the flat terrain: its linearization is solved twice (measured)."""
    return plan_keeping_conic_model(make_problem("flat", robot="hyq", gait="trot"))


def test_a_plan_with_two_linearizations_compiles_only_the_rows_the_second_time(trot_plan):
    result, _ = trot_plan
    assert result.status in ("optimal", "feasible") and result.verification.passed
    assert result.stats["scp_iterations"] >= 2  # the premise: there is a second linearization
    assert result.stats["scp_partial_compiles"] == result.stats["scp_iterations"] - 1
    assert "scp_full_compile_reason" not in result.stats


def test_conic_model_patched_data_equal_a_fresh_compile(trot_plan):
    _, model = trot_plan
    ctx = model.ctx
    rec = recompile.PartialRecompile(model.problem, SETTINGS)
    rec.solve()  # at the last linearization of the plan
    assert model.problem.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)
    vals = values(ctx)
    rng = np.random.default_rng(11)
    feet = [vals["feet"][leg] + rng.normal(0, 0.01, vals["feet"][leg].shape) for leg in range(4)]
    forces = [vals["forces"][leg] * rng.uniform(0.8, 1.2, vals["forces"][leg].shape) for leg in range(4)]
    com = vals["com"] + rng.normal(0, 0.01, vals["com"].shape)
    dynamics.set_linearization(ctx, feet, com, forces, vals["footholds"][4:] + 0.01)
    ctx.params["trust_radius"].value = 0.02
    patched = rec.current_data()
    assert rec.partial_solves == 1 and rec.full_compile_reason == ""
    _assert_same_data(patched, _fresh(model.problem))
    # and Clarabel's answer is the fresh compile's
    rec.solve()
    got = model.problem.value
    model.problem.solve(solver="CLARABEL", ignore_dpp=True, **SETTINGS)
    assert got == pytest.approx(model.problem.value, rel=1e-7, abs=1e-7)
