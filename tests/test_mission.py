"""Tests of the mission file format (gcs_bezier.mission)."""

from __future__ import annotations

import copy
import itertools
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_bezier.mission import (
    Mission,
    MissionError,
    Obstacle,
    load_mission,
    mission_to_dict,
    parse_mission,
)

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.yaml"))
EXAMPLE_NAMES = [
    "paper_ex1_two_drones.yaml",
    "paper_ex2_five_drones.yaml",
    "swap16.yaml",
    "swap50.yaml",
]

BASE_YAML = """\
name: test
dims: 3
planner:
  degree: 8
  segments: 1
  duration: 12.0
  cost_derivative: 3
  constraints: adaptive
limits:
  v_max: [3.0, 3.0, 2.0]
  a_max: [4.0, 4.0, 3.0]
  safety_distance: 2.0
drones:
  - id: d1
    start: {position: [0, 0, -5]}
    goal: {position: [20, 0, -5]}
  - id: d2
    start: {position: [0, 6, -5], velocity: [0, 0, 0], acceleration: [0, 0, 0]}
    goal: {position: [20, -2, -5]}
  - id: d3
    start: {position: [0, 12, -5]}
    goal: {position: [20, 12, -5]}
obstacles:
  - {id: pillar, type: cylinder, center: [10, 1], radius: 1.5}
  - {id: ball, type: sphere, center: [10, -4, -5], radius: 1.0}
"""


def base() -> dict[str, Any]:
    """A fresh valid mission dict."""
    return yaml.safe_load(BASE_YAML)


def problems_of(data: Any) -> list[str]:
    """The problem lines of parse_mission(data); fails if it does not raise."""
    with pytest.raises(MissionError) as info:
        parse_mission(data)
    err = info.value
    assert err.problems, "MissionError without problems"
    # str(err): one line per problem, each prefixed by the source.
    assert str(err).splitlines() == [f"<mission>: {p}" for p in err.problems]
    return err.problems


def one_problem(data: Any, *fragments: str) -> str:
    """Exactly one problem, containing every fragment."""
    problems = problems_of(data)
    assert len(problems) == 1, problems
    for fragment in fragments:
        assert fragment in problems[0], (fragment, problems[0])
    return problems[0]


def write(tmp_path: Path, text: str, name: str = "m.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


# ------------------------------------------------------------------------------------------
# Examples
# ------------------------------------------------------------------------------------------


def test_all_examples_present() -> None:
    assert [p.name for p in EXAMPLES] == sorted(EXAMPLE_NAMES)


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_example_loads(path: Path) -> None:
    m = load_mission(path)
    assert isinstance(m, Mission)
    assert m.name == path.stem
    for d in m.drones:
        for state in (d.start, d.goal):
            assert len(state.position) == len(state.velocity) == len(state.acceleration) == m.dims
    assert len(m.limits.v_max) == len(m.limits.a_max) == m.dims
    # Sanity of the scenario (not a validation rule): starts and goals are separated.
    for attr in ("start", "goal"):
        points = np.array([getattr(d, attr).position for d in m.drones])
        for a, b in itertools.combinations(points, 2):
            assert np.linalg.norm(a - b) > 1.5 * m.limits.safety_distance


def test_paper_ex1_contents() -> None:
    m = load_mission(ROOT / "examples" / "paper_ex1_two_drones.yaml")
    assert (m.dims, m.planner.degree, m.planner.segments) == (2, 6, 1)
    assert m.planner.cost_derivative == 3 and m.planner.constraint_kind == "adaptive"
    assert m.limits.safety_distance == 2.0
    assert {o.type for o in m.obstacles} == {"sphere", "cylinder"}
    assert sorted(o.appear_at for o in m.obstacles if o.moving) == [5.6, 6.8]
    assert all(o.appear_at == 0.0 for o in m.obstacles if not o.moving)
    assert all(len(o.center) == 2 for o in m.obstacles)


def test_paper_ex2_contents() -> None:
    m = load_mission(ROOT / "examples" / "paper_ex2_five_drones.yaml")
    assert m.dims == 3 and m.planner.duration == "min" and m.planner.min_time
    assert m.limits.v_max == (3.0, 3.0, 2.0) and m.limits.a_max == (4.0, 4.0, 3.0)
    assert m.origin is not None and m.origin.lat == pytest.approx(47.397742)
    assert len(m.drones) == 5
    for i, d in enumerate(m.drones):
        start, goal = np.array(d.start.position), np.array(d.goal.position)
        angle = math.radians(72 * i)
        assert start[:2] == pytest.approx([8 * math.cos(angle), 8 * math.sin(angle)], abs=1e-3)
        assert goal[:2] == pytest.approx(-start[:2], abs=1e-9)
        assert start[2] == goal[2] == -5.0
        assert d.link == f"udpin://0.0.0.0:{14540 + i}" and d.system_id == i + 1


@pytest.mark.parametrize(
    ("name", "count", "radius", "duration"),
    [("swap16.yaml", 16, 12.0, 20.0), ("swap50.yaml", 50, 25.0, 30.0)],
)
def test_swap_examples_are_antipodal(name: str, count: int, radius: float, duration: float) -> None:
    m = load_mission(ROOT / "examples" / name)
    assert len(m.drones) == count and m.planner.duration == duration
    assert [d.system_id for d in m.drones] == list(range(1, count + 1))
    assert len({d.link for d in m.drones}) == count
    for d in m.drones:
        start, goal = np.array(d.start.position), np.array(d.goal.position)
        assert np.linalg.norm(start[:2]) == pytest.approx(radius, abs=1e-3)
        assert goal[:2] == pytest.approx(-start[:2], abs=1e-9)
        assert goal[2] == start[2]


def test_swap50_layers() -> None:
    m = load_mission(ROOT / "examples" / "swap50.yaml")
    zs = [d.start.position[2] for d in m.drones]
    assert zs.count(-5.0) == 25 and zs.count(-9.0) == 25


def test_docs_example_loads(tmp_path: Path) -> None:
    text = (ROOT / "docs" / "mission-format.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```yaml\n(.*?)```", text, flags=re.S)
    assert blocks
    for i, block in enumerate(blocks):
        m = load_mission(write(tmp_path, block, f"doc{i}.yaml"))
        assert isinstance(m, Mission)


# ------------------------------------------------------------------------------------------
# Normalisation and defaults
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dims", [2, 3])
def test_scalar_limits_expand_to_dims(dims: int) -> None:
    data = base()
    data["dims"] = dims
    data["limits"]["v_max"] = 3
    data["limits"]["a_max"] = 4.5
    for d in data["drones"]:
        d["start"] = {"position": d["start"]["position"][:dims]}
        d["goal"]["position"] = d["goal"]["position"][:dims]
    data["obstacles"] = [data["obstacles"][0]]
    m = parse_mission(data)
    assert m.limits.v_max == (3.0,) * dims
    assert m.limits.a_max == (4.5,) * dims
    assert all(isinstance(x, float) for x in m.limits.v_max)


def test_defaults_fill_zeros() -> None:
    data = base()
    data["obstacles"].append({"id": "w", "type": "sphere", "center": [1, 2, 3], "radius": 1})
    m = parse_mission(data)
    d1 = m.drone("d1")
    assert d1.start.velocity == (0.0, 0.0, 0.0)
    assert d1.start.acceleration == (0.0, 0.0, 0.0)
    assert d1.goal.velocity == (0.0, 0.0, 0.0)
    assert d1.link is None and d1.system_id is None
    assert m.frame == "ned" and m.origin is None
    assert m.planner.max_iterations == 30 and m.planner.tolerance == 1e-3
    assert m.planner.replan_tolerance == 5e-3
    assert m.obstacle("pillar").velocity == (0.0, 0.0)
    assert m.obstacle("w").velocity == (0.0, 0.0, 0.0)
    assert m.obstacle("w").appear_at == 0.0


def test_dims_and_obstacles_default() -> None:
    data = base()
    del data["dims"]
    del data["obstacles"]
    m = parse_mission(data)
    assert m.dims == 3 and m.obstacles == []


def test_drone_lookup() -> None:
    m = parse_mission(base())
    assert m.drone("d2").goal.position == (20.0, -2.0, -5.0)
    with pytest.raises(KeyError):
        m.drone("nope")


@pytest.mark.parametrize(
    ("text", "kind", "param"),
    [
        ("hull", "hull", 0),
        ("adaptive", "adaptive", 0),
        ("elevate:3", "elevate", 3),
        ("subdivide:8", "subdivide", 8),
        ("subdivide:64", "subdivide", 64),
    ],
)
def test_constraint_parsing(text: str, kind: str, param: int) -> None:
    data = base()
    data["planner"]["constraints"] = text
    planner = parse_mission(data).planner
    assert planner.constraints == text
    assert (planner.constraint_kind, planner.constraint_param) == (kind, param)


def test_center_at_moving_obstacle() -> None:
    o = Obstacle(
        id="w", type="sphere", center=(15, 8, -5), radius=1.0, velocity=(0, -1, 0), appear_at=5.6
    )
    assert o.center_at(0.0) == pytest.approx([15, 8, -5])
    assert o.center_at(2.5) == pytest.approx([15, 5.5, -5])
    t = np.array([[0.0, 1.0], [2.0, 3.0]])
    out = o.center_at(t)
    assert out.shape == (2, 2, 3)
    assert out[1, 1] == pytest.approx([15, 5, -5])
    static = Obstacle(id="p", type="cylinder", center=(1, 2), radius=1.0)
    assert static.center_at(np.linspace(0, 10, 5)) == pytest.approx(np.tile([1, 2], (5, 1)))


def test_yaml_exponent_is_a_number(tmp_path: Path) -> None:
    text = BASE_YAML.replace("constraints: adaptive", "constraints: adaptive\n  tolerance: 1e-4")
    m = load_mission(write(tmp_path, text))
    assert m.planner.tolerance == 1e-4


def test_exponent_read_as_text_gets_a_hint() -> None:
    data = base()
    data["planner"]["tolerance"] = "1e-3"  # what yaml.safe_load gives for an unquoted 1e-3
    one_problem(data, "planner.tolerance: expected a number", "1.0e-3")


def test_numpy_input_is_accepted() -> None:
    data = base()
    data["drones"][0]["start"]["position"] = np.array([0.0, 0.0, -5.0])
    data["planner"]["degree"] = np.int64(8)
    data["limits"]["safety_distance"] = np.float64(2.0)
    m = parse_mission(data)
    assert m.drone("d1").start.position == (0.0, 0.0, -5.0)
    assert type(m.planner.degree) is int


# ------------------------------------------------------------------------------------------
# Round trip
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_mission_to_dict_round_trip(path: Path) -> None:
    m = load_mission(path)
    d = mission_to_dict(m)
    assert parse_mission(d) == m
    # Through YAML text too (safe_dump accepts only plain types).
    assert parse_mission(yaml.safe_load(yaml.safe_dump(d))) == m
    assert mission_to_dict(parse_mission(d)) == d


_finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)
_positive = st.floats(min_value=1e-3, max_value=1e3, allow_nan=False)


@st.composite
def _missions(draw: st.DrawFn) -> dict[str, Any]:
    dims = draw(st.sampled_from([2, 3]))
    vec = st.lists(_finite, min_size=dims, max_size=dims)
    limit = st.one_of(_positive, st.lists(_positive, min_size=dims, max_size=dims))
    n = draw(st.integers(min_value=1, max_value=4))
    drones = []
    for i in range(n):
        drone: dict[str, Any] = {
            "id": f"d{i}",
            "start": {"position": draw(vec)},
            "goal": {"position": draw(vec), "velocity": draw(vec)},
        }
        if draw(st.booleans()):
            drone["system_id"] = i + 1
            drone["link"] = f"udpin://0.0.0.0:{14540 + i}"
        drones.append(drone)
    obstacles = []
    for i in range(draw(st.integers(min_value=0, max_value=3))):
        kind = draw(st.sampled_from(["sphere", "cylinder"]))
        size = 2 if kind == "cylinder" else dims
        obstacle: dict[str, Any] = {
            "id": f"o{i}",
            "type": kind,
            "center": draw(st.lists(_finite, min_size=size, max_size=size)),
            "radius": draw(_positive),
        }
        if draw(st.booleans()):
            obstacle["velocity"] = draw(st.lists(_finite, min_size=size, max_size=size))
            obstacle["appear_at"] = draw(st.floats(min_value=0, max_value=100))
        obstacles.append(obstacle)
    return {
        "name": "random",
        "dims": dims,
        "planner": {
            "degree": draw(st.integers(min_value=5, max_value=20)),
            "segments": draw(st.integers(min_value=1, max_value=32)),
            "duration": draw(st.one_of(st.just("min"), _positive)),
            "cost_derivative": draw(st.integers(min_value=1, max_value=4)),
            "constraints": draw(st.sampled_from(["hull", "adaptive", "elevate:2", "subdivide:16"])),
        },
        "limits": {"v_max": draw(limit), "a_max": draw(limit), "safety_distance": draw(_positive)},
        "drones": drones,
        "obstacles": obstacles,
    }


@settings(max_examples=60, deadline=None)
@given(_missions())
def test_round_trip_random_missions(data: dict[str, Any]) -> None:
    m = parse_mission(data)
    assert len(m.limits.v_max) == m.dims
    assert parse_mission(mission_to_dict(m)) == m
    assert parse_mission(yaml.safe_load(yaml.safe_dump(mission_to_dict(m)))) == m


def test_mission_to_dict_is_plain() -> None:
    data = base()
    data["limits"]["v_max"] = 2.0
    data["origin"] = {"lat": 47.397742, "lon": 8.545594, "alt": 488.0}
    d = mission_to_dict(parse_mission(data))
    assert d["limits"]["v_max"] == [2.0, 2.0, 2.0]
    assert d["drones"][0]["start"]["velocity"] == [0.0, 0.0, 0.0]
    assert "link" not in d["drones"][0]
    assert d["origin"] == {"lat": 47.397742, "lon": 8.545594, "alt": 488.0}
    assert parse_mission(copy.deepcopy(d)) == parse_mission(data)


# ------------------------------------------------------------------------------------------
# Errors from files
# ------------------------------------------------------------------------------------------


def test_malformed_yaml_names_line(tmp_path: Path) -> None:
    text = "name: x\nplanner:\n  degree: 8\n   segments: 1\n"
    path = write(tmp_path, text)
    with pytest.raises(MissionError) as info:
        load_mission(path)
    message = str(info.value)
    assert str(path) in message
    assert "line 4" in message and "YAML" in message


def test_unclosed_bracket_names_line(tmp_path: Path) -> None:
    path = write(tmp_path, "name: x\nplanner: {degree: 8\n")
    with pytest.raises(MissionError, match=r"line \d+, column \d+: YAML syntax error"):
        load_mission(path)


def test_duplicate_yaml_key(tmp_path: Path) -> None:
    text = BASE_YAML + "name: again\n"
    with pytest.raises(MissionError) as info:
        load_mission(write(tmp_path, text))
    (problem,) = info.value.problems
    assert "duplicate key 'name'" in problem
    assert f"line {BASE_YAML.count(chr(10)) + 1}" in problem


def test_yaml_merge_keys_may_be_overridden(tmp_path: Path) -> None:
    text = BASE_YAML.replace(
        "drones:\n",
        "drones:\n  - &first\n    id: d0\n    start: {position: [0, -6, -5]}\n"
        "    goal: {position: [20, -6, -5]}\n  - <<: *first\n    id: d9\n",
    )
    m = load_mission(write(tmp_path, text))
    assert m.drone_ids[:2] == ["d0", "d9"]
    assert m.drone("d9").goal.position == (20.0, -6.0, -5.0)


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.yaml"
    with pytest.raises(MissionError) as info:
        load_mission(path)
    assert info.value.problems == ["file not found"]
    assert str(path) in str(info.value)
    assert isinstance(info.value, ValueError)


def test_directory_is_not_a_file(tmp_path: Path) -> None:
    with pytest.raises(MissionError, match="directory"):
        load_mission(tmp_path)


def test_top_level_list(tmp_path: Path) -> None:
    with pytest.raises(MissionError) as info:
        load_mission(write(tmp_path, "- name: x\n- dims: 3\n"))
    (problem,) = info.value.problems
    assert "top level must be a mapping" in problem and "list" in problem


def test_empty_file(tmp_path: Path) -> None:
    with pytest.raises(MissionError, match="top level must be a mapping"):
        load_mission(write(tmp_path, "# nothing\n"))


def test_parse_mission_rejects_non_dict() -> None:
    one_problem([1, 2], "top level must be a mapping")


def test_file_errors_name_the_field(tmp_path: Path) -> None:
    text = BASE_YAML.replace("degree: 8", "degree: eight")
    with pytest.raises(MissionError) as info:
        load_mission(write(tmp_path, text, "bad.yaml"))
    assert str(info.value).startswith(f"{tmp_path / 'bad.yaml'}: planner.degree: ")


# ------------------------------------------------------------------------------------------
# Validation errors: field path, id and what is wrong
# ------------------------------------------------------------------------------------------


def test_missing_drones() -> None:
    data = base()
    del data["drones"]
    one_problem(data, "missing field 'drones'")


def test_empty_drones() -> None:
    data = base()
    data["drones"] = []
    one_problem(data, "drones:", "at least 1")


def test_missing_goal_names_drone() -> None:
    data = base()
    del data["drones"][2]["goal"]
    assert one_problem(data) == "drones[d3]: missing field 'goal'"


def test_missing_id_falls_back_to_index() -> None:
    data = base()
    del data["drones"][1]["id"]
    assert one_problem(data) == "drones[1]: missing field 'id'"


def test_degree_wrong_type() -> None:
    data = base()
    data["planner"]["degree"] = "eight"
    assert one_problem(data) == "planner.degree: expected an integer (got 'eight')"


@pytest.mark.parametrize("value", [True, 8.5, "8"])
def test_degree_not_an_integer(value: Any) -> None:
    data = base()
    data["planner"]["degree"] = value
    one_problem(data, "planner.degree:", "expected an integer")


def test_degree_4_explains_why() -> None:
    data = base()
    data["planner"]["degree"] = 4
    problem = one_problem(data, "planner.degree:", "4 is too low", ">= 5")
    assert "first and last three control points" in problem


def test_degree_too_high() -> None:
    data = base()
    data["planner"]["degree"] = 21
    one_problem(data, "planner.degree:", "<= 20")


@pytest.mark.parametrize(
    ("field", "value", "fragment"),
    [
        ("segments", 0, ">= 1"),
        ("segments", 33, "<= 32"),
        ("cost_derivative", 0, ">= 1"),
        ("cost_derivative", 5, "<= 4"),
        ("max_iterations", 0, ">= 1"),
        ("tolerance", 0.0, "> 0"),
        ("replan_tolerance", -1e-3, "> 0"),
    ],
)
def test_planner_ranges(field: str, value: Any, fragment: str) -> None:
    data = base()
    data["planner"][field] = value
    one_problem(data, f"planner.{field}:", fragment, f"(got {value})")


@pytest.mark.parametrize("key", ["v_max", "a_max"])
def test_negative_limits(key: str) -> None:
    data = base()
    data["limits"][key] = -1.0
    assert one_problem(data) == f"limits.{key}: must be > 0 (got -1.0)"


def test_negative_limit_in_list() -> None:
    data = base()
    data["limits"]["a_max"] = [4.0, -2.0, 3.0]
    one_problem(data, "limits.a_max:", "> 0", "-2.0")


@pytest.mark.parametrize("value", [0, -2.0])
def test_nonpositive_safety_distance(value: float) -> None:
    data = base()
    data["limits"]["safety_distance"] = value
    one_problem(data, "limits.safety_distance:", "must be > 0")


def test_limits_length_mismatch() -> None:
    data = base()
    data["limits"]["v_max"] = [3.0, 3.0]
    one_problem(data, "limits.v_max:", "expected 3 numbers", "got 2")


def test_zero_radius_names_obstacle() -> None:
    data = base()
    data["obstacles"][1]["radius"] = 0
    assert one_problem(data) == "obstacles[ball].radius: must be > 0 (got 0)"


def test_bad_obstacle_type() -> None:
    data = base()
    data["obstacles"][1]["type"] = "cube"
    assert one_problem(data) == "obstacles[ball].type: must be one of sphere, cylinder (got 'cube')"


def test_negative_appear_at() -> None:
    data = base()
    data["obstacles"][0]["appear_at"] = -1
    one_problem(data, "obstacles[pillar].appear_at:", ">= 0")


def test_velocity_dims_mismatch() -> None:
    data = base()
    data["drones"][1]["start"]["velocity"] = [0, 0]
    assert one_problem(data) == "drones[d2].start.velocity: expected 3 numbers (dims: 3), got 2"


def test_position_dims_mismatch_in_2d() -> None:
    data = base()
    data["dims"] = 2
    data["limits"]["v_max"] = 3
    data["limits"]["a_max"] = 3
    data["obstacles"] = []
    for d in data["drones"]:
        d["start"] = {"position": d["start"]["position"][:2]}
        d["goal"]["position"] = d["goal"]["position"][:2]
    data["drones"][2]["goal"]["position"] = [1, 2, 3]
    assert one_problem(data) == "drones[d3].goal.position: expected 2 numbers (dims: 2), got 3"


def test_sphere_center_with_two_numbers_in_3d() -> None:
    data = base()
    data["obstacles"][1]["center"] = [10, -4]
    one_problem(data, "obstacles[ball].center:", "expected 3 numbers", "dims: 3", "got 2")


def test_cylinder_center_is_always_2d() -> None:
    data = base()
    data["obstacles"][0]["center"] = [10, 1, -5]
    one_problem(data, "obstacles[pillar].center:", "expected 2 numbers", "got 3")


def test_obstacle_velocity_must_match_center() -> None:
    data = base()
    data["obstacles"][0]["velocity"] = [0, 1, 0]
    one_problem(data, "obstacles[pillar].velocity:", "expected 2 numbers", "got 3")


def test_dims_problems_reported_with_field_errors() -> None:
    """A dimension problem is reported in the same pass as an unrelated field error."""
    data = base()
    data["drones"][1]["start"]["velocity"] = [0, 0]
    data["planner"]["degree"] = 4
    problems = problems_of(data)
    assert len(problems) == 2
    assert any(p.startswith("planner.degree:") for p in problems)
    assert "drones[d2].start.velocity: expected 3 numbers (dims: 3), got 2" in problems


@pytest.mark.parametrize(
    ("section", "key", "expected"),
    [
        ("limits", "safety_distnce", "did you mean 'safety_distance'"),
        ("planner", "degre", "did you mean 'degree'"),
        (None, "obstacle", "did you mean 'obstacles'"),
    ],
)
def test_unknown_key(section: str | None, key: str, expected: str) -> None:
    data = base()
    (data[section] if section else data)[key] = 1
    path = f"{section}.{key}" if section else key
    one_problem(data, f"{path}: unknown field", expected)


def test_unknown_key_in_drone_names_id() -> None:
    data = base()
    data["drones"][1]["start"]["velocty"] = [0, 0, 0]
    one_problem(data, "drones[d2].start.velocty: unknown field", "did you mean 'velocity'")


def test_duplicate_drone_id() -> None:
    data = base()
    data["drones"][2]["id"] = "d1"
    one_problem(data, "drones[d1].id:", "duplicate drone id 'd1'")


def test_duplicate_obstacle_id() -> None:
    data = base()
    data["obstacles"][1]["id"] = "pillar"
    one_problem(data, "obstacles[pillar].id:", "duplicate obstacle id 'pillar'")


@pytest.mark.parametrize("value", ["", "   "])
def test_empty_drone_id(value: str) -> None:
    data = base()
    data["drones"][0]["id"] = value
    one_problem(data, "drones[0].id:", "non-empty")


def test_numeric_drone_id_is_rejected() -> None:
    data = base()
    data["drones"][0]["id"] = 1
    one_problem(data, "drones[0].id:", "expected a string")


@pytest.mark.parametrize(
    ("value", "fragment"),
    [
        ("subdivide:x", "S must be a positive integer"),
        ("foo", "unknown constraint method 'foo'"),
        ("elevate", "needs a parameter"),
        ("elevate:0", "between 1 and 30"),
        ("elevate:31", "between 1 and 30"),
        ("subdivide:65", "between 1 and 64"),
        ("hull:2", "takes no parameter"),
        ("subdivide:-3", "positive integer"),
    ],
)
def test_bad_constraints(value: str, fragment: str) -> None:
    data = base()
    data["planner"]["constraints"] = value
    one_problem(data, "planner.constraints:", fragment)


@pytest.mark.parametrize("value", [-1.0, 0, "fast", "MIN", True, None])
def test_bad_duration(value: Any) -> None:
    data = base()
    data["planner"]["duration"] = value
    one_problem(data, "planner.duration:", "> 0", "'min'")


@pytest.mark.parametrize("value", [float("inf"), float("nan")])
def test_non_finite_numbers(value: float) -> None:
    data = base()
    data["drones"][0]["goal"]["position"] = [value, 0, -5]
    one_problem(data, "drones[d1].goal.position[0]:", "finite")
    data = base()
    data["planner"]["duration"] = value
    one_problem(data, "planner.duration:", "finite")


def test_non_finite_from_yaml(tmp_path: Path) -> None:
    text = BASE_YAML.replace("safety_distance: 2.0", "safety_distance: .inf")
    with pytest.raises(MissionError, match=r"limits\.safety_distance: must be a finite number"):
        load_mission(write(tmp_path, text))


def test_wrong_element_type_names_index() -> None:
    data = base()
    data["drones"][2]["start"]["position"] = [0, "a", -5]
    one_problem(data, "drones[d3].start.position[1]:", "expected a number", "'a'")


@pytest.mark.parametrize(
    ("field", "value", "fragment"),
    [
        ("frame", "enu", "must be one of ned"),
        ("dims", 4, "must be one of 2, 3"),
        ("origin", {"lat": 91.0, "lon": 8.5, "alt": 488.0}, "origin.lat: must be <= 90"),
        ("origin", {"lat": 47.0, "lon": -181, "alt": 488.0}, "origin.lon: must be >= -180"),
        ("origin", {"lat": 47.0, "lon": 8.5}, "origin: missing field 'alt'"),
    ],
)
def test_top_level_fields(field: str, value: Any, fragment: str) -> None:
    data = base()
    data[field] = value
    one_problem(data, fragment)


@pytest.mark.parametrize(("value", "fragment"), [(0, ">= 1"), (256, "<= 255"), ("1", "integer")])
def test_bad_system_id(value: Any, fragment: str) -> None:
    data = base()
    data["drones"][1]["system_id"] = value
    one_problem(data, "drones[d2].system_id:", fragment)


def test_link_must_be_a_string() -> None:
    data = base()
    data["drones"][0]["link"] = 14540
    one_problem(data, "drones[d1].link:", "expected a string")


def test_several_problems_one_per_line() -> None:
    data = base()
    data["planner"]["degree"] = 4
    data["limits"]["v_max"] = -1.0
    del data["drones"][2]["goal"]
    data["obstacles"][1]["type"] = "cube"
    problems = problems_of(data)
    assert len(problems) == 4
    heads = sorted(p.split(":")[0] for p in problems)
    assert heads == ["drones[d3]", "limits.v_max", "obstacles[ball].type", "planner.degree"]


def test_geometric_infeasibility_is_not_a_validation_error() -> None:
    data = base()
    data["drones"][1]["goal"]["position"] = [20, 0.5, -5]  # 0.5 m from d1's goal
    data["drones"][2]["start"]["position"] = [10, -4, -5]  # inside obstacle 'ball'
    assert isinstance(parse_mission(data), Mission)


# ------------------------------------------------------------------ flight settings


def test_flight_settings_defaults_and_values() -> None:
    m = parse_mission(base())
    assert (m.takeoff_altitude, m.stream_rate_hz, m.max_tracking_error) == (2.5, 20.0, 1.5)
    assert (m.on_arrival, m.on_abort, m.on_link_return) == ("hold", "hold", "hold")
    assert m.signing is None and m.geofence is None
    data = base()
    data.update(
        takeoff_altitude=4,
        stream_rate_hz=50,
        on_arrival="land",
        on_abort="land",
        on_link_return="resume",
        max_tracking_error=0.8,
        signing={"key_file": "fleet.key"},
    )
    m = parse_mission(data)
    assert (m.takeoff_altitude, m.stream_rate_hz, m.on_link_return) == (4.0, 50.0, "resume")
    assert m.signing is not None and m.signing.key_file == "fleet.key"
    assert m.signing.allow_unsigned is False


@pytest.mark.parametrize(
    ("field", "value", "fragment"),
    [
        ("stream_rate_hz", 200, "stream_rate_hz: must be <= 100"),
        ("stream_rate_hz", 0.5, "stream_rate_hz: must be >= 1"),
        ("takeoff_altitude", 0, "takeoff_altitude: must be > 0"),
        ("on_abort", "lnd", "on_abort: must be one of hold, land"),
        ("on_link_return", "rtl", "on_link_return: must be one of hold, resume, land"),
        ("max_tracking_error", -1, "max_tracking_error: must be > 0"),
        ("signing", {"key": "abc"}, "signing"),
    ],
)
def test_flight_settings_errors_name_the_field(field: str, value: Any, fragment: str) -> None:
    data = base()
    data[field] = value
    problems = problems_of(data)
    assert any(fragment in p for p in problems), problems


def test_geofence_shape_order_and_containment() -> None:
    data = base()
    data["geofence"] = {"min": [-30, -30], "max": [30, 30, 0]}
    one_problem(data, "geofence.min", "expected 3 numbers")
    data["geofence"] = {"min": [-30, -30, 0], "max": [30, 30, 0]}
    one_problem(data, "geofence.min", "must be below max", "on z")
    data["geofence"] = {"min": [-30, -30, -20], "max": [30, 30, 0]}
    m = parse_mission(data)
    assert m.geofence is not None and m.geofence.contains([0, 0, -5])
    assert not m.geofence.contains([0, 31, -5])
    first = data["drones"][0]["id"]
    data["geofence"] = {"min": [-30, -30, -20], "max": [30, 30, -5.5]}
    problems = problems_of(data)
    assert any(p.startswith(f"drones[{first}].") and "outside the geofence" in p for p in problems)
