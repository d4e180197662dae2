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


class GuideFileError(InvalidInputError):
    """A guide JSON file that does not follow the guide contract (:mod:`planner.guide`)."""


class GuideInfeasibleError(GaitplanError):
    """No guide path exists: some region between start and goal fails the reachability condition.

    Not an input error: the terrain, robot and poses are valid, but no sequence of
    root poses joins start and goal with the body clear of the terrain and every
    leg's reach polytope touching a surface.

    Attributes:
        reason: one sentence naming the region (and the legs or the surface) that blocks.
        where_xy: (x, y) of that region in metres, or None.
        legs: the legs that reach no surface there (may be empty, e.g. a body collision).
        kind: ``"start"``, ``"goal"`` (that pose itself fails) or ``"route"`` (no path between them).
    """

    def __init__(self, reason: str, where_xy: tuple[float, float] | None = None,
                 legs: tuple[str, ...] = (), kind: str = "route") -> None:
        self.reason = reason
        self.where_xy = where_xy
        self.legs = legs
        self.kind = kind
        super().__init__(reason)
