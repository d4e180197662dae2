"""Terrain files: validated convex planar surfaces a foot may stand on.

A terrain is a set of convex planar polygons ("surfaces") plus an optional task
(robot, gait, start and goal poses). This module reads the terrain contract
(``schema_version`` "1", see the README and the design notes), refuses anything
the planner could not use with a :class:`~planner.errors.TerrainError` whose
message reads ``<file>: <JSON field>: <reason>``, and precomputes what the
mixed-integer program needs for each surface:

* the plane ``normal @ x == offset`` (unit normal with n_z > 0),
* the half-space form ``A @ x <= b``: one unit outward edge normal per edge,
  lying in the plane (so ``A @ normal == 0``),
* an inset polygon shrunk by a safety margin ``inset_m`` (metres, measured in
  the plane) in the same form, or ``None`` when the margin swallows it,
* the area (m^2) and the centroid.

Geometry checks (area, simplicity, convexity, orientation) run in each plane's
own 2-D coordinates: an orthonormal basis (u, v) of the plane with
u x v = normal, so an inclined surface is checked like a horizontal one.
Lengths are metres, angles radians, unless a name says otherwise.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from shapely.geometry import LinearRing, LineString, MultiPoint, Polygon
from shapely.geometry.polygon import orient

from planner.errors import TerrainError

FloatArray = npt.NDArray[np.float64]

MAX_FILE_BYTES: int = 5_000_000
"""Terrain files larger than this (bytes) are refused without being parsed."""

PLANARITY_TOL_M: float = 1e-3
"""Largest distance (m) of a vertex from its surface's best-fit plane."""

DEFAULT_INSET_M: float = 0.03
"""Safety margin (m): the inset polygon is the surface shrunk by this much."""

SCHEMA_VERSION = "1"
"""The terrain contract version this module reads and writes."""

_GAITS = ("walk", "trot", "free")
_MIN_AREA_M2 = 1e-6  # a surface smaller than this is "zero area"
_DUPLICATE_TOL_M = 1e-6  # two vertices closer than this are "the same point"
_CONVEXITY_TOL_M = 1e-6  # a corner may sit this far on the wrong side of its neighbours' chord
_NORMAL_TOL_RAD = 1e-2  # a given normal may differ this much from the best-fit plane's
_MIN_NORMAL_Z = 1e-9  # n_z at or below this is a wall (or worse)
_MAX_COORD_M = 1e6  # larger coordinates are refused as nonsense
_MAX_FRICTION = 2.0
_MIN_INSET_AREA_M2 = 1e-12  # an inset polygon smaller than this counts as empty
_NEGLIGIBLE_INSET_M = 1e-9  # smaller insets keep the polygon as it is


# --------------------------------------------------------------------------- data types


@dataclass(frozen=True, eq=False)
class Surface:
    """One convex planar polygon a foot may stand on (arrays are read-only).

    Attributes:
        id: unique name within its terrain.
        vertices: (n, 3) metres, counter-clockwise seen from the normal side, no
            repeated closing vertex; as given in the file (planar within
            ``PLANARITY_TOL_M``).
        normal: (3,) unit normal pointing away from the ground (n_z > 0): the
            file's normal (normalized) or, when absent, Newell's normal of the
            vertices.
        offset: metres; the plane is ``normal @ x == offset``.
        friction: Coulomb friction coefficient, in (0, 2].
        A: (n, 3) one row per edge (edge k runs from vertex k to k+1): the unit
            outward edge normal, lying in the plane.
        b: (n,) metres; ``A @ x <= b`` for every point x of the polygon.
        inset_m: safety margin (m) used for the inset polygon.
        inset_vertices: (m, 3) the polygon shrunk by ``inset_m`` in its plane,
            counter-clockwise; ``None`` when the shrunk polygon is empty.
        inset_A: (m, 3) H-rep rows of the inset polygon, or ``None``.
        inset_b: (m,) metres, or ``None``.
        area_m2: polygon area (m^2).
        centroid: (3,) area centroid (m), on the plane.
    """

    id: str
    vertices: FloatArray
    normal: FloatArray
    offset: float
    friction: float
    A: FloatArray
    b: FloatArray
    inset_m: float
    inset_vertices: FloatArray | None
    inset_A: FloatArray | None
    inset_b: FloatArray | None
    area_m2: float
    centroid: FloatArray
    _normal_given: bool = dataclasses.field(
        default=False, repr=False
    )  # to_dict writes the normal back

    def signed_distance_to_plane(self, point: npt.ArrayLike) -> float:
        """Distance (m) of ``point`` from the plane, > 0 on the normal side (above)."""
        return float(self.normal @ _point3(point) - self.offset)

    def contains(self, point: npt.ArrayLike, tol_m: float = 1e-6, inset: bool = False) -> bool:
        """True if ``point`` (3,) is on the plane within ``tol_m`` and inside the polygon.

        Inside means ``A @ p <= b + tol_m`` (in-plane distance, metres). With
        ``inset=True`` the inset polygon is used (always False when it is empty).
        """
        p = _point3(point)
        A, b = self._hrep(inset)
        if A is None or b is None:
            return False
        if abs(float(self.normal @ p) - self.offset) > tol_m:
            return False
        return bool(np.all(A @ p <= b + tol_m))

    def contains_xy(self, x: float, y: float, inset: bool = False, tol_m: float = 1e-9) -> bool:
        """True if the vertical projection of (x, y) onto the plane lies in the polygon.

        ``tol_m`` is an in-plane distance (m) the point may lie outside an edge.
        """
        A, b = self._hrep(inset)
        if A is None or b is None:
            return False
        p = np.array([x, y, self.height_at(x, y)], dtype=np.float64)
        return bool(np.all(A @ p <= b + tol_m))

    def height_at(self, x: float, y: float) -> float:
        """z (m) of the surface's plane at (x, y), whether or not (x, y) is over the polygon."""
        n = self.normal
        return float((self.offset - n[0] * x - n[1] * y) / n[2])

    def _hrep(self, inset: bool) -> tuple[FloatArray | None, FloatArray | None]:
        return (self.inset_A, self.inset_b) if inset else (self.A, self.b)

    def __repr__(self) -> str:
        inset = "empty" if self.inset_vertices is None else f"{len(self.inset_vertices)} vertices"
        return (
            f"Surface(id={self.id!r}, vertices={len(self.vertices)}, area_m2={self.area_m2:.4g}, "
            f"slope_deg={_slope_deg(self):.1f}, friction={self.friction:g}, "
            f"inset={inset})"
        )


@dataclass(frozen=True)
class Pose2D:
    """A planar pose: position ``xy`` (m) and heading ``yaw`` (rad, about +z)."""

    xy: tuple[float, float]
    yaw: float


@dataclass(frozen=True)
class Task:
    """The optional ``task`` block of a terrain file; every field is optional.

    Attributes:
        robot: robot name, e.g. "hyq" or "go1".
        gait: "walk", "trot" or "free".
        start: pose the robot starts at, standing in its nominal stance.
        goal: pose to reach.
        footsteps: number of footsteps to plan (an optional extension).
    """

    robot: str | None = None
    gait: str | None = None
    start: Pose2D | None = None
    goal: Pose2D | None = None
    footsteps: int | None = None


@dataclass(frozen=True, eq=False)
class Terrain:
    """A validated terrain: named surfaces and an optional task.

    Attributes:
        name: terrain name (the file's "name", else the file stem).
        description: free text, e.g. the dimensions.
        surfaces: the surfaces, in file order.
        task: the file's task block, or None.
        source: the file path as given, or "<dict>".
    """

    name: str
    description: str
    surfaces: tuple[Surface, ...]
    task: Task | None
    source: str

    def surface(self, surface_id: str) -> Surface:
        """The surface with this id; raises :class:`TerrainError` naming it if absent."""
        for s in self.surfaces:
            if s.id == surface_id:
                return s
        known = ", ".join(repr(s.id) for s in self.surfaces)
        raise TerrainError(
            self.source, "surfaces", f"no surface with id {surface_id!r} (known: {known})"
        )

    def surfaces_under(self, x: float, y: float, inset: bool = False) -> list[Surface]:
        """Surfaces whose vertical projection contains (x, y), highest plane first."""
        under = [s for s in self.surfaces if s.contains_xy(x, y, inset=inset)]
        return sorted(under, key=lambda s: s.height_at(x, y), reverse=True)

    def height_at(self, x: float, y: float) -> float | None:
        """Height (m) of the highest surface under (x, y), or None if there is none."""
        under = self.surfaces_under(x, y)
        return under[0].height_at(x, y) if under else None

    def heights_at(self, xy: np.ndarray) -> FloatArray:
        """(n,) height (m) of the highest surface under each of the (n,2) points, nan where there is none.

        The vectorized :meth:`height_at` (same polygons, same 1e-9 m edge tolerance).
        """
        pts = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        best = np.full(len(pts), -np.inf)
        for s in self.surfaces:
            if s.A is None or s.b is None:
                continue
            n = s.normal
            z = (s.offset - n[0] * pts[:, 0] - n[1] * pts[:, 1]) / n[2]
            p3 = np.column_stack([pts, z])
            inside = np.all(p3 @ s.A.T <= s.b[None, :] + 1e-9, axis=1)
            best = np.where(inside & (z > best), z, best)
        return np.where(np.isfinite(best), best, np.nan)

    @property
    def bounds(self) -> tuple[FloatArray, FloatArray]:
        """(min xyz, max xyz) in metres over all vertices."""
        allv = np.vstack([s.vertices for s in self.surfaces])
        return allv.min(axis=0), allv.max(axis=0)

    def to_dict(self) -> dict[str, Any]:
        """The terrain contract JSON object; ``terrain_from_dict`` reads it back.

        A surface's normal is written only if its file gave one: the vertices
        imply it, and a stale normal would refuse edited vertices.
        """
        out: dict[str, Any] = {
            "schema_version": SCHEMA_VERSION,
            "name": self.name,
            "description": self.description,
            "surfaces": [_surface_to_dict(s) for s in self.surfaces],
        }
        if self.task is not None:
            out["task"] = _task_to_dict(self.task)
        return out

    def __repr__(self) -> str:
        ids = ", ".join(s.id for s in self.surfaces)
        return (
            f"Terrain(name={self.name!r}, surfaces=[{ids}], task={self.task!r}, "
            f"source={self.source!r})"
        )


# --------------------------------------------------------------------------- public functions


def bundled_terrain_dir() -> Path:
    """Folder of the terrains shipped with gaitplan."""
    return Path(__file__).parent / "data" / "terrains"


def bundled_terrains() -> list[str]:
    """Sorted names (file stems) of the bundled terrains."""
    folder = bundled_terrain_dir()
    if not folder.is_dir():
        return []
    return sorted(p.stem for p in folder.glob("*.json"))


def load_terrain(path_or_name: str | os.PathLike[str], inset_m: float = DEFAULT_INSET_M) -> Terrain:
    """Read and validate a terrain file.

    Args:
        path_or_name: a file path, or the name of a bundled terrain ("flat" or
            "flat.json"; a path that exists wins over a bundled name).
        inset_m: safety margin (m) for the inset polygons.

    Raises:
        TerrainError: the file is missing, unreadable, too large, not JSON, or
            fails validation; the message names the file, the field and why.
    """
    given = os.fspath(path_or_name)
    path = Path(given)
    source = given
    if not path.exists():
        bundled = _bundled_path(given)
        if bundled is None:
            names = ", ".join(bundled_terrains()) or "none"
            raise TerrainError(source, "", f"file not found (bundled terrains: {names})")
        path, source = bundled, str(bundled)
    if path.is_dir():
        raise TerrainError(source, "", "is a directory, not a terrain file")
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise TerrainError(
                source, "", f"file is {size} bytes, over the {MAX_FILE_BYTES}-byte limit"
            )
        with open(path, "rb") as fh:
            blob = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise TerrainError(source, "", f"cannot read the file: {exc.strerror or exc}") from None
    if len(blob) > MAX_FILE_BYTES:
        raise TerrainError(source, "", f"file is over the {MAX_FILE_BYTES}-byte limit")
    try:
        text = blob.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise TerrainError(
            source, "", f"cannot read the file: not UTF-8 text (bad byte at offset {exc.start})"
        ) from None
    data = _parse_json(text, source)
    return terrain_from_dict(data, source=source, inset_m=inset_m)


def terrain_from_dict(
    data: dict[str, Any], source: str = "<dict>", inset_m: float = DEFAULT_INSET_M
) -> Terrain:
    """Validate a terrain contract object (parsed JSON) and build a :class:`Terrain`.

    Lists may also be tuples or numpy arrays. Unknown keys are ignored, but any
    non-finite number anywhere is refused. A task pose without "yaw" gets yaw 0.

    Each surface is checked in this order, so the first reason found is the
    most specific one: id (present, string, unique); vertices (a list of at
    least 3 lists of 3 finite numbers); normal if given (3 finite numbers, not
    zero); friction (a number in (0, 2]); repeated closing or consecutive
    vertices; planarity; zero area; self-intersection; convexity; the normal
    (matches the plane, n_z > 0; without one, not vertical); counter-clockwise
    order seen from the normal side.

    Raises:
        TerrainError: naming ``source``, the JSON field and the reason.
    """
    source = str(source)
    if (
        isinstance(inset_m, bool)
        or not isinstance(inset_m, int | float | np.integer | np.floating)
        or not math.isfinite(float(inset_m))
        or inset_m < 0
    ):
        raise TerrainError(source, "inset_m", f"must be a finite number >= 0 m, got {inset_m!r}")
    inset = float(inset_m)
    if not isinstance(data, dict):
        raise TerrainError(
            source, "", f"the top level must be a JSON object, got {_describe(data)}"
        )

    if "schema_version" not in data:
        raise TerrainError(
            source, "schema_version", f'missing: add "schema_version": "{SCHEMA_VERSION}"'
        )
    version = data["schema_version"]
    if version != SCHEMA_VERSION or not isinstance(version, str):
        raise TerrainError(
            source,
            "schema_version",
            f'unknown version {_short(version)}: this gaitplan reads "{SCHEMA_VERSION}" (a string)',
        )

    default_name = "unnamed" if source.startswith("<") else Path(source).stem
    name = _optional_str(data.get("name"), source, "name", default_name)
    description = _optional_str(data.get("description"), source, "description", "")

    if "surfaces" not in data:
        raise TerrainError(source, "surfaces", "missing: a terrain needs at least one surface")
    raw_surfaces = _as_list(data["surfaces"])
    if raw_surfaces is None:
        raise TerrainError(
            source,
            "surfaces",
            f"must be a list of surface objects, got {_describe(data['surfaces'])}",
        )
    if not raw_surfaces:
        raise TerrainError(source, "surfaces", "empty: a terrain needs at least one surface")
    seen: dict[str, int] = {}
    surfaces = tuple(
        _parse_surface(raw, i, source, inset, seen) for i, raw in enumerate(raw_surfaces)
    )
    task = _parse_task(data.get("task"), source)
    _refuse_non_finite(data, source)
    return Terrain(name=name, description=description, surfaces=surfaces, task=task, source=source)


def summarize(terrain: Terrain) -> str:
    """A few human-readable lines about a terrain, for ``gaitplan check``."""
    n = len(terrain.surfaces)
    lines = [f"terrain {terrain.name!r} ({terrain.source}): {n} surface{'s' if n != 1 else ''}"]
    if terrain.description:
        lines.append(f"  {terrain.description}")
    width = max(len(s.id) for s in terrain.surfaces)
    for s in terrain.surfaces:
        z = s.vertices[:, 2]
        if s.inset_vertices is None:
            inset = f"inset EMPTY at {s.inset_m:g} m"
        else:
            inset = f"inset {s.inset_m:g} m ok"
        lines.append(
            f"  {s.id:<{width}}  area {s.area_m2:7.3f} m^2  slope {_slope_deg(s):5.1f} deg"
            f"  friction {s.friction:.2f}  z {z.min():.3f}..{z.max():.3f} m  {inset}"
        )
    lines.append("task: " + _describe_task(terrain))
    lo, hi = terrain.bounds
    lines.append(
        f"bounds: x {lo[0]:.3f}..{hi[0]:.3f} m, y {lo[1]:.3f}..{hi[1]:.3f} m, "
        f"z {lo[2]:.3f}..{hi[2]:.3f} m"
    )
    return "\n".join(lines)


# --------------------------------------------------------------------------- reading


class _DuplicateKeyError(Exception):
    def __init__(self, key: str) -> None:
        super().__init__(key)
        self.key = key


def _no_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise _DuplicateKeyError(key)
        out[key] = value
    return out


def _parse_json(text: str, source: str) -> Any:
    if not text.strip():
        raise TerrainError(source, "", "not valid JSON: the file is empty")
    try:
        return json.loads(text, object_pairs_hook=_no_duplicate_keys)
    except json.JSONDecodeError as exc:
        raise TerrainError(
            source, "", f"not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}"
        ) from None
    except _DuplicateKeyError as exc:
        raise TerrainError(
            source, "", f"not valid JSON for gaitplan: key {exc.key!r} appears twice in one object"
        ) from None
    except RecursionError:
        raise TerrainError(source, "", "not valid JSON for gaitplan: nested too deeply") from None


def _bundled_path(name: str) -> Path | None:
    if not name or "/" in name or "\\" in name or name in (".", ".."):
        return None
    stem = name[:-5] if name.endswith(".json") else name
    candidate = bundled_terrain_dir() / f"{stem}.json"
    return candidate if candidate.is_file() else None


def _parse_surface(
    raw: Any, index: int, source: str, inset_m: float, seen: dict[str, int]
) -> Surface:
    where = f"surfaces[{index}]"
    if not isinstance(raw, dict):
        raise TerrainError(
            source, where, f"must be an object with id, friction and vertices, got {_describe(raw)}"
        )
    if "id" not in raw:
        raise TerrainError(source, where, "missing 'id' (a unique string naming the surface)")
    sid = raw["id"]
    if not isinstance(sid, str):
        raise TerrainError(source, f"{where}.id", f"must be a string, got {_describe(sid)}")
    if not sid.strip():
        raise TerrainError(source, f"{where}.id", "must not be empty")
    tag = f" (id {sid!r})"

    def field(sub: str = "") -> str:
        return f"{where}{sub}{tag}"

    if sid in seen:
        raise TerrainError(
            source,
            field(".id"),
            f"duplicate id {sid!r} (also surfaces[{seen[sid]}]): surface ids must be unique",
        )
    seen[sid] = index

    # ---- vertices: shape and numbers
    if "vertices" not in raw:
        raise TerrainError(source, field(".vertices"), "missing: a list of [x, y, z] points (m)")
    raw_vertices = _as_list(raw["vertices"])
    if raw_vertices is None:
        raise TerrainError(
            source,
            field(".vertices"),
            f"must be a list of [x, y, z] points (m), got {_describe(raw['vertices'])}",
        )
    if len(raw_vertices) < 3:
        raise TerrainError(
            source,
            field(".vertices"),
            f"fewer than 3 vertices (got {len(raw_vertices)}): a surface is a polygon",
        )
    rows = []
    for k, rv in enumerate(raw_vertices):
        coords = _as_list(rv)
        if coords is None or len(coords) != 3:
            raise TerrainError(
                source,
                field(f".vertices[{k}]"),
                f"must be a list of 3 numbers [x, y, z] (m), got {_describe(rv)}",
            )
        rows.append(
            [_coordinate(c, source, field(f".vertices[{k}][{j}]")) for j, c in enumerate(coords)]
        )
    vertices = np.array(rows, dtype=np.float64)

    # ---- optional normal: shape and numbers
    given_normal: FloatArray | None = None
    if raw.get("normal") is not None:
        nl = _as_list(raw["normal"])
        if nl is None or len(nl) != 3:
            raise TerrainError(
                source,
                field(".normal"),
                f"must be a list of 3 numbers, got {_describe(raw['normal'])}",
            )
        nv = np.array(
            [_number(c, source, field(f".normal[{j}]")) for j, c in enumerate(nl)], dtype=np.float64
        )
        norm = float(np.linalg.norm(nv))
        if not math.isfinite(norm) or norm < 1e-9:
            raise TerrainError(
                source, field(".normal"), f"cannot be normalized to unit length (got {nl!r})"
            )
        given_normal = nv / norm

    # ---- friction
    if "friction" not in raw:
        raise TerrainError(
            source,
            field(".friction"),
            f"missing: the Coulomb coefficient, in (0, {_MAX_FRICTION:g}]",
        )
    friction = _number(raw["friction"], source, field(".friction"))
    if not 0.0 < friction <= _MAX_FRICTION:
        raise TerrainError(
            source, field(".friction"), f"must be in (0, {_MAX_FRICTION:g}], got {friction:g}"
        )

    normal, u, v, origin, p2 = _check_polygon(vertices, given_normal, source, field)
    return _build_surface(
        sid, vertices, normal, u, v, origin, p2, friction, inset_m, given_normal is not None
    )


def _parse_task(raw: Any, source: str) -> Task | None:
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise TerrainError(source, "task", f"must be an object, got {_describe(raw)}")
    robot = raw.get("robot")
    if robot is not None and (not isinstance(robot, str) or not robot.strip()):
        raise TerrainError(source, "task.robot", f"must be a robot name, got {_describe(robot)}")
    gait = raw.get("gait")
    if gait is not None and (not isinstance(gait, str) or gait not in _GAITS):
        raise TerrainError(
            source, "task.gait", f"unknown gait {_short(gait)}: use one of {', '.join(_GAITS)}"
        )
    start = _parse_pose(raw.get("start"), source, "task.start")
    goal = _parse_pose(raw.get("goal"), source, "task.goal")
    footsteps = raw.get("footsteps")
    if footsteps is not None and (
        isinstance(footsteps, bool) or not isinstance(footsteps, int | np.integer) or footsteps < 1
    ):
        raise TerrainError(
            source, "task.footsteps", f"must be a positive integer, got {_describe(footsteps)}"
        )
    return Task(
        robot=robot,
        gait=gait,
        start=start,
        goal=goal,
        footsteps=None if footsteps is None else int(footsteps),
    )


def _parse_pose(raw: Any, source: str, where: str) -> Pose2D | None:
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise TerrainError(
            source, where, f'must be an object {{"xy": [x, y], "yaw": rad}}, got {_describe(raw)}'
        )
    if "xy" not in raw:
        raise TerrainError(source, f"{where}.xy", "missing: the position [x, y] (m)")
    xy = _as_list(raw["xy"])
    if xy is None or len(xy) != 2:
        raise TerrainError(
            source,
            f"{where}.xy",
            f"must be a list of 2 numbers [x, y] (m), got {_describe(raw['xy'])}",
        )
    x = _coordinate(xy[0], source, f"{where}.xy[0]")
    y = _coordinate(xy[1], source, f"{where}.xy[1]")
    yaw = 0.0 if raw.get("yaw") is None else _number(raw["yaw"], source, f"{where}.yaw")
    return Pose2D(xy=(x, y), yaw=yaw)


def _refuse_non_finite(data: Any, source: str) -> None:
    """Refuse NaN/Infinity anywhere, including keys this reader does not use."""
    stack: list[tuple[Any, str]] = [(data, "")]
    while stack:
        value, path = stack.pop()
        if isinstance(value, dict):
            stack.extend((v, f"{path}.{k}" if path else str(k)) for k, v in value.items())
        elif isinstance(value, list | tuple):
            stack.extend((v, f"{path}[{i}]") for i, v in enumerate(value))
        elif isinstance(value, float | np.floating) and not math.isfinite(float(value)):
            raise TerrainError(
                source,
                path,
                f"not a finite number (got {value!r}; NaN and Infinity are not allowed)",
            )


# --------------------------------------------------------------------------- geometry


def _check_polygon(
    vertices: FloatArray,
    given_normal: FloatArray | None,
    source: str,
    field: Callable[..., str],
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Validate a polygon; return (normal, u, v, origin, 2-D CCW coordinates)."""
    n = len(vertices)
    # repeated vertices (the closing one first: the most common mistake)
    if np.linalg.norm(vertices[-1] - vertices[0]) < _DUPLICATE_TOL_M:
        raise TerrainError(
            source,
            field(f".vertices[{n - 1}]"),
            "repeated closing vertex: the last vertex repeats the first; drop it "
            "(the polygon closes itself)",
        )
    steps = np.linalg.norm(np.diff(vertices, axis=0), axis=1)
    if np.any(steps < _DUPLICATE_TOL_M):
        k = int(np.argmax(steps < _DUPLICATE_TOL_M))
        raise TerrainError(
            source,
            field(f".vertices[{k + 1}]"),
            f"repeated vertex: vertices {k} and {k + 1} are the same point "
            f"(within {_DUPLICATE_TOL_M:g} m); remove one",
        )

    # best-fit plane and planarity
    origin = vertices.mean(axis=0)
    centred = vertices - origin
    _, _, vt = np.linalg.svd(centred)
    n_fit = vt[2]
    if given_normal is not None:
        if n_fit @ given_normal < 0:
            n_fit = -n_fit
    elif n_fit[2] < 0:
        n_fit = -n_fit
    dist = np.abs(centred @ n_fit)
    worst = int(np.argmax(dist))
    if dist[worst] > PLANARITY_TOL_M:
        raise TerrainError(
            source,
            field(f".vertices[{worst}]"),
            f"not planar: vertex {worst} is {dist[worst]:.4g} m from the best-fit plane "
            f"(tolerance {PLANARITY_TOL_M:g} m)",
        )

    # 2-D coordinates in the fitted plane (orientation not yet known)
    u, v = _plane_basis(n_fit)
    p2 = np.column_stack([centred @ u, centred @ v])
    hull_area = float(MultiPoint([tuple(p) for p in p2]).convex_hull.area)
    if hull_area < _MIN_AREA_M2:
        raise TerrainError(
            source,
            field(),
            f"zero area ({hull_area:.3g} m^2 < {_MIN_AREA_M2:g} m^2): the vertices are (nearly) "
            "collinear",
        )
    ring = LinearRing(p2)
    if not ring.is_simple:
        raise TerrainError(source, field(), f"self-intersecting: {_crossing_edges(p2)}")
    signed = _signed_area(p2)
    if abs(signed) < _MIN_AREA_M2:
        raise TerrainError(
            source, field(), f"zero area ({abs(signed):.3g} m^2 < {_MIN_AREA_M2:g} m^2)"
        )
    turn = _turn_heights(p2) * math.copysign(1.0, signed)
    if np.any(turn < -_CONVEXITY_TOL_M):
        k = int(np.argmin(turn))
        raise TerrainError(
            source,
            field(f".vertices[{k}]"),
            f"non-convex: vertex {k} is a reflex corner ({-turn[k]:.3g} m past the line "
            "through its neighbours); split the surface into convex polygons",
        )

    # orientation against the normal that points away from the ground
    newell = _newell(centred)
    if given_normal is not None:
        angle = float(math.acos(min(1.0, abs(float(given_normal @ n_fit)))))
        off = float(np.max(np.abs(centred @ given_normal)))
        if angle > _NORMAL_TOL_RAD or off > PLANARITY_TOL_M:
            raise TerrainError(
                source,
                field(".normal"),
                f"does not match the vertices' plane: {math.degrees(angle):.3g} deg from the "
                f"best-fit normal {_fmt_vec(n_fit)}, vertices up to {off:.3g} m off the plane "
                f"(tolerance {PLANARITY_TOL_M:g} m)",
            )
        up = given_normal
        if up[2] <= _MIN_NORMAL_Z:
            what = (
                "is horizontal (the surface is vertical)"
                if abs(up[2]) <= _MIN_NORMAL_Z
                else "points down"
            )
            raise TerrainError(
                source,
                field(".normal"),
                f"{what} (n_z = {up[2]:.3g}): it must point away from the ground (n_z > 0); "
                "a foot can't stand on a wall or a ceiling",
            )
    else:
        up = n_fit
        if up[2] <= _MIN_NORMAL_Z:
            raise TerrainError(
                source,
                field(),
                f"vertical surface (normal n_z = {abs(up[2]):.3g}): a foot can't stand on a wall",
            )
    if float(newell @ up) < 0:
        raise TerrainError(
            source,
            field(".vertices"),
            "clockwise: reverse the vertex order (vertices must be counter-clockwise "
            "seen from the normal side, i.e. from above)",
        )
    normal = up if given_normal is not None else newell / float(np.linalg.norm(newell))
    u, v = _plane_basis(normal)
    p2 = np.column_stack([centred @ u, centred @ v])
    return normal, u, v, origin, p2


def _build_surface(
    sid: str,
    vertices: FloatArray,
    normal: FloatArray,
    u: FloatArray,
    v: FloatArray,
    origin: FloatArray,
    p2: FloatArray,
    friction: float,
    inset_m: float,
    normal_given: bool,
) -> Surface:
    A, b = _hrep(p2, origin, u, v)
    area = _signed_area(p2)
    c2 = _area_centroid(p2, area)
    centroid = origin + c2[0] * u + c2[1] * v

    inset_vertices = inset_A = inset_b = None
    q2 = _inset_polygon(p2, inset_m)
    if q2 is not None:
        inset_vertices = origin + q2[:, :1] * u + q2[:, 1:] * v
        inset_A, inset_b = _hrep(q2, origin, u, v)

    return Surface(
        id=sid,
        vertices=_frozen(vertices),
        normal=_frozen(normal),
        offset=float(normal @ origin),
        friction=float(friction),
        A=_frozen(A),
        b=_frozen(b),
        inset_m=float(inset_m),
        inset_vertices=None if inset_vertices is None else _frozen(inset_vertices),
        inset_A=None if inset_A is None else _frozen(inset_A),
        inset_b=None if inset_b is None else _frozen(inset_b),
        area_m2=float(area),
        centroid=_frozen(centroid),
        _normal_given=normal_given,
    )


def _plane_basis(normal: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Orthonormal (u, v) spanning the plane with u x v = normal; u follows +x if it can."""
    ref = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = ref - (ref @ normal) * normal
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    return u, v / np.linalg.norm(v)


def _newell(centred: FloatArray) -> FloatArray:
    """Newell's normal (length = 2 x area) of a closed polygon, vertices relative to their mean."""
    return np.sum(np.cross(centred, np.roll(centred, -1, axis=0)), axis=0)


def _signed_area(p2: FloatArray) -> float:
    x, y = p2[:, 0], p2[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _area_centroid(p2: FloatArray, area: float) -> FloatArray:
    x, y = p2[:, 0], p2[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    return np.array([np.sum((x + xn) * cross), np.sum((y + yn) * cross)]) / (6.0 * area)


def _turn_heights(p2: FloatArray) -> FloatArray:
    """Per vertex: signed distance (m) of the vertex left of the chord from its neighbours."""
    prev, nxt = np.roll(p2, 1, axis=0), np.roll(p2, -1, axis=0)
    a, c = p2 - prev, nxt - p2
    cross = a[:, 0] * c[:, 1] - a[:, 1] * c[:, 0]
    chord = np.linalg.norm(nxt - prev, axis=1)
    return cross / np.maximum(chord, 1e-300)


def _crossing_edges(p2: FloatArray) -> str:
    n = len(p2)
    edges = [LineString([tuple(p2[i]), tuple(p2[(i + 1) % n])]) for i in range(n)]
    for i in range(n):
        for j in range(i + 1, n):
            adjacent = j == i + 1 or (i == 0 and j == n - 1)
            if adjacent:
                if edges[i].intersection(edges[j]).length > 0:
                    return f"edges {i} and {j} overlap (the boundary folds back on itself)"
            elif edges[i].intersects(edges[j]):
                return (
                    f"edge {i} (vertices {i}-{(i + 1) % n}) crosses edge {j} "
                    f"(vertices {j}-{(j + 1) % n})"
                )
    return "the boundary touches itself"


def _hrep(
    p2: FloatArray, origin: FloatArray, u: FloatArray, v: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """H-rep (A, b) of a CCW 2-D polygon in the plane through ``origin`` spanned by u, v."""
    d = np.roll(p2, -1, axis=0) - p2
    a2 = np.column_stack([d[:, 1], -d[:, 0]]) / np.linalg.norm(d, axis=1)[:, None]
    A = a2[:, :1] * u + a2[:, 1:] * v
    b = np.sum(a2 * p2, axis=1) + A @ origin
    return A, b


def _inset_polygon(p2: FloatArray, inset_m: float) -> FloatArray | None:
    """The CCW polygon shrunk by ``inset_m`` (2-D), or None when nothing is left."""
    if inset_m < _NEGLIGIBLE_INSET_M:  # GEOS returns EMPTY for buffers of ~1e-16 x the size
        return p2.copy()
    shrunk = Polygon(p2).buffer(-inset_m, join_style="mitre")
    if shrunk.is_empty or shrunk.geom_type != "Polygon" or shrunk.area < _MIN_INSET_AREA_M2:
        return None
    coords = np.asarray(orient(shrunk, sign=1.0).exterior.coords, dtype=np.float64)[:-1]
    coords = _drop_degenerate(coords)
    if len(coords) < 3 or abs(_signed_area(coords)) < _MIN_INSET_AREA_M2:
        return None
    return coords


def _drop_degenerate(p2: FloatArray, tol_m: float = 1e-9) -> FloatArray:
    """Remove repeated and collinear vertices of a CCW polygon (buffer leftovers)."""
    pts = p2
    changed = True
    while changed and len(pts) >= 3:
        changed = False
        nxt = np.roll(pts, -1, axis=0)
        keep = np.linalg.norm(nxt - pts, axis=1) > tol_m
        if not np.all(keep):
            pts, changed = pts[keep], True
            continue
        flat = np.abs(_turn_heights(pts)) <= tol_m
        if np.any(flat):
            pts = np.delete(pts, int(np.argmax(flat)), axis=0)
            changed = True
    return pts


# --------------------------------------------------------------------------- small helpers


def _frozen(a: npt.ArrayLike) -> FloatArray:
    arr = np.array(a, dtype=np.float64)
    arr.setflags(write=False)
    return arr


def _point3(point: npt.ArrayLike) -> FloatArray:
    p = np.asarray(point, dtype=np.float64).reshape(-1)
    if p.shape != (3,):
        raise ValueError(f"expected a 3-D point, got shape {np.shape(point)}")
    return p


def _as_list(value: Any) -> list[Any] | None:
    if isinstance(value, np.ndarray):
        return list(value.tolist()) if value.ndim >= 1 else None
    if isinstance(value, list | tuple):
        return list(value)
    return None


def _number(value: Any, source: str, field: str) -> float:
    if isinstance(value, bool | np.bool_) or not isinstance(
        value, int | float | np.integer | np.floating
    ):
        raise TerrainError(source, field, f"must be a number, got {_describe(value)}")
    try:
        x = float(value)
    except OverflowError:
        x = math.inf
    if not math.isfinite(x):
        raise TerrainError(
            source,
            field,
            f"not a finite number (got {_short(value)}; NaN and Infinity are not allowed)",
        )
    return x


def _coordinate(value: Any, source: str, field: str) -> float:
    x = _number(value, source, field)
    if abs(x) > _MAX_COORD_M:
        raise TerrainError(
            source, field, f"coordinate {x:g} m is out of range (|x| <= {_MAX_COORD_M:g} m)"
        )
    return x


def _optional_str(value: Any, source: str, field: str, default: str) -> str:
    if value is None:
        return default
    if not isinstance(value, str):
        raise TerrainError(source, field, f"must be a string, got {_describe(value)}")
    return value


def _short(value: Any, limit: int = 40) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _describe(value: Any) -> str:
    kinds = {dict: "an object", list: "a list", tuple: "a list", str: "a string", bool: "a boolean"}
    if value is None:
        return "null"
    kind = next((k for t, k in kinds.items() if isinstance(value, t)), type(value).__name__)
    return f"{kind} {_short(value)}"


def _fmt_vec(v: FloatArray) -> str:
    return "(" + ", ".join(f"{c:.3f}" for c in v) + ")"


def _surface_to_dict(surface: Surface) -> dict[str, Any]:
    out: dict[str, Any] = {
        "id": surface.id,
        "friction": surface.friction,
        "vertices": surface.vertices.tolist(),
    }
    if surface._normal_given:
        out["normal"] = surface.normal.tolist()
    return out


def _pose_to_dict(pose: Pose2D) -> dict[str, Any]:
    return {"xy": [pose.xy[0], pose.xy[1]], "yaw": pose.yaw}


def _task_to_dict(task: Task) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if task.robot is not None:
        out["robot"] = task.robot
    if task.gait is not None:
        out["gait"] = task.gait
    if task.start is not None:
        out["start"] = _pose_to_dict(task.start)
    if task.goal is not None:
        out["goal"] = _pose_to_dict(task.goal)
    if task.footsteps is not None:
        out["footsteps"] = task.footsteps
    return out


def _describe_task(terrain: Terrain) -> str:
    task = terrain.task
    if task is None:
        return "none (give robot, gait, start and goal on the command line)"
    parts = [f"robot {task.robot or '-'}", f"gait {task.gait or '-'}"]
    for label, pose in (("start", task.start), ("goal", task.goal)):
        if pose is None:
            parts.append(f"{label} -")
            continue
        under = terrain.surfaces_under(*pose.xy)
        over = f"over {under[0].id!r}" if under else "over NO surface"
        parts.append(
            f"{label} ({pose.xy[0]:.3f}, {pose.xy[1]:.3f}) m yaw {math.degrees(pose.yaw):.1f} deg "
            f"{over}"
        )
    if task.start is not None and task.goal is not None:
        dist = math.dist(task.start.xy, task.goal.xy)
        parts.append(f"distance {dist:.3f} m")
    if task.footsteps is not None:
        parts.append(f"footsteps {task.footsteps}")
    return ", ".join(parts)


def _slope_deg(surface: Surface) -> float:
    """Angle (degrees) between a surface's normal and the vertical."""
    return math.degrees(math.acos(min(1.0, max(-1.0, float(surface.normal[2])))))
