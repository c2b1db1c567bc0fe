"""Tests of the tracking budget (gcs_bezier.budget): the budgeted mission, the planner and the
exact checker certifying R + 2e, the plan file record and the mission field."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from gcs_bezier import cli
from gcs_bezier.budget import Certified, budget_record, budgeted, tracking_tolerance
from gcs_bezier.checker import check_plan
from gcs_bezier.mission import MissionError, mission_to_dict, parse_mission
from gcs_bezier.plan import Plan, PlanFormatError
from gcs_bezier.planner.fleet import build_problem, plan_mission

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
TOL = 1e-6  # the checker's default distance tolerance
FENCE = {"min": [-1.0, -3.0], "max": [21.0, 3.0]}


def example(name: str) -> dict[str, Any]:
    with open(EXAMPLES / f"{name}.yaml", encoding="utf-8") as f:
        return yaml.safe_load(f)


def with_tolerance(data: dict[str, Any], e: float | None) -> dict[str, Any]:
    out = copy.deepcopy(data)
    if e is not None:
        out["limits"]["tracking_tolerance"] = e
    return out


def swap2d(e: float | None = None, fence: dict | None = None) -> dict[str, Any]:
    """paper_ex1 without obstacles turned into a head-on swap along y = 0 (R = 2 m)."""
    data = example("paper_ex1_two_drones")
    data["obstacles"] = []
    data["drones"][0]["start"]["position"] = [0.0, 0.0]
    data["drones"][0]["goal"] = {"position": [20.0, 0.0]}
    data["drones"][1]["start"]["position"] = [20.0, 0.0]
    data["drones"][1]["goal"] = {"position": [0.0, 0.0]}
    if fence is not None:
        data["geofence"] = copy.deepcopy(fence)
    return with_tolerance(data, e)


def ex1_fenced(e: float | None = None) -> dict[str, Any]:
    """paper_ex1 (static and moving obstacles, a cylinder) with a geofence."""
    data = example("paper_ex1_two_drones")
    data["geofence"] = {"min": [-2.0, -8.0], "max": [22.0, 12.0]}
    return with_tolerance(data, e)


def sampled_min_distance(plan: Plan, n: int = 4001) -> float:
    t = np.linspace(0.0, plan.t_end, n)
    a, b = (tr.position(t) for tr in plan.trajectories)
    return float(np.linalg.norm(a - b, axis=1).min())


# ------------------------------------------------------------------------ the budgeted mission
def test_budgeted_mission_matches_its_definition() -> None:
    mission = parse_mission(ex1_fenced())
    e = 0.4
    out = budgeted(mission, e)
    assert out.limits.safety_distance == pytest.approx(2.0 + 2 * e)
    assert out.limits.tracking_tolerance == 0.0  # the budget is spent
    assert [o.radius for o in out.obstacles] == pytest.approx(
        [o.radius + e for o in mission.obstacles]
    )
    for new, old in zip(out.obstacles, mission.obstacles, strict=True):
        assert (new.id, new.type, new.center, new.velocity, new.appear_at) == (
            old.id,
            old.type,
            old.center,
            old.velocity,
            old.appear_at,
        )
    assert any(o.moving for o in out.obstacles)  # moving ones are kept moving
    assert out.geofence.min == pytest.approx((-2.0 + e, -8.0 + e))
    assert out.geofence.max == pytest.approx((22.0 - e, 12.0 - e))
    # nothing else changed
    assert out.drones == mission.drones
    assert out.planner == mission.planner
    assert (out.limits.v_max, out.limits.a_max) == (mission.limits.v_max, mission.limits.a_max)
    assert (out.name, out.dims, out.frame) == (mission.name, mission.dims, mission.frame)
    # the input is not touched
    assert mission.limits.safety_distance == 2.0 and mission.geofence.min == (-2.0, -8.0)


def test_budgeted_default_is_the_missions_own_tolerance() -> None:
    mission = parse_mission(ex1_fenced(0.3))
    assert tracking_tolerance(mission) == 0.3
    assert budgeted(mission) == budgeted(mission, 0.3)
    assert budgeted(mission).limits.safety_distance == pytest.approx(2.6)
    assert budgeted(mission, 0.5).limits.safety_distance == pytest.approx(3.0)  # e overrides
    assert budget_record(mission) == Certified(2.0, 0.3, 2.6, 0.3, 0.3)
    assert budget_record(mission, 0.0) == Certified(2.0, 0.0, 2.0, 0.0, 0.0)


def test_zero_budget_is_the_identity_and_budgeting_twice_changes_nothing() -> None:
    mission = parse_mission(ex1_fenced())
    assert mission.limits.tracking_tolerance is None
    assert budgeted(mission) is mission
    assert budgeted(mission, 0.0) == mission
    assert budget_record(mission) == Certified(2.0, 0.0, 2.0, 0.0, 0.0)
    once = budgeted(parse_mission(ex1_fenced(0.5)))
    assert budgeted(once) == once


def test_budgeted_mission_stays_a_valid_mission() -> None:
    out = budgeted(parse_mission(ex1_fenced(0.5)))
    assert parse_mission(mission_to_dict(out)) == out


def test_a_fence_that_the_budget_empties_is_refused() -> None:
    data = swap2d(fence={"min": [-1.0, -0.5], "max": [21.0, 0.5]})  # 1 m wide on y
    mission = parse_mission(data)
    budgeted(mission, 0.49)  # still 2 cm wide
    with pytest.raises(MissionError, match=r"limits\.tracking_tolerance: .* empty on y"):
        budgeted(mission, 0.5)
    result = plan_mission(mission, tracking_tolerance=0.6)
    assert not result.certified and result.plan is None
    assert "empty on y" in result.reason
    assert any("tracking_tolerance" in h for h in result.hints)


def test_negative_or_infinite_tolerance_argument_is_refused() -> None:
    mission = parse_mission(swap2d())
    for bad in (-0.1, math.inf, math.nan):
        with pytest.raises(ValueError, match="tracking tolerance"):
            budgeted(mission, bad)


def test_build_problem_uses_the_budget() -> None:
    problem = build_problem(parse_mission(ex1_fenced(0.5)))
    assert problem.safety_distance == pytest.approx(3.0)
    assert problem.obstacle_radius == pytest.approx([2.0, 2.0, 1.5, 1.5])
    assert problem.fence_min == pytest.approx([-1.5, -7.5])
    plain = build_problem(parse_mission(ex1_fenced()))
    assert plain.safety_distance == 2.0


# ------------------------------------------------------------------------ planner and checker
def test_plan_with_budget_is_certified_at_r_plus_2e() -> None:
    e = 0.5
    mission = parse_mission(swap2d(e, fence=FENCE))
    result = plan_mission(mission)
    assert result.certified, result.reason
    plan = result.plan
    assert plan.certified == Certified(2.0, e, 3.0, e, e)
    report = check_plan(plan, mission)  # the mission's own e by default
    assert report.ok
    assert report.certified.separation == pytest.approx(3.0)
    drone_pairs = [p for p in report.pairs if p.kind == "drone"]
    assert drone_pairs and all(p.required == pytest.approx(3.0) for p in drone_pairs)
    assert report.min_separation >= 3.0 - TOL
    assert min(p.lower_bound for p in drone_pairs) >= 3.0 - TOL
    assert sampled_min_distance(plan) >= 3.0 - TOL  # ground truth, independent of the checker
    # the fence checked is the one shrunk by e, and the plan keeps inside it
    assert [f.fence_min for f in report.geofence if f.axis == 1] == pytest.approx([-2.5] * 2)
    assert [f.fence_max for f in report.geofence if f.axis == 1] == pytest.approx([2.5] * 2)
    assert report.min_geofence_margin >= -TOL
    # checked at R only (e = 0), the same plan is fine too
    at_r = check_plan(plan, mission, tracking_tolerance=0.0)
    assert at_r.ok and at_r.certified.separation == 2.0
    assert all(p.required == 2.0 for p in at_r.pairs if p.kind == "drone")
    assert at_r.min_separation >= 3.0 - TOL


def test_plan_with_budget_keeps_radius_plus_e_from_obstacles() -> None:
    e = 0.5
    mission = parse_mission(with_tolerance(example("paper_ex1_two_drones"), e))
    result = plan_mission(mission)
    assert result.certified, result.reason
    radius = {o.id: o.radius for o in mission.obstacles}
    obstacle_pairs = [p for p in result.report.pairs if p.kind == "obstacle"]
    assert len(obstacle_pairs) == 8
    for p in obstacle_pairs:
        assert p.required == pytest.approx(radius[p.b] + e)
        assert p.lower_bound >= radius[p.b] + e - TOL


def test_plan_made_without_budget_is_rejected_once_e_is_set() -> None:
    e = 0.5
    plain = plan_mission(parse_mission(swap2d()))
    assert plain.certified and plain.plan.certified.tracking_tolerance == 0.0
    # premise: the drones pass between R and R + 2e apart
    assert 2.0 - TOL <= plain.report.min_separation < 2.0 + 2 * e
    rejected = check_plan(plain.plan, parse_mission(swap2d(e)))
    assert not rejected.ok
    assert "closer than R + 2e" in rejected.verdict()
    bad = [p for p in rejected.pairs if not p.ok]
    assert [(p.kind, p.required) for p in bad] == [("drone", pytest.approx(3.0))]
    # the argument does the same with a mission that has no tolerance
    assert not check_plan(plain.plan, parse_mission(swap2d()), tracking_tolerance=e).ok
    assert check_plan(plain.plan, parse_mission(swap2d(e)), tracking_tolerance=0.0).ok


def test_checker_reports_an_emptied_fence_as_a_problem() -> None:
    plain = plan_mission(parse_mission(swap2d(fence=FENCE)))
    assert plain.certified
    report = check_plan(plain.plan, parse_mission(swap2d(3.5, fence=FENCE)))
    assert not report.ok
    assert any("empty on y" in p for p in report.problems)


def test_starts_closer_than_r_plus_2e_are_named() -> None:
    data = example("paper_ex1_two_drones")  # the starts are 4 m apart
    data["obstacles"] = []
    result = plan_mission(parse_mission(with_tolerance(data, 1.1)))
    assert not result.certified
    assert "less than R + 2e = 4.2 m (R 2 m + 2e, e = 1.1 m)" in result.reason
    assert plan_mission(parse_mission(with_tolerance(data, 0.9))).certified


# ------------------------------------------------------------------------ the plan file
def test_plan_file_round_trip_keeps_the_record(tmp_path: Path) -> None:
    mission = parse_mission(swap2d(0.45))
    result = plan_mission(mission)
    assert result.certified
    path = tmp_path / "p.json"
    result.plan.save(path)
    data = json.loads(path.read_text())
    assert data["certified"] == {
        "safety_distance": 2.0,
        "tracking_tolerance": 0.45,
        "separation": pytest.approx(2.9),
        "obstacle_margin": 0.45,
        "geofence_margin": 0.45,
    }
    back = Plan.load(path)
    assert back.certified == result.plan.certified
    assert check_plan(back, mission).ok


def test_old_plan_files_without_a_record_still_load() -> None:
    plain = plan_mission(parse_mission(swap2d())).plan
    data = plain.to_dict()
    del data["certified"]
    back = Plan.from_dict(data)
    assert back.certified is None
    assert "certified" not in back.to_dict()
    assert check_plan(back, parse_mission(swap2d())).ok


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"tracking_tolerance": "0.5"}, r"certified\.tracking_tolerance: expected a number"),
        ({"tracking_tolerance": True}, r"certified\.tracking_tolerance: expected a number"),
        ({"tracking_tolerance": -0.1}, r"certified\.tracking_tolerance: must be >= 0"),
        ({"safety_distance": 0}, r"certified\.safety_distance: must be > 0"),
        ({"separation": 2.5}, r"certified\.separation: 2\.5 does not match"),
        ({"extra": 1}, r"certified: unknown field 'extra'"),
    ],
)
def test_bad_plan_records_are_refused(change: dict[str, Any], message: str) -> None:
    data = plan_mission(parse_mission(swap2d(0.5))).plan.to_dict()
    data["certified"] = {**data["certified"], **change}
    with pytest.raises(PlanFormatError, match=message):
        Plan.from_dict(data)
    data["certified"] = [1, 2]
    with pytest.raises(PlanFormatError, match="certified must be a JSON object"):
        Plan.from_dict(data)


# ------------------------------------------------------------------------ the mission field
@pytest.mark.parametrize(
    ("value", "message"),
    [
        (-0.1, "must be >= 0 (got -0.1)"),
        (math.inf, "must be a finite number"),
        (math.nan, "must be a finite number"),
        ("abc", "expected a number (got 'abc')"),
        ("0.5", "expected a number (got the string '0.5'"),
        (True, "expected a number (got True)"),
    ],
)
def test_mission_field_validation(value: Any, message: str) -> None:
    with pytest.raises(MissionError) as info:
        parse_mission(swap2d(value))
    assert f"limits.tracking_tolerance: {message}" in str(info.value)


def test_mission_field_is_optional_and_round_trips() -> None:
    assert parse_mission(swap2d()).limits.tracking_tolerance is None
    mission = parse_mission(swap2d(0))
    assert mission.limits.tracking_tolerance == 0.0
    with_e = parse_mission(swap2d(0.45))
    assert parse_mission(mission_to_dict(with_e)) == with_e
    assert "tracking_tolerance" not in mission_to_dict(parse_mission(swap2d()))["limits"]


# ------------------------------------------------------------------------ the command line
def test_cli_plan_and_check_say_r_e_and_the_separation(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = tmp_path / "swap.yaml"
    src.write_text(yaml.safe_dump(swap2d(0.45)))
    out = tmp_path / "swap.plan.json"
    assert cli.main(["plan", str(src), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    line = next(x for x in text.splitlines() if x.startswith("certified"))
    assert "separation >= 2.9 m = R 2 m + 2e (e = 0.45 m)" in line
    assert "R = 2 m" in text
    assert cli.main(["check", str(out), "--mission", str(src)]) == 0
    captured = capsys.readouterr()
    assert "e = 0.45 m; checked: separation >= 2.9 m = R 2 m + 2e" in captured.out
    assert captured.err == ""
    # the same plan against the mission without e: a warning, still certified at R
    plain = tmp_path / "plain.yaml"
    plain.write_text(yaml.safe_dump(swap2d()))
    assert cli.main(["check", str(out), "--mission", str(plain)]) == 0
    captured = capsys.readouterr()
    assert "the plan was certified for separation 2.9 m" in captured.err
    assert "Tracking budget" not in captured.out


def test_cli_plan_without_e_prints_no_budget_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = tmp_path / "swap.yaml"
    src.write_text(yaml.safe_dump(swap2d()))
    assert cli.main(["plan", str(src), "-o", str(tmp_path / "p.json")]) == 0
    text = capsys.readouterr().out
    assert "certified " not in text and "2e" not in text
    assert "R = 2 m" in text
