"""Every bundled terrain, for HyQ and Go1, walking and trotting.

Each case either plans, passes the verifier and the model-independent checks of
``tests/plan_checks.py``, or, where the robot cannot do it, comes back
``infeasible`` with a reason. The infeasible cases and why are listed below;
everything else must plan.
"""

from __future__ import annotations

import re

import pytest
from plan_checks import check_plan

from planner.guide import find_guide
from planner.problem import make_problem
from planner.robot import load_robot
from planner.solve import plan
from planner.terrain import bundled_terrains, load_terrain

# (terrain, robot) -> (why no plan exists, a pattern the answer's message must match: the limit, named
# with its numbers). Reach from the URDF (the reach polytopes: vertical chord through the nominal foot
# HyQ 0.33 m, Go1 0.22 m, less the swing's 3 cm clearance over the higher foothold).
OUT_OF_REACH = {
    ("stairs_30cm", "hyq"): ("0.30 m risers against 0.30 m of vertical reach less the clearance (29.6 cm)",
                             r"a 30\.0 cm riser is more than the 29\.6 cm hyq climbs"),
    ("stairs_20cm", "go1"): ("0.20 m risers against 0.22 m of vertical reach less the clearance (19.3 cm)",
                             r"a 20\.0 cm riser is more than the 19\.3 cm go1 climbs"),
    ("stairs_30cm", "go1"): ("0.30 m risers against 0.22 m of vertical reach",
                             r"a 30\.0 cm riser is more than the 19\.3 cm go1 climbs"),
}

# (terrain, robot, gait) -> options: Go1's walk over exp2_gap_and_step (small deviation bounds for its
# 26 cm gap) has no MIP start at the 40 footsteps the distance suggests, and HiGHS takes about 22 s of
# its own search (30.2 s in all, the default 30 s limit, on the development machine): a slower
# machine gets the time it needs
SLOW_MILP = {("exp2_gap_and_step", "go1", "walk"): {"time_limit_s": 120.0}}

# Long courses and routes that are not a straight line are planned in windows along the guide
# (tests/test_long_course.py plans them); here their guide is checked.
LONG_COURSES = {
    "long_course": "long course: planned in windows along the guide (tests/test_long_course.py)",
    "detour": "a hole on the straight line: planned in windows along the guide (tests/test_long_course.py)",
}

CASES = [(t, r, g) for t in bundled_terrains() if t not in LONG_COURSES for r in ("hyq", "go1")
         for g in ("walk", "trot")]


@pytest.mark.parametrize(("terrain", "robot", "gait"), CASES, ids=["-".join(c) for c in CASES])
def test_bundled_terrain_plans(terrain: str, robot: str, gait: str) -> None:
    p = plan(make_problem(terrain, robot, gait=gait, **SLOW_MILP.get((terrain, robot, gait), {})))
    if (terrain, robot) in OUT_OF_REACH:
        why, pattern = OUT_OF_REACH[(terrain, robot)]
        assert p.status == "infeasible", f"expected no plan ({why}), got {p.status}"
        assert re.search(pattern, p.message), p.message
        # no motion, or the stage-1 motion for inspection, which fails verification
        assert p.trajectory is None or (p.stats.get("stage") == "milp" and not p.verification.passed)
        return
    assert p.status in ("optimal", "feasible"), p.message
    assert p.verification is not None and p.verification.passed, [
        (c.name, c.worst, c.detail) for c in p.verification.checks if not c.passed]
    assert check_plan(p, terrain) == []
    # rotation: the model's angular-momentum rate matches Σ (p − r) × λ (seed 003, eq. 9), stated bound
    mgh = p.total_mass_kg * 9.81 * load_robot(robot).com_height_m
    assert p.stats["angular_residual_max_nm"] <= 2e-3 * mgh


@pytest.mark.parametrize("terrain", sorted(LONG_COURSES))
def test_long_course_has_a_guide(terrain: str) -> None:
    """The guide the windows follow finds a route on each."""
    t = load_terrain(terrain)
    assert t.task is not None and t.task.start is not None and t.task.goal is not None
    g = find_guide(t, t.task.robot or "hyq", t.task.start, t.task.goal)
    assert g.length_m >= 3.0 and all(all(leg for leg in pose) for pose in g.surfaces)
    assert g.com_m[-1, :2] == pytest.approx(t.task.goal.xy, abs=1e-9)
