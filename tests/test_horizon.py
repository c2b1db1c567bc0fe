"""The receding horizon (gcs_bezier.planner.horizon, mission option planner.horizon): every
horizon plan ends each drone at rest at a free terminal point and is certified by the exact
checker (run here, not taken from the planner); the joined plan reaches the goals and passes
the exact checker against the mission; a drone stops short of a blocked way; the option
round-trips through the mission file and bad values are refused with a clear message."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from gcs_bezier import cli
from gcs_bezier.budget import budgeted
from gcs_bezier.checker import check_plan
from gcs_bezier.mission import Mission, MissionError, load_mission, mission_to_dict, parse_mission
from gcs_bezier.plan import Plan
from gcs_bezier.planner import horizon as hz
from gcs_bezier.planner.fleet import plan_mission
from gcs_bezier.planner.horizon import (
    MARGIN,
    REACH,
    RecedingResult,
    plan_horizon,
    plan_receding,
    reach_distance,
    reach_time,
    replan_horizon,
    rest_point_free,
    terminal_points,
)
from gcs_bezier.planner.replan import world_at

ROOT = Path(__file__).resolve().parents[1]
EX1 = ROOT / "examples" / "paper_ex1_two_drones.yaml"
EX2 = ROOT / "examples" / "paper_ex2_five_drones.yaml"
SWAP16 = ROOT / "examples" / "swap16.yaml"
REST_TOL = 1e-6  # m/s, m/s^2: at rest at the end of a horizon


def with_horizon(data: dict[str, Any], length: float, period: float) -> dict[str, Any]:
    out = copy.deepcopy(data)
    out["planner"]["horizon"] = {"length": length, "period": period}
    return out


def swap_like(keep: list[str], length: float, period: float, e: float | None = None) -> Mission:
    """examples/swap16.yaml with only the drones ``keep`` (antipodal swaps through the centre)."""
    data = yaml.safe_load(SWAP16.read_text())
    data["drones"] = [d for d in data["drones"] if d["id"] in keep]
    if e is not None:
        data["limits"]["tracking_tolerance"] = e
    return parse_mission(with_horizon(data, length, period))


def assert_horizons_safe(mission: Mission, result: RecedingResult) -> None:
    """Every certified horizon plan passes the exact checker against its own sub-mission and
    ends every drone at rest at a point inside the free space (budgeted: R + 2e apart, radii
    + e, the fence shrunk by e), clear of every obstacle's path from then on."""
    e = float(mission.limits.tracking_tolerance or 0.0)
    assert result.steps, "no horizon planned"
    for step in result.steps:
        if not step.certified:
            continue
        h = step.horizon
        assert h is not None and h.plan is not None and h.mission is not None
        report = check_plan(h.plan, h.mission, tracking_tolerance=e)
        assert report.ok, f"t = {step.t_switch}: {report.verdict()}"
        end, length = h.plan.t_end, mission.planner.horizon.length  # type: ignore[union-attr]
        assert end == pytest.approx(length) or (step.final and end < length)
        ends = []
        for tr in h.plan.trajectories:
            assert np.max(np.abs(tr.velocity(end))) <= REST_TOL, (step.t_switch, tr.id)
            assert np.max(np.abs(tr.acceleration(end))) <= REST_TOL, (step.t_switch, tr.id)
            ends.append(tr.position(end))
        world = budgeted(world_at(mission, step.t_switch, keep_unknown=True), e)
        r = float(world.limits.safety_distance)
        for i, q in enumerate(ends):
            others = [o for j, o in enumerate(ends) if j != i]
            assert min((np.linalg.norm(q - o) for o in others), default=np.inf) >= r
            if world.geofence is not None:
                assert world.geofence.contains(q)
            for ob in world.obstacles:  # at rest from the end of the horizon on
                for t in np.linspace(end, end + 60.0, 601):
                    c = ob.center_at(t)
                    assert np.linalg.norm(q[: len(c)] - c) >= float(ob.radius), (ob.id, t)


def assert_joined_certified(mission: Mission, result: RecedingResult) -> Plan:
    """The joined plan reaches the goals and passes the exact checker against ``mission``."""
    assert result.reached, result.reason
    plan = result.plan
    assert plan is not None
    report = check_plan(plan, mission)
    assert report.ok, report.verdict()
    for d in mission.drones:
        tr = plan.trajectory(d.id)
        assert np.allclose(tr.position(plan.t_end), d.goal.position, atol=1e-6)
        assert np.allclose(tr.position(0.0), d.start.position, atol=1e-6)
    return plan


# --- the mission option ------------------------------------------------------------------------


def test_horizon_option_round_trips_and_defaults_to_the_whole_way(tmp_path: Path) -> None:
    data = yaml.safe_load(EX2.read_text())
    whole = parse_mission(data)
    assert whole.planner.horizon is None
    assert "horizon" not in mission_to_dict(whole)["planner"]  # plan files / dicts unchanged
    path = tmp_path / "h.yaml"
    path.write_text(yaml.safe_dump(with_horizon(data, 4, 1.5)))
    m = load_mission(path)
    assert m.planner.horizon is not None
    assert (m.planner.horizon.length, m.planner.horizon.period) == (4.0, 1.5)
    dumped = mission_to_dict(m)
    assert dumped["planner"]["horizon"] == {"length": 4.0, "period": 1.5}
    again = tmp_path / "again.yaml"
    again.write_text(yaml.safe_dump(dumped))
    assert load_mission(again) == m
    data["planner"]["horizon"] = None  # null: the whole way, written out as nothing
    assert parse_mission(data) == whole


@pytest.mark.parametrize(
    ("horizon", "message"),
    [
        (
            {"length": 4, "period": 4},
            "planner.horizon.period: must be shorter than the horizon length 4 s (got 4 s)",
        ),
        ({"length": 4}, "planner.horizon: missing field 'period'"),
        ({"length": -2, "period": 1}, "planner.horizon.length: must be >= 0.001 (got -2)"),
        ({"length": 4, "period": 0}, "planner.horizon.period: must be > 0 (got 0)"),
        ({"lenght": 4, "period": 1}, "did you mean 'length'?"),
        ({"length": "4", "period": 1}, "planner.horizon.length: expected a number"),
        (4, "planner.horizon: expected a mapping"),
    ],
)
def test_bad_horizon_refused_with_a_clear_message(horizon: Any, message: str) -> None:
    data = yaml.safe_load(EX2.read_text())
    data["planner"]["horizon"] = horizon
    with pytest.raises(MissionError) as info:
        parse_mission(data, "m.yaml")
    assert message in str(info.value)
    assert any("planner.horizon" in p for p in info.value.problems)


# --- terminal points -----------------------------------------------------------------------


def test_reach_distance_trapezoid_and_triangle() -> None:
    v, a = np.array([3.0, 3.0]), np.array([4.0, 4.0])
    # long horizon: cruise at v (3 (6 - 3 / 4) = 15.75 m); short: triangle a h^2 / 4
    assert reach_distance(np.array([1.0, 0.0]), v, a, 6.0) == pytest.approx(15.75)
    assert reach_distance(np.array([1.0, 0.0]), v, a, 1.0) == pytest.approx(1.0)
    # diagonal: each axis carries 1/sqrt(2) of the motion, so the limits along it are sqrt(2)x
    diag = np.array([1.0, 1.0]) / np.sqrt(2.0)
    vd, ad = 3.0 * np.sqrt(2.0), 4.0 * np.sqrt(2.0)
    assert reach_distance(diag, v, a, 6.0) == pytest.approx(vd * (6.0 - vd / ad))
    assert reach_distance(np.zeros(2), v, a, 6.0) == 0.0
    for h in (0.5, 1.0, 1.5, 3.0, 6.0):  # reach_time inverts it, on both sides of 2 v / a
        for u in (np.array([1.0, 0.0]), diag):
            assert reach_time(u, v, a, reach_distance(u, v, a, h)) == pytest.approx(h)


def test_rest_point_refused_on_a_moving_obstacles_path_and_near_others() -> None:
    data = {
        "name": "rest",
        "dims": 2,
        "planner": {"duration": 10.0},
        "limits": {"v_max": 2.0, "a_max": 2.0, "safety_distance": 1.0},
        "drones": [{"id": "a", "start": {"position": [0, 0]}, "goal": {"position": [5, 0]}}],
        "obstacles": [
            {"id": "mover", "type": "sphere", "center": [-10, 0], "radius": 1, "velocity": [1, 0]}
        ],
        "geofence": {"min": [-30, -5], "max": [30, 5]},
    }
    world = parse_mission(data)
    ahead, behind = np.array([5.0, 0.0]), np.array([-20.0, 0.0])
    assert not rest_point_free(ahead, world, 5.0, [])  # far now, but it comes by later
    assert rest_point_free(behind, world, 5.0, [])  # it has passed by then
    assert rest_point_free(np.array([5.0, 3.0]), world, 5.0, [])  # beside its path
    assert not rest_point_free(np.array([5.0, 3.0]), world, 5.0, [np.array([5.0, 3.9])])
    assert not rest_point_free(np.array([5.0, 4.99]), world, 5.0, [])  # on the fence


def test_terminal_stops_short_of_a_blocked_point_and_goes_around() -> None:
    """The straight-line reach point lies inside a rock: the first terminal point is outside
    it (beside it, nearer than the reach), the first plan is certified and ends there at rest,
    and the receding loop goes around the rock to the goal."""
    data = {
        "name": "rock",
        "dims": 2,
        "planner": {"degree": 7, "duration": 20.0, "horizon": {"length": 5.0, "period": 1.5}},
        "limits": {"v_max": 2.0, "a_max": 2.0, "safety_distance": 1.0},
        "drones": [{"id": "a", "start": {"position": [0, 0]}, "goal": {"position": [20, 0]}}],
        "obstacles": [{"id": "rock", "type": "sphere", "center": [4.0, 0.0], "radius": 1.5}],
    }
    mission = parse_mission(data)
    p0 = np.zeros(2)
    reach = REACH[0] * reach_distance(np.array([1.0, 0.0]), np.full(2, 2.0), np.full(2, 2.0), 5.0)
    assert np.linalg.norm(np.array([reach, 0.0]) - [4.0, 0.0]) < 1.5  # the raw point: blocked
    ends = terminal_points(mission, {"a": (p0, p0, p0)}, 5.0, REACH[0])
    assert isinstance(ends, dict)
    q = ends["a"]
    assert np.linalg.norm(q - [4.0, 0.0]) >= 1.5 and np.linalg.norm(q) <= reach + 1e-9
    result = plan_receding(mission)
    assert_horizons_safe(mission, result)
    first = result.steps[0].horizon
    assert first is not None and first.plan is not None
    assert np.allclose(first.plan.trajectory("a").position(5.0), q)
    assert len(result.steps) > 2
    assert_joined_certified(mission, result)


def test_a_drone_keeps_its_rest_point_when_the_others_would_crowd_it() -> None:
    """Two slow drones at rest 0.5 m more than the rest spacing apart, each heading past the
    other (a reach of about 1.1 m): chosen greedily, whichever chooses first moves up to the
    other's point and leaves it none, in either order. With the points they rest at kept,
    the first moves up to the spacing from the other's point and the other keeps its own."""
    data = {
        "name": "face-to-face",
        "dims": 2,
        "planner": {"degree": 7, "duration": 20.0, "horizon": {"length": 4.0, "period": 1.5}},
        "limits": {"v_max": 1.0, "a_max": 0.5, "safety_distance": 2.0},
        "drones": [
            {"id": "a", "start": {"position": [0, 0]}, "goal": {"position": [10, 0]}},
            {"id": "b", "start": {"position": [2.6, 0]}, "goal": {"position": [-8, 0]}},
        ],
    }
    world = parse_mission(data)
    spacing = 2.0 * (1.0 + MARGIN)
    zero = np.zeros(2)
    states = {d.id: (np.asarray(d.start.position, float), zero, zero) for d in world.drones}
    reach = REACH[0] * reach_distance(np.array([1.0, 0.0]), np.ones(2), np.full(2, 0.5), 4.0)
    assert reach > 2.6 + 1e-3 - spacing  # enough to crowd the other drone's point
    greedy = terminal_points(world, states, 4.0, REACH[0])
    assert isinstance(greedy, str) and "no free rest point" in greedy
    kept = {d: s[0] for d, s in states.items()}
    ends = terminal_points(world, states, 4.0, REACH[0], kept)
    assert isinstance(ends, dict), ends
    assert np.linalg.norm(ends["a"] - ends["b"]) >= spacing - 1e-9
    moved = [d for d in ends if np.linalg.norm(ends[d] - kept[d]) > 1e-9]
    assert len(moved) == 1 and np.linalg.norm(ends[moved[0]] - kept[moved[0]]) > 0.0
    # the horizon planner keeps the points of drones at rest by itself: certified
    h = plan_horizon(world, states, 4.0)
    assert h.plan is not None and h.mission is not None and check_plan(h.plan, h.mission).ok


def test_a_blocked_corridor_stops_short_at_rest_and_says_so() -> None:
    """A rock closes a corridor of the geofence: no plan reaches the goal (the whole-way
    planner finds none either); every horizon stops the drone short of the rock, at rest, and
    the loop gives up saying the drones come no nearer."""
    data = {
        "name": "corridor",
        "dims": 2,
        "planner": {"degree": 7, "duration": 20.0, "horizon": {"length": 5.0, "period": 1.5}},
        "limits": {"v_max": 2.0, "a_max": 2.0, "safety_distance": 1.0},
        "drones": [{"id": "a", "start": {"position": [0, 0]}, "goal": {"position": [20, 0]}}],
        "obstacles": [{"id": "rock", "type": "sphere", "center": [6.0, 0.0], "radius": 1.5}],
        "geofence": {"min": [-2.0, -1.0], "max": [22.0, 1.0]},
    }
    mission = parse_mission(data)
    assert not plan_mission(mission).certified
    result = plan_receding(mission, max_steps=40)
    assert not result.reached and result.plan is None
    assert "no nearer" in result.reason
    assert_horizons_safe(mission, result)
    assert any(s.certified for s in result.steps)
    joined = result.joined
    assert joined is not None
    x_end = joined.trajectory("a").position(joined.t_end)
    assert x_end[0] <= 6.0 - 1.5  # short of the rock
    assert np.max(np.abs(joined.trajectory("a").velocity(joined.t_end))) <= REST_TOL


# --- the receding loop -------------------------------------------------------------------------


def test_swap_reaches_the_goals_with_replans_every_period() -> None:
    """Six drones of swap16 through the centre, 4 s ahead every second: several horizons,
    the first ones short of the goals, all certified and at rest at free points, the joined
    plan certified and at the goals."""
    mission = swap_like(["d1", "d3", "d6", "d9", "d11", "d14"], length=4.0, period=1.0)
    result = plan_receding(mission)
    assert_horizons_safe(mission, result)
    plan = assert_joined_certified(mission, result)
    assert len(result.steps) >= 4 and not result.steps[0].final and result.steps[-1].final
    first = result.steps[0].horizon
    assert first is not None and first.plan is not None
    for d in mission.drones:  # 24 m away, at most REACH x 12 m covered in the first 4 s
        q = first.plan.trajectory(d.id).position(first.plan.t_end)
        assert np.linalg.norm(q - d.goal.position) > 10.0
    starts = [s.t_switch for s in result.steps]
    assert starts == pytest.approx([float(k) for k in range(len(starts))])
    assert starts[-1] < plan.t_end <= starts[-1] + 4.0 + 1e-9  # the last one may be shorter
    stats = plan.stats["horizon"]
    assert stats["replans"] == len(result.steps) and stats["length"] == 4.0


def test_swap_with_a_tracking_budget_keeps_r_plus_2e() -> None:
    mission = swap_like(["d1", "d5", "d9", "d13"], length=5.0, period=1.5, e=0.4)
    result = plan_receding(mission)
    assert_horizons_safe(mission, result)  # rest points R + 2e = 2.3 m apart
    plan = assert_joined_certified(mission, result)
    report = check_plan(plan, mission)
    assert report.certified is not None and report.certified.separation == pytest.approx(2.3)
    assert report.min_separation >= 2.3 - 1e-6


def test_paper_example_2_with_a_horizon() -> None:
    mission = parse_mission(with_horizon(yaml.safe_load(EX2.read_text()), 4.0, 1.0))
    result = plan_receding(mission)
    assert_horizons_safe(mission, result)
    assert_joined_certified(mission, result)
    assert len(result.steps) > 1


def test_paper_example_1_rests_clear_of_the_moving_obstacles() -> None:
    """Example 1 with every obstacle known (as `plan` takes them): the terminal points stay
    clear of the walkers' paths from the end of each horizon on (assert_horizons_safe)."""
    mission = parse_mission(with_horizon(yaml.safe_load(EX1.read_text()), 5.0, 1.5))
    result = plan_receding(mission)
    assert_horizons_safe(mission, result)
    assert_joined_certified(mission, result)


def test_rest_points_keep_off_a_head_on_movers_path() -> None:
    """A disc comes head-on along the drone's line: the straight-line rest points are free
    now but on its path later, so every terminal point is beside the line until the disc has
    passed; the drone dodges it and reaches the goal, certified."""
    data = {
        "name": "mover",
        "dims": 2,
        "planner": {"degree": 7, "duration": 20.0, "horizon": {"length": 5.0, "period": 1.5}},
        "limits": {"v_max": 2.0, "a_max": 2.0, "safety_distance": 1.0},
        "drones": [{"id": "a", "start": {"position": [0, 0]}, "goal": {"position": [20, 0]}}],
        "obstacles": [
            {"id": "disc", "type": "sphere", "center": [30, 0], "radius": 1, "velocity": [-1, 0]}
        ],
    }
    mission = parse_mission(data)
    assert not rest_point_free(np.array([4.4, 0.0]), mission, 5.0, [])  # on the line
    result = plan_receding(mission)
    assert_horizons_safe(mission, result)
    assert_joined_certified(mission, result)
    for step in result.steps[:-1]:  # the disc reaches x = 20 at t = 10: off the line till then
        h = step.horizon
        assert h is not None and h.plan is not None
        if step.t_switch + 5.0 < 10.0:
            assert abs(h.plan.trajectory("a").position(5.0)[1]) >= 1.0, step.t_switch


def test_a_failed_replan_keeps_the_plan_that_stops(monkeypatch: pytest.MonkeyPatch) -> None:
    """Replans 2 to 6 fail: the fleet flies its last plan to rest and holds there (past that
    plan's end), then the next replan starts from rest; the joined plan is still certified."""
    real = hz.plan_horizon
    calls: list[float] = []

    def flaky(world: Mission, states: Any, length: float, **kw: Any) -> hz.HorizonResult:
        calls.append(length)
        if 2 <= len(calls) <= 6:
            return hz.HorizonResult(None, None, reason="made to fail")
        return real(world, states, length, **kw)

    monkeypatch.setattr(hz, "plan_horizon", flaky)
    mission = swap_like(["d1", "d9"], length=3.0, period=1.0)
    result = plan_receding(mission)
    assert [s.certified for s in result.steps[:7]] == [True] + [False] * 5 + [True]
    plan = assert_joined_certified(mission, result)
    tr = plan.trajectory("d1")
    assert np.max(np.abs(tr.velocity(np.linspace(3.0, 5.0, 9)))) <= REST_TOL  # held at rest


def test_plan_horizon_from_a_moving_state() -> None:
    """From a drone moving at speed (a switch state), the horizon plan starts in that state
    and still ends at rest, certified."""
    mission = swap_like(["d1", "d9"], length=4.0, period=1.0)
    v = np.array([-3.0, 0.5, 0.0])
    states = {
        "d1": (np.array([6.0, 0.0, -5.0]), v, np.array([0.5, 0.0, 0.0])),
        "d9": (np.array([-6.0, 2.0, -5.0]), -v, np.zeros(3)),
    }
    h = plan_horizon(mission, states, 4.0)
    assert h.plan is not None and h.mission is not None
    assert check_plan(h.plan, h.mission).ok
    tr = h.plan.trajectory("d1")
    assert np.allclose(tr.velocity(0.0), v) and np.allclose(tr.velocity(4.0), 0.0, atol=1e-6)


def test_replan_horizon_of_a_plan_flown_joins_c2_and_knows_what_is_known() -> None:
    """The flight's view (paper example 1): the whole-way plan made at t = 0, replanned with
    the horizon at t = 6 s knowing what has appeared by then (walker1, not walker2): the piece
    is certified against that world and ends at rest, the joined plan is the old one up to the
    switch and C2 there."""
    mission = parse_mission(with_horizon(yaml.safe_load(EX1.read_text()), 5.0, 1.5))
    first = plan_mission(world_at(mission, 0.0))
    assert first.certified and first.plan is not None
    joined, h = replan_horizon(mission, first.plan, 6.0, known_at=6.0)
    assert joined is not None and h.plan is not None and h.mission is not None
    assert [o.id for o in h.mission.obstacles] == ["pillar", "disc", "walker1"]
    assert check_plan(h.plan, h.mission).ok
    assert joined.t_end == pytest.approx(6.0 + h.plan.t_end)
    for tr in joined.trajectories:
        old = first.plan.trajectory(tr.id)
        assert np.allclose(tr.position(3.0), old.position(3.0))
        for f in (tr.position, tr.velocity, tr.acceleration):  # C2 at the switch
            assert np.allclose(f(6.0 - 1e-9), f(6.0 + 1e-9), atol=1e-6)
        assert np.allclose(tr.velocity(joined.t_end), 0.0, atol=REST_TOL)


# --- the command line -----------------------------------------------------------------------


def test_gcs_bezier_plan_honours_the_horizon(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "ex2h.yaml"
    path.write_text(yaml.safe_dump(with_horizon(yaml.safe_load(EX2.read_text()), 4.0, 1.0)))
    assert cli.main(["plan", str(path), "-o", "h.json"]) == 0
    out = capsys.readouterr().out
    assert "receding horizon" in out and "4.0 s ahead every 1.0 s" in out
    plan = Plan.load(tmp_path / "h.json")
    mission = load_mission(path)
    assert check_plan(plan, mission).ok
    assert plan.mission == mission.name and plan.stats["horizon"]["replans"] > 1
    assert cli.main(["check", "h.json", "--mission", str(path)]) == 0
