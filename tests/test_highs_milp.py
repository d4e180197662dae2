"""The MILP stage's HiGHS driver (planner.highs_milp) and its relax-and-round start.

Checked: the MIP start is a feasible point of the MILP; every objective the driver reports
(start, incumbent, bound) is on the scale of ``prob.value`` (cvxpy keeps the objective's
constant part from HiGHS); the stopping rule stops where it says (an ``optimal`` answer is
within the gaps of its bound, a capped one never worse than its start).
"""

from __future__ import annotations

import time

import cvxpy as cp
import numpy as np
import pytest
from cvxpy.settings import PARAM_PROB

from planner.highs_milp import _lp_from_data, _relax_and_round, solve_milp
from planner.model.assemble import build_model
from planner.model.gait import build_schedule, fixed_gait_matrix, make_timing
from planner.model.rounding import mip_start
from planner.problem import make_problem
from planner.solve import _durations, choose_footsteps


def _milp(terrain: str, gait: str = "walk", robot: str = "hyq", **kw):
    problem = make_problem(terrain, robot, gait=gait, **kw)
    o = problem.options
    swing_s, shift_s, final_s = _durations(problem)
    sched = build_schedule(gait, choose_footsteps(problem),
                           make_timing(swing_s, shift_s, final_s, o.dt, o.milp_swing_knots))
    return problem, build_model(problem, "milp", sched)


def _toy(constant: float):
    """min x + 2y + constant, x + y >= 1.5, y binary, 0 <= x <= 1: optimum y = 1, x = 0.5."""
    x = cp.Variable(name="x")
    y = cp.Variable(boolean=True, name="y")
    prob = cp.Problem(cp.Minimize(x + 2 * y + constant), [x + y >= 1.5, x >= 0, x <= 1])
    return prob, x, y


@pytest.mark.parametrize("constant", [0.0, 10.5, -7.0])
def test_start_objective_bound_and_objective_are_on_the_scale_of_prob_value(constant):
    prob, x, y = _toy(constant)

    def rounding(value):
        return {y: np.ones(())}

    res = solve_milp(prob, time_limit_s=5.0, mip_rel_gap=0.0, mip_abs_gap=0.0, rounding=rounding)
    assert res.status == "optimal"
    assert res.objective == pytest.approx(2.5 + constant, abs=1e-6)
    assert res.objective == pytest.approx(float(prob.value), abs=1e-9)
    # the start is the optimum here: the same number as the MILP's answer, constant included
    assert res.start_objective == pytest.approx(res.objective, abs=1e-6)
    assert res.bound == pytest.approx(res.objective, abs=1e-6)


def test_maximize_objectives_keep_their_sign():
    x = cp.Variable(name="x")
    y = cp.Variable(boolean=True, name="y")
    prob = cp.Problem(cp.Maximize(-x - 2 * y + 4.0), [x + y >= 1.5, x >= 0, x <= 1])
    res = solve_milp(prob, time_limit_s=5.0, mip_rel_gap=0.0, mip_abs_gap=0.0,
                     rounding=lambda value: {y: np.ones(())})
    assert res.objective == pytest.approx(1.5, abs=1e-6)
    assert res.start_objective == pytest.approx(1.5, abs=1e-6)


def _check_feasible(lp, ints, x, tol=1e-6):
    a = lp.a_matrix_
    import scipy.sparse as sp

    mat = sp.csc_matrix((np.asarray(a.value_), np.asarray(a.index_), np.asarray(a.start_)),
                        shape=(lp.num_row_, lp.num_col_))
    row = mat @ x
    assert np.all(row <= np.asarray(lp.row_upper_) + tol * (1 + np.abs(lp.row_upper_)))
    assert np.all(row >= np.asarray(lp.row_lower_) - tol * (1 + np.abs(lp.row_lower_)))
    assert np.all(x >= np.asarray(lp.col_lower_) - tol) and np.all(x <= np.asarray(lp.col_upper_) + tol)
    assert np.allclose(x[ints], np.round(x[ints]), atol=1e-9)


@pytest.mark.parametrize(("terrain", "gait"), [("exp1_step_up", "walk"), ("exp4_uneven", "free")])
def test_mip_start_is_feasible_for_the_milp_and_its_objective_is_its_cost(terrain, gait):
    _, model = _milp(terrain, gait)
    data, _, inverse = model.problem.get_problem_data("HIGHS")
    lp, ints = _lp_from_data(data)
    assert len(ints)
    offsets = dict(data[PARAM_PROB].var_id_to_col)
    rounding = mip_start(model.ctx)
    x, obj, _ = _relax_and_round(lp, ints, offsets, rounding, 30.0)
    assert x is not None
    _check_feasible(lp, ints, x)
    assert obj == pytest.approx(float(np.asarray(lp.col_cost_) @ x), rel=1e-7, abs=1e-9)
    if gait == "free":  # the free gait's start is the walk, fixed before the first relaxation
        off = offsets[model.ctx.swing.id]
        walk = fixed_gait_matrix("walk", model.ctx.schedule.n_slots)
        swing = x[off:off + walk.size].reshape(walk.shape, order="F")
        assert np.array_equal(np.round(swing), walk)
        assert set(rounding.fixed_before) == {model.ctx.swing}


@pytest.mark.parametrize(("terrain", "gait"), [("exp1_step_up", "walk"), ("exp3_stones", "walk")])
def test_stage1_closes_within_its_gaps_and_never_reports_worse_than_its_start(terrain, gait):
    problem, model = _milp(terrain, gait)
    o = problem.options
    res = solve_milp(model.problem, time_limit_s=60.0, mip_rel_gap=o.mip_gap, mip_abs_gap=o.mip_abs_gap,
                     rounding=mip_start(model.ctx), improve_limit_s=60.0)
    # without a cap that binds, HiGHS stops at the gap it was given: the answer is within it of the bound
    assert res.status == "optimal", res
    assert res.objective == pytest.approx(float(model.problem.value), abs=1e-9)
    assert res.objective == pytest.approx(float(model.problem.objective.value), rel=1e-7, abs=1e-7)
    allowed = max(o.mip_abs_gap, o.mip_gap * abs(res.objective))
    assert res.bound <= res.objective + 1e-7
    assert res.objective - res.bound <= allowed + 1e-7
    assert res.objective <= res.start_objective + 1e-6


def test_improve_limit_returns_the_incumbent_no_worse_than_the_start():
    problem, model = _milp("exp4_uneven", "free")
    res = solve_milp(model.problem, time_limit_s=30.0, mip_rel_gap=0.0, mip_abs_gap=0.0,
                     rounding=mip_start(model.ctx), improve_limit_s=0.2)
    assert res.status in ("improve_limit", "optimal")
    assert np.isfinite(res.start_objective)
    assert res.objective <= res.start_objective + 1e-6
    assert res.objective == pytest.approx(float(model.problem.value), abs=1e-9)
    if res.status == "improve_limit":  # a bound, if the root LP finished, is below the incumbent
        assert np.isnan(res.bound) or res.bound <= res.objective + 1e-7


def test_stall_stops_when_no_better_plan_comes_and_keeps_the_incumbent():
    """Exp. 4 trot: HiGHS does not improve its start; with a 0.3 s stall the search stops long
    before a 20 s improvement cap, with the incumbent (never worse than the start)."""
    problem, model = _milp("exp4_uneven", "trot")
    res = solve_milp(model.problem, time_limit_s=30.0, mip_rel_gap=0.0, mip_abs_gap=0.0,
                     rounding=mip_start(model.ctx), improve_limit_s=20.0, stall_s=0.3)
    assert res.status == "stalled", res
    assert res.solve_s < 10.0  # far below the 20 s cap (the stall counts from the last incumbent)
    assert np.isfinite(res.start_objective) and res.objective <= res.start_objective + 1e-6
    assert res.objective == pytest.approx(float(model.problem.value), abs=1e-9)


def test_stall_is_reported_in_the_plan_message():
    from planner.solve import plan

    p = plan(make_problem("exp4_uneven", "hyq", gait="trot", milp_stall_s=0.3, milp_improve_s=20.0))
    assert p.stats["milp_status"] == "stalled"
    assert "no better plan had come for 0.3 s (milp_stall_s)" in p.message
    assert p.verification is not None and p.verification.passed
    from planner.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="milp_stall_s"):
        make_problem("flat", "hyq", milp_stall_s=-1.0)


def _two_choices():
    """min 3a + b + x over one-hot (a, b), x >= 0.5 - 10 b: a = 1 costs 3.5, b = 1 costs 1."""
    z = cp.Variable(2, boolean=True, name="z")
    x = cp.Variable(name="x")
    prob = cp.Problem(cp.Minimize(3 * z[0] + z[1] + x), [cp.sum(z) == 1, x >= 0.5 - 10 * z[1], x >= 0])
    return prob, z


def test_the_start_is_the_best_of_the_rounding_and_its_alternatives():
    prob, z = _two_choices()

    def rounding(value):
        return {z: np.array([1.0, 0.0])}  # the worse choice: 3.5

    rounding.alternatives = (lambda value, main: {z: np.array([0.0, 1.0])},)  # 1.0
    res = solve_milp(prob, time_limit_s=5.0, mip_rel_gap=0.0, mip_abs_gap=0.0, rounding=rounding)
    assert res.start_objective == pytest.approx(1.0, abs=1e-6)
    # and the other way round: the alternative does not replace a better rounding
    rounding.alternatives = (lambda value, main: {z: np.array([1.0, 0.0])},)

    def better(value):
        return {z: np.array([0.0, 1.0])}

    better.alternatives = rounding.alternatives
    res = solve_milp(prob, time_limit_s=5.0, mip_rel_gap=0.0, mip_abs_gap=0.0, rounding=better)
    assert res.start_objective == pytest.approx(1.0, abs=1e-6)



@pytest.mark.parametrize("cores", [1, 2])
def test_a_first_start_within_the_gaps_is_kept_even_beside_a_better_alternative(monkeypatch, cores):
    """The alternatives' LPs may run on a second core, but the answer is the one the LPs in turn
    give: a first start within the gaps of the relaxation's bound ends the search."""
    import planner.highs_milp as hm

    monkeypatch.setattr(hm, "_usable_cores", lambda: cores)
    prob, z = _two_choices()  # the relaxation's bound is 1.0 (z = (0, 1)); z = (1, 0) costs 3.5

    def rounding(value):
        return {z: np.array([1.0, 0.0])}

    rounding.alternatives = (lambda value, main: {z: np.array([0.0, 1.0])},)
    res = solve_milp(prob, time_limit_s=5.0, mip_rel_gap=0.0, mip_abs_gap=3.5, rounding=rounding)
    assert res.info.get("closed_at_start")
    assert res.start_objective == pytest.approx(3.5, abs=1e-6)
    assert np.allclose(z.value, [1.0, 0.0])
    res = solve_milp(prob, time_limit_s=5.0, mip_rel_gap=0.0, mip_abs_gap=2.0, rounding=rounding)
    assert res.start_objective == pytest.approx(1.0, abs=1e-6)  # not within the gaps: the better one
    assert np.allclose(z.value, [0.0, 1.0])


def test_side_by_side_lps_give_the_start_the_lps_in_turn_give(monkeypatch):
    """Exp. 2 walk: the reference feet's start needs no relaxation (no yaw segments) and is within
    the gaps of the relaxation's bound; the rounding of the relaxation is another start (other
    surfaces). On two cores the reference feet's LP runs beside the relaxation; on one core after
    it; the start is the same point either way, and it is the reference feet's, which come first.

    On two cores the test sets the order: the reference feet's LP either ends before the relaxation
    does (it is read first and no LP is started for the rounding) or is held until the rounding's LP
    has been started beside the wait for it (that one is then not read)."""
    import threading

    import planner.highs_milp as hm

    pool = hm._side_pool()
    submitted = []
    real_submit = type(pool).submit
    problem, model = _milp("exp2_gap_and_step")
    o = problem.options
    data, _, _ = model.problem.get_problem_data("HIGHS")
    lp, ints = _lp_from_data(data)
    offsets = dict(data[PARAM_PROB].var_id_to_col)
    starts = {}
    for cores, order in ((1, "none"), (2, "early_ends_first"), (2, "early_held")):
        monkeypatch.setattr(hm, "_usable_cores", lambda cores=cores: cores)
        submitted.clear()
        release = threading.Event()

        def held(fn, *args, release=release):
            assert release.wait(30.0)
            return fn(*args)

        def submit(fn, *args, order=order, release=release):
            submitted.append(args)
            if order == "early_ends_first" and len(submitted) == 1:
                job = real_submit(pool, fn, *args)
                job.result()  # ended before the relaxation starts
                return job
            if order == "early_held" and len(submitted) == 1:
                return real_submit(pool, held, fn, *args)
            release.set()
            return real_submit(pool, fn, *args)

        monkeypatch.setattr(pool, "submit", submit)
        rounding = mip_start(model.ctx)
        assert len(rounding.before_relaxation) == 1 and not getattr(rounding, "alternatives", ())
        x, obj, info = _relax_and_round(lp, ints, offsets, rounding, 30.0, o.mip_gap, o.mip_abs_gap)
        assert x is not None and np.isfinite(info.bound)
        assert hm._closed(obj, info.bound, o.mip_gap, o.mip_abs_gap)
        # one core: nothing beside; two cores: the reference feet's LP beside the relaxation, and the
        # rounding's only while the first is still running
        assert len(submitted) == {"none": 0, "early_ends_first": 1, "early_held": 2}[order]
        _check_feasible(lp, ints, x)
        starts[order] = (x[ints], obj)
    for order in ("early_ends_first", "early_held"):
        assert np.array_equal(starts["none"][0], starts[order][0])
        assert starts["none"][1] == pytest.approx(starts[order][1], rel=1e-9, abs=1e-9)
    monkeypatch.setattr(pool, "submit", lambda *a, **k: real_submit(pool, *a, **k))
    # the relaxation's own rounding is another start (other surfaces): had the side-by-side runs
    # taken it instead of the reference feet's, their integers would differ from the run in turn's
    rounding = mip_start(model.ctx)
    rounding.before_relaxation = ()
    x, obj_rounded, info = _relax_and_round(lp, ints, offsets, rounding, 30.0, o.mip_gap, o.mip_abs_gap)
    assert x is not None and not np.array_equal(x[ints], starts["none"][0])
    assert obj_rounded != pytest.approx(starts["none"][1], rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("cores", [1, 2])
def test_a_start_before_the_relaxation_comes_first(monkeypatch, cores):
    """A start that needs no relaxation is tried first: within the gaps it is the answer, even
    beside a better rounding; otherwise the best of all the starts is."""
    import planner.highs_milp as hm

    monkeypatch.setattr(hm, "_usable_cores", lambda: cores)
    prob, z = _two_choices()  # the relaxation's bound is 1.0 (z = (0, 1)); z = (1, 0) costs 3.5

    def rounding(value):
        return {z: np.array([0.0, 1.0])}  # 1.0

    rounding.before_relaxation = (lambda: {z: np.array([1.0, 0.0])},)  # 3.5
    res = solve_milp(prob, time_limit_s=5.0, mip_rel_gap=0.0, mip_abs_gap=3.0, rounding=rounding)
    assert res.info.get("closed_at_start") and res.start_objective == pytest.approx(3.5, abs=1e-6)
    assert np.allclose(z.value, [1.0, 0.0])
    res = solve_milp(prob, time_limit_s=5.0, mip_rel_gap=0.0, mip_abs_gap=2.0, rounding=rounding)
    assert res.start_objective == pytest.approx(1.0, abs=1e-6)
    assert np.allclose(z.value, [0.0, 1.0])

def test_an_alternative_gives_the_start_when_the_rounding_is_infeasible():
    z = cp.Variable(2, boolean=True, name="z")
    x = cp.Variable(name="x")
    prob = cp.Problem(cp.Minimize(x), [cp.sum(z) == 1, x >= 2 - 4 * z[1], x >= 0, x <= 1])  # z[0] = 1: x >= 2

    def rounding(value):
        return {z: np.array([1.0, 0.0])}

    rounding.alternatives = (lambda value, main: {z: np.array([0.0, 1.0])},)
    res = solve_milp(prob, time_limit_s=5.0, mip_rel_gap=0.0, mip_abs_gap=0.0, rounding=rounding)
    assert res.start_objective == pytest.approx(0.0, abs=1e-6)
    assert res.objective == pytest.approx(0.0, abs=1e-6)


def test_a_stepping_stone_field_gets_a_start_from_the_reference_feet():
    """20 stones, 12 footsteps: the relaxation spreads each foot over several stones and rounding
    each to the stone nearest it gives no motion; the reference pose's feet do (before this start,
    HiGHS searched 29 s without one)."""
    from planner.bench import stepping_stone_field
    from planner.solve import plan

    result = plan(make_problem(stepping_stone_field(20, footsteps=12), "hyq", footsteps=12, time_limit_s=30))
    assert np.isfinite(result.stats["objective_mip_start"])
    assert result.stats["milp_status"] == "optimal"
    assert result.status == "optimal" and result.verification.passed


@pytest.mark.parametrize(("terrain", "gait"), [("turn_in_place", "trot"), ("exp3_stones", "walk")])
def test_reference_feet_follow_the_body_reference(terrain, gait):
    from planner.model.kinematics import rot2
    from planner.model.rounding import nominal_footholds_xy

    problem, model = _milp(terrain, gait)
    ctx = model.ctx
    feet = nominal_footholds_xy(ctx)
    sch = ctx.schedule
    swing = np.asarray(sch.swing_const)
    nominal = np.asarray(problem.robot.nominal_feet_m)[:, :2]
    assert feet.shape == (ctx.foothold_var.shape[0], 2)
    seen = set()
    for j in range(sch.n_slots):
        for leg in range(4):
            if swing[j, leg] > 0.5:
                row = int(sch.after[j + 1, leg]) - 4
                seen.add(row)
                # the foot sits at its nominal offset from the reference base, turned by its yaw:
                # the offset's length and its angle to the reference heading are the nominal ones
                later = [jj for jj in range(j + 1, sch.n_slots) if swing[jj, leg] > 0.5]
                mid = min(len(ctx.ref_nodes.yaw_rad) - 1, (j + 1 + (later[0] if later else sch.n_slots)) // 2)
                offset = feet[row] - ctx.ref_nodes.xy_m[mid]
                assert np.allclose(rot2(-float(ctx.ref_nodes.yaw_rad[mid])) @ offset, nominal[leg], atol=1e-9)
    assert seen == set(range(feet.shape[0]))
    if terrain == "turn_in_place":  # the feet go round the body: the last ones face the goal's yaw
        turn = float(np.angle(np.exp(1j * (problem.goal.yaw - problem.start.yaw))))
        assert abs(turn) > 1.0
        last_row = max(int(sch.after[j + 1, 0]) - 4 for j in range(sch.n_slots) if swing[j, 0] > 0.5)
        offset = feet[last_row] - np.asarray(problem.start.xy)
        turned = np.angle(complex(*offset)) - np.angle(complex(*(rot2(problem.start.yaw) @ nominal[0])))
        assert abs(float(np.angle(np.exp(1j * turned)))) > 0.5 * abs(turn)


def test_a_start_within_the_gaps_of_the_relaxation_is_the_answer_without_branch_and_bound():
    # min x + 2y, x + y >= 1.5, y binary, 0 <= x <= 1: the relaxation (y = 0.5, x = 1: 2.0) is
    # below the optimum (y = 1, x = 0.5: 2.5) by 0.5
    prob, x, y = _toy(0.0)
    res = solve_milp(prob, time_limit_s=5.0, mip_rel_gap=0.0, mip_abs_gap=0.6,
                     rounding=lambda value: {y: np.ones(())})
    assert res.status == "optimal" and res.info.get("closed_at_start")
    assert res.solve_s == 0.0 and res.nodes == 0
    assert res.objective == pytest.approx(2.5, abs=1e-6) and res.bound == pytest.approx(2.0, abs=1e-6)
    assert float(y.value) == pytest.approx(1.0) and float(x.value) == pytest.approx(0.5)
    # a tighter gap than the relaxation's: HiGHS closes it
    prob, x, y = _toy(0.0)
    res = solve_milp(prob, time_limit_s=5.0, mip_rel_gap=0.0, mip_abs_gap=0.1,
                     rounding=lambda value: {y: np.ones(())})
    assert res.status == "optimal" and not res.info.get("closed_at_start")
    assert res.objective == pytest.approx(2.5, abs=1e-6)


def test_no_relaxation_bound_when_the_start_fixes_binaries_before_it():
    # the free gait's start fixes the gait before the first relaxation: that LP bounds the walk,
    # not the MILP, so it never closes the MILP
    _, model = _milp("exp4_uneven", "free")
    data, _, _ = model.problem.get_problem_data("HIGHS")
    lp, ints = _lp_from_data(data)
    offsets = dict(data[PARAM_PROB].var_id_to_col)
    x, obj, info = _relax_and_round(lp, ints, offsets, mip_start(model.ctx), 30.0, 1.0, 1e9)
    assert x is not None and np.isnan(info.bound)
    _, model = _milp("exp3_stones", "walk")
    data, _, _ = model.problem.get_problem_data("HIGHS")
    lp, ints = _lp_from_data(data)
    offsets = dict(data[PARAM_PROB].var_id_to_col)
    x, obj, info = _relax_and_round(lp, ints, offsets, mip_start(model.ctx), 30.0)
    assert x is not None and np.isfinite(info.bound) and info.bound <= obj + 1e-9


def test_without_a_start_no_search_is_made_when_the_caller_says_so():
    """A rounding whose fixed LP is infeasible gives no start: with ``search_without_start``
    False the driver stops there (``no_start``, no branch and bound, no values), with the
    default HiGHS searches and finds the optimum."""
    prob, x, y = _toy(0.0)

    def rounding(value):  # y = 0 leaves x + y >= 1.5 with x <= 1: infeasible
        return {y: np.zeros(())}

    res = solve_milp(prob, time_limit_s=5.0, mip_rel_gap=0.0, mip_abs_gap=0.0, rounding=rounding,
                     search_without_start=False)
    assert res.status == "no_start"
    assert res.solve_s == 0.0 and res.nodes == 0
    assert np.isnan(res.objective) and np.isnan(res.start_objective)
    assert y.value is None
    searched = solve_milp(prob, time_limit_s=5.0, mip_rel_gap=0.0, mip_abs_gap=0.0, rounding=rounding)
    assert searched.status == "optimal"
    assert searched.objective == pytest.approx(2.5, abs=1e-6)
    assert float(y.value) == pytest.approx(1.0)


def test_work_beside_the_search_sees_the_start_and_the_answer_is_highs(monkeypatch):
    """While HiGHS searches from a start that is not within the gaps, ``beside_search`` runs with
    the start in the variables; afterwards they hold HiGHS's better answer. On one core, or with a
    stall stop (whose callback needs the GIL), nothing runs beside."""
    import planner.highs_milp as hm

    prob, z = _two_choices()

    def rounding(value):
        return {z: np.array([1.0, 0.0])}  # 3.5, against the bound 1.0 and the optimum 1.0

    seen = []
    res = solve_milp(prob, time_limit_s=5.0, mip_rel_gap=0.0, mip_abs_gap=0.0, rounding=rounding,
                     beside_search=lambda: seen.append(np.array(z.value)) or "stage 2")
    assert len(seen) == 1 and np.allclose(seen[0], [1.0, 0.0])
    assert res.info["beside_search"] == "stage 2" and res.info["beside_search_s"] >= 0.0
    assert res.status == "optimal" and res.objective == pytest.approx(1.0, abs=1e-6)
    assert np.allclose(z.value, [0.0, 1.0])
    for cores, stall in ((1, None), (2, 5.0)):
        monkeypatch.setattr(hm, "_usable_cores", lambda cores=cores: cores)
        seen.clear()
        res = solve_milp(prob, time_limit_s=5.0, mip_rel_gap=0.0, mip_abs_gap=0.0, rounding=rounding,
                         stall_s=stall, beside_search=lambda: seen.append(1))
        assert not seen and "beside_search" not in res.info
        assert res.objective == pytest.approx(1.0, abs=1e-6)


def test_an_exception_beside_the_search_is_raised_after_highs_ends():
    prob, z = _two_choices()

    def rounding(value):
        return {z: np.array([1.0, 0.0])}

    def fails():
        raise RuntimeError("stage 2 broke")

    with pytest.raises(RuntimeError, match="stage 2 broke"):
        solve_milp(prob, time_limit_s=5.0, mip_rel_gap=0.0, mip_abs_gap=0.0, rounding=rounding, beside_search=fails)


def test_a_forked_child_gets_its_own_threads_for_the_lps():
    """A child forked after the parent used the side threads has none of them: it makes its own
    pool (the parent's would queue its LPs forever)."""
    import multiprocessing

    import planner.highs_milp as hm

    parent_pool = hm._side_pool()
    assert parent_pool.submit(lambda: 1).result() == 1
    ctx = multiprocessing.get_context("fork")
    with ctx.Pool(1) as pool:
        assert pool.apply_async(_child_uses_side_pool).get(timeout=60) == (True, 2)
    assert hm._side_pool() is parent_pool


def _child_uses_side_pool():
    import planner.highs_milp as hm

    fresh = hm._SIDE_POOL is None
    return fresh, hm._side_pool().submit(lambda: 2).result(timeout=30)


@pytest.mark.parametrize("stop", [True, False])
def test_the_search_stops_when_the_work_beside_it_ends(monkeypatch, stop):
    """Exp. 4 walk: HiGHS cannot prove its start within a 20 s improvement cap. With
    ``stop_with_beside`` the search ends once ``beside_search`` has returned (0.3 s of work), with
    the incumbent; without it, it runs to the cap (here 1 s, to keep the test short)."""
    import planner.highs_milp as hm

    monkeypatch.setattr(hm, "_usable_cores", lambda: 2)
    problem, model = _milp("exp4_uneven", "walk")
    ended = []

    def work():
        time.sleep(0.3)
        ended.append(time.perf_counter())
        return "stage 2"

    res = solve_milp(model.problem, time_limit_s=30.0, mip_rel_gap=0.0, mip_abs_gap=0.0,
                     rounding=mip_start(model.ctx), improve_limit_s=20.0 if stop else 1.0,
                     beside_search=work, stop_with_beside=stop)
    assert res.info["beside_search"] == "stage 2" and len(ended) == 1
    assert res.status == ("stopped_with_beside" if stop else "improve_limit"), res
    if stop:
        assert res.solve_s < 10.0  # stopped, far below the 20 s cap
    else:
        assert res.solve_s >= 1.0 - 0.05  # the cap, not the work beside, ended it
    assert np.isfinite(res.start_objective) and res.objective <= res.start_objective + 1e-6
    assert res.objective == pytest.approx(float(model.problem.value), abs=1e-9)
