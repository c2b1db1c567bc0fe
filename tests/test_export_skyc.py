"""``gcs-bezier export --format skyc``: the Skybrush show file, certified after conversion."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from gcs_bezier import bezier, cli, skyc
from gcs_bezier.checker import check_plan
from gcs_bezier.mission import Mission, load_mission
from gcs_bezier.plan import BezierSegment, Certified, Plan, Trajectory

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "paper_ex2_five_drones.yaml"


@pytest.fixture(scope="module")
def ex2(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Plan, Mission]:
    """The five-drone example, planned by ``gcs-bezier plan``."""
    out = tmp_path_factory.mktemp("ex2") / "ex2.plan.json"
    assert cli.main(["plan", str(EXAMPLE), "-o", str(out), "-q"]) == 0
    return out, Plan.load(out), load_mission(str(EXAMPLE))


def _curves(show: dict[str, Any]) -> dict[str, list[tuple[float, float, np.ndarray]]]:
    """Per drone name, the (t0, t1, control points NWU) of every segment, read independently of
    the module's reader: each entry after the first is [t, end, controls]."""
    out = {}
    for drone in show["swarm"]["drones"]:
        pts = drone["settings"]["trajectory"]["points"]
        segs = []
        for (t0, start, _), (t1, end, ctrl) in zip(pts[:-1], pts[1:], strict=True):
            segs.append((t0, t1, np.array([start, *ctrl, end], dtype=float)))
        out[drone["settings"]["name"]] = segs
    return out


def test_round_trip_matches_plan_and_is_cubic(ex2: tuple[Path, Plan, Mission], tmp_path: Path):
    plan_path, plan, mission = ex2
    out = tmp_path / "show.skyc"
    done = skyc.export_skyc(plan, mission, out, tolerance=0.01)
    with zipfile.ZipFile(out) as zf:
        assert "show.json" in zf.namelist()
        show = json.loads(zf.read("show.json"))
    assert show["version"] == 1 and show["environment"]["type"] == "outdoor"
    curves = _curves(show)
    assert sorted(curves) == sorted(tr.id for tr in plan.trajectories)
    worst = 0.0
    for tr in plan.trajectories:
        traj = next(d for d in show["swarm"]["drones"] if d["settings"]["name"] == tr.id)
        assert traj["settings"]["trajectory"]["version"] == 1
        assert traj["settings"]["trajectory"]["points"][0][2] == []
        for t0, t1, cp in curves[tr.id]:
            assert cp.shape == (4, 3)  # cubic: Skybrush's encoder takes no degree 8
            assert round(t1 * 1000) == pytest.approx(t1 * 1000, abs=1e-6)  # whole ms
            ts = np.linspace(t0, t1, 25)
            ours = bezier.evaluate(cp, (ts - t0) / (t1 - t0)) * np.array([1.0, -1.0, -1.0])
            worst = max(worst, float(np.linalg.norm(ours - tr.position(ts), axis=1).max()))
    assert worst < 0.01
    assert worst <= done.deviation + 1e-12  # the bound is a bound


def test_converted_plan_is_certified(ex2: tuple[Path, Plan, Mission], tmp_path: Path):
    _, plan, mission = ex2
    out = tmp_path / "show.skyc"
    skyc.export_skyc(plan, mission, out)
    flown = skyc.plan_from_show(skyc.read_skyc(out), like=plan)
    assert all(s.degree == 3 for tr in flown.trajectories for s in tr.segments)
    report = check_plan(flown, mission)
    assert report.ok, report.table()
    assert report.min_separation >= mission.limits.safety_distance


def test_ned_to_nwu_known_point():
    # 3 m north, 4 m east, 5 m up (down = -5) is 3 m north, 4 m west negative, 5 m up in NWU
    assert skyc.ned_to_nwu(np.array([3.0, 4.0, -5.0])).tolist() == [3.0, -4.0, 5.0]
    assert skyc.nwu_to_ned(np.array([3.0, -4.0, 5.0])).tolist() == [3.0, 4.0, -5.0]


def test_exported_start_point_in_nwu(ex2: tuple[Path, Plan, Mission], tmp_path: Path):
    _, plan, mission = ex2
    out = tmp_path / "show.skyc"
    skyc.export_skyc(plan, mission, out)
    show = skyc.read_skyc(out)
    d2 = next(d for d in show["swarm"]["drones"] if d["settings"]["name"] == "d2")
    t, start, _ = d2["settings"]["trajectory"]["points"][0]
    # mission: d2 starts at NED (2.4721, 7.6085, -5.0): north, east, 5 m up
    assert t == 0.0
    assert start == pytest.approx([2.4721, -7.6085, 5.0], abs=1e-12)
    t_end, goal, _ = d2["settings"]["trajectory"]["points"][-1]
    assert goal == pytest.approx([-2.4721, 7.6085, 5.0], abs=1e-12)
    assert t_end == pytest.approx(plan.t_end, abs=1e-3)


def test_millisecond_knots():
    knots = skyc.millisecond_knots(7.4481234, 4)
    assert knots[0] == 0.0 and knots[-1] == pytest.approx(7.449)
    assert np.allclose(knots * 1000, np.round(knots * 1000))
    assert len(knots) == 5


def _wiggle(tmp_path: Path) -> tuple[Plan, Mission, Path]:
    """Drone ``a`` hovers, ``b`` sweeps past it on a wiggly degree-8 curve: R is set just under
    their closest approach, so a coarse cubic fit brings them closer than R."""
    t_end, z = 4.0, -5.0
    a = np.tile([0.0, 0.0, z], (9, 1))
    xs = np.array([-4, -4, -4, -1, 0, 1, 4, 4, 4], dtype=float)
    ys = np.array([1.6, 1.6, 1.6, -2.0, 4.0, -2.0, 1.6, 1.6, 1.6])
    b = np.stack([xs, ys, np.full(9, z)], axis=1)
    probe = Plan(
        "wiggle",
        "ned",
        3,
        [
            Trajectory("a", [BezierSegment(0.0, t_end, a)]),
            Trajectory("b", [BezierSegment(0.0, t_end, b)]),
        ],
    )
    data = {
        "name": "wiggle",
        "frame": "ned",
        "dims": 3,
        "planner": {"degree": 8, "segments": 1, "duration": t_end},
        "limits": {"v_max": [50.0] * 3, "a_max": [200.0] * 3, "safety_distance": 0.1},
        "drones": [
            {"id": "a", "start": {"position": a[0].tolist()}, "goal": {"position": a[-1].tolist()}},
            {"id": "b", "start": {"position": b[0].tolist()}, "goal": {"position": b[-1].tolist()}},
        ],
        "obstacles": [],
    }
    path = tmp_path / "wiggle.yaml"
    path.write_text(yaml.safe_dump(data))
    closest = check_plan(probe, load_mission(str(path))).min_separation
    data["limits"]["safety_distance"] = round(closest - 0.003, 4)
    path.write_text(yaml.safe_dump(data))
    probe.certified = Certified.of(data["limits"]["safety_distance"], 0.0)
    return probe, load_mission(str(path)), path


def test_coarse_conversion_breaking_separation_is_refused(tmp_path: Path):
    plan, mission, _ = _wiggle(tmp_path)
    assert check_plan(plan, mission).ok  # the plan itself is certified
    out = tmp_path / "coarse.skyc"
    with pytest.raises(skyc.SkycExportError) as err:
        skyc.export_skyc(plan, mission, out, tolerance=0.5)
    assert "not certified" in str(err.value) and "m short of" in str(err.value)
    assert not out.exists()
    skyc.export_skyc(plan, mission, out, tolerance=0.001)  # fine enough: certified, written
    assert check_plan(skyc.plan_from_show(skyc.read_skyc(out)), mission).ok


def test_cli_refuses_coarse_with_exit_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    plan, _, mission_path = _wiggle(tmp_path)
    plan_path, out = tmp_path / "wiggle.plan.json", tmp_path / "w.skyc"
    plan.save(plan_path)
    argv = ["export", str(plan_path), "--mission", str(mission_path), "-o", str(out)]
    assert cli.main([*argv, "--tolerance", "0.5"]) == 1
    assert "not exported" in capsys.readouterr().err
    assert not out.exists()


def test_cli_end_to_end(
    ex2: tuple[Path, Plan, Mission], tmp_path: Path, capsys: pytest.CaptureFixture[str]
):
    plan_path, plan, mission = ex2
    out = tmp_path / "show.skyc"
    argv = ["export", str(plan_path), "--mission", str(EXAMPLE), "--format", "skyc"]
    assert cli.main([*argv, "-o", str(out)]) == 0
    assert "CERTIFIED" in capsys.readouterr().out
    show = skyc.read_skyc(out)
    assert len(show["swarm"]["drones"]) == 5
    assert check_plan(skyc.plan_from_show(show, like=plan), mission).ok


def test_cli_wrong_mission_is_refused(
    ex2: tuple[Path, Plan, Mission], tmp_path: Path, capsys: pytest.CaptureFixture[str]
):
    plan_path, _, _ = ex2
    _, _, other = _wiggle(tmp_path)
    out = tmp_path / "x.skyc"
    assert cli.main(["export", str(plan_path), "--mission", str(other), "-o", str(out)]) == 1
    assert "plan itself is not certified" in capsys.readouterr().err
    assert not out.exists()
