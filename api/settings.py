"""Service settings, read from ``GAITPLAN_*`` environment variables.

Every setting has a default that suits a robot's onboard computer; ``gaitplan
serve --host --port --workers --db`` overrides the matching variables. Times
are seconds, sizes bytes. A malformed value is refused at start-up with an
:class:`~planner.errors.InvalidInputError` naming the variable (the CLI turns
it into exit code 2), not silently replaced by the default.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

from planner.errors import InvalidInputError


def _default_workers() -> int:
    return max(1, (os.cpu_count() or 2) - 1)


def _default_db_path(env: Mapping[str, str]) -> str:
    state = env.get("XDG_STATE_HOME")
    if not state:
        try:
            state = str(Path.home() / ".local" / "state")
        except RuntimeError:  # no home directory (a container's numeric user): the working directory
            state = "."
    return str(Path(state) / "gaitplan" / "jobs.sqlite3")


@dataclass(frozen=True)
class Settings:
    """What the service may do. The environment variable of each field is its name
    upper-cased with a ``GAITPLAN_`` prefix (``workers`` -> ``GAITPLAN_WORKERS``).

    Attributes:
        host, port: address uvicorn listens on.
        workers: solver worker processes (each solves one problem at a time).
        queue_size: synchronous ``POST /v1/plans`` requests that may wait for a worker
            beyond the ``workers`` running ones; more get 503 with Retry-After.
        job_queue_size: jobs that may be queued (accepted, not yet running); more get 503.
        db: SQLite file of the durable jobs (its folder is created); default
            ``$XDG_STATE_HOME/gaitplan/jobs.sqlite3`` (``~/.local/state/...``).
        default_time_limit_s: MILP time limit when a request gives none.
        max_time_limit_s: cap on a request's ``options.time_limit_s``.
        solve_grace_s: a solve still running ``time_limit_s + solve_grace_s`` after it
            started is stopped (its worker replaced): model building, the conic stage
            and the verifier come on top of the MILP limit.
        max_body_bytes: larger request bodies get 413.
        max_surfaces: most surfaces in an inline terrain.
        max_vertices: most vertices of one inline surface.
        retry_after_s: smallest Retry-After sent with a 503 (the service estimates
            more from recent solve times when the queue is long).
        log_level: DEBUG, INFO, WARNING or ERROR.
        api_keys_file: file of API keys (one a line, # comments); when set, ``/v1/...`` and
            ``/metrics`` need ``Authorization: Bearer <key>`` (see ``api.auth``). Empty: no
            authentication (the server says so at start-up).
        job_ttl_s: finished jobs older than this (since they finished) are deleted; default 7 days.
        max_jobs: most jobs kept in the database; beyond it the oldest finished ones are deleted
            (queued and running jobs never are).
    """

    host: str = "127.0.0.1"
    port: int = 8000
    workers: int = 1
    queue_size: int = 4
    job_queue_size: int = 100
    db: str = ""
    default_time_limit_s: float = 30.0
    max_time_limit_s: float = 120.0
    solve_grace_s: float = 60.0
    max_body_bytes: int = 1_000_000
    max_surfaces: int = 256
    max_vertices: int = 64
    retry_after_s: int = 2
    log_level: str = "INFO"
    api_keys_file: str = ""
    job_ttl_s: float = 7 * 24 * 3600.0
    max_jobs: int = 10_000

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None, **overrides: Any) -> Settings:
        """Settings from ``env`` (default ``os.environ``), then ``overrides`` (None = keep)."""
        env = os.environ if env is None else env
        values: dict[str, Any] = {"workers": _default_workers()}
        if not env.get("GAITPLAN_DB", "").strip() and not overrides.get("db"):
            values["db"] = _default_db_path(env)
        for f in fields(cls):
            var = f"GAITPLAN_{f.name.upper()}"
            if var in env and env[var].strip() != "":
                values[f.name] = _parse(var, env[var].strip(), type(getattr(cls(), f.name)))
        for name, value in overrides.items():
            if value is not None:
                values[name] = value
        settings = replace(cls(), **values)
        settings.check()
        return settings

    def check(self) -> None:
        """Refuse settings the service cannot run with (InvalidInputError naming the variable)."""
        def bad(name: str, why: str) -> None:
            raise InvalidInputError("environment", f"GAITPLAN_{name.upper()}", why)

        for name in ("workers", "max_body_bytes", "max_surfaces", "max_vertices", "max_jobs"):
            if getattr(self, name) < 1:
                bad(name, f"must be at least 1, got {getattr(self, name)}")
        for name in ("queue_size", "job_queue_size", "retry_after_s"):
            if getattr(self, name) < 0:
                bad(name, f"must be 0 or more, got {getattr(self, name)}")
        if not 0 <= self.port <= 65535:
            bad("port", f"must be in 0..65535, got {self.port}")
        for name in ("default_time_limit_s", "max_time_limit_s", "solve_grace_s", "job_ttl_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                bad(name, f"must be a positive number of seconds, got {v}")
        if self.default_time_limit_s > self.max_time_limit_s:
            bad("default_time_limit_s", f"{self.default_time_limit_s} s is over GAITPLAN_MAX_TIME_LIMIT_S "
                f"({self.max_time_limit_s} s)")
        if self.max_vertices < 3:
            bad("max_vertices", "must be at least 3 (a surface is a polygon)")
        if self.log_level.upper() not in ("DEBUG", "INFO", "WARNING", "ERROR"):
            bad("log_level", f"must be DEBUG, INFO, WARNING or ERROR, got {self.log_level!r}")
        if not self.db:
            bad("db", "must be a file path")


def _parse(var: str, text: str, kind: type) -> Any:
    try:
        if kind is int:
            return int(text)
        if kind is float:
            value = float(text)
            if not math.isfinite(value):
                raise ValueError(text)
            return value
    except ValueError:
        raise InvalidInputError("environment", var, f"expected a{'n integer' if kind is int else ' number'}, "
                                f"got {text!r}") from None
    return text
