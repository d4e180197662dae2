"""Durable jobs in SQLite: one row per accepted job, its request, state and result.

The database is the record of what the service accepted: a job row is
committed (WAL journal, ``synchronous=FULL``) before ``POST /v1/jobs`` answers
202, and every state change is a guarded ``UPDATE`` (``... WHERE state IN
(...)``), so a job finishes at most once even when a cancel races its result.
At start-up :meth:`JobStore.recover` puts jobs left ``running`` by a killed
server back to ``queued``; their attempts count goes on.

A lock file beside the database (``<db>.lock``, ``flock``) keeps a second
server off the same database: two would run each other's jobs.

Methods are blocking; the job service calls them from one dedicated thread,
which also keeps their order.
"""

from __future__ import annotations

import contextlib
import json
import os
import sqlite3
import threading
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

from planner.errors import InvalidInputError

_SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    seq          INTEGER PRIMARY KEY AUTOINCREMENT,
    id           TEXT NOT NULL UNIQUE,
    state        TEXT NOT NULL CHECK (state IN ('queued', 'running', 'done', 'failed', 'cancelled')),
    payload      TEXT NOT NULL,
    time_limit_s REAL NOT NULL,
    deadline_s   REAL NOT NULL,
    request_id   TEXT,
    created_at   TEXT NOT NULL,
    started_at   TEXT,
    finished_at  TEXT,
    attempts     INTEGER NOT NULL DEFAULT 0,
    plan         TEXT,
    error        TEXT
);
CREATE INDEX IF NOT EXISTS jobs_by_state ON jobs (state, seq);
CREATE INDEX IF NOT EXISTS jobs_by_finish ON jobs (finished_at);
"""
SCHEMA_VERSION = 1
FINISHED = ("done", "failed", "cancelled")
_WAL_LIMIT_BYTES = 4 * 1024 * 1024  # the write-ahead log is truncated to this after a checkpoint
_INCREMENTAL = 2  # PRAGMA auto_vacuum value


def now_rfc3339() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


class JobStore:
    """The jobs table of one SQLite file (created with its folder if missing)."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._lock_fh = open(f"{self.path}.lock", "a+")  # noqa: SIM115 (held for the store's life)
        except OSError as exc:
            raise InvalidInputError(str(self.path), "GAITPLAN_DB", f"cannot create the job database: "
                                    f"{exc.strerror or exc}") from None
        try:
            import fcntl

            fcntl.flock(self._lock_fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except ImportError:  # not POSIX: no lock
            pass
        except OSError:
            self._lock_fh.close()
            raise InvalidInputError(str(self.path), "GAITPLAN_DB", "the job database is in use by another gaitplan "
                                    "server (its .lock file is held); give each server its own database") from None
        try:
            self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None, timeout=10)
            self._db.row_factory = sqlite3.Row
            self._space_reclaimed()
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute(f"PRAGMA journal_size_limit = {_WAL_LIMIT_BYTES}")
            self._db.execute("PRAGMA synchronous=FULL")
            self._db.executescript(_SCHEMA)
            version = self._db.execute("PRAGMA user_version").fetchone()[0]
            if version not in (0, SCHEMA_VERSION):
                raise InvalidInputError(str(self.path), "GAITPLAN_DB", f"job database schema {version} is newer "
                                        f"than this gaitplan's ({SCHEMA_VERSION})")
            self._db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
        except sqlite3.Error as exc:
            self._lock_fh.close()
            raise InvalidInputError(str(self.path), "GAITPLAN_DB", f"not a usable SQLite database: {exc}") from None
        self._mutex = threading.Lock()

    def _space_reclaimed(self) -> None:
        """Make the file give deleted rows' pages back (``auto_vacuum = INCREMENTAL``).

        A new database gets it before its first table; an older one without it is
        converted once, by a VACUUM (this server holds the lock file, so nobody else
        is using the file).
        """
        if int(self._db.execute("PRAGMA auto_vacuum").fetchone()[0]) == _INCREMENTAL:
            return
        has_tables = self._db.execute("SELECT COUNT(*) FROM sqlite_master").fetchone()[0] > 0
        self._db.execute(f"PRAGMA auto_vacuum = {_INCREMENTAL}")
        if has_tables:
            self._db.execute("VACUUM")

    def close(self) -> None:
        with self._mutex:
            with contextlib.suppress(sqlite3.Error):
                self._db.close()
            self._lock_fh.close()

    def ping(self) -> str:
        try:
            with self._mutex:
                self._db.execute("SELECT 1").fetchone()
            return "ok"
        except sqlite3.Error as exc:
            return f"error: {exc}"

    # ---------------------------------------------------------------- writes
    def insert(self, job_id: str, payload: dict[str, Any], time_limit_s: float, deadline_s: float,
               request_id: str) -> dict[str, Any]:
        with self._mutex:
            self._db.execute(
                "INSERT INTO jobs (id, state, payload, time_limit_s, deadline_s, request_id, created_at) "
                "VALUES (?, 'queued', ?, ?, ?, ?, ?)",
                (job_id, json.dumps(payload, allow_nan=False), time_limit_s, deadline_s, request_id,
                 now_rfc3339()))
        job = self.get(job_id)
        assert job is not None
        return job

    def mark_running(self, job_id: str) -> bool:
        with self._mutex:
            cur = self._db.execute(
                "UPDATE jobs SET state = 'running', started_at = ?, attempts = attempts + 1 "
                "WHERE id = ? AND state IN ('queued', 'running')", (now_rfc3339(), job_id))
        return cur.rowcount == 1

    def finish(self, job_id: str, state: str, plan_json: str | None = None,
               error: dict[str, Any] | None = None) -> bool:
        """Record the result once (``plan_json``: the plan contract as JSON text); only a queued or
        running job can finish."""
        assert state in FINISHED
        with self._mutex:
            cur = self._db.execute(
                "UPDATE jobs SET state = ?, finished_at = ?, plan = ?, error = ? "
                "WHERE id = ? AND state IN ('queued', 'running')",
                (state, now_rfc3339(), plan_json,
                 None if error is None else json.dumps(error, allow_nan=False), job_id))
        return cur.rowcount == 1

    def recover(self) -> list[dict[str, Any]]:
        """Jobs a previous server left unfinished, oldest first, all back to ``queued``."""
        with self._mutex:
            self._db.execute("UPDATE jobs SET state = 'queued' WHERE state = 'running'")
            rows = self._db.execute("SELECT * FROM jobs WHERE state = 'queued' ORDER BY seq").fetchall()
        return [self._row(r, with_result=False) for r in rows]

    def prune(self, ttl_s: float, max_jobs: int, now: datetime | None = None) -> dict[str, int]:
        """Delete finished jobs (done, failed, cancelled) past the retention: those that finished more
        than ``ttl_s`` seconds before ``now``, then, while more than ``max_jobs`` jobs are stored, the
        oldest finished ones (by finish time). Queued and running jobs are never deleted (they may keep
        the count over ``max_jobs``). The freed pages go back to the file system. Returns the number
        deleted by reason (``ttl``, ``max_jobs``)."""
        cutoff = ((now or datetime.now(UTC)) - timedelta(seconds=ttl_s)).isoformat(timespec="milliseconds")
        cutoff = cutoff.replace("+00:00", "Z")
        finished = ", ".join(f"'{s}'" for s in FINISHED)
        with self._mutex:
            expired = self._db.execute(
                f"DELETE FROM jobs WHERE state IN ({finished}) AND finished_at < ?", (cutoff,)).rowcount
            total = int(self._db.execute("SELECT COUNT(*) FROM jobs").fetchone()[0])
            over = 0
            if total > max_jobs:
                over = self._db.execute(
                    f"DELETE FROM jobs WHERE seq IN (SELECT seq FROM jobs WHERE state IN ({finished}) "
                    "ORDER BY finished_at, seq LIMIT ?)", (total - max_jobs,)).rowcount
            if expired or over:
                self._db.execute("PRAGMA incremental_vacuum")
                self._db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        return {"ttl": max(0, expired), "max_jobs": max(0, over)}

    def size_bytes(self) -> int:
        """The database file and its write-ahead log, bytes."""
        total = 0
        for suffix in ("", "-wal"):
            with contextlib.suppress(OSError):
                total += os.stat(f"{self.path}{suffix}").st_size
        return total

    # ---------------------------------------------------------------- reads
    def counts(self) -> dict[str, int]:
        """Jobs by state."""
        with self._mutex:
            rows = self._db.execute("SELECT state, COUNT(*) FROM jobs GROUP BY state").fetchall()
        return {str(r[0]): int(r[1]) for r in rows}

    def get(self, job_id: str, with_result: bool = True) -> dict[str, Any] | None:
        with self._mutex:
            row = self._db.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone()
        return None if row is None else self._row(row, with_result)

    def count(self, state: str) -> int:
        with self._mutex:
            return int(self._db.execute("SELECT COUNT(*) FROM jobs WHERE state = ?", (state,)).fetchone()[0])

    @staticmethod
    def _row(row: sqlite3.Row, with_result: bool) -> dict[str, Any]:
        out = {k: row[k] for k in row.keys() if k not in ("plan", "error", "payload")}
        out["payload"] = json.loads(row["payload"])
        if with_result:
            out["plan"] = None if row["plan"] is None else json.loads(row["plan"])
            out["error"] = None if row["error"] is None else json.loads(row["error"])
        return out
