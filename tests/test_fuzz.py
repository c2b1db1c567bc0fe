"""No crash on any input: mutated missions and plans through the CLI entry point, and one
regression test per attack that used to crash, hang or exhaust memory."""

from __future__ import annotations

import copy
import json
import math
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gcs_bezier.cli import EXIT_PIPE, main
from gcs_bezier.mission import parse_mission

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SMALL = EXAMPLES / "paper_ex1_two_drones.yaml"
MISSIONS = sorted(EXAMPLES.glob("*.yaml"))
FUZZ = settings(
    max_examples=150,
    deadline=5000,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)

# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """``main(argv)``; asserts a documented exit status and no traceback."""
    code = main(argv)
    out, err = capsys.readouterr()
    assert code in (0, 1, 2), (code, err[-2000:])
    assert "Traceback" not in err and "Traceback" not in out
    return code, out, err


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A certified plan of the two-drone example, made by ``gcs-bezier plan``."""
    path = tmp_path_factory.mktemp("plan") / "ex1.plan.json"
    assert main(["plan", str(SMALL), "-o", str(path), "-q"]) == 0
    return path


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


def mission_data(path: Path = SMALL) -> dict[str, Any]:
    return yaml.safe_load(path.read_text())


def write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def check_argv(plan: Path, mission: Path) -> list[str]:
    return ["check", str(plan), "--mission", str(mission)]


# --------------------------------------------------------------------------------------------
# Mutation strategies
# --------------------------------------------------------------------------------------------


def _paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every key/index path of a nested dict/list (the root excluded)."""
    if not isinstance(node, dict | list):
        return []
    out: list[tuple[Any, ...]] = []
    for key, child in node.items() if isinstance(node, dict) else enumerate(node):
        out.append((*prefix, key))
        out.extend(_paths(child, (*prefix, key)))
    return out


def _nested(depth: int) -> Any:
    value: Any = 1.0
    for _ in range(depth):
        value = [value]
    return value


WEIRD = st.one_of(
    st.sampled_from(
        [None, True, False, "", "1.0", "min", "é\u202e\U0001f600", [], {}, 0, -1, 2, 10**30]
    ),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e300, -1e300, 1e308, 1e-300, -0.0]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**400), max_value=10**400),
    st.text(max_size=20),
    st.integers(min_value=1, max_value=60).map(_nested),
)


@st.composite
def mutated(draw: st.DrawFn, data: Any) -> Any:
    """``data`` with one to three keys deleted or values replaced by odd ones."""
    data = copy.deepcopy(data)
    for _ in range(draw(st.integers(min_value=1, max_value=3))):
        paths = _paths(data)
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = data
        for key in path[:-1]:
            parent = parent[key]
        if draw(st.booleans()) and isinstance(parent, dict):
            del parent[path[-1]]
        else:
            parent[path[-1]] = draw(WEIRD)
    return data


YAML_TAILS = st.sampled_from(
    [
        "",
        "\nextra: &a [1, 2]\nmore: *a\n",
        "\nloop: &l [*l]\n",
        "\nx: " + "[" * 200 + "]" * 200 + "\n",
        "\n\ttab: 1\n",
        "\n- not a mapping\n",
        "\nbad: *undefined\n",
        "\n" + "a" * 5000 + ": 1\n",
    ]
)


def _dump_yaml(data: Any) -> str:
    try:
        return yaml.safe_dump(data, allow_unicode=True, sort_keys=False)
    except (yaml.YAMLError, ValueError):  # e.g. an integer beyond Python's str limit
        return "name: [unbalanced\n"


# --------------------------------------------------------------------------------------------
# Fuzz tests
# --------------------------------------------------------------------------------------------


@FUZZ
@given(
    data=st.sampled_from(MISSIONS).map(mission_data).flatmap(mutated),
    tail=YAML_TAILS,
)
def test_fuzz_mission_check(
    data: Any, tail: str, plan_file: Path, work: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A mutated example mission, checked against a real plan: exit 0, 1 or 2, no traceback."""
    mission = write(work / "mutated.yaml", _dump_yaml(data) + tail)
    run(check_argv(plan_file, mission), capsys)


@settings(FUZZ, max_examples=80)
@given(data=mutated(mission_data()))
def test_fuzz_mission_plan(data: Any, work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A mutated two-drone mission through ``plan``: exit 0, 1 or 2, no traceback."""
    mission = write(work / "plan_me.yaml", _dump_yaml(data))
    run(["plan", str(mission), "-o", str(work / "out.plan.json"), "-q"], capsys)


@FUZZ
@given(data=st.data())
def test_fuzz_plan_check(
    data: st.DataObject, plan_file: Path, work: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A mutated plan file through ``check``: exit 0, 1 or 2, no traceback."""
    plan = data.draw(mutated(json.loads(plan_file.read_text())))
    try:
        text = json.dumps(plan)  # NaN and Infinity included, as Python writes them
    except ValueError:  # an integer beyond Python's str limit
        text = "{"
    bad = write(work / "mutated.plan.json", text)
    run(check_argv(bad, SMALL), capsys)


# --------------------------------------------------------------------------------------------
# Regression tests: one per attack
# --------------------------------------------------------------------------------------------


def billion_laughs() -> str:
    """The two-drone mission with ``obstacles`` a 9**9-leaf alias bomb (once 103 s, 3.1 GB)."""
    lines = ['a: &a ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for prev, name in zip("abcdefgh", "bcdefghi", strict=True):
        lines.append(f"{name}: &{name} [{', '.join([f'*{prev}'] * 9)}]")
    head = SMALL.read_text().split("\nobstacles:")[0]
    return head + "\nlaughs:\n" + "".join(f"  {line}\n" for line in lines) + "obstacles: *i\n"


def test_billion_laughs_refused_fast_and_small(
    plan_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    mission = write(tmp_path / "laughs.yaml", billion_laughs())
    tracemalloc.start()
    start = time.perf_counter()
    try:
        code, _, err = run(check_argv(plan_file, mission), capsys)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert code == 2 and "aliases expanded" in err
    assert time.perf_counter() - start < 5.0
    assert peak < 50 * 2**20


def test_recursive_alias_refused(
    plan_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    mission = write(tmp_path / "loop.yaml", SMALL.read_text() + "\nloop: &l [*l]\n")
    code, _, err = run(check_argv(plan_file, mission), capsys)
    assert code == 2 and "recursive alias" in err


def test_huge_integer_in_mission(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = SMALL.read_text().replace("duration: 15.0", "duration: " + "9" * 100_000, 1)
    code, _, err = run(["plan", str(write(tmp_path / "big.yaml", text))], capsys)
    assert code == 2 and "digits" in err


@pytest.mark.parametrize(
    ("where", "value"),
    [
        (("drones", 0, "start", "position", 0), 1e300),
        (("drones", 0, "start", "position", 0), -1e300),
        (("obstacles", 0, "center", 0), 1e300),
        (("obstacles", 0, "center", 0), -1e300),
        (("obstacles", 2, "velocity", 1), 1e300),
        (("obstacles", 2, "velocity", 1), -1e300),
        (("limits", "v_max"), 1e300),
        (("planner", "duration"), 1e300),
    ],
)
def test_values_near_1e300(
    where: tuple[Any, ...], value: float, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = mission_data()
    parent = data
    for key in where[:-1]:
        parent = parent[key]
    parent[where[-1]] = value
    mission = write(tmp_path / "m.yaml", yaml.safe_dump(data))
    code, _, err = run(["plan", str(mission), "-o", str(tmp_path / "p.json")], capsys)
    assert code == 2 and "must be" in err


def test_deep_nesting_in_mission(
    plan_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    text = SMALL.read_text() + "\nx: " + "[" * 100_000 + "]" * 100_000 + "\n"
    code, _, err = run(check_argv(plan_file, write(tmp_path / "deep.yaml", text)), capsys)
    assert code == 2 and "nested more than" in err


def test_mission_file_too_large(
    plan_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    text = SMALL.read_text() + "#" * (11 * 2**20) + "\n"
    code, _, err = run(check_argv(plan_file, write(tmp_path / "huge.yaml", text)), capsys)
    assert code == 2 and "too large" in err


@pytest.mark.parametrize("n", [1000, 1001])
def test_large_fleet_refused_up_front(
    n: int, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Every drone crosses the centre of a circle (all pairs can meet): refused for its memory
    before any planning (1000 drones), or for its size (1001: one more than a mission holds)."""
    data = mission_data()
    data["obstacles"] = []
    drone = data["drones"][0]
    radius = 3.0 * n / (2 * math.pi)  # neighbours 3 m apart on the circle
    ends = [radius * np.array([math.cos(a), math.sin(a)]) for a in np.linspace(0, 6.28, n)]
    data["drones"] = [
        {
            **copy.deepcopy(drone),
            "id": f"d{i}",
            "start": {"position": [float(x) for x in p]},
            "goal": {"position": [float(-x) for x in p]},
        }
        for i, p in enumerate(ends)
    ]
    mission = write(tmp_path / "fleet.yaml", yaml.safe_dump(data))
    start = time.perf_counter()
    code, _, err = run(["plan", str(mission), "-o", str(tmp_path / "p.json")], capsys)
    assert code == 2 and "too large to plan" in err and "at most" in err
    assert time.perf_counter() - start < 20.0


def test_a_large_fleet_spread_out_is_not_refused_for_its_memory() -> None:
    """500 drones on parallel lines 10 m apart: only neighbours can come near, so the memory
    estimate counts their pairs, not all 124750 (which would need about 3.6 GiB)."""
    data = mission_data()
    data["obstacles"] = []
    data["drones"] = [
        {
            "id": f"d{i}",
            "start": {"position": [0.0, 10.0 * i]},
            "goal": {"position": [20.0, 10.0 * i]},
        }
        for i in range(500)
    ]
    assert len(parse_mission(data).drones) == 500
    data["drones"][1]["goal"]["position"] = [20.0, 10.0 * 499]  # crosses every other line
    parse_mission(data)  # one drone near all: 498 pairs more, still far from the limit


def _set_cp(plan: dict[str, Any], value: Any) -> None:
    plan["drones"][0]["segments"][0]["control_points"][2][0] = value


PLAN_ATTACKS = {
    "control point 1e308": lambda p: _set_cp(p, 1e308),
    "duration 1e-300": lambda p: p["drones"][0]["segments"][0].update(duration=1e-300),
    "200k control points": lambda p: p["drones"][0]["segments"][0].update(
        control_points=[[0.0, 0.0]] * 200_000
    ),
    "string number": lambda p: _set_cp(p, "1.5"),
    "string t0": lambda p: p["drones"][0]["segments"][0].update(t0="0.0"),
    "true": lambda p: _set_cp(p, True),
    "true duration": lambda p: p["drones"][0]["segments"][0].update(duration=True),
    "version true": lambda p: p.update(version=True),
}


@pytest.mark.parametrize("attack", sorted(PLAN_ATTACKS))
def test_check_refuses_bad_plan(
    attack: str, plan_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    plan = json.loads(plan_file.read_text())
    PLAN_ATTACKS[attack](plan)
    bad = write(tmp_path / "bad.json", json.dumps(plan))
    code, _, err = run(check_argv(bad, SMALL), capsys)
    assert code == 2, err


@pytest.mark.parametrize(
    "text",
    ["[" * 100_000 + "]" * 100_000, '{"version": ' + "1" * 100_000 + "}", " " * 11 * 2**20],
    ids=["deep", "huge-int", "too-large"],
)
def test_check_refuses_hostile_json(
    text: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = run(check_argv(write(tmp_path / "bad.json", text), SMALL), capsys)
    assert code == 2 and ("nested" in err or "digits" in err or "too large" in err)


class _ClosedPipe:
    """A stdout whose reader went away."""

    def write(self, _text: str) -> int:
        raise BrokenPipeError(32, "Broken pipe")

    def flush(self) -> None:
        raise BrokenPipeError(32, "Broken pipe")


def test_check_into_closed_pipe_in_process(
    plan_file: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(sys, "stdout", _ClosedPipe())
    assert main(check_argv(plan_file, SMALL)) == EXIT_PIPE


def test_check_into_closed_pipe_subprocess(plan_file: Path) -> None:
    """``gcs-bezier check ... | head -0``: quiet, status 141, no traceback."""
    cmd = [sys.executable, "-m", "gcs_bezier", *check_argv(plan_file, SMALL)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == EXIT_PIPE, err
    assert "Traceback" not in err and "Exception ignored" not in err
