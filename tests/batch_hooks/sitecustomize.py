"""Test-only crash hook for tests/test_batch.py (not part of gaitplan).

When this folder is on PYTHONPATH and GAITPLAN_TEST_CRASH is set, e.g.
``crash_exit:exit,crash_segv:segv``, every new Python process wraps
``planner.solve.plan`` so that planning the terrain named ``crash_exit`` ends
the process with ``os._exit(3)`` and ``crash_segv`` kills it with SIGSEGV: a
worker that dies without a word, as one hit by a solver segfault or the OOM
killer would. ``hang`` sleeps (a plan that never ends, until its process is
killed); the name ``*`` stands for every terrain.
"""

import os

_SPEC = os.environ.get("GAITPLAN_TEST_CRASH", "")

if _SPEC:
    import signal

    import planner.solve as _solve

    _MODES = dict(item.split(":", 1) for item in _SPEC.split(",") if ":" in item)
    _real_plan = _solve.plan

    def _crashing_plan(problem):  # type: ignore[no-untyped-def]
        mode = _MODES.get(problem.terrain.name, _MODES.get("*"))
        if mode == "hang":
            import time

            time.sleep(3600)
        if mode == "exit":
            os._exit(3)
        if mode == "segv":
            os.kill(os.getpid(), signal.SIGSEGV)
        return _real_plan(problem)

    _solve.plan = _crashing_plan
