"""Exceptions raised by gaitplan, each saying what went wrong and where.

Every error a user can cause derives from :class:`GaitplanError`; the CLI turns
:class:`InvalidInputError` into exit code 2 with its one-line message.
"""

from __future__ import annotations


class GaitplanError(Exception):
    """Base class of every error gaitplan raises on purpose."""


class InvalidInputError(GaitplanError):
    """Input (a file, a field, an argument) that cannot be used.

    The message reads ``<source>: <field>: <reason>`` so a user can find the
    offending file and field without a traceback.

    Attributes:
        source: file path or other origin of the input ("<request>", "<dict>").
        field: JSON path or argument name, e.g. ``surfaces[2] (id 'step')``.
        reason: what is wrong and, where possible, what to do.
    """

    def __init__(self, source: str, field: str, reason: str) -> None:
        self.source = source
        self.field = field
        self.reason = reason
        parts = [p for p in (source, field, reason) if p]
        super().__init__(": ".join(parts))


class TerrainError(InvalidInputError):
    """A terrain file or surface that fails validation."""


class RobotError(InvalidInputError):
    """A robot name, robot file or URDF that cannot be loaded."""


class PlanFileError(InvalidInputError):
    """A plan JSON file that does not follow the plan contract."""
