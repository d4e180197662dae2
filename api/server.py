"""``gaitplan serve``: run the HTTP service with uvicorn (one process, its own solver workers).

One uvicorn process only: the solver parallelism is the worker pool
(``--workers``), and the job database belongs to one server at a time.
"""

from __future__ import annotations

from typing import Any

from .settings import Settings


def serve(host: str | None = None, port: int | None = None, workers: int | None = None, db: str | None = None,
          **overrides: Any) -> int:
    """Serve until SIGINT/SIGTERM; arguments override the ``GAITPLAN_*`` variables. Returns 0."""
    import uvicorn

    from .app import create_app
    from .logs import configure_logging

    settings = Settings.from_env(host=host, port=port, workers=workers, db=db, **overrides)
    configure_logging(settings.log_level)
    from .store import JobStore

    JobStore(settings.db).close()  # refuse a bad or busy database now, with exit code 2, not in the lifespan
    uvicorn.run(create_app(settings), host=settings.host, port=settings.port, log_config=None,
                access_log=False, lifespan="on", timeout_graceful_shutdown=10, server_header=False)
    return 0
