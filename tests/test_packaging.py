"""What an installed gcs-bezier carries: the example missions as package data found with
importlib.resources (not by a path into the source tree), and every package of the source
tree (pyproject.toml lists them, because examples/ is installed as gcs_bezier.examples)."""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path

from gcs_bezier.demo import SCENARIOS, scenario_mission
from gcs_bezier.example_missions import PACKAGE, example, examples_dir

ROOT = Path(__file__).resolve().parents[1]
SETUPTOOLS = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]


def test_examples_are_a_resource_package() -> None:
    root = resources.files(PACKAGE)
    names = {p.name for p in root.iterdir() if p.name.endswith(".yaml")}
    assert names == {p.name for p in (ROOT / "examples").glob("*.yaml")}
    assert len(names) >= 4
    assert examples_dir() == root
    for name in names:
        assert example(name).read_bytes() == (ROOT / "examples" / name).read_bytes()


def test_every_scenario_mission_is_an_installed_example() -> None:
    for name in SCENARIOS:
        path = scenario_mission(name)
        assert path.is_file() and path.parent == examples_dir()


def test_pyproject_lists_every_package() -> None:
    found = {
        ".".join(init.parent.relative_to(ROOT).parts)
        for top in ("gcs_bezier", "sitl_mock")
        for init in (ROOT / top).rglob("__init__.py")
    }
    assert set(SETUPTOOLS["packages"]) == found | {PACKAGE}
    assert SETUPTOOLS["package-dir"] == {PACKAGE: "examples"}
    assert SETUPTOOLS["package-data"][PACKAGE] == ["*.yaml"]
