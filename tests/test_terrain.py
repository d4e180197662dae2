"""Tests of planner.terrain: validation messages, H-rep, insets, bundled terrains."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from shapely.geometry import MultiPoint, Point, Polygon
from shapely.geometry.polygon import orient

from planner import terrain as terrain_module
from planner.errors import InvalidInputError, TerrainError
from planner.terrain import (
    DEFAULT_INSET_M,
    MAX_FILE_BYTES,
    PLANARITY_TOL_M,
    SCHEMA_VERSION,
    Pose2D,
    Surface,
    Task,
    Terrain,
    bundled_terrain_dir,
    bundled_terrains,
    load_terrain,
    summarize,
    terrain_from_dict,
)

HYQ_HALF_STANCE_M = (0.37, 0.25)  # half the front-hind and left-right foot spacing
EXPECTED_TERRAINS = {
    "flat",
    "turn_in_place",
    "turn_walking",
    "ramp_20deg",
    "ramp_go1_15deg",
    "stairs_go1_8cm",
    "stairs_10cm",
    "stairs_20cm",
    "stairs_30cm",
    "gap_30cm",
    "stepping_stones",
    "slope",
    "roof",
    "exp1_step_up",
    "exp2_gap_and_step",
    "exp3_stones",
    "exp4_uneven",
    "long_course",
    "detour",
}
# courses longer than one plan: (shortest and longest start-goal distance, m); the others are 0.8..1.7 m
LONG_COURSES = {"long_course": (6.0, 7.0), "detour": (2.5, 3.5)}
FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def square(x0: float, x1: float, y0: float, y1: float, z: float = 0.0) -> list[list[float]]:
    return [[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]]


def valid_dict() -> dict[str, Any]:
    """Two surfaces; the mutations below break surfaces[1], id 'step'."""
    return {
        "schema_version": "1",
        "name": "two",
        "description": "floor and a 10 cm step",
        "surfaces": [
            {"id": "floor", "friction": 0.7, "vertices": square(-0.6, 0.5, -0.6, 0.6)},
            {"id": "step", "friction": 0.7, "vertices": square(0.5, 1.5, -0.6, 0.6, 0.1)},
        ],
        "task": {
            "robot": "hyq",
            "gait": "walk",
            "start": {"xy": [0.0, 0.0], "yaw": 0.0},
            "goal": {"xy": [1.0, 0.0], "yaw": 0.0},
        },
    }


def write(tmp_path: Path, data: Any, name: str = "bad_terrain.json") -> Path:
    path = tmp_path / name
    if isinstance(data, bytes):
        path.write_bytes(data)
    elif isinstance(data, str):
        path.write_text(data)
    else:
        path.write_text(json.dumps(data, indent=2))  # NaN/Infinity become JSON literals
    return path


def assert_refused(path: Path, *fragments: str) -> TerrainError:
    with pytest.raises(TerrainError) as info:
        load_terrain(path)
    err = info.value
    message = str(err)
    assert str(path) in message, message
    assert err.source == str(path)
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"
    assert "\n" not in message and "Traceback" not in message
    return err


def step_vertices(data: dict[str, Any], vertices: Any) -> None:
    data["surfaces"][1]["vertices"] = vertices


# --------------------------------------------------------------------------- file-level refusals


def test_missing_file_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "nowhere.json"
    err = assert_refused(path, "file not found", "flat")
    assert isinstance(err, InvalidInputError)


def test_unknown_bundled_name_is_refused() -> None:
    with pytest.raises(TerrainError, match="no_such_terrain: file not found"):
        load_terrain("no_such_terrain")


def test_directory_is_refused(tmp_path: Path) -> None:
    folder = tmp_path / "folder.json"
    folder.mkdir()
    assert_refused(folder, "is a directory")


def test_non_utf8_file_is_refused(tmp_path: Path) -> None:
    assert_refused(write(tmp_path, b'{"name": "\xff\xfe"}'), "cannot read the file", "UTF-8")


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root reads anything")
def test_unreadable_file_is_refused(tmp_path: Path) -> None:
    path = write(tmp_path, valid_dict())
    path.chmod(0)
    try:
        assert_refused(path, "cannot read the file")
    finally:
        path.chmod(0o644)


def test_invalid_json_gives_line_and_column(tmp_path: Path) -> None:
    text = '{\n  "schema_version": "1",\n  "surfaces": [}\n'
    assert_refused(write(tmp_path, text), "not valid JSON", "line 3 column 16")


def test_empty_file_is_refused(tmp_path: Path) -> None:
    assert_refused(write(tmp_path, "  \n"), "not valid JSON", "empty")


def test_duplicate_json_key_is_refused(tmp_path: Path) -> None:
    text = json.dumps(valid_dict())[:-1] + ', "name": "again"}'
    assert_refused(write(tmp_path, text), "'name' appears twice")


def test_top_level_not_an_object_is_refused(tmp_path: Path) -> None:
    assert_refused(write(tmp_path, "[1, 2, 3]"), "must be a JSON object", "a list")


def test_too_large_file_is_refused_before_parsing(tmp_path: Path) -> None:
    text = json.dumps(valid_dict()) + " " * MAX_FILE_BYTES
    assert_refused(write(tmp_path, text), f"over the {MAX_FILE_BYTES}-byte limit")


def test_file_size_limit_is_read_at_call_time(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = write(tmp_path, valid_dict())
    monkeypatch.setattr(terrain_module, "MAX_FILE_BYTES", 100)
    assert_refused(path, "over the 100-byte limit")


def test_deeply_nested_json_is_refused(tmp_path: Path) -> None:
    assert_refused(write(tmp_path, "[" * 100_000 + "]" * 100_000), "nested too deeply")


# --------------------------------------------------------------------------- field refusals

Mutation = Callable[[dict[str, Any]], None]


def _set(path: list[Any], value: Any) -> Mutation:
    def mutate(data: dict[str, Any]) -> None:
        node = data
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value

    return mutate


def _delete(path: list[Any]) -> Mutation:
    def mutate(data: dict[str, Any]) -> None:
        node = data
        for key in path[:-1]:
            node = node[key]
        del node[path[-1]]

    return mutate


def _chain(*mutations: Mutation) -> Mutation:
    def mutate(data: dict[str, Any]) -> None:
        for m in mutations:
            m(data)

    return mutate


STEP = "surfaces[1]"
STEP_ID = "(id 'step')"
NAN = float("nan")
INF = float("inf")

REFUSALS = [
    # (test id, mutation, fragments the message must contain)
    ("schema_version missing", _delete(["schema_version"]), ["schema_version", "missing"]),
    ("schema_version unknown", _set(["schema_version"], "2"), ["schema_version", "unknown"]),
    ("schema_version not a string", _set(["schema_version"], 1), ["schema_version", "string"]),
    ("name not a string", _set(["name"], 5), ["name", "must be a string"]),
    ("surfaces missing", _delete(["surfaces"]), ["surfaces", "missing"]),
    ("surfaces empty", _set(["surfaces"], []), ["surfaces", "empty"]),
    ("surfaces not a list", _set(["surfaces"], {"id": "x"}), ["surfaces", "must be a list"]),
    ("surface not an object", _set(["surfaces", 1], "step"), [STEP, "must be an object"]),
    ("id missing", _delete(["surfaces", 1, "id"]), [STEP, "missing 'id'"]),
    ("id not a string", _set(["surfaces", 1, "id"], 42), [f"{STEP}.id", "must be a string"]),
    ("id empty", _set(["surfaces", 1, "id"], " "), [f"{STEP}.id", "must not be empty"]),
    (
        "duplicate id",
        _set(["surfaces", 1, "id"], "floor"),
        [f"{STEP}.id (id 'floor')", "duplicate id 'floor'", "surfaces[0]"],
    ),
    (
        "vertices missing",
        _delete(["surfaces", 1, "vertices"]),
        [f"{STEP}.vertices {STEP_ID}", "missing"],
    ),
    (
        "vertices not a list",
        _set(["surfaces", 1, "vertices"], "square"),
        [f"{STEP}.vertices {STEP_ID}", "must be a list"],
    ),
    (
        "fewer than 3 vertices",
        _set(["surfaces", 1, "vertices"], [[0, 0, 0], [1, 0, 0]]),
        [f"{STEP}.vertices {STEP_ID}", "fewer than 3 vertices (got 2)"],
    ),
    (
        "vertex with 2 numbers",
        _set(["surfaces", 1, "vertices", 2], [1.5, 0.6]),
        [f"{STEP}.vertices[2] {STEP_ID}", "list of 3 numbers"],
    ),
    (
        "vertex not a list",
        _set(["surfaces", 1, "vertices", 2], 1.5),
        [f"{STEP}.vertices[2] {STEP_ID}", "list of 3 numbers"],
    ),
    (
        "vertex coordinate a string",
        _set(["surfaces", 1, "vertices", 2, 0], "1.5"),
        [f"{STEP}.vertices[2][0] {STEP_ID}", "must be a number", "'1.5'"],
    ),
    (
        "vertex coordinate a boolean",
        _set(["surfaces", 1, "vertices", 2, 2], True),
        [f"{STEP}.vertices[2][2] {STEP_ID}", "must be a number", "boolean"],
    ),
    (
        "vertex coordinate NaN",
        _set(["surfaces", 1, "vertices", 2, 2], NAN),
        [f"{STEP}.vertices[2][2] {STEP_ID}", "not a finite number", "nan"],
    ),
    (
        "vertex coordinate Infinity",
        _set(["surfaces", 1, "vertices", 0, 0], -INF),
        [f"{STEP}.vertices[0][0] {STEP_ID}", "not a finite number"],
    ),
    (
        "vertex coordinate absurd",
        _set(["surfaces", 1, "vertices", 0, 0], 1e300),
        [f"{STEP}.vertices[0][0] {STEP_ID}", "out of range"],
    ),
    (
        "repeated closing vertex",
        _set(["surfaces", 1, "vertices"], [*square(0.5, 1.5, -0.6, 0.6, 0.1), [0.5, -0.6, 0.1]]),
        [f"{STEP}.vertices[4] {STEP_ID}", "repeated closing vertex", "drop it"],
    ),
    (
        "repeated consecutive vertex",
        _set(
            ["surfaces", 1, "vertices"],
            [
                [0.5, -0.6, 0.1],
                [1.5, -0.6, 0.1],
                [1.5, -0.6, 0.1],
                [1.5, 0.6, 0.1],
                [0.5, 0.6, 0.1],
            ],
        ),
        [f"{STEP}.vertices[2] {STEP_ID}", "repeated vertex", "vertices 1 and 2"],
    ),
    (
        "non-planar",
        _set(["surfaces", 1, "vertices", 2, 2], 0.12),
        [STEP, STEP_ID, "not planar", "m from the best-fit plane", "tolerance 0.001 m"],
    ),
    (
        "zero area (collinear)",
        _set(["surfaces", 1, "vertices"], [[0.5, 0, 0.1], [1.0, 0, 0.1], [1.5, 0, 0.1]]),
        [f"{STEP} {STEP_ID}", "zero area"],
    ),
    (
        "zero area (tiny)",
        _set(["surfaces", 1, "vertices"], square(0.5, 0.5005, 0, 0.0005, 0.1)),
        [f"{STEP} {STEP_ID}", "zero area", "< 1e-06 m^2"],
    ),
    (
        "self-intersecting",
        _set(
            ["surfaces", 1, "vertices"],
            [[0.5, -0.6, 0.1], [1.5, 0.6, 0.1], [1.5, -0.6, 0.1], [0.5, 0.6, 0.1]],
        ),
        [f"{STEP} {STEP_ID}", "self-intersecting", "edge 0", "edge 2"],
    ),
    (
        "self-intersecting star (convex-looking turns)",
        _set(
            ["surfaces", 1, "vertices"],
            [[math.cos(4 * math.pi * k / 5), math.sin(4 * math.pi * k / 5), 0.1] for k in range(5)],
        ),
        [f"{STEP} {STEP_ID}", "self-intersecting"],
    ),
    (
        "non-convex",
        _set(
            ["surfaces", 1, "vertices"],
            [[0.5, -0.6, 0.1], [1.5, -0.6, 0.1], [1.0, 0.0, 0.1], [1.5, 0.6, 0.1], [0.5, 0.6, 0.1]],
        ),
        [f"{STEP}.vertices[2] {STEP_ID}", "non-convex", "vertex 2", "convex polygons"],
    ),
    (
        "clockwise",
        _set(["surfaces", 1, "vertices"], square(0.5, 1.5, -0.6, 0.6, 0.1)[::-1]),
        [f"{STEP}.vertices {STEP_ID}", "clockwise: reverse the vertex order"],
    ),
    (
        "clockwise as seen from a given normal",
        _chain(
            _set(["surfaces", 1, "normal"], [0, 0, 1]),
            _set(["surfaces", 1, "vertices"], square(0.5, 1.5, -0.6, 0.6, 0.1)[::-1]),
        ),
        [f"{STEP}.vertices {STEP_ID}", "clockwise: reverse the vertex order"],
    ),
    (
        "vertical surface (no normal)",
        _set(
            ["surfaces", 1, "vertices"], [[1, -0.6, 0], [1, 0.6, 0], [1, 0.6, 0.3], [1, -0.6, 0.3]]
        ),
        [f"{STEP} {STEP_ID}", "vertical surface", "wall"],
    ),
    (
        "normal points down",
        _set(["surfaces", 1, "normal"], [0, 0, -1]),
        [f"{STEP}.normal {STEP_ID}", "points down", "n_z > 0"],
    ),
    (
        "normal horizontal for a wall",
        _set(
            ["surfaces", 1],
            {
                "id": "step",
                "friction": 0.7,
                "normal": [-1, 0, 0],
                "vertices": [[1, -0.6, 0], [1, 0.6, 0], [1, 0.6, 0.3], [1, -0.6, 0.3]],
            },
        ),
        [f"{STEP}.normal {STEP_ID}", "wall"],
    ),
    (
        "normal not matching the plane",
        _set(["surfaces", 1, "normal"], [0.2, 0, 1]),
        [f"{STEP}.normal {STEP_ID}", "does not match the vertices' plane", "deg"],
    ),
    (
        "normal not normalizable",
        _set(["surfaces", 1, "normal"], [0, 0, 0]),
        [f"{STEP}.normal {STEP_ID}", "cannot be normalized"],
    ),
    (
        "normal of 2 numbers",
        _set(["surfaces", 1, "normal"], [0, 1]),
        [f"{STEP}.normal {STEP_ID}", "list of 3 numbers"],
    ),
    (
        "normal NaN",
        _set(["surfaces", 1, "normal"], [0, NAN, 1]),
        [f"{STEP}.normal[1] {STEP_ID}", "not a finite number"],
    ),
    (
        "friction missing",
        _delete(["surfaces", 1, "friction"]),
        [f"{STEP}.friction {STEP_ID}", "missing", "(0, 2]"],
    ),
    (
        "friction not a number",
        _set(["surfaces", 1, "friction"], "high"),
        [f"{STEP}.friction {STEP_ID}", "must be a number"],
    ),
    (
        "friction a boolean",
        _set(["surfaces", 1, "friction"], True),
        [f"{STEP}.friction {STEP_ID}", "must be a number"],
    ),
    (
        "friction Infinity",
        _set(["surfaces", 1, "friction"], INF),
        [f"{STEP}.friction {STEP_ID}", "not a finite number"],
    ),
    (
        "friction zero",
        _set(["surfaces", 1, "friction"], 0),
        [f"{STEP}.friction {STEP_ID}", "must be in (0, 2]"],
    ),
    (
        "friction above 2",
        _set(["surfaces", 1, "friction"], 2.5),
        [f"{STEP}.friction {STEP_ID}", "must be in (0, 2]", "2.5"],
    ),
    ("task not an object", _set(["task"], "go"), ["task", "must be an object"]),
    ("unknown gait", _set(["task", "gait"], "gallop"), ["task.gait", "unknown gait 'gallop'"]),
    ("robot not a string", _set(["task", "robot"], 3), ["task.robot", "robot name"]),
    ("start not an object", _set(["task", "start"], [0, 0]), ["task.start", "must be an object"]),
    ("goal xy missing", _delete(["task", "goal", "xy"]), ["task.goal.xy", "missing"]),
    ("goal xy too short", _set(["task", "goal", "xy"], [1.0]), ["task.goal.xy", "2 numbers"]),
    ("goal xy NaN", _set(["task", "goal", "xy", 1], NAN), ["task.goal.xy[1]", "not a finite"]),
    ("start yaw a string", _set(["task", "start", "yaw"], "north"), ["task.start.yaw", "number"]),
    ("start yaw Infinity", _set(["task", "start", "yaw"], INF), ["task.start.yaw", "finite"]),
    ("footsteps zero", _set(["task", "footsteps"], 0), ["task.footsteps", "positive integer"]),
    ("footsteps float", _set(["task", "footsteps"], 2.5), ["task.footsteps", "positive integer"]),
    ("NaN in an unknown key", _set(["extra"], [1, NAN]), ["extra[1]", "not a finite number"]),
]


@pytest.mark.parametrize(
    ("mutate", "fragments"), [pytest.param(m, f, id=name) for name, m, f in REFUSALS]
)
def test_refusal_names_file_field_and_reason(
    tmp_path: Path, mutate: Mutation, fragments: list[str]
) -> None:
    data = valid_dict()
    mutate(data)
    err = assert_refused(write(tmp_path, data), *fragments)
    assert err.reason and err.field


def test_nan_and_infinity_literals_in_the_file_are_refused(tmp_path: Path) -> None:
    text = json.dumps(valid_dict(), indent=2).replace('"friction": 0.7', '"friction": NaN', 1)
    assert "NaN" in text
    assert_refused(write(tmp_path, text), "surfaces[0].friction (id 'floor')", "not a finite")
    text = json.dumps(valid_dict()).replace('"yaw": 0.0', '"yaw": Infinity', 1)
    assert_refused(write(tmp_path, text), "task.start.yaw", "not a finite")
    text = json.dumps(valid_dict()).replace("0.1]", "1e999]", 1)
    assert_refused(write(tmp_path, text), "(id 'step')", "not a finite")


def test_refused_inset_argument() -> None:
    with pytest.raises(TerrainError, match="inset_m"):
        terrain_from_dict(valid_dict(), inset_m=-0.01)
    with pytest.raises(TerrainError, match="inset_m"):
        terrain_from_dict(valid_dict(), inset_m=float("nan"))


JSON_VALUES = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(10**30), 10**30)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=5),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=4), inner, max_size=4)
    ),
    max_leaves=12,
)


def _paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix] if prefix else []
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _paths(v, (*prefix, i))
    return out


VALID_PATHS = _paths(valid_dict())


@FAST
@given(path=st.sampled_from(VALID_PATHS), value=JSON_VALUES)
def test_any_malformed_shape_gives_terrain_error_only(path: tuple[Any, ...], value: Any) -> None:
    data = valid_dict()
    _set(list(path), value)(data)
    try:
        terrain = terrain_from_dict(data, source="fuzz.json")
    except TerrainError as err:
        assert str(err).startswith("fuzz.json: ")
    else:
        assert isinstance(terrain, Terrain)


@FAST
@given(value=JSON_VALUES)
def test_any_top_level_value_gives_terrain_error_only(value: Any) -> None:
    try:
        terrain_from_dict(value, source="fuzz.json")
    except TerrainError as err:
        assert str(err).startswith("fuzz.json: ")


# --------------------------------------------------------------------------- accepted variants


def test_valid_file_loads_with_task(tmp_path: Path) -> None:
    terrain = load_terrain(write(tmp_path, valid_dict(), "two.json"))
    assert terrain.name == "two"
    assert [s.id for s in terrain.surfaces] == ["floor", "step"]
    assert terrain.task == Task(
        robot="hyq", gait="walk", start=Pose2D((0.0, 0.0), 0.0), goal=Pose2D((1.0, 0.0), 0.0)
    )
    assert terrain.source.endswith("two.json")


def test_optional_fields_have_defaults(tmp_path: Path) -> None:
    data = valid_dict()
    del data["name"], data["description"], data["task"]["goal"]["yaw"], data["task"]["robot"]
    data["task"]["footsteps"] = 8
    data["color"] = "grey"  # unknown keys are ignored
    terrain = load_terrain(write(tmp_path, data, "no_name.json"))
    assert terrain.name == "no_name" and terrain.description == ""
    assert terrain.task is not None and terrain.task.goal == Pose2D((1.0, 0.0), 0.0)
    assert terrain.task.robot is None and terrain.task.footsteps == 8
    del data["task"]
    assert terrain_from_dict(data).task is None


def test_given_normal_is_used_when_it_matches(tmp_path: Path) -> None:
    data = valid_dict()
    data["surfaces"][1]["normal"] = [0, 0, 2.0]  # any length
    surface = load_terrain(write(tmp_path, data)).surface("step")
    np.testing.assert_allclose(surface.normal, [0, 0, 1])
    assert surface.offset == pytest.approx(0.1)


def test_slightly_non_planar_within_tolerance_is_accepted() -> None:
    data = valid_dict()
    data["surfaces"][1]["vertices"][2][2] += 0.5 * PLANARITY_TOL_M
    surface = terrain_from_dict(data).surface("step")
    assert all(
        abs(surface.signed_distance_to_plane(v)) <= PLANARITY_TOL_M for v in surface.vertices
    )


def test_numpy_and_tuple_inputs_are_accepted() -> None:
    data = valid_dict()
    data["surfaces"][0]["vertices"] = np.array(square(-0.6, 0.5, -0.6, 0.6))
    data["surfaces"][1]["vertices"] = tuple(tuple(v) for v in square(0.5, 1.5, -0.6, 0.6, 0.1))
    terrain = terrain_from_dict(data)
    assert terrain.height_at(1.0, 0.0) == pytest.approx(0.1)


def test_collinear_middle_vertex_is_accepted() -> None:
    data = valid_dict()
    data["surfaces"][1]["vertices"].insert(1, [1.0, -0.6, 0.1])
    surface = terrain_from_dict(data).surface("step")
    assert surface.area_m2 == pytest.approx(1.2)
    assert surface.A.shape == (5, 3)


def test_unknown_surface_id_raises_terrain_error() -> None:
    terrain = terrain_from_dict(valid_dict(), source="two.json")
    with pytest.raises(TerrainError, match=r"two\.json: surfaces: no surface with id 'roof'"):
        terrain.surface("roof")


def test_arrays_are_read_only() -> None:
    surface = terrain_from_dict(valid_dict()).surface("step")
    with pytest.raises(ValueError):
        surface.vertices[0, 0] = 5.0


# --------------------------------------------------------------------------- geometry and H-rep


def inclined_terrain() -> Terrain:
    """A ramp rising 25 deg in +x, and a quad tilted about a skew axis."""
    rise = math.tan(math.radians(25))
    tilt = rotation(np.array([1.0, 1.0, 0.0]) / math.sqrt(2), math.radians(35))
    quad2d = np.array([[0, 0, 0], [0.8, -0.1, 0], [1.0, 0.5, 0], [0.1, 0.7, 0]], dtype=float)
    quad = quad2d @ tilt.T + np.array([3.0, 1.0, 0.5])
    return terrain_from_dict(
        {
            "schema_version": "1",
            "surfaces": [
                {
                    "id": "ramp",
                    "friction": 0.6,
                    "vertices": [[0, -0.5, 0], [1, -0.5, rise], [1, 0.5, rise], [0, 0.5, 0]],
                },
                {"id": "skew", "friction": 0.6, "vertices": quad.tolist()},
            ],
        }
    )


def rotation(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rodrigues' rotation matrix about a unit axis."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle_rad) * k + (1 - math.cos(angle_rad)) * (k @ k)


def test_plane_normal_offset_and_height() -> None:
    ramp = inclined_terrain().surface("ramp")
    angle = math.radians(25)
    np.testing.assert_allclose(ramp.normal, [-math.sin(angle), 0, math.cos(angle)], atol=1e-12)
    assert ramp.height_at(0.5, 0.3) == pytest.approx(0.5 * math.tan(angle))
    p = np.array([0.5, 0.0, ramp.height_at(0.5, 0.0)])
    assert ramp.signed_distance_to_plane(p) == pytest.approx(0.0, abs=1e-12)
    assert ramp.signed_distance_to_plane(p + 0.1 * ramp.normal) == pytest.approx(0.1)
    assert ramp.signed_distance_to_plane(p - [0, 0, 0.1]) < 0
    assert ramp.area_m2 == pytest.approx(1.0 / math.cos(angle))
    assert ramp.centroid == pytest.approx([0.5, 0.0, 0.5 * math.tan(angle)])


@pytest.mark.parametrize("sid", ["ramp", "skew"])
def test_hrep_rows_are_in_plane_unit_and_tight(sid: str) -> None:
    surface = inclined_terrain().surface(sid)
    n = len(surface.vertices)
    assert surface.A.shape == (n, 3) and surface.b.shape == (n,)
    np.testing.assert_allclose(np.linalg.norm(surface.A, axis=1), 1.0)
    np.testing.assert_allclose(surface.A @ surface.normal, 0.0, atol=1e-12)
    slack = surface.b[:, None] - surface.A @ surface.vertices.T  # (edge, vertex)
    assert np.all(slack >= -1e-9)
    for k in range(n):  # edge k is tight at vertices k and k+1
        assert slack[k, k] == pytest.approx(0, abs=1e-9)
        assert slack[k, (k + 1) % n] == pytest.approx(0, abs=1e-9)


def test_contains_inside_outside_and_off_plane() -> None:
    ramp = inclined_terrain().surface("ramp")
    inside = np.array([0.5, 0.2, ramp.height_at(0.5, 0.2)])
    assert ramp.contains(inside)
    assert ramp.contains_xy(0.5, 0.2)
    assert not ramp.contains(inside + [0, 0, 0.01])  # above the plane
    assert ramp.contains(inside + 1e-7 * ramp.normal)  # within tol_m
    assert ramp.contains(inside + [0, 0, 0.01], tol_m=0.02)
    outside = np.array([1.2, 0.0, ramp.height_at(1.2, 0.0)])  # on the plane, past the top edge
    assert not ramp.contains(outside)
    assert not ramp.contains_xy(1.2, 0.0)
    assert not ramp.contains_xy(0.5, 0.6)
    assert ramp.contains_xy(1.0, 0.5)  # a corner, boundary included
    with pytest.raises(ValueError):
        ramp.contains([1.0, 2.0])


@pytest.mark.parametrize("sid", ["ramp", "skew"])
def test_hrep_agrees_with_shapely(sid: str) -> None:
    surface = inclined_terrain().surface(sid)
    footprint = Polygon(surface.vertices[:, :2])  # vertical projection
    rng = np.random.default_rng(7)
    lo, hi = surface.vertices[:, :2].min(axis=0) - 0.2, surface.vertices[:, :2].max(axis=0) + 0.2
    checked = 0
    for x, y in rng.uniform(lo, hi, size=(2000, 2)):
        if footprint.exterior.distance(Point(x, y)) < 1e-6:
            continue
        inside = footprint.contains(Point(x, y))
        p = np.array([x, y, surface.height_at(x, y)])
        assert bool(np.all(surface.A @ p <= surface.b)) == inside
        assert surface.contains(p) == inside
        assert surface.contains_xy(x, y) == inside
        checked += 1
    assert checked > 1900


def test_surfaces_under_sorts_highest_first_and_height_at() -> None:
    data = valid_dict()
    data["surfaces"].append(
        {"id": "shelf", "friction": 0.5, "vertices": square(0.8, 1.2, -0.2, 0.2, 0.3)}
    )
    terrain = terrain_from_dict(data)
    assert [s.id for s in terrain.surfaces_under(1.0, 0.0)] == ["shelf", "step"]
    assert terrain.height_at(1.0, 0.0) == pytest.approx(0.3)
    assert terrain.height_at(1.0, 0.5) == pytest.approx(0.1)
    assert terrain.height_at(0.0, 0.0) == pytest.approx(0.0)
    assert terrain.height_at(5.0, 0.0) is None
    assert [s.id for s in terrain.surfaces_under(0.81, 0.0, inset=True)] == ["step"]
    lo, hi = terrain.bounds
    np.testing.assert_allclose(lo, [-0.6, -0.6, 0.0])
    np.testing.assert_allclose(hi, [1.5, 0.6, 0.3])


# --------------------------------------------------------------------------- insets


def assert_valid_inset(surface: Surface) -> None:
    assert surface.inset_vertices is not None
    assert surface.inset_A is not None and surface.inset_b is not None
    d = surface.inset_m
    verts = surface.inset_vertices
    # every inset vertex is at least inset_m from every edge of the original polygon
    assert np.all(surface.b[:, None] - surface.A @ verts.T >= d - 1e-6)
    # on the plane, and inside the original
    np.testing.assert_allclose(verts @ surface.normal, surface.offset, atol=1e-9)
    assert all(surface.contains(v) for v in verts)
    # its own H-rep is tight and in-plane
    np.testing.assert_allclose(surface.inset_A @ surface.normal, 0.0, atol=1e-9)
    assert np.all(surface.inset_A @ verts.T <= surface.inset_b[:, None] + 1e-9)
    # CCW seen from the normal side
    centred = verts - verts.mean(axis=0)
    newell = np.sum(np.cross(centred, np.roll(centred, -1, axis=0)), axis=0)
    assert newell @ surface.normal > 0


def test_inset_of_a_rectangle() -> None:
    step = terrain_from_dict(valid_dict()).surface("step")
    assert step.inset_m == DEFAULT_INSET_M
    assert_valid_inset(step)
    assert step.inset_vertices is not None and len(step.inset_vertices) == 4
    expected = (1.0 - 2 * DEFAULT_INSET_M) * (1.2 - 2 * DEFAULT_INSET_M)
    assert Polygon(step.inset_vertices[:, :2]).area == pytest.approx(expected)
    assert step.contains([0.52, 0.0, 0.1]) and not step.contains([0.52, 0.0, 0.1], inset=True)
    assert step.contains([0.54, 0.0, 0.1], inset=True)
    assert step.contains_xy(0.54, 0.0, inset=True) and not step.contains_xy(0.52, 0.0, inset=True)


@pytest.mark.parametrize("sid", ["ramp", "skew"])
def test_inset_of_inclined_surfaces(sid: str) -> None:
    assert_valid_inset(inclined_terrain().surface(sid))


def test_inset_is_none_for_a_tiny_surface() -> None:
    data = valid_dict()
    data["surfaces"].append(
        {"id": "pebble", "friction": 0.7, "vertices": square(3.0, 3.05, 0.0, 0.05)}
    )
    terrain = terrain_from_dict(data)
    pebble = terrain.surface("pebble")
    assert pebble.inset_vertices is None and pebble.inset_A is None and pebble.inset_b is None
    assert pebble.contains([3.025, 0.025, 0.0])
    assert not pebble.contains([3.025, 0.025, 0.0], inset=True)
    assert not pebble.contains_xy(3.025, 0.025, inset=True)
    assert terrain.surfaces_under(3.025, 0.025, inset=True) == []
    assert "EMPTY" in summarize(terrain)


def test_inset_zero_and_custom_margin() -> None:
    step = terrain_from_dict(valid_dict(), inset_m=0.0).surface("step")
    assert step.inset_vertices is not None
    np.testing.assert_allclose(step.inset_vertices, step.vertices, atol=1e-12)
    wide = terrain_from_dict(valid_dict(), inset_m=0.2).surface("step")
    assert_valid_inset(wide)
    assert Polygon(wide.inset_vertices[:, :2]).area == pytest.approx(0.6 * 0.8)


# --------------------------------------------------------------------------- round trip


def assert_same_terrain(a: Terrain, b: Terrain) -> None:
    assert (a.name, a.description, a.task) == (b.name, b.description, b.task)
    assert [s.id for s in a.surfaces] == [s.id for s in b.surfaces]
    for sa, sb in zip(a.surfaces, b.surfaces, strict=True):
        np.testing.assert_allclose(sa.vertices, sb.vertices)
        np.testing.assert_allclose(sa.normal, sb.normal, atol=1e-12)
        np.testing.assert_allclose(sa.A, sb.A, atol=1e-12)
        np.testing.assert_allclose(sa.b, sb.b, atol=1e-12)
        assert sa.friction == sb.friction and sa.offset == pytest.approx(sb.offset)


def test_round_trip_through_to_dict_and_json() -> None:
    data = valid_dict()
    data["task"]["footsteps"] = 12
    data["surfaces"][1]["normal"] = [0, 0, 1]
    terrain = inclined_terrain()
    for original in (terrain_from_dict(data), terrain):
        exported = original.to_dict()
        assert exported["schema_version"] == SCHEMA_VERSION
        again = terrain_from_dict(json.loads(json.dumps(exported, allow_nan=False)))
        assert_same_terrain(original, again)
        assert again.to_dict() == exported
    exported = terrain_from_dict(data).to_dict()
    assert "normal" not in exported["surfaces"][0]  # computed: not written back
    assert exported["surfaces"][1]["normal"] == [0.0, 0.0, 1.0]  # given: kept
    assert exported["task"]["footsteps"] == 12


# --------------------------------------------------------------------------- bundled terrains


def stance(pose: Pose2D) -> list[tuple[float, float]]:
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    hx, hy = HYQ_HALF_STANCE_M
    return [
        (pose.xy[0] + c * dx - s * dy, pose.xy[1] + s * dx + c * dy)
        for dx in (hx, -hx)
        for dy in (hy, -hy)
    ]


def test_bundled_terrain_list() -> None:
    assert set(bundled_terrains()) == EXPECTED_TERRAINS
    assert bundled_terrains() == sorted(bundled_terrains())
    assert bundled_terrain_dir() == Path(terrain_module.__file__).parent / "data" / "terrains"
    assert load_terrain("flat").name == load_terrain("flat.json").name == "flat"


@pytest.mark.parametrize("name", sorted(EXPECTED_TERRAINS))
def test_bundled_terrain_is_valid_and_its_task_fits(name: str) -> None:
    path = bundled_terrain_dir() / f"{name}.json"
    raw = json.loads(path.read_text())
    assert raw["schema_version"] == SCHEMA_VERSION and raw["name"] == name
    assert path.read_text().startswith('{\n  "schema_version"')  # indent 2
    terrain = load_terrain(path)
    assert len(terrain.description) > 20
    assert all(s.normal[2] > 0 for s in terrain.surfaces)
    assert all(s.inset_vertices is not None for s in terrain.surfaces)
    for s in raw["surfaces"]:
        assert all(round(c, 4) == c for v in s["vertices"] for c in v)
    task = terrain.task
    assert task is not None and task.robot in ("hyq", "go1") and task.gait in ("walk", "trot", "free")
    assert task.start is not None and task.goal is not None
    for pose in (task.start, task.goal):
        assert terrain.height_at(*pose.xy) is not None
        for foot in stance(pose):
            assert terrain.height_at(*foot) is not None, (name, pose, foot)
            assert terrain.surfaces_under(*foot, inset=True), (name, pose, foot)
    # the start stance stands on one surface
    start_ids = [{s.id for s in terrain.surfaces_under(*f, inset=True)} for f in stance(task.start)]
    assert set.intersection(*start_ids)
    if name.startswith("turn_"):  # a turn: the goal yaw is a quarter turn or more away
        assert abs(task.goal.yaw - task.start.yaw) >= math.pi / 2 - 1e-6  # yaw written with 6 decimals
        assert math.dist(task.start.xy, task.goal.xy) <= 1.7
    else:
        lo, hi = LONG_COURSES.get(name, (0.8, 3.2))
        assert lo <= math.dist(task.start.xy, task.goal.xy) <= hi
    text = summarize(terrain)
    assert name in text and f"{len(terrain.surfaces)} surface" in text and f"task: robot {task.robot}" in text


def test_bundled_terrain_shapes() -> None:
    def slopes_deg(name: str) -> list[float]:
        return [round(math.degrees(math.acos(s.normal[2])), 1) for s in load_terrain(name).surfaces]

    for riser in (10, 20, 30):
        stairs = load_terrain(f"stairs_{riser}cm")
        heights = [s.vertices[0, 2] for s in stairs.surfaces]
        assert heights == pytest.approx([0, riser / 100, 2 * riser / 100, 3 * riser / 100])
        # 10 cm: treads longer than HyQ's hip spacing (a level body spans one riser at a time);
        # 20 and 30 cm: 0.35 m treads, risers beyond the legs' vertical reach (infeasibility cases)
        tread = 0.80 if riser == 10 else 0.35
        assert [s.area_m2 for s in stairs.surfaces[1:3]] == pytest.approx([tread * 1.2] * 2)
    assert slopes_deg("slope") == [0.0, 15.0, 0.0]
    roof = load_terrain("roof")
    assert slopes_deg("roof")[1:] == [20.0, 20.0]
    assert roof.surface("roof_left").normal[1] == pytest.approx(
        -roof.surface("roof_right").normal[1]
    )
    assert roof.task is not None and roof.task.gait == "free"
    gap = load_terrain("gap_30cm")
    assert gap.surfaces[1].vertices[:, 0].min() - gap.surfaces[0].vertices[:, 0].max() == (
        pytest.approx(0.30)
    )
    stones = load_terrain("stepping_stones")
    assert 4 <= sum(s.area_m2 < 0.1 for s in stones.surfaces) <= 6
    assert [len(load_terrain(n).surfaces) for n in ("exp1_step_up", "exp2_gap_and_step")] == [3, 3]
    assert len(load_terrain("exp3_stones").surfaces) == 4
    exp4 = load_terrain("exp4_uneven")
    assert len(exp4.surfaces) == 3 and exp4.task is not None and exp4.task.gait == "walk"
    assert 5.0 <= max(slopes_deg("exp4_uneven")) <= 10.0
    assert slopes_deg("ramp_20deg") == [0.0, 20.0, 0.0]
    assert slopes_deg("ramp_go1_15deg") == [0.0, 15.0, 0.0]
    go1_stairs = load_terrain("stairs_go1_8cm")
    assert [s.vertices[0, 2] for s in go1_stairs.surfaces] == pytest.approx([0, 0.08, 0.16, 0.24])
    assert go1_stairs.task is not None and go1_stairs.task.robot == "go1"
    for name, turn_rad, distance_m in (("turn_in_place", math.pi, 0.0), ("turn_walking", math.pi / 2, 1.1)):
        task = load_terrain(name).task
        assert task is not None and task.goal is not None and task.start is not None
        assert task.goal.yaw == pytest.approx(turn_rad, abs=1e-6)
        assert math.dist(task.goal.xy, task.start.xy) == pytest.approx(distance_m)
    assert len({round(float(s.centroid[2]), 3) for s in exp4.surfaces}) == 3


# --------------------------------------------------------------------------- property tests


@st.composite
def tilted_convex_polygons(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, Polygon, np.ndarray]:
    """(vertices (n,3), rotation R, 2-D polygon before R, translation) with n_z > 0.3."""
    coordinate = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)
    points = draw(st.lists(st.tuples(coordinate, coordinate), min_size=3, max_size=12))
    hull = MultiPoint(points).convex_hull
    assume(hull.geom_type == "Polygon" and hull.area > 1e-2)
    hull = orient(hull, sign=1.0)
    ring = np.asarray(hull.exterior.coords)[:-1]
    edges = np.roll(ring, -1, axis=0) - ring
    assume(np.linalg.norm(edges, axis=1).min() > 1e-3)
    cross = (
        edges[:, 0] * np.roll(edges, -1, axis=0)[:, 1]
        - edges[:, 1] * np.roll(edges, -1, axis=0)[:, 0]
    )
    assume(cross.min() > 1e-6)  # strictly convex corners
    azimuth = draw(st.floats(0.0, 2 * math.pi))
    tilt = draw(st.floats(0.0, math.acos(0.3)))
    yaw = draw(st.floats(0.0, 2 * math.pi))
    axis = np.array([math.cos(azimuth), math.sin(azimuth), 0.0])
    R = rotation(axis, tilt) @ rotation(np.array([0.0, 0.0, 1.0]), yaw)
    shift = np.array(draw(st.tuples(coordinate, coordinate, coordinate))) * 5
    vertices = np.column_stack([ring, np.zeros(len(ring))]) @ R.T + shift
    return vertices, R, hull, shift


def surface_from(vertices: np.ndarray, **extra: Any) -> Surface:
    data = {
        "schema_version": "1",
        "surfaces": [{"id": "poly", "friction": 0.8, "vertices": vertices.tolist(), **extra}],
    }
    return terrain_from_dict(data, source="poly.json").surfaces[0]


@FAST
@given(tilted_convex_polygons())
def test_random_convex_polygons_validate(case: tuple[np.ndarray, np.ndarray, Polygon, Any]) -> None:
    vertices, R, hull, _ = case
    surface = surface_from(vertices)
    np.testing.assert_allclose(surface.normal, R[:, 2], atol=1e-9)
    assert surface.normal[2] > 0.3 - 1e-9
    assert surface.area_m2 == pytest.approx(hull.area, rel=1e-9)
    assert surface.contains(surface.centroid)
    assert surface.contains_xy(*surface.centroid[:2])
    assert surface.contains_xy(*surface.centroid[:2], inset=True) == surface.contains(
        surface.centroid, inset=True
    )
    given_normal = surface_from(vertices, normal=(R[:, 2] * 3).tolist())
    np.testing.assert_allclose(given_normal.A, surface.A, atol=1e-9)


@FAST
@given(tilted_convex_polygons(), st.floats(1e-4, 0.2))
def test_points_pushed_past_an_edge_are_outside(
    case: tuple[np.ndarray, np.ndarray, Polygon, Any], push_m: float
) -> None:
    surface = surface_from(case[0])
    n = len(surface.vertices)
    for k in range(n):
        mid = 0.5 * (surface.vertices[k] + surface.vertices[(k + 1) % n])
        assert surface.contains(mid)
        assert not surface.contains(mid + push_m * surface.A[k])
        assert not surface.contains_xy(*(mid + push_m * surface.A[k])[:2])
        assert not surface.contains(mid + push_m * surface.normal)


@FAST
@given(tilted_convex_polygons())
def test_reversed_random_polygons_are_refused_as_clockwise(
    case: tuple[np.ndarray, np.ndarray, Polygon, Any],
) -> None:
    vertices, R, _, _ = case
    for extra in ({}, {"normal": R[:, 2].tolist()}):
        with pytest.raises(TerrainError, match="clockwise: reverse the vertex order") as info:
            surface_from(vertices[::-1], **extra)
        assert "poly.json: surfaces[0].vertices (id 'poly')" in str(info.value)


@FAST
@given(
    tilted_convex_polygons(),
    st.just(0.0) | st.floats(1e-6, 0.3) | st.floats(0.0, 1e-8),
    st.integers(0, 2**32 - 1),
)
def test_hrep_matches_shapely_on_random_polygons(
    case: tuple[np.ndarray, np.ndarray, Polygon, np.ndarray], inset_m: float, seed: int
) -> None:
    vertices, R, hull, shift = case
    data = {
        "schema_version": "1",
        "surfaces": [{"id": "poly", "friction": 0.8, "vertices": vertices.tolist()}],
    }
    surface = terrain_from_dict(data, inset_m=inset_m).surfaces[0]
    rng = np.random.default_rng(seed)
    minx, miny, maxx, maxy = hull.bounds
    for q in rng.uniform([minx - 0.1, miny - 0.1], [maxx + 0.1, maxy + 0.1], size=(50, 2)):
        if hull.exterior.distance(Point(q)) < 1e-6:
            continue
        p = R @ np.array([q[0], q[1], 0.0]) + shift  # the same point, on the tilted plane
        assert bool(np.all(surface.A @ p <= surface.b)) == hull.contains(Point(q))
        assert surface.contains(p) == hull.contains(Point(q))
    if surface.inset_vertices is None:
        assert hull.buffer(-surface.inset_m, join_style="mitre").area < 1e-9
    else:
        assert_valid_inset(surface)
        shrunk = hull.buffer(-inset_m, join_style="mitre") if inset_m > 1e-9 else hull
        assert Polygon((surface.inset_vertices - shift) @ R[:, :2]).area == pytest.approx(
            shrunk.area, rel=1e-6, abs=1e-9
        )
