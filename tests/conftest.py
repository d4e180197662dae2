"""Test tiers: ``make test`` runs everything (what CI runs); ``make test-fast`` leaves out the tests
marked ``slow`` (``pytest -m "not slow"``), for the edit loop.

What is slow is listed here, in one place, rather than in each module: the terrain matrix, the
Docker install, schemathesis, the subprocess servers' concurrency and durability tests, the
benchmark smoke test, the Dask cluster and the longest single plans. The fast tier still plans
(both stages: tests/test_solve.py, tests/test_cli.py, tests/test_batch.py), answers HTTP (the app
with real worker processes, tests/test_api.py, and a real ``gaitplan serve`` with the Python
client, tests/test_api_production.py) and exports. Tests may also carry ``@pytest.mark.slow``
themselves.
"""

from __future__ import annotations

import pytest

SLOW_MODULES = frozenset({
    "test_planner_terrains.py",  # every bundled terrain x robot x gait: minutes
    "test_long_course.py",  # courses planned window by window along their guide
    "test_api_docker.py",  # the Dockerfile's install steps in a fresh virtual environment
    "test_api_schema.py",  # schemathesis against a served app
    "test_api_server.py",  # concurrency and SIGKILL durability of gaitplan serve
    "test_bench.py",  # the benchmark harness
    "test_dask_batch.py",  # a Dask scheduler and workers
    "test_simulate.py",  # physics rollouts of whole plans
    "test_simulate_api.py",  # a rollout as a job of a served app
})
SLOW_TESTS = frozenset({
    "test_solve.py::test_free_gait_finds_the_only_feasible_gait",  # a free-gait search of several seconds
    # generated stairs, ramp and turn variants (the module's other tests stay fast)
    "test_body_orientation.py::test_variant_plans_verify",
    "test_body_orientation.py::test_stairs_variant_pitches_nose_up_and_clears_the_risers",
    "test_body_orientation.py::test_turn_plan_carries_the_rotation_in_its_angular_momentum",
    "test_body_orientation.py::test_verifier_uses_the_full_orientation",
    "test_body_orientation.py::test_verifier_catches_a_swing_through_a_riser",
    "test_body_orientation.py::test_plan_json_round_trip_keeps_orientation",
})


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        name = item.path.name
        if name in SLOW_MODULES or f"{name}::{getattr(item, 'originalname', item.name)}" in SLOW_TESTS:
            item.add_marker(pytest.mark.slow)


@pytest.fixture(scope="session")
def trot():  # type: ignore[no-untyped-def]
    """HyQ trotting on the bundled flat terrain, planned once for the session (verified); the
    previous plan of the replan tests."""
    from planner.problem import make_problem
    from planner.solve import plan

    p = plan(make_problem("flat", "hyq", gait="trot"))
    assert p.status in ("optimal", "feasible") and p.verification.passed, p.message
    return p
