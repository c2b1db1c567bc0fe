"""Tests of the command line (gcs_bezier.cli): exit codes, messages, files written or not."""

from __future__ import annotations

import copy
import json
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from gcs_bezier import cli
from gcs_bezier.checker import check_plan
from gcs_bezier.mission import load_mission
from gcs_bezier.plan import Plan

ROOT = Path(__file__).resolve().parents[1]
EX2 = ROOT / "examples" / "paper_ex2_five_drones.yaml"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

# Two drones pass each other 3 m apart (R = 2) on straight lines, rest to rest in 10 s: with
# degree 6 and the control points below, |v| <= 3 m/s and |a| <= 3 m/s^2 (limits 4 and 4).
PASSING: dict[str, Any] = {
    "name": "passing",
    "dims": 3,
    "planner": {
        "degree": 6,
        "segments": 1,
        "duration": 10.0,
        "cost_derivative": 3,
        "constraints": "adaptive",
    },
    "limits": {"v_max": 4.0, "a_max": 4.0, "safety_distance": 2.0},
    "drones": [
        {"id": "d1", "start": {"position": [0, 0, -5]}, "goal": {"position": [10, 0, -5]}},
        {"id": "d2", "start": {"position": [10, 3, -5]}, "goal": {"position": [0, 3, -5]}},
    ],
}
PASSING_PLAN: dict[str, Any] = {
    "version": 1,
    "mission": "passing",
    "frame": "ned",
    "dims": 3,
    "drones": [
        {
            "id": "d1",
            "segments": [
                {
                    "t0": 0.0,
                    "duration": 10.0,
                    "control_points": [[0, 0, -5]] * 3 + [[5, 0, -5]] + [[10, 0, -5]] * 3,
                }
            ],
        },
        {
            "id": "d2",
            "segments": [
                {
                    "t0": 0.0,
                    "duration": 10.0,
                    "control_points": [[10, 3, -5]] * 3 + [[5, 3, -5]] + [[0, 3, -5]] * 3,
                }
            ],
        },
    ],
    "stats": {},
}


def write_yaml(path: Path, data: Any) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def write_json(path: Path, data: Any) -> Path:
    path.write_text(json.dumps(data), encoding="utf-8")
    return path


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def passing(tmp_path: Path) -> tuple[Path, Path]:
    """A mission and a hand-made certified plan for it."""
    return write_yaml(tmp_path / "passing.yaml", PASSING), write_json(
        tmp_path / "passing.plan.json", PASSING_PLAN
    )


# ---------------------------------------------------------------------------------------------
# plan
# ---------------------------------------------------------------------------------------------


def test_plan_example_certified_then_check(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    code, out, err = run(capsys, "plan", str(EX2), "-o", "ex2.json")
    assert code == 0, err
    assert "CERTIFIED" in out and "paper_ex2_five_drones" in out
    assert "drones" in out and " ms" in out and "R = 2 m" in out
    plan = Plan.load(tmp_path / "ex2.json")
    assert plan.stats["certified"] is True
    assert [tr.id for tr in plan.trajectories] == ["d1", "d2", "d3", "d4", "d5"]
    # Certified again from the file alone, by the checker directly and through the CLI.
    assert check_plan(plan, load_mission(EX2)).ok
    code, out, err = run(capsys, "check", "ex2.json", "--mission", str(EX2))
    assert code == 0, err
    assert out.strip().endswith("CERTIFIED") and "NOT CERTIFIED" not in out


def test_plan_default_output_name_and_plot(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    code, out, err = run(capsys, "plan", str(EX2), "--plot", "ex2.png", "--quiet")
    assert code == 0, err
    assert out == ""  # --quiet
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "ex2.png",
        "paper_ex2_five_drones.plan.json",
    ]
    assert (tmp_path / "ex2.png").read_bytes()[:8] == PNG_SIGNATURE


def test_goals_too_close_exit_1_no_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    data = copy.deepcopy(PASSING)
    data["drones"][0]["id"], data["drones"][1]["id"] = "alpha", "bravo"
    data["drones"][1]["goal"]["position"] = [10, 1, -5]  # 1 m from alpha's goal, R = 2
    mission = write_yaml(tmp_path / "close.yaml", data)
    code, out, err = run(capsys, "plan", str(mission), "--plot", "close.png")
    assert code == 1
    assert err.startswith("no plan: ")
    assert "alpha" in err and "bravo" in err and "goal" in err
    assert "hint" in err and "Traceback" not in err
    assert out == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["close.yaml"]


def test_failed_plan_leaves_existing_output_untouched(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    data = copy.deepcopy(PASSING)
    data["drones"][1]["start"]["position"] = [0.5, 0, -5]  # starts 0.5 m from d1
    mission = write_yaml(tmp_path / "bad.yaml", data)
    old = tmp_path / "out.json"
    old.write_text("previous plan\n")
    code, _, err = run(capsys, "plan", str(mission), "-o", str(old))
    assert code == 1
    assert "d1" in err and "d2" in err and "start" in err
    assert old.read_text() == "previous plan\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml", "out.json"]


def test_plan_that_fails_the_check_once_written_is_not_kept(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The file is read back and checked before it replaces the output: a failure writes nothing."""
    from gcs_bezier import checker

    monkeypatch.chdir(tmp_path)
    old = tmp_path / "plan.json"
    old.write_text("previous plan\n")

    def rejecting(plan: Plan, mission: Any, **kwargs: Any) -> checker.CheckReport:
        return checker.CheckReport(problems=["made up for the test"])

    # The planner keeps its own reference to the real checker; only the CLI's re-check fails.
    monkeypatch.setattr(checker, "check_plan", rejecting)
    code, out, err = run(capsys, "plan", str(EX2), "-o", "plan.json", "--plot", "plan.png")
    assert code == 1
    assert "no plan: the plan as written to a file fails the check" in err
    assert "NOT CERTIFIED" in err and out == ""
    assert old.read_text() == "previous plan\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.json"]  # no temporary left


def _missing_limits(d: dict[str, Any]) -> None:
    del d["limits"]


def _negative_limit(d: dict[str, Any]) -> None:
    d["limits"]["v_max"] = -1.0


def _degree_4(d: dict[str, Any]) -> None:
    d["planner"]["degree"] = 4


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (_missing_limits, "missing field 'limits'"),
        (_negative_limit, "limits.v_max: must be > 0"),
        (_degree_4, "planner.degree: 4 is too low"),
    ],
)
def test_bad_mission_exit_2(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    edit: Any,
    expected: str,
) -> None:
    monkeypatch.chdir(tmp_path)
    data = copy.deepcopy(PASSING)
    edit(data)
    mission = write_yaml(tmp_path / "m.yaml", data)
    code, out, err = run(capsys, "plan", str(mission))
    assert code == 2
    assert expected in err and "m.yaml" in err
    assert "Traceback" not in err and out == ""
    assert not list(tmp_path.glob("*.json"))


def test_malformed_yaml_and_missing_file_exit_2(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "broken.yaml").write_text("name: x\nplanner: [degree: 6\n")
    code, _, err = run(capsys, "plan", "broken.yaml")
    assert code == 2
    assert "broken.yaml" in err and "YAML syntax error" in err and "line" in err
    assert "Traceback" not in err
    code, _, err = run(capsys, "plan", "nothere.yaml")
    assert code == 2
    assert err.strip() == "nothere.yaml: file not found"
    assert not list(tmp_path.glob("*.json"))


@pytest.mark.parametrize("value", ["foo", "subdivide", "elevate:x", "subdivide:0"])
def test_bad_constraints_option_exit_2(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    value: str,
) -> None:
    monkeypatch.chdir(tmp_path)
    code, _, err = run(capsys, "plan", str(EX2), "--constraints", value)
    assert code == 2
    assert "--constraints" in err and repr(value) in err
    assert "Traceback" not in err
    assert not list(tmp_path.iterdir())


def test_output_into_missing_directory_exit_2(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)

    def no_planning(*args: Any, **kwargs: Any) -> None:
        raise AssertionError("planned although the output cannot be written")

    monkeypatch.setattr("gcs_bezier.planner.fleet.plan_mission", no_planning)
    code, _, err = run(capsys, "plan", str(EX2), "-o", "nodir/plan.json")
    assert code == 2 and "nodir" in err and "does not exist" in err
    code, _, err = run(capsys, "plan", str(EX2), "--plot", "plan.bmpx")
    assert code == 2 and "bmpx" in err


def test_keyboard_interrupt_exit_130(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)

    def interrupted(*args: Any, **kwargs: Any) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr("gcs_bezier.planner.fleet.plan_mission", interrupted)
    code, _, err = run(capsys, "plan", str(EX2))
    assert code == 130
    assert "interrupted" in err and "Traceback" not in err
    assert not list(tmp_path.iterdir())


# ---------------------------------------------------------------------------------------------
# check
# ---------------------------------------------------------------------------------------------


def test_check_handmade_plan_ok(
    passing: tuple[Path, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    mission, plan = passing
    code, out, err = run(capsys, "check", str(plan), "--mission", str(mission))
    assert code == 0, out + err
    assert "min separation 3.000000 m" in out
    assert out.strip().splitlines()[-1] == "CERTIFIED"


def test_check_collision_exit_1(
    passing: tuple[Path, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    mission, plan_path = passing
    data = copy.deepcopy(PASSING_PLAN)
    # Pull d2's free middle control point across d1's path: at t = 5 s, d2 is at
    # y = 3 - 6 * C(6,3)/2^6 = 1.125 m from d1, below R = 2; the end points are unchanged.
    data["drones"][1]["segments"][0]["control_points"][3] = [5, -3, -5]
    write_json(plan_path, data)
    code, out, err = run(capsys, "check", str(plan_path), "--mission", str(mission))
    assert code == 1, err
    verdict = out.strip().splitlines()[-1]
    assert verdict.startswith("NOT CERTIFIED")
    assert "1 drone pair(s) closer than the safety distance" in verdict
    assert "FAIL" in out and "1.125000" in out


def test_check_wrong_goal_exit_1(
    passing: tuple[Path, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    mission, plan_path = passing
    data = copy.deepcopy(PASSING_PLAN)
    data["drones"][0]["segments"][0]["control_points"][-1] = [12, 0, -5]
    write_json(plan_path, data)
    code, out, _ = run(capsys, "check", str(plan_path), "--mission", str(mission))
    assert code == 1
    assert out.strip().splitlines()[-1].startswith("NOT CERTIFIED")
    assert "drone d1: goal position (12, 0, -5) != mission (10, 0, -5)" in out


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        ('{"version": 1, "dims": ', "not valid JSON"),
        (b"\xff\xfe\x00binary", "not a JSON text file"),
        ('{"version": 2}', "version must be 1"),
        ("[]", "top level must be a JSON object"),
    ],
)
def test_check_broken_plan_exit_2(
    passing: tuple[Path, Path],
    capsys: pytest.CaptureFixture[str],
    content: str | bytes,
    expected: str,
) -> None:
    mission, plan_path = passing
    if isinstance(content, bytes):
        plan_path.write_bytes(content)
    else:
        plan_path.write_text(content)
    code, out, err = run(capsys, "check", str(plan_path), "--mission", str(mission))
    assert code == 2
    assert expected in err and "Traceback" not in err and out == ""


def test_check_missing_files_exit_2(
    passing: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    mission, plan = passing
    code, _, err = run(capsys, "check", str(tmp_path / "no.json"), "--mission", str(mission))
    assert code == 2 and "no.json" in err and "cannot read plan" in err
    code, _, err = run(capsys, "check", str(plan), "--mission", str(tmp_path / "no.yaml"))
    assert code == 2 and "no.yaml: file not found" in err
    code, _, err = run(capsys, "check", str(plan))  # --mission is required
    assert code == 2 and "--mission" in err


def test_check_against_another_mission_fails(
    passing: tuple[Path, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    _, plan = passing
    code, out, err = run(capsys, "check", str(plan), "--mission", str(EX2))
    assert code == 1
    assert "made for mission 'passing'" in err
    assert "drone d3: in the mission but missing from the plan" in out


# ---------------------------------------------------------------------------------------------
# bench, demo, global options
# ---------------------------------------------------------------------------------------------


def test_bench_forwards_arguments(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from gcs_bezier import bench

    seen: list[list[str] | None] = []

    def fake_main(argv: list[str] | None = None) -> int:
        seen.append(argv)
        return 7

    monkeypatch.setattr(bench, "main", fake_main)
    assert cli.main(["bench", "--repeat", "3", "--help", "x.yaml"]) == 7
    assert seen == [["--repeat", "3", "--help", "x.yaml"]]


def test_bench_help_reaches_bench(capsys: pytest.CaptureFixture[str]) -> None:
    from gcs_bezier import bench

    with pytest.raises(SystemExit):
        bench.main(["--help"])
    capsys.readouterr()
    code, out, _ = run(capsys, "bench", "--help")
    assert code == 0
    assert "usage" in out.lower() and "bench" in out


def test_demo_flies_the_example_against_the_mock(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``make demo``: the five-drone example flown against the in-process mock fleet (the
    fitted PX4 model); exit 0 only on arrival within 0.5 m and ground-truth separation >= R;
    the certified, measured and true separations side by side."""
    out_dir = tmp_path / "demo" / "nested"
    # on the main thread, whose run-queue waits the suite's clock takes out (conftest): on
    # another thread a busy machine stalled the flight unseen (d5 0.61 m off, e = 0.6 m).
    # Bounded: the demo gives up by itself after DEMO_TIMEOUT.
    status = cli.main(["demo", "--out", str(out_dir)])
    captured = capsys.readouterr()
    assert status == 0, captured.err
    png = (out_dir / "report.png").read_bytes()
    assert png[:8] == PNG_SIGNATURE and len(png) > 10_000
    lines = [json.loads(x) for x in (out_dir / "flight.jsonl").read_text().splitlines()]
    assert {"plan", "setpoint", "telemetry", "summary"} <= {x["kind"] for x in lines}
    flown = load_mission(str(out_dir / "mission.yaml"))
    assert [d.id for d in flown.drones] == [d.id for d in load_mission(EX2).drones]
    assert all(d.link.startswith("udpin://127.0.0.1:") for d in flown.drones)
    summary = (out_dir / "summary.txt").read_text()
    assert "paper_ex2_five_drones (5 drones)" in summary and "min separation" in summary
    out = captured.out
    assert "demo: OK" in out and "(px4 model)" in out
    # the flight's outcome, not an exit status of its own (the demo's is 0 or 1)
    assert re.search(r"^result: OK$", out, re.M) and re.search(r"^flight result +OK$", out, re.M)
    certified = float(re.search(r"certified by the plan +>= ([0-9.]+) m", out).group(1))
    e = float(re.search(r"\(R 2 m \+ 2e, e = ([0-9.]+) m\)", out).group(1))
    assert certified == pytest.approx(2.0 + 2 * e) and 0 < e <= 0.6
    measured = float(re.search(r"measured \(telemetry\) +([0-9.]+) m", out).group(1))
    sep = float(re.search(r"ground truth \(the mock\) ([0-9.]+) m", out).group(1))
    assert sep >= 2.0 and measured >= 2.0  # the promise: R in the air, not only on paper
    finals = [float(x) for x in re.findall(r"final distance to goal ([0-9.]+) m", out)]
    assert len(finals) == 5 and max(finals) < 0.5


def test_demo_scenario_paper_ex1_replans_in_flight_and_draws_the_replans(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``demo --scenario paper-ex1``: the paper's example 1 flown in its plane, its walkers
    appearing at 5.6 s and 6.8 s: two replans in flight, logged with their switch instants,
    the fleet arriving with the ground truth R apart, and a report drawn from the plan flown
    in the end (the replans joined on), with the switches on it."""
    from gcs_bezier.report import analyse

    out_dir = tmp_path / "ex1"
    status = cli.main(["demo", "--scenario", "paper-ex1", "--out", str(out_dir)])
    out = capsys.readouterr().out
    assert status == 0, out[-2000:]
    assert "gives no origin and no tracking budget: using origin" in out
    assert "tracking budget e = 0.3 m" in out
    assert len(re.findall(r"replanned: walker[12] appeared", out)) == 2
    sep = float(re.search(r"ground truth \(the mock\) ([0-9.]+) m", out).group(1))
    assert sep >= 2.0
    rows = [json.loads(x) for x in (out_dir / "flight.jsonl").read_text().splitlines()]
    replans = [x for x in rows if x["kind"] == "replan" and x.get("ok")]
    assert [x["appeared"] for x in replans] == ["walker1", "walker2"]
    rep = analyse(out_dir)
    assert [(s.kind, s.appeared) for s in rep.switches] == [
        ("replan", "walker1"),
        ("replan", "walker2"),
    ]
    start = replans[0]["mission_start"]
    assert [s.t for s in rep.switches] == pytest.approx([start + x["t_switch"] for x in replans])
    assert rep.first_plan is not None  # the plan before the replans, drawn faint
    last = rep.plan.trajectory("d2")
    # the report's plan is the last replan's: it differs from the first after the switches
    t_after = rep.switches[-1].t + 1.0
    assert (
        np.linalg.norm(last.position(t_after) - rep.first_plan.trajectory("d2").position(t_after))
        > 0.1
    )
    assert rep.max_tracking_error is not None and rep.max_tracking_error <= 0.3 + 0.05
    png = (out_dir / "report.png").read_bytes()
    assert png[:8] == PNG_SIGNATURE and len(png) > 10_000


def test_demo_plan_only_writes_certified_plan_and_png(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out_dir = tmp_path / "demo" / "nested"
    code, out, err = run(capsys, "demo", "--plan-only", "--out", str(out_dir))
    assert code == 0, err
    png = (out_dir / "plan.png").read_bytes()
    assert png[:8] == PNG_SIGNATURE and len(png) > 10_000
    plan = Plan.load(out_dir / "plan.json")
    assert check_plan(plan, load_mission(EX2)).ok
    assert "CERTIFIED" in out and "paper_ex2_five_drones" in out
    assert str(out_dir / "plan.json") in out and str(out_dir / "plan.png") in out


def test_demo_missing_mission_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(capsys, "demo", "--out", str(tmp_path), "--mission", "nope.yaml")
    assert code == 2 and "nope.yaml: file not found" in err
    assert not list(tmp_path.iterdir())


def test_version_and_usage(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "--version")
    assert code == 0 and out.startswith("gcs-bezier ")
    code, _, err = run(capsys)
    assert code == 2 and "usage" in err
    code, _, err = run(capsys, "fly")  # a mission file is required
    assert code == 2 and "required" in err
    code, _, err = run(capsys, "hover")
    assert code == 2 and "invalid choice" in err


# ---------------------------------------------------------------------------------------------
# Through the entry point, in a fresh interpreter
# ---------------------------------------------------------------------------------------------


def _module(*argv: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "gcs_bezier", *argv],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_module_entry_point_check(passing: tuple[Path, Path], tmp_path: Path) -> None:
    mission, plan = passing
    proc = _module("check", plan.name, "--mission", mission.name, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().endswith("CERTIFIED")


def test_module_entry_point_bad_mission(tmp_path: Path) -> None:
    (tmp_path / "m.yaml").write_text("- just\n- a list\n")
    proc = _module("plan", "m.yaml", cwd=tmp_path)
    assert proc.returncode == 2
    assert "m.yaml: top level must be a mapping" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.yaml"]


def test_handmade_plan_is_what_the_comments_say() -> None:
    """The fixture really is certified by the checker, 3 m apart at t = 5 s."""
    from gcs_bezier.mission import parse_mission

    plan = Plan.from_dict(copy.deepcopy(PASSING_PLAN))
    report = check_plan(plan, parse_mission(copy.deepcopy(PASSING)))
    assert report.ok, report.table()
    assert report.min_separation == pytest.approx(3.0, abs=1e-6)
    assert np.allclose(plan.trajectory("d2").position(5.0), [5, 3, -5])


def test_fly_traffic_and_drift_options_reach_the_flight_config(
    fly_configs: list[Any], capsys: pytest.CaptureFixture[str]
) -> None:
    """``fly --no-traffic --traffic-radius M --traffic-drone-radius M``: what the service is
    given (traffic on by default, with the documented radii)."""
    seen = fly_configs
    assert cli.main(["fly", str(EX2)]) == 130
    assert cli.main(["fly", str(EX2), "--no-traffic", "--traffic-radius", "25",
                     "--traffic-drone-radius", "3.5"]) == 130  # fmt: skip
    assert [(c.traffic, c.traffic_radius, c.traffic_drone_radius) for c in seen] == [
        (True, 10.0, 2.0),
        (False, 25.0, 3.5),
    ]
    assert cli.main(["fly", str(EX2), "--traffic-radius", "0"]) == 2
    assert "--traffic-radius" in capsys.readouterr().err
    assert cli.main(["fly", str(EX2), "--replan-drift", "1.5"]) == 2
    assert "--replan-drift" in capsys.readouterr().err
    assert cli.main(["fly", str(EX2), "--replan-drift", "0.7"]) == 130
    assert seen[0].replan_drift is None and seen[-1].replan_drift == 0.7
