"""gaitplan's HTTP planning service (``gaitplan serve``): FastAPI routes, worker pool, durable jobs,
API keys (``api.auth``), Prometheus metrics (``api.metrics``), and a Python client (``api.client``).

No planning logic lives here: requests become :func:`planner.problem.make_problem`
calls, solved by :func:`planner.solve.plan` in worker processes. Start with
:func:`api.app.create_app` and the README's "HTTP service".
"""
