"""API keys: ``Authorization: Bearer <key>`` on ``/v1/...`` and ``/metrics`` when
``GAITPLAN_API_KEYS_FILE`` names a file of keys.

The file holds one key a line; blank lines and lines starting with ``#`` are
comments, so a key can carry its owner's name on the line above. A key is at
least 16 characters without blanks (``openssl rand -hex 32`` makes a good
one). The file is read at start-up (a missing, unreadable or keyless file
stops the server with exit code 2) and read again when it changes, so keys
can be added or revoked without a restart; a change that makes it unusable
keeps the keys loaded before and logs an error.

A request's key is compared with every key, each in constant time
(:func:`hmac.compare_digest` on SHA-256 digests, all of them, also after a
match), so the time taken says nothing about how much of a key was right.
Keys are never logged: the access log names the key that made a request by
its id, the first 12 hex digits of its SHA-256 (:func:`key_id`), which the
operator can compute from the file (``gaitplan serve`` logs the ids it
loaded). ``/healthz``, ``/readyz``, ``/docs``, ``/openapi.json`` and the
``/problems/...`` pages stay open.
"""

from __future__ import annotations

import hashlib
import hmac
import logging
import os
import threading
from dataclasses import dataclass
from pathlib import Path

from planner.errors import InvalidInputError

log = logging.getLogger("gaitplan.api.auth")

MIN_KEY_LENGTH = 16
ENV_VAR = "GAITPLAN_API_KEYS_FILE"
PROTECTED_PREFIXES = ("/v1/",)
PROTECTED_PATHS = ("/metrics",)
REALM = "gaitplan"


def key_id(key: str) -> str:
    """The id of a key in logs: the first 12 hex digits of its SHA-256 (the key itself is never logged)."""
    return hashlib.sha256(key.encode()).hexdigest()[:12]


def parse_keys(text: str, source: str) -> list[str]:
    """The keys of a keys file's text (InvalidInputError naming the line; the key is never quoted)."""
    keys: list[str] = []
    for n, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if any(c.isspace() for c in line):
            raise InvalidInputError(source, f"line {n}", "a key must not contain blanks (one key a line; "
                                    "comments on their own line, starting with #)")
        if len(line) < MIN_KEY_LENGTH:
            raise InvalidInputError(source, f"line {n}", f"a key must have at least {MIN_KEY_LENGTH} characters, "
                                    f"this one has {len(line)} (e.g. openssl rand -hex 32)")
        if not line.isascii() or not line.isprintable():
            raise InvalidInputError(source, f"line {n}", "a key must be printable ASCII")
        keys.append(line)
    if not keys:
        raise InvalidInputError(source, ENV_VAR, "the file holds no key (one key a line; # starts a comment)")
    return keys


def _read(path: Path) -> list[str]:
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        why = getattr(exc, "strerror", None) or str(exc)
        raise InvalidInputError(str(path), ENV_VAR, f"cannot read the API keys file: {why}") from None
    return parse_keys(text, str(path))


@dataclass(frozen=True)
class Verdict:
    """The result of checking a request: ``ok``, and the key's id, or why not (``missing``, ``invalid``)."""

    ok: bool
    key_id: str = ""
    reason: str = ""


class ApiKeys:
    """The keys of one file, reloaded when the file changes."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self._lock = threading.Lock()
        self._digests: list[tuple[bytes, str]] = []
        self._stamp: tuple[int, int, int] | None = None
        self._load(initial=True)

    @property
    def ids(self) -> list[str]:
        return [i for _, i in self._digests]

    def _file_stamp(self) -> tuple[int, int, int] | None:
        try:
            st = self.path.stat()
        except OSError:
            return None
        return (st.st_mtime_ns, st.st_size, st.st_ino)

    def _load(self, initial: bool = False) -> None:
        stamp = self._file_stamp()
        try:
            keys = _read(self.path)
        except InvalidInputError as exc:
            if initial:
                raise
            log.error("API keys file not reloaded, the keys loaded before stay in force",
                      extra={"file": str(self.path), "reason": str(exc)})
            self._stamp = stamp
            return
        self._digests = [(hashlib.sha256(k.encode()).digest(), key_id(k)) for k in keys]
        self._stamp = stamp
        if not initial:
            log.info("API keys reloaded", extra={"file": str(self.path), "keys": len(keys), "key_ids": self.ids})

    def _maybe_reload(self) -> None:
        if self._file_stamp() != self._stamp:
            with self._lock:
                if self._file_stamp() != self._stamp:
                    self._load()

    def check(self, authorization: str | None) -> Verdict:
        """Check an ``Authorization`` header value."""
        self._maybe_reload()
        if not authorization:
            return Verdict(False, reason="missing")
        scheme, _, token = authorization.strip().partition(" ")
        token = token.strip()
        if scheme.lower() != "bearer" or not token:
            return Verdict(False, reason="missing")
        given = hashlib.sha256(token.encode("utf-8", "surrogateescape")).digest()
        found = ""
        for digest, ident in self._digests:  # every key, also after a match: constant time
            if hmac.compare_digest(given, digest):
                found = ident
        return Verdict(True, key_id=found) if found else Verdict(False, reason="invalid")


def is_protected(path: str) -> bool:
    return path.startswith(PROTECTED_PREFIXES) or path in PROTECTED_PATHS


def challenge(reason: str) -> str:
    """The ``WWW-Authenticate`` value of a 401 (RFC 6750)."""
    if reason == "invalid":
        return f'Bearer realm="{REALM}", error="invalid_token", error_description="unknown API key"'
    return f'Bearer realm="{REALM}"'
